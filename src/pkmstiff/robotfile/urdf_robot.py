"""``pkmstiff.from_urdf``: a serial arm from a URDF file, the Python twin of a robot file with one
chain made of one ``urdf`` element (``docs/robot-file.md``, "urdf")."""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from pathlib import Path

from .._util.numbers import scalar
from ..robot import Robot
from . import FORMAT, robot_from_dict


def from_urdf(path, *, base: str, tip: str, stiffness: dict, passive=(), name: str | None = None,
              initial: dict | None = None, scale: float = 1.0, chain: str = "arm",
              masses: bool = True) -> Robot:
    """A :class:`Robot` of one chain: the joints of the URDF file ``path`` from link ``base`` to
    link ``tip``, the tool point at the origin of ``tip``'s frame.

    Parameters
    ----------
    path : str or Path
        The URDF file (only its links, their masses and its joints are read; meshes never).
    base, tip : str
        Link names: the world frame is ``base``'s frame, the tool frame ``tip``'s.
    stiffness : dict {joint name: float}
        The actuated joints' stiffness (force*length/rad for revolute and continuous joints,
        force/length for prismatic ones, in the units of ``scale``: N m/rad and N/m for the
        URDF's metres). Every movable joint between the links must have one or be ``passive``.
    passive : sequence of str
        Movable joints that are passive (free) instead of actuated.
    name : str, optional
        The robot's name; default the file name without its extension.
    initial : dict {joint name: float}, optional
        Inverse-kinematics starting values (rad, or length); default 0 (clipped to the limits).
    scale : float
        Multiplies the URDF's lengths (1: metres, the default; 1000: millimetres).
    chain : str
        The chain's name (``posture.actuated(chain)``).
    masses : bool
        Whether the chain carries the links' ``<inertial>`` masses (kg; centres of mass in the
        links' frames, lengths times ``scale``): the links after ``base`` on the path, the side
        branches off them (a gripper's fingers, at joint value 0) and everything below ``tip``
        (dead loads under gravity, :mod:`pkmstiff.gravity`). Default True.

    Returns
    -------
    Robot
        ``units`` ``{length: m, force: N}`` (``mm`` for ``scale=1000``). The joints' limits are
        the URDF's ``<limit lower upper>``.

    Raises
    ------
    RobotFileError
        Naming the file and the key (``urdf.stiffness``, ``urdf.tip``, ...) and the joint or link:
        an unreadable or malformed file, an unknown link, no path from ``base`` to ``tip``, a
        joint without stiffness, an unsupported joint type.
    """
    # arguments of the wrong kind go to the reader as they are, which names them in a
    # RobotFileError (as it would in a robot file) rather than failing here with a TypeError
    is_path = isinstance(path, (str, os.PathLike))
    path = Path(path) if is_path else path
    element = {"file": path.name if is_path else path, "base": base, "tip": tip,
               "stiffness": dict(stiffness) if isinstance(stiffness, Mapping) else stiffness,
               "passive": list(passive) if isinstance(passive, (list, tuple, set, frozenset))
               else passive, "scale": scale, "masses": masses}
    if initial is not None:
        element["initial"] = dict(initial) if isinstance(initial, Mapping) else initial
    factor = scalar(scale)
    length = {1.0: "m", 1000.0: "mm"}.get(factor, "m") if factor is not None else "m"
    if factor is not None and math.isfinite(factor) and factor > 0 and length == "m" \
            and factor != 1:
        length = f"{1.0 / factor:g} m"  # a unit of that many metres
    data = {"format": FORMAT, "name": name or (path.stem if is_path else "urdf"),
            "units": {"length": length, "force": "N"},
            "chains": [{"name": chain, "elements": [{"urdf": element}]}]}
    return robot_from_dict(data, source=str(path) if is_path else None)
