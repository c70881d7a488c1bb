"""The ``pkmstiff compile`` command: compile numba's kernels now (or load them from numba's disk
cache), so that no later call waits for them (:func:`pkmstiff.compile_kernels`)."""

from __future__ import annotations

from ._common import EXIT_OK, dump_json

__all__ = ["register", "run"]


def register(subparsers) -> None:
    """Add the ``compile`` subcommand."""
    p = subparsers.add_parser(
        "compile", help="compile the numba kernels once (cached for later runs)",
        description="Compile the compiled kernels of pkmstiff (numba) now and store them in "
                    "numba's disk cache, or load them from it where they are there already, and "
                    "report the time. Without it they are compiled by the first call big enough "
                    "to need them (one line on stderr says so), while smaller calls run on numpy; "
                    "once per machine, numba version and pkmstiff install (~50-70 s on 2 cores).")
    p.add_argument("--json", action="store_true",
                   help="print the result as JSON (seconds, compiled, cache)")
    p.set_defaults(run=run)


def run(args, out) -> int:
    """Run ``pkmstiff compile``: one line (or JSON) on ``out``; exit status 0."""
    from .. import compile_kernels

    report = compile_kernels()
    if args.json:
        dump_json({"seconds": report["seconds"], "compiled": report["compiled"],
                   "not_reached": report["not_reached"], "cache": report["cache"]}, out)
        return EXIT_OK
    what = (f"compiled {len(report['compiled'])} kernels" if report["compiled"]
            else "the kernels were in numba's cache: loaded")
    print(f"{what} in {report['seconds']:.1f} s (cache: {report['cache']})", file=out)
    if report["not_reached"]:
        print(f"not compiled (no call reached them): {', '.join(report['not_reached'])}", file=out)
    return EXIT_OK
