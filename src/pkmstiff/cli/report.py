"""The ``pkmstiff report`` command: a self-contained HTML stiffness report (see :mod:`pkmstiff.report`)."""

from __future__ import annotations

from ._common import angle, finite, note

__all__ = ["register", "run"]


def register(subparsers) -> None:
    """Add the ``report`` subcommand."""
    p = subparsers.add_parser(
        "report", help="self-contained HTML report: model, compliance tables, loaded mode, maps",
        description="Write one self-contained HTML page (no network needed to view it) with the model "
                    "summary, the compliance tables at characteristic points, unloaded and loaded "
                    "(as in the paper's Tables 1-3), workspace maps and, with two robot files, a "
                    "side-by-side comparison.")
    p.add_argument("robot", help="robot file (format pkmstiff/1)")
    p.add_argument("robot2", nargs="?", default=None, help="second robot file, to compare with")
    p.add_argument("-o", "--output", default="report.html", help="HTML file to write (default report.html)")
    p.add_argument("--point", nargs=3, type=finite, action="append", metavar=("X", "Y", "Z"),
                   help="a characteristic point (tool point position, length unit of the file); "
                        "repeat for several, labelled Q0, Q1, ... (default from the robot: the "
                        "Orthoglide's Q0 = 0, Q1 = -73.65, Q2 = 126.35 on x = y = z for a "
                        "translational robot whose home point is Q0, else the home pose and "
                        "points along x, y, z in the usable workspace around it)")
    p.add_argument("--points", metavar="FILE",
                   help="characteristic points from a text file: one point per line, 'X Y Z' or "
                        "'LABEL X Y Z' (commas or spaces; # starts a comment)")
    p.add_argument("--rotation", nargs=3, type=angle, default=None, metavar=("RX", "RY", "RZ"),
                   help="platform orientation at every point, a rotation vector in rad or e.g. "
                        "90deg (default: the first robot's home orientation, 0 for the Orthoglides)")
    p.add_argument("--displacement", nargs=6, type=finite, metavar=("DX", "DY", "DZ", "RX", "RY", "RZ"),
                   default=None,
                   help="prescribed platform displacement of the loaded mode (default 0.5 0.5 0.5 "
                        "0 0 0 without --wrench or --gravity; with --gravity: under the weights)")
    p.add_argument("--wrench", nargs=6, type=finite, metavar=("FX", "FY", "FZ", "MX", "MY", "MZ"),
                   default=None,
                   help="loaded mode under this external wrench at the tool point (world frame), "
                        "e.g. a machining force: the deflection, the loaded compliance, stability")
    p.add_argument("--gravity", nargs=3, type=finite, metavar=("GX", "GY", "GZ"), default=None,
                   help="loaded mode under gravity (world frame, force unit per mass unit, e.g. "
                        "0 0 -9.81 for N and kg): the weights of the robot's masses and payload, "
                        "alone (the robot's own weight), with --wrench or with --displacement")
    p.add_argument("--no-loaded", action="store_true", help="leave the loaded mode out")
    p.add_argument("--no-maps", action="store_true", help="leave the workspace maps out (faster)")
    p.add_argument("--map-n", type=int, default=31, metavar="N",
                   help="grid points per side of the workspace maps (default 31)")
    p.add_argument("--digits", type=int, default=3, help="significant digits in the tables (default 3)")
    p.add_argument("--title", help="page title (default from the robot names)")
    p.set_defaults(run=run)


#: the largest --points file a report reads: its characteristic points are a few table rows
MAX_POINTS_FILE_BYTES = 1 << 20


def _read_points(path):
    """The characteristic points of a --points file, ``[(label, [x, y, z]), ...]``: read by
    :func:`pkmstiff.maps.load_points` (labels ``Q<i>`` for the points the file does not label),
    at most :data:`MAX_POINTS_FILE_BYTES`, positions only."""
    from ..errors import InputError
    from ..maps import load_points

    points = load_points(path, labels=True, max_bytes=MAX_POINTS_FILE_BYTES,
                         purpose="a report's characteristic points")
    if points.rotation is not None:
        raise InputError(f"{path}: a report's characteristic points are positions, 'X Y Z' or "
                         "'LABEL X Y Z' (no rotations rx ry rz)", argument="points")
    return [(label, xyz.tolist()) for label, xyz in zip(points.labels, points.points)]


def _characteristic_points(args):
    """The points of --points and then --point (labelled Q0, Q1, ..., skipping the labels the
    --points file uses), or None for the report's default points."""
    points = None
    if args.points is not None:
        points = _read_points(args.points)
    if args.point:
        points = list(points or [])
        used = {label for label, _ in points}
        k = 0
        for p in args.point:
            while f"Q{k}" in used:
                k += 1
            used.add(f"Q{k}")
            points.append((f"Q{k}", p))
    return points


def _load(args) -> dict:
    """The loaded mode's keyword arguments of :func:`pkmstiff.report.write_report` (refusing the
    combinations that mean nothing with an InputError: one line, exit status 2)."""
    from ..errors import InputError
    from ..report.loads import DEFAULT

    given = [name for name, v in (("--displacement", args.displacement), ("--wrench", args.wrench),
                                  ("--gravity", args.gravity)) if v is not None]
    if args.no_loaded:
        if given:
            raise InputError(f"--no-loaded leaves the loaded mode out: it takes no {given[0]}",
                             argument="no_loaded")
        return {"displacement": None}
    if args.displacement is not None and args.wrench is not None:
        raise InputError("--displacement and --wrench exclude each other (the one is the other's "
                         "result); --gravity goes with either", argument="wrench")
    return {"displacement": DEFAULT if args.displacement is None else args.displacement,
            "wrench": args.wrench, "gravity": args.gravity}


def run(args, out) -> int:
    """Run ``pkmstiff report``: write the HTML report and name it on ``out``; exit status 0. How
    the default characteristic points were chosen (and the candidates dropped) goes to stderr as
    notes."""
    from ..errors import PkmstiffError
    from ..gravity import total_mass
    from ..report import write_report
    from ..report.loads import load_case
    from ..report.page import _digits, check_output
    from ..report.points import _load_robot, choose_points

    if args.map_n < 3:
        raise PkmstiffError(f"--map-n must be at least 3, got {args.map_n}")
    load = _load(args)
    load_case(**load)                   # refuse a bad load, digits or output before any work
    _digits(args.digits)
    check_output(args.output)
    points = _characteristic_points(args)
    robots = [args.robot] + ([args.robot2] if args.robot2 else [])
    if not args.no_maps:  # refuse maps that cannot fit before any work (the report would skip them)
        from ..maps import check_point_count, check_map_resources

        check_point_count([args.map_n, args.map_n], "the report's map grid (--map-n)",
                           "use a smaller --map-n, or --no-maps")
        check_map_resources(args.map_n ** 2, what="the report's maps (--map-n)",
                            matrices=("compliance",), copies=len(robots), points_allocated=False)
    robots = [_load_robot(r) for r in robots]
    choice = choose_points(robots, points, args.rotation)
    if choice.rule != "given":
        for line in choice.messages():
            note(line)
    if args.gravity is not None:
        for r in robots:
            if total_mass(r) == 0:
                note(f"{r.name} has no masses: --gravity has no effect on it")
    path = write_report(args.output, robots, points=choice, **load, maps=not args.no_maps,
                        map_n=args.map_n, digits=args.digits, title=args.title)
    size = path.stat().st_size
    print(f"wrote {path} ({size / 1024:.0f} kB)", file=out)
    return 0
