"""The ``pkmstiff paper`` command: the paper's Tables 1-3 beside the library's numbers."""

from __future__ import annotations

import json


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "paper", help="reproduce the paper's Tables 1-3 with the Orthoglide examples",
        description="Recompute the paper's Tables 1-3 (3-PUU and 3-PRPaR Orthoglide at Q0, Q1, Q2, "
                    "unloaded and loaded with delta_t = (0.5, 0.5, 0.5, 0, 0, 0)) and print them "
                    "beside the published values, with the relative differences and the paper's "
                    "two conclusions checked.")
    p.add_argument("--puu", help="3-PUU robot file (default: examples/orthoglide_3puu.yaml)")
    p.add_argument("--prpar", help="3-PRPaR robot file (default: examples/orthoglide_3prpar.yaml)")
    p.add_argument("--method", choices=("newton", "fixed-point"), default="newton")
    p.add_argument("--json", action="store_true", help="print the comparison as JSON")
    p.set_defaults(run=_run)


def _run(args, out):
    from .paper import comparison_json, default_examples, format_report, reproduce

    files = default_examples() if not (args.puu and args.prpar) else {}
    if args.puu:
        files["3-PUU"] = args.puu
    if args.prpar:
        files["3-PRPaR"] = args.prpar
    cmp = reproduce(files, method=args.method)
    if args.json:
        json.dump(comparison_json(cmp), out, indent=2, allow_nan=False)
        print(file=out)
    else:
        print(format_report(cmp), file=out)
    return 0
