"""The ``pkmstiff map`` command: a workspace stiffness map (library: :mod:`pkmstiff.maps`), its
summary table, files (.npz, .csv) and plots (:mod:`pkmstiff.plots`, needs matplotlib)."""

from __future__ import annotations

import argparse
import math
import shutil
import sys
import warnings
from pathlib import Path

from ._common import EXIT_INTERRUPTED, check_output, finite, note, positive_int, write_output

__all__ = ["register", "run"]

EPILOG = """\
examples:
  pkmstiff map examples/orthoglide_3puu.yaml --box -73.65 126.35 -73.65 126.35 -73.65 126.35 --n 21 -o map.npz
  pkmstiff map examples/orthoglide_3puu.yaml --plane z=0 --extent -300 300 -300 300 --n 61 \\
      --plot cmap.png --index c_tran_max
  pkmstiff map examples/orthoglide_3puu.yaml --plane z=0 --extent -200 200 -200 200 \\
      --compare examples/orthoglide_3prpar.yaml --plot compare.png --index c_rx
  pkmstiff map ROBOT --points points.csv --wrench 0 0 -100 0 0 0 --loaded --csv map.csv

Indices (see docs/maps.md): c_tx c_ty c_tz c_rx c_ry c_rz c_tran_max c_rot_max k_tran_min
k_tran_cond; with --wrench: defl_t defl_r; with --loaded: loaded_defl_t loaded_defl_r
loaded_c_tx .. loaded_c_rz loaded_min_eig.  Ctrl-C stops a long run cleanly: the points done so
far are summarized and written (the rest marked not evaluated) and the exit status is 130.

Memory: with -o the results are streamed to OUT.npz chunk by chunk as they are computed (a
temporary .OUT.npz.XXXX.part next to it, renamed when complete), so memory stays near the chunk's
working set plus a few bytes per point whatever --store keeps (10^7 points with both matrices:
a peak of about 0.4 GB, for a 7.1 GB file); the directory needs room for the whole map (checked
before computing). Without -o the map is held in memory (about 0.7 kB per point with the default
--store compliance).
"""


def register(subparsers) -> None:
    """Add the ``map`` subcommand."""
    p = subparsers.add_parser(
        "map", help="workspace stiffness map over a box, a plane or a list of points",
        description="Inverse kinematics, Cartesian stiffness and compliance, stiffness indices "
                    "and (with --wrench) deflections at every point of a grid or a list; "
                    "unreachable and singular points are marked and excluded from the statistics.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("robot", help="robot file (format pkmstiff/1)")
    where = p.add_argument_group("points (one of --box, --plane, --points; --plane may take its "
                                 "extent from --box)")
    where.add_argument("--box", nargs=6, type=finite, metavar=("X0", "X1", "Y0", "Y1", "Z0", "Z1"),
                       help="box bounds, world frame, robot length unit")
    where.add_argument("--plane", metavar="AXIS=VALUE",
                       help="an axis-aligned plane: x=VALUE, y=VALUE or z=VALUE, e.g. z=0 or "
                            "x=-12.5 (with --extent, or --box for the in-plane ranges; default "
                            "+-robot length scale around the origin)")
    where.add_argument("--extent", nargs=4, type=finite, metavar=("A0", "A1", "B0", "B1"),
                       help="in-plane ranges of --plane, world-axis order (z=c: x then y; y=c: x "
                            "then z; x=c: y then z)")
    where.add_argument("--points", metavar="FILE",
                       help="points file: .npy, or .csv/.txt with columns x y z [rx ry rz] "
                            "(header optional)")
    where.add_argument("--n", nargs="+", type=positive_int, default=[21], metavar="N",
                       help="points per axis: one number, or one per axis (default 21)")
    ev = p.add_argument_group("evaluation")
    ev.add_argument("--rotation", nargs=3, type=finite, default=None, metavar=("RX", "RY", "RZ"),
                    help="platform orientation as a rotation vector in rad (default 0 0 0, or the "
                         "points file's rx ry rz)")
    ev.add_argument("--wrench", nargs=6, type=finite, metavar=("FX", "FY", "FZ", "MX", "MY", "MZ"),
                    help="external wrench at the tool point (world frame): linear deflection C w")
    ev.add_argument("--loaded", action="store_true",
                    help="also the loaded equilibrium under --wrench and/or --gravity (slower)")
    ev.add_argument("--gravity", nargs=3, type=finite, metavar=("GX", "GY", "GZ"),
                    help="with --loaded: gravity (world frame, force unit per mass unit, e.g. 0 0 "
                         "-9.81) on the robot file's masses and payload")
    ev.add_argument("--steps", type=positive_int, default=5, metavar="N",
                    help="load steps of --loaded (default 5)")
    ev.add_argument("--method", choices=("newton", "fixed-point"), default="newton",
                    help="equilibrium solver of --loaded (default newton)")
    ev.add_argument("--chunk", type=positive_int, default=None, metavar="N",
                    help="points evaluated at once (default: pkmstiff.maps.DEFAULT_CHUNK)")
    ev.add_argument("--workers", type=positive_int, default=None, metavar="N",
                    help="threads evaluating chunks at once (default: every core this process "
                         "may use); the results do not depend on it")
    ev.add_argument("--no-continuation", action="store_true",
                    help="solve every point's inverse kinematics from the elements' starting "
                         "values, not by grid continuation (values differ by the IK tolerance; "
                         "slower)")
    ev.add_argument("--store", choices=("indices", "compliance", "all"), default="compliance",
                    help="per-point 6x6 matrices to keep: none, the compliance and stiffness "
                         "(default), or also the loaded ones")
    ev.add_argument("--float32", action="store_true",
                    help="store indices and matrices as float32 (half the memory, or the disk "
                         "with -o)")
    ev.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    out = p.add_argument_group("output")
    out.add_argument("-o", "--output", metavar="OUT.npz",
                     help="write the map as .npz, streamed to disk while it is computed (memory "
                          "bounded for any grid size); the summary, --csv and --plot then read it "
                          "from there")
    out.add_argument("--csv", metavar="OUT.csv", help="write one CSV row per point")
    out.add_argument("--csv-matrices", action="store_true",
                     help="include the kept 6x6 matrices in the CSV (36 columns each)")
    out.add_argument("--plot", metavar="OUT.png",
                     help="plot an index (.png/.svg/.pdf): colour map on a plane, 3D scatter for a "
                          "box or points, side by side with --compare")
    out.add_argument("--index", default=None,
                     help="index to plot (default c_tran_max, or c_rx with --compare)")
    scale = out.add_mutually_exclusive_group()
    scale.add_argument("--log", dest="log", action="store_const", const=True, default=None,
                       help="log colour scale (default: automatic)")
    scale.add_argument("--linear", dest="log", action="store_const", const=False,
                       help="linear colour scale")
    out.add_argument("--compare", metavar="ROBOT2",
                     help="a second robot file evaluated at the same points: both summaries, "
                          "the ratios, and a side-by-side plot")
    p.set_defaults(run=run)


def run(args, out) -> int:
    """Run ``pkmstiff map``: check the arguments and what the map needs before any work, evaluate
    the map (and the --compare robot's), print the summaries and write the files; exit status 0,
    or 130 when Ctrl-C stopped the evaluation (what was finished is summarized and written)."""
    from ..errors import InputError
    from ..robotfile import load

    robots = [load(args.robot)] + ([load(args.compare)] if args.compare else [])
    outputs = _check_arguments(args, len(robots))
    index, extra = _index_to_plot(args, compare=len(robots) == 2)
    if args.plot is not None:
        from ..plots import require_matplotlib

        require_matplotlib()  # fail before a long computation
    options = _map_options(args, extra)
    points = _points(args, robots[0], _resource_check(args, options, robots))
    if args.plot is not None and len(robots) == 2 and points.kind == "points":
        raise InputError("the comparison plot needs a plane or box grid (--plane or --box)")
    maps = _evaluate(args, robots, points, outputs, options)
    _print_and_write(args, maps, outputs, out)
    if args.plot is not None:
        _plot(args, maps, index, out)
    return _interrupted(maps, len(robots))


# -- before the work -------------------------------------------------------------------------------
def _check_arguments(args, n_maps) -> list:
    """Refuse option combinations and output files that cannot work, before a long computation;
    the ``-o`` paths of the maps (``[None, None]`` without -o)."""
    from ..errors import InputError

    if args.loaded and args.wrench is None and args.gravity is None:
        raise InputError("--loaded needs --wrench FX FY FZ MX MY MZ and/or --gravity GX GY GZ")
    if args.gravity is not None and not args.loaded:
        raise InputError("--gravity acts in the loaded mode: add --loaded")
    if args.output is not None and not args.output.lower().endswith(".npz"):
        raise InputError(f"-o/--output writes a .npz file; got {args.output!r} (use --csv for CSV)")
    if args.plot is not None and Path(args.plot).suffix.lower() not in (".png", ".svg", ".pdf"):
        raise InputError(f"--plot writes .png, .svg or .pdf; got {args.plot!r}")
    outputs = [None, None]
    if args.output is not None:                  # fail now rather than after a long computation
        outputs = [args.output, _second(args.output)]
        for path in outputs[:n_maps]:
            check_output(path, "map")
    if args.csv is not None:
        for path in [args.csv, _second(args.csv)][:n_maps]:
            check_output(path, "CSV")
    return outputs


def _index_to_plot(args, compare: bool):
    """``(index, extra)``: the index --plot shows (--index, default c_tran_max, or c_rx with
    --compare), refused if the map will not have it, and the optional indices to compute for it
    (computed on request only)."""
    from ..errors import InputError
    from ..maps import INDEX_INFO, OPTIONAL_INDICES, index_names

    index = args.index or ("c_rx" if compare else "c_tran_max")
    extra = (index,) if index in OPTIONAL_INDICES else ()
    available = index_names(args.wrench, args.loaded, extra)[0]
    if index not in available:
        raise InputError(f"no index {index!r} in this map; indices: {', '.join(available)}"
                         + (" (add --wrench / --loaded for the deflection indices)"
                            if index in INDEX_INFO else ""))
    return index, extra


def _map_options(args, extra) -> dict:
    """The keyword arguments of :func:`pkmstiff.maps.stiffness_map` that the options ask for."""
    from ..maps import MATRICES

    matrices = {"indices": (), "compliance": ("compliance", "stiffness"),
                "all": MATRICES if args.loaded else ("compliance", "stiffness")}[args.store]
    options = dict(rotation=args.rotation, wrench=args.wrench, loaded=args.loaded,
                   matrices=matrices, dtype="float32" if args.float32 else "float64",
                   loaded_options={"steps": args.steps, "method": args.method,
                                   **({} if args.gravity is None else {"gravity": args.gravity})},
                   extra_indices=extra)
    if args.chunk is not None:
        options["chunk"] = args.chunk
    if args.workers is not None:
        options["workers"] = args.workers
    if args.no_continuation:
        options["continuation"] = False
    return options


def _resource_check(args, options, robots):
    """``check(n, allocated, file_rotation)`` for :func:`_points`: refuses, before the points are
    built, maps of ``n`` points that would not fit in memory or on disk (the .npz of -o, the CSV
    of --csv), and notes on stderr a map that keeps more than 2 GB in memory without -o."""
    from .._util.checks import format_bytes
    from ..errors import ResourceLimitError
    from ..maps import DEFAULT_CHUNK, check_map_resources, map_resources
    from .._util.parallel import get_workers

    n_maps = len(robots)
    heaviest = max(robots, key=lambda r: sum(c.n_vars for c in r.chains))
    matrices, extra = options["matrices"], options["extra_indices"]

    def check(n, allocated, file_rotation):
        per_point_rotation = file_rotation and args.rotation is None
        what = "the map" if n_maps == 1 else "the two maps"
        kw = dict(robot=heaviest, chunk=options.get("chunk", DEFAULT_CHUNK),
                  wrench=args.wrench is not None, loaded=args.loaded, matrices=matrices,
                  dtype=options["dtype"], per_point_rotation=per_point_rotation,
                  extra_indices=extra, points_allocated=allocated, copies=n_maps,
                  workers=options.get("workers") or get_workers())
        check_map_resources(n, out=args.output, what=what, **kw)
        if args.csv is not None:
            size = _csv_bytes(n, n_maps, args.wrench, args.loaded, matrices, extra,
                              per_point_rotation, args.csv_matrices)
            folder = Path(args.csv).resolve().parent
            free = shutil.disk_usage(folder).free
            if size > free:
                raise ResourceLimitError(
                    f"cannot write CSV {args.csv}: {what} of {n:,} points make about "
                    f"{format_bytes(size)} of CSV and {folder} has {format_bytes(free)} free; use "
                    "fewer points, leave out --csv-matrices, or write elsewhere", estimate=size)
        if args.output is None:
            kept = map_resources(n, out=False, **{**kw, "points_allocated": False})["results"]
            if kept > 2e9:
                note(f"this map keeps {kept / 1e9:.3g} GB of results in memory; "
                     "-o OUT.npz streams them to disk instead")

    return check


def _grid_size(n, k) -> int:
    """Points of a grid with the --n counts ``n`` (one per axis, or one for all ``k`` axes)."""
    return math.prod(n * k if len(n) == 1 else n)


def _points(args, robot, check):
    """The point set the arguments ask for; ``check(n, allocated, file_rotation)`` is called with
    the number of points before a grid is built (``allocated`` False) or after a points file is
    read (True; ``file_rotation``: the file gives per-point rotations), to refuse what would not
    fit before anything large is allocated."""
    from ..errors import InputError
    from ..maps import box_grid, load_points, parse_plane, plane_grid

    chosen = [o for o in ("box", "plane", "points") if getattr(args, o) is not None]
    if args.extent is not None and args.plane is None:
        raise InputError("--extent goes with --plane")
    if not chosen:
        raise InputError("say where to evaluate: --box X0 X1 Y0 Y1 Z0 Z1, --plane AXIS=VALUE or "
                         "--points FILE")
    if args.points is not None and len(chosen) > 1:
        raise InputError("--points cannot be combined with --box or --plane")
    if args.points is not None:
        points = load_points(args.points)
        check(len(points), True, points.rotation is not None)
        return points
    if args.plane is not None:
        parse_plane(args.plane)                       # the plane's grammar first
        if args.extent is not None and args.box is not None:
            raise InputError("give the plane's extent by --extent or by --box, not both")
        if len(args.n) not in (1, 2):
            raise InputError("--n takes one number or two (per in-plane axis) with --plane")
        extent = args.extent or args.box
        if extent is None:
            s = robot.length_scale
            extent = (-s, s, -s, s)
        check(_grid_size(args.n, 2), False, False)
        return plane_grid(args.plane, extent, args.n)
    if len(args.n) not in (1, 3):
        raise InputError("--n takes one number or three (nx ny nz) with --box")
    check(_grid_size(args.n, 3), False, False)
    return box_grid(*args.box, args.n)


def _csv_bytes(n, n_maps, wrench, loaded, matrices, extra, per_point_rotation, with_matrices):
    """About the size of the --csv files: 24 characters per value (17 significant digits, sign,
    point, exponent, comma) in every column."""
    from ..maps import VECTOR_INFO, index_names

    names, vectors = index_names(wrench, loaded, extra)
    columns = (1 + 3 + (3 if per_point_rotation else 0) + 5 + len(names)
               + sum(len(VECTOR_INFO[k][1]) for k in vectors)
               + (36 * len(matrices) if with_matrices else 0))
    return n * n_maps * columns * 24


def _second(path: str) -> str:
    """The file of the --compare robot's map beside ``path``: ``OUT.compare.npz``."""
    p = Path(path)
    return str(p.with_name(f"{p.stem}.compare{p.suffix}"))


# -- the work and its output -----------------------------------------------------------------------
def _evaluate(args, robots, points, outputs, options) -> list:
    """The maps of ``robots`` at ``points`` (streamed to ``outputs``), a progress bar on stderr
    unless --no-progress; the second robot is not evaluated when Ctrl-C stopped the first."""
    from .._util.progress import ProgressBar
    from ..maps import stiffness_map

    def evaluate(r, path):
        bar = None if args.no_progress else ProgressBar(label=f"map {r.name}")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return stiffness_map(r, points, progress=bar, out=path, **options)

    maps = [evaluate(robots[0], outputs[0])]
    if len(robots) == 2 and not maps[0].interrupted:
        maps.append(evaluate(robots[1], outputs[1]))
    return maps


def _print_and_write(args, maps, outputs, out) -> None:
    """The maps' summaries (and the comparison table) on ``out``, then the --csv files, each
    written file named on ``out``."""
    for k, m in enumerate(maps):
        if k:
            print(file=out)
        print(m.summary(), file=out)
    if len(maps) == 2:
        print(file=out)
        print(_compare_table(*maps), file=out)
    for k, m in enumerate(maps):
        if args.output is not None:                  # streamed there by stiffness_map
            print(f"wrote {outputs[k]}", file=out)
        if args.csv is not None:
            path = args.csv if k == 0 else _second(args.csv)
            write_output(lambda p, m=m: m.to_csv(p, matrices=args.csv_matrices), path, "CSV")
            print(f"wrote {path}", file=out)


def _compare_table(a, b) -> str:
    """The comparison of two maps at the points valid in both: each index's means and the
    median, min and max of its point-wise ratio A/B."""
    import numpy as np

    from ..maps import index_ratio

    lines = [f"Comparison A = {a.robot_name}, B = {b.robot_name} (points valid in both)",
             f"  {'index':14s}  {'mean A':>11s}  {'mean B':>11s}  {'median A/B':>11s}  "
             f"{'min A/B':>9s}  {'max A/B':>9s}"]
    sa, sb = a.statistics(), b.statistics()
    for name in a.indices:
        if name not in b.indices:
            continue
        r = index_ratio(a, b, name)
        ok = np.isfinite(r)
        med, lo, hi = ((float(np.median(r[ok])), float(r[ok].min()), float(r[ok].max()))
                       if ok.any() else (float("nan"),) * 3)
        lines.append(f"  {name:14s}  {sa[name].mean:11.4g}  {sb[name].mean:11.4g}  {med:11.4g}  "
                     f"{lo:9.3g}  {hi:9.3g}")
    return "\n".join(lines)


def _plot(args, maps, index, out) -> None:
    """The --plot file of ``index``: side by side with --compare, a colour map on a plane, else a
    3D scatter (nothing when no point was evaluated)."""
    import numpy as np

    from .. import plots

    if len(maps) == 2:
        fig = lambda p: plots.plot_compare(maps[0], maps[1], index, log=args.log, path=p)  # noqa
    elif maps[0].kind == "plane":
        fig = lambda p: plots.plot_plane(maps[0], index, log=args.log, path=p)  # noqa
    else:
        fig = lambda p: plots.plot_scatter3d(maps[0], index, log=args.log, path=p)  # noqa
    if np.any(maps[0].evaluated):
        write_output(fig, args.plot, "plot")
        print(f"wrote {args.plot}", file=out)


def _interrupted(maps, n_maps) -> int:
    """The exit status: 0, or 130 (what was interrupted said on stderr) when Ctrl-C stopped a map
    or kept the --compare robot's map from being evaluated."""
    if not any(m.interrupted for m in maps) and len(maps) == n_maps:
        return 0
    for m in maps:
        if m.interrupted:
            print(f"interrupted: {m.robot_name}: {int(m.evaluated.sum())} of {len(m)} points "
                  "evaluated", file=sys.stderr)
    if len(maps) == 1 and n_maps == 2:
        print("interrupted: the comparison robot was not evaluated", file=sys.stderr)
    return EXIT_INTERRUPTED
