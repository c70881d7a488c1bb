"""The report's default characteristic points from the robots' own workspace.

The home pose (:func:`home_pose`: the direct or forward kinematics of the actuated joints'
``initial`` values), the platform's motions there (the translational robots, whose mechanism
fixes the orientation), and the usable region around it: points that every robot reaches
(inverse kinematics, joint limits), at a non-singular and well-conditioned posture
(:func:`point_status`). :func:`workspace_points` puts Q0 at the home point and one point along each
world axis the platform moves along, half-way to the border of the usable region, and says why it
dropped the others.

Positions are in the robot's length unit (world frame, at the tool point), orientations are
rotation vectors in rad (world frame)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._numerics import twist_scale
from ..errors import PkmstiffError
from ..kinematics import forward

__all__ = ["Home", "home_pose", "point_status", "workspace_points", "COND_FACTOR", "RAY_REACH",
           "RAY_STEPS", "REASONS"]

#: status codes of :func:`point_status`
OK, UNREACHABLE, OUT_OF_LIMITS, SINGULAR, ILL_CONDITIONED, FAILED = range(6)
#: what each status means, as the report words it
REASONS = {UNREACHABLE: "unreachable", OUT_OF_LIMITS: "out of the joint limits",
           SINGULAR: "singular", ILL_CONDITIONED: "ill-conditioned",
           FAILED: "inverse kinematics failed"}
#: a point is ill-conditioned when the condition number of its scaled stiffness (rotations weighed
#: by the length scale L) exceeds this many times the home point's: a factor 100 is ten times the
#: compliance in some direction relative to the others, the approach to a singularity
COND_FACTOR = 100.0
#: the axis search steps out to RAY_REACH length scales in RAY_STEPS steps; its point lies half-way
#: to the last usable step, so at most RAY_REACH / 2 = 0.15 L from Q0 (the paper's Q1 and Q2 lie
#: 0.19 and 0.33 L from its Q0): points of the region around the home pose, not of its far border
RAY_REACH = 0.3
RAY_STEPS = 40
#: a world axis is a motion of the platform when its translation keeps at least this part of its
#: length once projected on the platform's motions (the projector's entries are O(1))
MOTION_TOL = 1e-6


@dataclass(frozen=True, eq=False)
class Home:
    """The home pose of a robot: ``position`` (3,) and ``rotation`` (3,) (rotation vector, rad),
    ``source`` (how it was found, as the report words it), ``motions`` (6, 6) the projector onto
    the platform's motions there (twists scaled by (1, 1, 1, L, L, L)) or None, ``translational``
    True when the mechanism fixes the orientation and leaves the three translations."""

    position: np.ndarray
    rotation: np.ndarray
    source: str
    motions: np.ndarray | None
    translational: bool


def _actuated_initial(robot) -> np.ndarray:
    """The actuated joints' ``initial`` values, chain after chain (n_actuated,)."""
    return np.concatenate([np.asarray(c.initial, dtype=float)[c.actuated] for c in robot.chains])


def _clean(v, decimals=None) -> np.ndarray:
    """``v`` with its round-off entries (below 1e-6: the direct kinematics' tolerance leaves
    ~1e-8) set to 0, rounded to ``decimals`` if given (no -0)."""
    v = np.array(v, dtype=float)
    v[np.abs(v) < 1e-6] = 0.0
    return (v if decimals is None else np.round(v, decimals)) + 0.0


def home_pose(robot) -> Home:
    """The platform pose at the actuated joints' ``initial`` values: ``robot.posture(actuated=q0)``
    (direct kinematics of a parallel robot, forward kinematics of a serial one), with the motions
    of the platform there; when that fails, the mean tool point of the chains' own forward
    kinematics at their ``initial`` values, rotation 0."""
    from ..compensation import motion_projector

    try:
        posture = robot.posture(actuated=_actuated_initial(robot))
        position, rotation = posture.position[0], posture.rotation[0]
        source = "direct kinematics of the actuated joints' initial values"
    except PkmstiffError:
        position = np.mean([forward(c, c.initial).position[0] for c in robot.chains], axis=0)
        rotation, posture = np.zeros(3), None
        source = "mean of the chains' forward kinematics at their initial values"
    motions, translational = None, False
    if posture is not None:
        try:
            motions = motion_projector(robot, posture)[0]
            translational = bool(np.abs(motions - np.diag([1.0, 1, 1, 0, 0, 0])).max() < 1e-6)
        except (PkmstiffError, np.linalg.LinAlgError):
            motions = None
    # a free orientation is rounded to 1e-6 rad (printed as given); one the mechanism fixes is kept
    rotation = _clean(rotation, None if translational else 6)
    return Home(_clean(position), rotation, source, motions, translational)


def _scaled_cond(K, L) -> np.ndarray:
    """(n,) condition numbers of the symmetric parts of the stiffnesses K (n, 6, 6) scaled by
    (1, 1, 1, 1/L, 1/L, 1/L) on both sides (inf where not positive definite)."""
    s = 1.0 / twist_scale(L)
    Ks = K * s[None, :, None] * s[None, None, :]
    w = np.linalg.eigvalsh(0.5 * (Ks + np.swapaxes(Ks, 1, 2)))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(w[:, 0] > 0, w[:, -1] / np.where(w[:, 0] > 0, w[:, 0], 1.0), np.inf)


def point_status(robot, positions, rotation, cond_ref=None):
    """Whether ``robot`` can serve as a characteristic point at each of ``positions`` (n, 3) with
    the orientation ``rotation`` (3,): status codes (n,) (:data:`OK`, :data:`UNREACHABLE`, ...,
    see :data:`REASONS`), the scaled stiffness's condition numbers (n,) (nan where not computed)
    and details (n,) (the joint outside its limits, the rank of a singular posture; else None).
    With ``cond_ref``, a condition number above ``COND_FACTOR * cond_ref`` is ill-conditioned."""
    P = np.asarray(positions, dtype=float).reshape(-1, 3)
    n = len(P)
    code, cond, detail = np.full(n, OK), np.full(n, np.nan), [None] * n
    try:
        posture = robot.posture(P, np.asarray(rotation, dtype=float), on_unreachable="mark")
    except PkmstiffError:
        if n == 1:
            return np.array([FAILED]), cond, detail
        parts = [point_status(robot, p, rotation, cond_ref) for p in P]
        return (np.concatenate([c for c, _, _ in parts]), np.concatenate([k for _, k, _ in parts]),
                [d[0] for _, _, d in parts])
    reach = np.asarray(posture.reachable, dtype=bool)
    limits = np.asarray(posture.out_of_limits, dtype=bool)
    for i in np.flatnonzero(~reach):
        code[i] = OUT_OF_LIMITS if limits[i] else UNREACHABLE
        if limits[i]:
            detail[i] = posture.limit_violation.describe(int(i))
    idx = np.flatnonzero(reach)
    if len(idx):
        try:
            res = robot.stiffness(posture.select(idx))
        except PkmstiffError:
            code[idx] = SINGULAR
            return code, cond, detail
        singular = np.asarray(res.singular, dtype=bool).reshape(-1)
        rank = np.asarray(res.rank).reshape(-1)
        cond[idx] = _scaled_cond(np.asarray(res.stiffness).reshape(-1, 6, 6), robot.length_scale)
        for j, i in enumerate(idx):
            if singular[j]:
                code[i], detail[i] = SINGULAR, f"rank {int(rank[j])}"
            elif cond_ref is not None and not cond[i] <= COND_FACTOR * cond_ref:
                code[i] = ILL_CONDITIONED
                detail[i] = f"condition number {cond[i]:.3g}, {cond[i] / cond_ref:.3g} times Q0's"
    return code, cond, detail


def _describe(code, detail) -> str:
    """A status as text: its reason and detail."""
    return REASONS.get(int(code), "usable") + (f" ({detail})" if detail else "")


def _status_all(robots, P, rotation, refs):
    """The first failing status over ``robots`` at each point of ``P``: (codes (n,), texts (n,)),
    texts naming the robot when there are two."""
    P = np.atleast_2d(P)
    code, text = np.full(len(P), OK), [""] * len(P)
    for r, ref in zip(robots, refs):
        c, _, d = point_status(r, P, rotation, ref)
        for i in np.flatnonzero((code == OK) & (c != OK)):
            code[i] = c[i]
            text[i] = _describe(c[i], d[i]) + (f" for {r.name}" if len(robots) > 1 else "")
    return code, text


def _fmt(p) -> str:
    return "(" + ", ".join(f"{v + 0.0:g}" for v in p) + ")"


def _center(robots, home, rotation, unit, dropped):
    """Q0: the home point (rounded to 0.01) if every robot can use it, else the nearest usable
    point of a grid of +-0.3 length scales around it; with the robots' reference condition
    numbers there."""
    h = home.position
    q0 = np.round(h, 2) + 0.0
    code, text = _status_all(robots, q0, rotation, [None] * len(robots))
    if code[0] != OK:
        dropped.append(f"the home point {_fmt(q0)} {unit}: {text[0]}")
        L = robots[0].length_scale
        g = np.linspace(-0.3, 0.3, 7) * L
        grid = h + np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
        grid = np.round(grid[np.argsort(np.linalg.norm(grid - h, axis=1))], 2) + 0.0
        code, _ = _status_all(robots, grid, rotation, [None] * len(robots))
        if not (code == OK).any():
            raise PkmstiffError(
                "found no reachable non-singular point near the robot's home point "
                f"({', '.join(f'{v:.4g}' for v in h)}); give the points with --point X Y Z")
        q0 = grid[np.argmax(code == OK)]
    refs = [point_status(r, q0, rotation)[1][0] for r in robots]
    return q0, refs


def workspace_points(robots, home, unit="mm"):
    """Characteristic points in the usable region around the first robot's home pose.

    Q0 is the home point (rounded to 0.01; else the nearest usable point around it). Then, for
    each world axis x, y, z that is a motion of every robot's platform at the home pose, the
    search steps out from Q0 on both sides up to :data:`RAY_REACH` length scales; a step is usable
    when every robot reaches it within its joint limits at a non-singular posture whose condition
    number is at most :data:`COND_FACTOR` times Q0's. The point lies half-way to the last usable
    step of the side with more room (+ on a tie), rounded to 0.01, labelled Q1, Q2, ... in axis
    order.

    Returns (points [(label, (3,))], notes [str] (how each point was placed), dropped [str] (the
    axes without a point, and why))."""
    rotation = home.rotation
    dropped, notes = [], []
    q0, refs = _center(robots, home, rotation, unit, dropped)
    notes.append(f"Q0 {_fmt(q0)} {unit}: the home pose ({home.source})"
                 if not dropped else f"Q0 {_fmt(q0)} {unit}: the nearest usable point to the "
                 "home point")
    points = [("Q0", q0)]
    L = max(r.length_scale for r in robots)
    t = np.arange(1, RAY_STEPS + 1) / RAY_STEPS * RAY_REACH * L
    homes = [home] + [home_pose(r) for r in robots[1:]]
    for k, axis in enumerate("xyz"):
        e = np.zeros(3)
        e[k] = 1.0
        frozen = [r.name for r, h in zip(robots, homes) if h.motions is not None
                  and np.linalg.norm(h.motions[:3, k]) < MOTION_TOL]
        if frozen:
            dropped.append(f"no point along {axis}: the platform of {', '.join(frozen)} does not "
                           f"translate along {axis} (not a motion of the mechanism)")
            continue
        sides = []
        for sign in (1.0, -1.0):
            code, text = _status_all(robots, q0 + sign * t[:, None] * e, rotation, refs)
            bad = np.flatnonzero(code != OK)
            n_ok = int(bad[0]) if len(bad) else len(t)
            why = (f"{text[bad[0]]} at {t[bad[0]]:.4g} {unit} from Q0" if len(bad)
                   else f"usable up to the search's reach {t[-1]:.4g} {unit}")
            sides.append((n_ok, sign, why))
        n_ok, sign, why = max(sides, key=lambda s: s[0])      # max keeps the first (+) on a tie
        s = "+" if sign > 0 else "-"
        if n_ok == 0:
            dropped.append(f"no point along {axis}: +{axis} {sides[0][2]}; -{axis} {sides[1][2]}")
            continue
        q = np.round(q0 + sign * 0.5 * t[n_ok - 1] * e, 2) + 0.0
        if _status_all(robots, q, rotation, refs)[0][0] != OK:
            dropped.append(f"no point along {axis}: {_fmt(q)} {unit} is not usable once rounded")
            continue
        label = f"Q{len(points)}"
        points.append((label, q))
        where = ("half the search's reach" if n_ok == len(t)
                 else "half-way to the border of the usable region")
        notes.append(f"{label} {_fmt(q)} {unit}: along {s}{axis} from Q0, {where} ({why})")
    return points, notes, dropped
