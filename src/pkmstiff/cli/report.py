"""The ``pkmstiff report`` command: a self-contained HTML stiffness report (see :mod:`pkmstiff.report`)."""

from __future__ import annotations

from ._common import finite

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
                        "repeat for several, labelled Q0, Q1, ... (default: the Orthoglide's "
                        "Q0 = 0, Q1 = -73.65, Q2 = 126.35 on x = y = z when reachable, else points "
                        "found in the workspace)")
    p.add_argument("--points", metavar="FILE",
                   help="characteristic points from a text file: one point per line, 'X Y Z' or "
                        "'LABEL X Y Z' (commas or spaces; # starts a comment)")
    p.add_argument("--displacement", nargs=6, type=finite, metavar=("DX", "DY", "DZ", "RX", "RY", "RZ"),
                   default=[0.5, 0.5, 0.5, 0.0, 0.0, 0.0],
                   help="prescribed platform displacement of the loaded mode (default 0.5 0.5 0.5 0 0 0)")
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


def run(args, out) -> int:
    """Run ``pkmstiff report``: write the HTML report and name it on ``out``; exit status 0."""
    from ..errors import PkmstiffError
    from ..report import write_report

    if args.map_n < 3:
        raise PkmstiffError(f"--map-n must be at least 3, got {args.map_n}")
    points = _characteristic_points(args)
    robots = [args.robot] + ([args.robot2] if args.robot2 else [])
    if not args.no_maps:  # refuse maps that cannot fit before any work (the report would skip them)
        from ..maps import check_point_count, check_map_resources

        check_point_count([args.map_n, args.map_n], "the report's map grid (--map-n)",
                           "use a smaller --map-n, or --no-maps")
        check_map_resources(args.map_n ** 2, what="the report's maps (--map-n)",
                            matrices=("compliance",), copies=len(robots), points_allocated=False)
    path = write_report(args.output, robots, points=points,
                        displacement=None if args.no_loaded else args.displacement,
                        maps=not args.no_maps, map_n=args.map_n, digits=args.digits, title=args.title)
    size = path.stat().st_size
    print(f"wrote {path} ({size / 1024:.0f} kB)", file=out)
    return 0
