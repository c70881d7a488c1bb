"""The ``pkmstiff sweep`` command: run a design study (``docs/sweep.md``), in-process or on Dask.

Argument parsing and printing only; the study is read and run by :mod:`pkmstiff.sweep`. Errors are
:class:`pkmstiff.PkmstiffError` subclasses, printed by :func:`pkmstiff.cli.main` as one line.
"""

from __future__ import annotations

import sys

from ._common import EXIT_INTERRUPTED, check_output, dump_json, positive_int, positive_number

__all__ = ["register", "run"]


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
    where.add_argument("--workers", type=positive_int, metavar="N",
                       help="start a local Dask cluster with N worker processes for this run")
    where.add_argument("-j", "--jobs", type=positive_int, metavar="N",
                       help="in-process: evaluate N tasks at once, on threads (default: every "
                            "core this process may use); the results do not depend on it")
    p.add_argument("--chunk", type=positive_int, metavar="N",
                   help="points per task (default: the study's chunk, else 1024); results are "
                        "bit-for-bit reproducible for a given chunk")
    p.add_argument("-o", "--output", metavar="FILE.npz", help="write all results to an .npz file")
    p.add_argument("--csv", metavar="FILE.csv", help="write one row per (variant, point) to a CSV file")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--worker-timeout", type=positive_number("seconds"), default=60.0,
                   metavar="SECONDS",
                   help="with --workers or --scheduler: how long to wait for Dask workers to start "
                        "or to join the scheduler before giving up with an error (default 60)")
    p.add_argument("--quiet", "--no-progress", dest="quiet", action="store_true",
                   help="no progress on standard error (the task counter on a terminal, and the "
                        "Dask stages: starting the cluster, waiting for workers)")
    p.set_defaults(run=run)


def _check_outputs(args) -> None:
    """Fail before the run if -o or --csv cannot be written (a directory, a missing folder)."""
    for path, what in ((args.output, "results"), (args.csv, "CSV")):
        if path:
            check_output(path, what)


def _save(result, args):
    """Write the results to -o (.npz) and --csv, as asked."""
    if args.output:
        result.save_npz(args.output)
    if args.csv:
        result.save_csv(args.csv)


def run(args, out) -> int:
    """Run ``pkmstiff sweep``: the study, its summary (text or JSON) on ``out`` and the result
    files; exit status 0, or 130 when Ctrl-C stopped it (the finished tasks are written)."""
    from .._util.progress import ProgressBar, status
    from ..sweep import SweepInterrupted, load_study, run_study

    _check_outputs(args)
    study = load_study(args.study)
    show = not args.quiet and not args.json and sys.stderr.isatty()
    bar = ProgressBar(label="sweep tasks") if show else None
    try:
        result = run_study(study, scheduler=args.scheduler, workers=args.workers, chunk=args.chunk,
                           progress=bar, worker_timeout=args.worker_timeout,
                           report=None if args.quiet else status, n_jobs=args.jobs)
    except SweepInterrupted as exc:
        if bar is not None:
            bar.close()
        _save(exc.result, args)
        kept = " (finished tasks written; the rest has status 1, not evaluated)" \
            if args.output or args.csv else ""
        print(f"pkmstiff: interrupted{kept}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BaseException:
        if bar is not None:
            bar.close()          # the error's line starts on a line of its own
        raise
    _save(result, args)
    if args.json:
        doc = result.to_json()
        doc["output"] = {"npz": args.output, "csv": args.csv}
        dump_json(doc, out)
        return 0
    _print_summary(study, result, args, out)
    return 0


def _print_summary(study, result, args, out) -> None:
    """The study's text summary: what ran, the statistics table, the files written."""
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
