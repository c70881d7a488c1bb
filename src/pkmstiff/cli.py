"""The ``pkmstiff`` command: argument parsing and printing only; every result comes from the library.

Errors of the library (:class:`pkmstiff.PkmstiffError`) are printed as one line, without a traceback,
and the command exits with status 2 (bad input) or 3 (numerical failure).
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from . import __version__
from .errors import ConvergenceError, PkmstiffError

__all__ = ["main", "build_parser"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pkmstiff",
        description="Stiffness analysis of parallel and serial manipulators (virtual joint method).")
    parser.add_argument("--version", action="version", version=f"pkmstiff {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    a = sub.add_parser("analyze", help="Cartesian stiffness and compliance at one platform pose",
                       description="Inverse kinematics, then the unloaded Cartesian stiffness "
                                   "(bordered system, eq. 9) at one platform pose.")
    a.add_argument("robot", help="robot file (format pkmstiff/1)")
    a.add_argument("--at", nargs=3, type=float, required=True, metavar=("X", "Y", "Z"),
                   help="tool point position in the world frame (robot file length unit)")
    a.add_argument("--rotation", nargs=3, type=float, default=(0.0, 0.0, 0.0),
                   metavar=("RX", "RY", "RZ"),
                   help="platform orientation as a rotation vector in rad (default 0 0 0)")
    a.add_argument("--json", action="store_true", help="print the result as JSON")
    a.set_defaults(run=_analyze)
    return parser


def _matrix_lines(M, scale=1.0, width=10, digits=4):
    """Rows of a matrix as text; entries below 1e-12 of the largest (round-off) print as 0."""
    M = np.asarray(M) * scale
    M = np.where(np.abs(M) < 1e-12 * np.abs(M).max(), 0.0, M)
    return ["  ".join(f"{v:{width}.{digits}g}" for v in row) for row in M]


def _analysis(robot, position, rotation):
    posture = robot.posture(np.array(position), np.array(rotation))
    return posture, robot.stiffness(posture)


def _analysis_json(robot, posture, result) -> dict:
    singular = bool(result.singular)
    return {
        "robot": robot.name,
        "units": dict(robot.units),
        "pose": {"position": posture.position[0].tolist(), "rotation": posture.rotation[0].tolist()},
        "stiffness": result.stiffness.tolist(),
        "compliance": None if singular else result.compliance.tolist(),
        "rank": int(result.rank),
        "unconstrained": result.unconstrained[0].tolist() if singular else [],
        "chains": [
            {"name": chain.name,
             "actuated": posture.actuated(chain.name).tolist(),
             "passive": posture.passive(chain.name).tolist(),
             "stiffness": cs.stiffness[0].tolist()}
            for chain, cs in zip(robot.chains, result.chains)
        ],
    }


def _print_analysis(robot, posture, result, out):
    from .stiffness import describe_twist

    L, F = robot.units["length"], robot.units["force"]
    p, r = posture.position[0], posture.rotation[0]
    print(f"{robot.name}", file=out)
    print(f"pose: position ({', '.join(f'{v:g}' for v in p)}) {L}, "
          f"rotation ({', '.join(f'{v:g}' for v in r)}) rad", file=out)
    for chain in robot.chains:
        act = ", ".join(f"{v:.6g}" for v in posture.actuated(chain.name))
        pas = ", ".join(f"{v:.6g}" for v in posture.passive(chain.name))
        print(f"  chain {chain.name}: actuated [{act}]  passive [{pas}]", file=out)
    print(f"\nCartesian stiffness K (rows Fx Fy Fz Mx My Mz; columns tx ty tz rx ry rz)\n"
          f"  units {F}/{L} (force/translation), {F}/rad and {F} (coupling), {F} {L}/rad (moment/rotation)", file=out)
    for line in _matrix_lines(result.stiffness):
        print("  " + line, file=out)
    print(f"  rank {int(result.rank)}", file=out)
    if bool(result.singular):
        print("\nThe stiffness matrix is singular (manipulator singularity): no compliance.\n"
              "Unconstrained twist directions:", file=out)
        for d in result.unconstrained[0]:
            print(f"  {describe_twist(d)}", file=out)
        return
    C = result.compliance
    print("\nCartesian compliance C = K^-1", file=out)
    for line in _matrix_lines(C):
        print("  " + line, file=out)
    print(f"\n  k_tran x 1e4 [{L}/{F}]{'':18s}k_rot x 1e7 [rad/({F} {L})]", file=out)
    for lt, lr in zip(_matrix_lines(C[:3, :3], 1e4, 8, 3), _matrix_lines(C[3:, 3:], 1e7, 8, 3)):
        print(f"  {lt:36s}{lr}", file=out)


def _analyze(args, out):
    from .robotfile import load

    robot = load(args.robot)
    posture, result = _analysis(robot, args.at, args.rotation)
    if args.json:
        json.dump(_analysis_json(robot, posture, result), out, indent=2)
        print(file=out)
    else:
        _print_analysis(robot, posture, result, out)
    return 0


def main(argv=None, out=None) -> int:
    """Entry point of the ``pkmstiff`` command; returns the exit status."""
    out = out or sys.stdout
    args = build_parser().parse_args(argv)
    try:
        return args.run(args, out)
    except BrokenPipeError:  # e.g. piped into `head`
        return 0
    except ConvergenceError as exc:
        print(f"pkmstiff: error: {exc}", file=sys.stderr)
        return 3
    except PkmstiffError as exc:
        print(f"pkmstiff: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
