"""The report's characteristic points: given points, the Orthoglide's Q0, Q1, Q2 for a robot of its
kind, or points found in the workspace of the robots (:mod:`.workspace`), and how they were chosen
(:class:`PointChoice`).

:data:`ORTHOGLIDE_POINTS` and :data:`DEFAULT_DISPLACEMENT` are the paper's (section 5, Tables 1-3);
:mod:`pkmstiff.paper` reads them from here (as ``POINTS`` and ``DISPLACEMENT``)."""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from .._util.checks import finite_array, short_repr
from ..errors import InputError
from ..kinematics import forward
from ..robotfile import load
from .workspace import REASONS, home_pose, point_status, workspace_points

__all__ = ["ORTHOGLIDE_POINTS", "DEFAULT_DISPLACEMENT", "PointChoice", "home_point",
           "characteristic_points", "choose_points"]

#: the paper's characteristic points of the Orthoglide (section 5, Tables 1-3), length unit mm
ORTHOGLIDE_POINTS = (("Q0", (0.0, 0.0, 0.0)),
                     ("Q1", (-73.65, -73.65, -73.65)),
                     ("Q2", (126.35, 126.35, 126.35)))
#: the paper's loaded mode (Table 3): 0.5 mm translation along x, y and z, no rotation
DEFAULT_DISPLACEMENT = (0.5, 0.5, 0.5, 0.0, 0.0, 0.0)


def _load_robot(robot):
    """``robot`` itself, or the robot read from the file ``robot`` names."""
    if isinstance(robot, (str, os.PathLike)):
        return load(robot)
    return robot


def home_point(robot) -> np.ndarray:
    """The tool point of the elements' ``initial`` values (mean over the chains' forward kinematics)."""
    return np.mean([forward(c, c.initial).position[0] for c in robot.chains], axis=0)


@dataclass(frozen=True, eq=False)
class PointChoice:
    """The report's characteristic points and how they were chosen.

    ``points`` [(label, (3,) position)] (length unit, world frame); ``rotation`` (3,) the platform
    orientation of every point (rotation vector, rad, world frame); ``rule`` ``"given"``,
    ``"paper"`` (the Orthoglide's Q0-Q2) or ``"workspace"``; ``summary`` one sentence saying how
    the points were chosen; ``notes`` how each point was placed; ``dropped`` the candidates left
    out and why (unreachable, out of the joint limits, singular, ill-conditioned, not a motion)."""

    points: list
    rotation: np.ndarray
    rule: str
    summary: str
    notes: tuple = ()
    dropped: tuple = ()

    def messages(self) -> list:
        """The choice as lines of text: the summary, how each point was placed, then each
        dropped candidate."""
        return [self.summary] + list(self.notes) + [f"dropped: {d}" for d in self.dropped]


def characteristic_points(robots, points=None) -> list:
    """The report's points: a list of (label, (3,) position); see :func:`choose_points`."""
    return choose_points(robots, points).points


def choose_points(robots, points=None, rotation=None) -> PointChoice:
    """The report's characteristic points, with the orientation and the reasons (PointChoice).

    ``points`` given (an (n, 3) array, or a list of positions or (label, position) pairs): those,
    labelled Q0, Q1, ... unless labelled. Otherwise, from the robots themselves:

    * the paper's Orthoglide points :data:`ORTHOGLIDE_POINTS` when every robot is of the
      Orthoglide's kind, a translational robot (the mechanism fixes the platform's orientation
      and leaves the three translations) whose home point is the paper's Q0 (within 0.01 length
      scales of the origin), and reaches Q0, Q1 and Q2 within its joint limits at non-singular
      postures: the points the paper defines on that workspace;
    * else points of the usable region around the first robot's home pose
      (:func:`pkmstiff.report.workspace.workspace_points`): Q0 at the home point, one point along
      each world axis the platform moves along.

    The home pose is the direct (or forward) kinematics of the actuated joints' ``initial``
    values (:func:`pkmstiff.report.workspace.home_pose`); its orientation, round-off entries set
    to 0, is every point's unless ``rotation`` (3,) is given (for the Orthoglides: 0)."""
    robots = [_load_robot(r) for r in (robots if isinstance(robots, (list, tuple)) else [robots])]
    home = home_pose(robots[0])
    rot = home.rotation if rotation is None else _rotation(rotation)
    unit = robots[0].units.get("length", "mm")
    rot_text = "rotation 0" if not rot.any() else f"rotation ({', '.join(f'{v:.6g}' for v in rot)}) rad"
    if points is not None:
        pts = _given_points(points)
        return PointChoice(pts, rot, "given", f"characteristic points given ({len(pts)}), {rot_text}")
    homes = [home] + [home_pose(r) for r in robots[1:]]
    paper = [(label, np.array(p)) for label, p in ORTHOGLIDE_POINTS]
    why_not = _why_not_paper(robots, homes, paper, rot)
    if why_not is None:
        return PointChoice(paper, rot, "paper",
                           "characteristic points: the paper's Orthoglide points Q0-Q2 (the robot "
                           "is translational with its home point at Q0 and reaches them), "
                           f"{rot_text}")
    pts, notes, dropped = workspace_points(robots, home, unit)
    summary = (f"characteristic points from the workspace around the home pose, {rot_text} (not "
               f"the paper's Orthoglide points: {why_not})")
    return PointChoice(pts, rot, "workspace", summary, tuple(notes), tuple(dropped))


def _why_not_paper(robots, homes, paper, rotation):
    """None when the paper's points suit every robot (see :func:`choose_points`), else why not."""
    for r, h in zip(robots, homes):
        if not h.translational:
            return f"{r.name} is not a translational robot"
        if np.linalg.norm(h.position) > 0.01 * r.length_scale:
            return f"the home point of {r.name} is not the paper's Q0 = (0, 0, 0)"
    P = np.array([p for _, p in paper])
    for r in robots:
        code, _, detail = point_status(r, P, rotation)
        for (label, _), c, d in zip(paper, code, detail):
            if c != 0:
                return (f"{label} is {REASONS[int(c)]}" + (f" ({d})" if d else "")
                        + (f" for {r.name}" if len(robots) > 1 else ""))
    return None


def _rotation(value) -> np.ndarray:
    """A platform orientation as a (3,) rotation vector of finite numbers."""
    try:
        r = finite_array(value, "rotation", last=(3,))
    except InputError:
        r = None
    if r is None or r.shape != (3,):
        raise InputError("the rotation must be three finite numbers (a rotation vector in rad)",
                         argument="rotation")
    return r


def _given_points(points) -> list:
    """The user's points as (label, (3,) position) pairs: unlabelled ones named Q0, Q1, ... by
    their index; three finite coordinates each, at least one point, unique labels (else an
    :class:`~pkmstiff.errors.InputError`)."""
    out = []
    for i, p in enumerate(points):
        if isinstance(p, (tuple, list)) and len(p) == 2 and isinstance(p[0], str):
            label, pos = p
        else:
            label, pos = f"Q{i}", p
        try:
            pos = finite_array(pos, f"point {label}", last=(3,))
        except InputError:
            pos = None
        if pos is None or pos.shape != (3,):
            raise InputError(f"point {label}: expected three finite coordinates, got "
                             f"{short_repr(p)}", argument="points")
        out.append((str(label), pos))
    if not out:
        raise InputError("no characteristic points given", argument="points")
    labels = [label for label, _ in out]
    dup = sorted({x for x in labels if labels.count(x) > 1})
    if dup:
        raise InputError(f"point labels must be unique; repeated: {', '.join(dup)}",
                         argument="points")
    return out
