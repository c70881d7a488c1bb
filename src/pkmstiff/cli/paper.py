"""The ``pkmstiff paper`` command: the paper's Tables 1-3 beside the library's numbers, and the
identification of the examples' parameters from the paper's unloaded rows (``--identify``)."""

from __future__ import annotations

from ._common import dump_json

__all__ = ["register", "run"]


def register(subparsers) -> None:
    """Add the ``paper`` subcommand."""
    p = subparsers.add_parser(
        "paper", help="reproduce the paper's Tables 1-3 with the Orthoglide examples",
        description="Recompute the paper's Tables 1-3 (3-PUU and 3-PRPaR Orthoglide at Q0, Q1, Q2, "
                    "unloaded and loaded with delta_t = (0.5, 0.5, 0.5, 0, 0, 0)) and print them "
                    "beside the published values, with the relative differences, the paper's two "
                    "conclusions checked and two diagnostics. With --identify, instead rerun the "
                    "joint identification of the examples' parameters from the paper's unloaded "
                    "rows (Tables 1 and 2) and print the fitted values, their intervals, the "
                    "identifiability diagnostics and the residuals.")
    p.add_argument("--puu", help="3-PUU robot file (default: examples/orthoglide_3puu.yaml)")
    p.add_argument("--prpar", help="3-PRPaR robot file (default: examples/orthoglide_3prpar.yaml)")
    p.add_argument("--method", choices=("newton", "fixed-point"), default="newton",
                   help="equilibrium solver of the loaded mode (default newton)")
    p.add_argument("--no-diagnostics", action="store_true",
                   help="skip the matched-force diagnostic at Q2")
    p.add_argument("--mirror", action="store_true",
                   help="use the mirror images of the robot files (reflected through y = z): the "
                        "same Tables 1-2, opposite moments M")
    p.add_argument("--identify", action="store_true",
                   help="rerun the identification from the paper's unloaded rows instead")
    p.add_argument("--start", choices=("guess", "files"), default="guess",
                   help="with --identify: start from the documented neutral guesses (default) or "
                        "from the values in the robot files")
    p.add_argument("--per-robot", action="store_true",
                   help="with --identify: also fit each table alone with pkmstiff.identify "
                        "(identifiability of each robot's parameters from its own table; ~25 s)")
    p.add_argument("--free-offset", action="store_true",
                   help="with --identify: also fit the foot offset (80 mm in the examples; it is "
                        "not identifiable from the paper's tables)")
    p.add_argument("--write", metavar="DIR",
                   help="with --identify: write the fitted robot files into DIR")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--no-progress", action="store_true",
                   help="with --identify: no progress lines on stderr")
    p.set_defaults(run=run)


def _files(args):
    """The robot files: ``{"3-PUU": path, "3-PRPaR": path}``, the examples unless --puu/--prpar."""
    from ..paper import default_examples

    files = default_examples() if not (args.puu and args.prpar) else {}
    if args.puu:
        files["3-PUU"] = args.puu
    if args.prpar:
        files["3-PRPaR"] = args.prpar
    return files


def _check_folder(path) -> None:
    """--write DIR: fail before fitting if DIR is a file or cannot be created."""
    import os
    from pathlib import Path

    from ..errors import InputError

    p = Path(path)
    if p.exists() and not p.is_dir():
        raise InputError(f"--write {path}: not a folder (a file of that name exists)")
    parent = p.absolute()
    while not parent.exists():
        parent = parent.parent
    if not os.access(parent, os.W_OK):
        raise InputError(f"--write {path}: cannot write into {parent} (permission denied)")


def run(args, out) -> int:
    """Run ``pkmstiff paper``: the Tables 1-3 comparison, or with --identify the identification
    from the paper's unloaded rows, as text or JSON on ``out``; exit status 0."""
    from ..paper import comparison_json, format_report, reproduce

    files = _files(args)
    if args.identify:
        return _identify(args, files, out)
    cmp = reproduce(files, method=args.method, diagnostics=not args.no_diagnostics,
                    mirror=args.mirror)
    if args.json:
        dump_json(comparison_json(cmp), out)
    else:
        print(format_report(cmp), file=out)
    return 0


def _identify(args, files, out) -> int:
    """``paper --identify``: the fit, its report, and the fitted files written to --write."""
    from ..paper import FIT_PARAMETERS, FOOT_OFFSET, identify_paper

    params = FIT_PARAMETERS + ((FOOT_OFFSET,) if args.free_offset else ())
    if args.write:
        _check_folder(args.write)
    fit = identify_paper(files, start=args.start, parameters=params, per_robot=args.per_robot,
                         progress=None if args.no_progress else True)
    written = fit.write(args.write) if args.write else {}
    if args.json:
        doc = fit.to_dict()
        doc["files"] = {k: str(v) for k, v in files.items()}
        doc["written"] = {k: str(v) for k, v in written.items()}
        dump_json(doc, out)
    else:
        print(fit.summary(), file=out)
        for robot, path in written.items():
            print(f"wrote {robot}: {path}", file=out)
    return 0
