"""The ``pkmstiff draw`` command: a picture of the robot at one platform pose, to check a model at a
glance (library: :func:`pkmstiff.plots.draw_robot`; needs matplotlib, the ``plot`` extra)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InputError
from ._common import angle, check_output, finite, positive_int, write_output

__all__ = ["register", "run"]

#: the picture formats (the suffix of -o)
FORMATS = (".png", ".svg", ".pdf")


def register(subparsers) -> None:
    """Add the ``draw`` subcommand."""
    d = subparsers.add_parser(
        "draw", help="draw the robot's chains in 3D at one platform pose",
        description="Inverse kinematics at one platform pose, then a 3D drawing of every chain: "
                    "links, joints by kind (actuated, passive, springs) with their frames, the "
                    "tool point and the world axes.")
    d.add_argument("robot", help="robot file (format pkmstiff/1)")
    d.add_argument("--at", nargs=3, type=finite, required=True, metavar=("X", "Y", "Z"),
                   help="tool point position in the world frame (robot file length unit)")
    d.add_argument("--rotation", nargs=3, type=angle, default=(0.0, 0.0, 0.0),
                   metavar=("RX", "RY", "RZ"),
                   help="platform orientation as a rotation vector in rad, or e.g. 90deg "
                        "(default 0 0 0)")
    d.add_argument("-o", "--output", metavar="OUT.png", default=None,
                   help="picture file, .png, .svg or .pdf (default: the robot file's name with "
                        ".png, in the current directory)")
    d.add_argument("--labels", action="store_true", help="write each joint's name beside it")
    d.add_argument("--dpi", type=positive_int, default=120, help="resolution of a .png (default 120)")
    d.set_defaults(run=run)


def run(args, out) -> int:
    """Run ``pkmstiff draw``: write the picture, print ``wrote PATH`` on ``out``; exit status 0."""
    from .. import plots
    from ..robotfile import load

    path = Path(args.output) if args.output is not None else Path(Path(args.robot).stem + ".png")
    if path.suffix.lower() not in FORMATS:
        raise InputError(f"-o writes .png, .svg or .pdf; got {str(path)!r}", argument="output")
    check_output(path, "picture")
    plots.require_matplotlib()      # before the robot is read and solved
    robot = load(args.robot)
    posture = robot.posture(np.array(args.at), np.array(args.rotation))
    write_output(lambda p: plots.draw_robot(robot, posture, labels=args.labels, path=p,
                                            dpi=args.dpi), path, "picture")
    print(f"wrote {path}", file=out)
    return 0
