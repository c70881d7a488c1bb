"""The ``pkmstiff sweep`` command: run a design study (``docs/sweep.md``), in-process or on Dask.

Argument parsing and printing only; the study is read and run by :mod:`pkmstiff.sweep`. Errors are
:class:`pkmstiff.PkmstiffError` subclasses, printed by :func:`pkmstiff.cli.main` as one line.
"""

from __future__ import annotations

import json
import sys


def register(subparsers) -> None:
    """Add the ``sweep`` subcommand."""
    p = subparsers.add_parser(
        "sweep", help="design study: stiffness indices over design variants x workspace points",
        description="Evaluate a design study (format pkmstiff-study/1, see docs/sweep.md): every "
                    "variant of the design variables at every workspace point, in-process by "
                    "default or on Dask (pip install 'pkmstiff[dask]'). Prints per-variant "
                    "statistics over the valid points.")
    p.add_argument("study", help="study file (YAML, format pkmstiff-study/1)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--scheduler", metavar="ADDRESS",
                       help="run on a running Dask scheduler, e.g. tcp://10.0.0.1:8786")
    where.add_argument("--workers", type=_positive, metavar="N",
                       help="start a local Dask cluster with N worker processes for this run")
    p.add_argument("--chunk", type=_positive, metavar="N",
                   help="points per task (default: the study's chunk, else 1024); results are "
                        "bit-for-bit reproducible for a given chunk")
    p.add_argument("-o", "--output", metavar="FILE.npz", help="write all results to an .npz file")
    p.add_argument("--csv", metavar="FILE.csv", help="write one row per (variant, point) to a CSV file")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress line on standard error")
    p.set_defaults(run=_sweep)


def _positive(text: str) -> int:
    import argparse

    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def _progress(stream):
    def report(done, total):
        stream.write(f"\rpkmstiff sweep: {done}/{total} tasks")
        if done == total:
            stream.write("\n")
        stream.flush()
    return report


def _save(result, args):
    if args.output:
        result.save_npz(args.output)
    if args.csv:
        result.save_csv(args.csv)


def _sweep(args, out):
    from .sweep import SweepInterrupted, load_study, run_study

    study = load_study(args.study)
    show = not args.quiet and not args.json and sys.stderr.isatty()
    try:
        result = run_study(study, scheduler=args.scheduler, workers=args.workers, chunk=args.chunk,
                           progress=_progress(sys.stderr) if show else None)
    except SweepInterrupted as exc:
        _save(exc.result, args)
        kept = " (finished tasks written; the rest has status 1, not evaluated)" \
            if args.output or args.csv else ""
        print(f"\npkmstiff: interrupted{kept}", file=sys.stderr)
        return 130
    _save(result, args)
    if args.json:
        doc = result.to_json()
        doc["output"] = {"npz": args.output, "csv": args.csv}
        json.dump(doc, out, indent=2, allow_nan=False)
        print(file=out)
        return 0
    s = study
    V, P = len(result.variants), s.n_points
    print(f"{s.name}", file=out)
    print(f"robot {s.robot_source}; {V} variant(s) ({s.combine} of "
          f"{', '.join(v.name for v in s.variables) or 'no variables'}) x {P} point(s); "
          f"{result.scheduler}, chunk {result.chunk}, {result.elapsed:.2f} s", file=out)
    if s.wrench is not None:
        print(f"wrench ({', '.join(f'{w:g}' for w in s.wrench)}) at the tool point, world frame",
              file=out)
    print("statistics over the valid (reachable, non-singular) points of each variant\n", file=out)
    print(result.summary_table(), file=out)
    for path in (args.output, args.csv):
        if path:
            print(f"\nwrote {path}", file=out)
    return 0
