"""The report's characteristic points: the Orthoglide's Q0, Q1, Q2, given points, or points found
in the workspace of the robots.

:data:`ORTHOGLIDE_POINTS` and :data:`DEFAULT_DISPLACEMENT` are the paper's (section 5, Tables 1-3);
:mod:`pkmstiff.paper` reads them from here (as ``POINTS`` and ``DISPLACEMENT``)."""

from __future__ import annotations

import os

import numpy as np

from .._util.checks import finite_array, short_repr
from ..errors import InputError, PkmstiffError
from ..kinematics import forward
from ..robotfile import load

__all__ = ["ORTHOGLIDE_POINTS", "DEFAULT_DISPLACEMENT", "home_point", "characteristic_points"]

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


def _point_ok(robot, position) -> bool:
    """True if ``robot`` reaches ``position`` (rotation 0) at a non-singular posture."""
    try:
        posture = robot.posture(np.asarray(position, dtype=float), on_unreachable="mark")
        if not bool(np.all(posture.reachable)):
            return False
        return not bool(np.any(robot.stiffness(posture).singular))
    except PkmstiffError:
        return False


def _points_ok(robot, positions) -> np.ndarray:
    """Vectorised :func:`_point_ok` over (n, 3) positions (falls back to one by one on errors)."""
    positions = np.asarray(positions, dtype=float).reshape(-1, 3)
    try:
        posture = robot.posture(positions, on_unreachable="mark")
        ok = np.array(posture.reachable, dtype=bool)
        if ok.any():
            sub = robot.posture(positions[ok])
            ok[ok] = ~np.asarray(robot.stiffness(sub).singular, dtype=bool)
        return ok
    except PkmstiffError:
        return np.array([_point_ok(robot, p) for p in positions], dtype=bool)


def home_point(robot) -> np.ndarray:
    """The tool point of the elements' ``initial`` values (mean over the chains' forward kinematics)."""
    return np.mean([forward(c, c.initial).position[0] for c in robot.chains], axis=0)


def characteristic_points(robots, points=None) -> list:
    """The report's points: a list of (label, (3,) position).

    ``points`` given (an (n, 3) array, or a list of positions or (label, position) pairs): those,
    labelled Q0, Q1, ... unless labelled. Otherwise the Orthoglide's Q0, Q1, Q2 when every robot of
    ``robots`` reaches them at a non-singular posture, else points found in the workspace (see
    :mod:`pkmstiff.report`) that every robot reaches."""
    robots = [_load_robot(r) for r in (robots if isinstance(robots, (list, tuple)) else [robots])]
    if points is not None:
        return _given_points(points)
    defaults = [(label, np.array(p)) for label, p in ORTHOGLIDE_POINTS]
    P = np.array([p for _, p in defaults])
    if all(_points_ok(r, P).all() for r in robots):
        return defaults
    return _workspace_points(robots)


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


def _ok_for_all(robots, P) -> np.ndarray:
    """(n,) True where every robot of ``robots`` reaches the (n, 3) points ``P`` non-singularly."""
    P = np.atleast_2d(P)
    ok = np.ones(len(P), dtype=bool)
    for r in robots:
        ok &= _points_ok(r, P)
    return ok


def _workspace_points(robots) -> list:
    """Q0 (:func:`_workspace_center`) and, when found, Q1 and Q2 half-way to the workspace border
    along -(1, 1, 1) and +(1, 1, 1) from Q0 (:func:`_diagonal_point`)."""
    center = _workspace_center(robots)
    out = [("Q0", center)]
    for label, sign in (("Q1", -1.0), ("Q2", 1.0)):
        q = _diagonal_point(robots, center, sign)
        if q is not None:
            out.append((label, q))
    return out


def _workspace_center(robots) -> np.ndarray:
    """Q0: the origin or the first robot's home point if every robot reaches it, else the nearest
    such point of a grid of +-0.3 length scales around the home point (rounded to 0.01)."""
    first = robots[0]
    candidates = [np.zeros(3), home_point(first)]
    center = next((c for c in candidates if _ok_for_all(robots, c)[0]), None)
    if center is None:  # search around the home point, nearest first
        h, L = candidates[1], first.length_scale
        g = np.linspace(-0.3, 0.3, 7) * L
        grid = h + np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
        grid = grid[np.argsort(np.linalg.norm(grid - h, axis=1))]
        ok = _ok_for_all(robots, grid)
        if not ok.any():
            raise PkmstiffError(
                "found no reachable non-singular point near the robot's home point "
                f"({', '.join(f'{v:.4g}' for v in h)}); give the points with --point X Y Z")
        center = grid[np.argmax(ok)]
    return np.round(center, 2) + 0.0  # (no -0)


def _diagonal_point(robots, center, sign):
    """The point half-way from ``center`` to the workspace border along ``sign * (1, 1, 1)``
    (searched in 40 steps up to the largest length scale; rounded to 0.01), or None."""
    L = max(r.length_scale for r in robots)
    t = np.linspace(0.0, 1.0, 41)[1:] * L
    d = sign * np.ones(3) / np.sqrt(3.0)
    ok = _ok_for_all(robots, center + t[:, None] * d)
    n_ok = len(ok) if ok.all() else int(np.argmin(ok))
    if n_ok == 0:
        return None
    q = np.round(center + 0.5 * t[n_ok - 1] * d, 2) + 0.0
    return q if _ok_for_all(robots, q)[0] else None
