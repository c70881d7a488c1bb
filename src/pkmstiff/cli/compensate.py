"""The ``pkmstiff compensate`` command: the actuator inputs that put the loaded tool on a path
(compliance error compensation; library: :func:`pkmstiff.compensation.compensate`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from ._common import check_output, finite, positive_int, write_output

__all__ = ["register", "run"]


def register(subparsers) -> None:
    """Add the ``compensate`` subcommand."""
    c = subparsers.add_parser(
        "compensate", help="actuator inputs that compensate the deflection along a path",
        description="For each target pose of a trajectory: the actuator inputs whose loaded "
                    "equilibrium, under the process wrench and/or gravity, puts the tool at the "
                    "target (compliance error compensation), with the deflection before and the "
                    "residual after; targets that cannot be compensated (unreachable, unstable, "
                    "not converged) are flagged per row.")
    c.add_argument("robot", help="robot file (format pkmstiff/1)")
    c.add_argument("--trajectory", required=True, metavar="PATH.csv",
                   help="target poses: a points file (x y z [rx ry rz], header optional; "
                        "a header may add the wrench columns fx fy fz mx my mz per row)")
    c.add_argument("--wrench", nargs=6, type=finite, metavar=("FX", "FY", "FZ", "MX", "MY", "MZ"),
                   help="process wrench at the tool for every row (world frame); not with "
                        "wrench columns in the trajectory")
    c.add_argument("--gravity", nargs=3, type=finite, metavar=("GX", "GY", "GZ"),
                   help="gravity (world frame, force unit per mass unit, e.g. 0 0 -9.81) on the "
                        "robot file's masses and payload")
    c.add_argument("--tol", type=finite, default=1e-3,
                   help="residual allowed, relative to each target's deflection (default 1e-3)")
    c.add_argument("--max-iter", type=positive_int, default=20,
                   help="compensation steps at most per target (default 20)")
    c.add_argument("--steps", type=positive_int, default=None, metavar="N",
                   help="load steps of each loaded solve (default 1)")
    c.add_argument("-o", "--output", required=True, metavar="OUT.csv",
                   help="CSV of the compensated inputs, deflection, residual and status per row")
    c.add_argument("--plot", metavar="OUT.png", default=None,
                   help="also draw the deflection before and after along the path (.png, .svg "
                        "or .pdf; needs matplotlib)")
    c.set_defaults(run=run)


def run(args, out) -> int:
    """Run ``pkmstiff compensate``: write the CSV (and the plot), print a summary on ``out``;
    exit status 0 (flagged rows are in the file and the summary, not an error)."""
    from .. import plots
    from .._util.progress import ProgressBar
    from ..maps.points import load_trajectory
    from ..robotfile import load

    check_output(args.output, "compensation table")
    if args.plot is not None:
        if Path(args.plot).suffix.lower() not in (".png", ".svg", ".pdf"):
            raise InputError(f"--plot writes .png, .svg or .pdf; got {args.plot!r}",
                             argument="plot")
        check_output(args.plot, "plot")
        plots.require_matplotlib()
    robot = load(args.robot)
    points, wrenches = load_trajectory(args.trajectory)
    if wrenches is not None and args.wrench is not None:
        raise InputError("the trajectory has wrench columns (fx .. mz): give --wrench only for "
                         "a trajectory without them", argument="wrench")
    wrench = wrenches if wrenches is not None else args.wrench
    if wrench is None and args.gravity is None:
        raise InputError("compensate needs a load: --wrench, wrench columns in the trajectory, "
                         "and/or --gravity", argument="wrench")
    options = {} if args.steps is None else {"steps": args.steps}
    bar = ProgressBar(label="compensate")
    result = robot.compensate(points.points, points.rotation, wrench=wrench,
                              gravity=args.gravity, tol=args.tol, max_iter=args.max_iter,
                              loaded_options=options, progress=bar)
    bar.close()
    write_output(lambda p: _write_csv(robot, result, p), args.output, "compensation table")
    if args.plot is not None:
        write_output(lambda p: plots.plot_compensation(result, path=p), args.plot, "plot")
    _summary(robot, result, args, out)
    return 0


def _columns(robot) -> list:
    """The CSV's joint columns: one per actuated joint, ``CHAIN:LABEL``."""
    return [f"{c.name}:{c.variables[v].label}".replace(",", ";") for c in robot.chains
            for v in c.actuated]


def _write_csv(robot, result, path) -> None:
    from ..compensation import STATUS

    joints = _columns(robot)
    twist = ("dx", "dy", "dz", "drx", "dry", "drz")
    header = (["row", "x", "y", "z", "rx", "ry", "rz"] + [f"q[{j}]" for j in joints]
              + [f"q_nominal[{j}]" for j in joints] + [f"deflection_{t}" for t in twist]
              + [f"residual_{t}" for t in twist] + ["iterations", "stable", "status"])
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(",".join(header) + "\n")
        for i in range(len(result.status)):
            values = np.concatenate([result.target_position[i], result.target_rotation[i],
                                     result.actuated[i], result.nominal_actuated[i],
                                     result.deflection[i], result.residual[i]])
            fh.write(",".join([str(i)] + [repr(float(v)) for v in values]
                              + [str(int(result.iterations[i])), str(bool(result.stable[i])),
                                 STATUS[int(result.status[i])]]) + "\n")


def _summary(robot, result, args, out) -> None:
    from ..compensation import STATUS

    L = robot.units["length"]
    N = len(result.status)
    ok = result.status == 0
    print(f"{robot.name}: {N} targets from {args.trajectory}, {int(ok.sum())} compensated "
          f"(tolerance {result.tol:g} of the deflection)", file=out)
    if ok.any():
        trans = np.linalg.norm(result.deflection[ok, :3], axis=1)
        after = np.linalg.norm(result.residual[ok, :3], axis=1)
        rot = np.linalg.norm(result.deflection[ok, 3:], axis=1)
        rot_after = np.linalg.norm(result.residual[ok, 3:], axis=1)
        print(f"  translational deflection  max {trans.max():.4g} {L}, mean {trans.mean():.4g} "
              f"{L}; after compensation max {after.max():.4g} {L}", file=out)
        print(f"  rotational deflection     max {rot.max():.4g} rad; after compensation max "
              f"{rot_after.max():.4g} rad", file=out)
        if np.trace(result.commandable[0]) < 5.5:
            print("  (the actuators command fewer than six directions: the rest of the "
                  "deflection, e.g. a translational robot's rotations, stays)", file=out)
        print(f"  steps per target          max {int(result.iterations[ok].max())}", file=out)
    for code in (1, 2, 3):
        rows = np.nonzero(result.status == code)[0]
        if rows.size:
            shown = ", ".join(str(int(r)) for r in rows[:12]) + (", ..." if rows.size > 12 else "")
            print(f"  {STATUS[code]:<25} {rows.size} rows: {shown}", file=out)
    print(f"wrote {args.output}" + (f" and {args.plot}" if args.plot else ""), file=out)
