"""Inverse kinematics of a map's chunk that exploits the point set's structure (grid continuation).

Today's way, the *independent* solve, starts every point's Levenberg-Marquardt iteration from the
chains' ``initial`` values (or ``ik_options["initial"]``); on the 3-PUU it takes 4-5 steps per
point. Starting a point from the solution of its neighbour does not help (measured: still 4 steps
on the 3-PUU's 31^3 and 61^3 cubes, the LM damping ``LM_LAMBDA0 = 1e-3`` makes the first steps
short), but starting it from a *prediction* accurate to ~1e-4 of the length scale takes 1-3 steps.
So a chunk is solved in (at most) three calls of :func:`pkmstiff.posture.solve_posture`:

1. the **anchors**, solved independently: along every line of the point set (the fastest axis of
   a box or plane grid, ``shape[-1]`` points; a list of points is one line), the points
   ``k = 0, S, 2S, ...`` and the line's last point (``S`` = :data:`ANCHOR_SPACING`); with them the
   points that have no usable prediction (below);
2. every other point, started from the cubic Lagrange interpolation (in the index along the
   line) of the chain variables at the four nearest anchors of its line, with at most
   :data:`CONTINUATION_MAX_ITER` steps;
3. the **fallback**: the points of step 2 whose continued solution is not accepted (the rule
   below) solved again independently, as today.

A point has a usable prediction when its stencil's anchors are all reachable, the stencil's
positions and rotations predict the point's own pose to :data:`POSE_TOL` (always true on a grid,
where positions are linear in the index; for a list it picks out runs of evenly spaced points on a
line: a scattered cloud gets no prediction) and the anchors are at most :data:`ANCHOR_REACH` apart.
Otherwise, a cubic stencil failing these, the linear one between the two anchors that bracket
the point is tried, and failing that the point is solved independently.

The branch rule (docs/maps.md, "Continuation"). The continued solution is accepted only if it is
reachable (residual <= tol) and within ``max(2 * spread, BRANCH_FLOOR)`` of the prediction, in every
unknown of every chain, with lengths divided by the length scale L and angles in rad (angle
differences taken modulo 2 pi); ``spread`` is the largest difference between the cubic and the
linear prediction from the same anchors, and the spread itself must be below :data:`BRANCH_TOL`.
Why this detects another assembly mode: on one smooth branch the cubic interpolation error is
O((S h)^4) while the cubic-linear difference is O((S h)^2) (h the point spacing), so the true
solution lies well inside ``2 * spread`` of the prediction (measured: the prediction error is below
0.05 x spread on the examples' grids); a solution on another branch of the chain at the same pose
differs by a finite amount (an elbow or a U joint flipping: of order 1 rad), far above
``2 * BRANCH_TOL``. Four anchors on two branches (today's independent solve switching mode between
them) make the spread of order 1 and the point goes to the fallback. The one case not caught is
an island where the independent solve would switch mode and back within one anchor segment
(S - 1 points): there the continuation keeps the anchors' branch.

Chunking and workers: anchors are at fixed indices of their line, solved independently (and each
point's IK does not depend on the rest of its batch), and a point's start is a function of its
stencil's anchors only, so the result of a point does not depend on the chunk it is in (a chunk
solves the anchors it needs outside itself, at most 2 S points away, again), nor on the number of
workers. Against today's independent solve the chain variables differ by the IK tolerance (both
are solutions to 1e-10 L; measured on a 31^3 3-PUU cube: <= 8e-8 mm and rad, compliance <= 2e-9
relative; ``benchmarks/README.md``, "Maps: continuation and cores").
"""

from __future__ import annotations

import numpy as np

__all__: list = []

#: anchors every S points along a line (and at its last point); measured on the 3-PUU's 31^3 and
#: 61^3 cubes, S = 4 with cubic interpolation takes the fewest LM evaluations per point
ANCHOR_SPACING = 4
#: a continued point's iteration limit: from a good prediction LM takes 1-3 steps, so a point that
#: needs more than this is not on the anchors' smooth branch and goes to the fallback (which then
#: spends at most this many evaluations more than the independent solve alone)
CONTINUATION_MAX_ITER = 12
#: a stencil is used when it predicts the point's own pose this well (lengths / L, rotations in
#: rad): ~1e-16 on a grid; 1e-3 admits a list sampled from a smooth path
POSE_TOL = 1e-3
#: ... and its consecutive anchors are at most this far apart (lengths / L, rad)
ANCHOR_REACH = 0.25
#: the largest cubic-minus-linear spread of a stencil accepted as one smooth branch (lengths / L,
#: rad); a mode switch between the anchors gives spreads of order 1
BRANCH_TOL = 0.05
#: a continued solution is accepted within BRANCH_FACTOR x spread of its prediction: measured
#: (prediction error / spread, same branch as the independent solve) <= 0.03 on the 3-PUU's cube,
#: <= 1.85 on the hexapod's 21^3 box; solutions on another mode were >= 0.74 rad away (serial arm)
#: while the radius is at most BRANCH_FACTOR x BRANCH_TOL = 0.2
BRANCH_FACTOR = 4.0
#: the smallest acceptance radius around a prediction (lengths / L, rad): 1e4 times the IK's
#: own resolution (tol 1e-10 L over the conditioning of a regular chain, ~1e-9), far below the
#: distance of two assembly modes at any regular posture
BRANCH_FLOOR = 1e-5


def line_length(kind: str, shape, n_points: int) -> int:
    """Points per line of a point set: the fastest grid axis (``shape[-1]``) of a box or plane
    grid, the whole set for a list of points."""
    if kind in ("box", "plane") and len(shape) and int(shape[-1]) > 0:
        return int(shape[-1])
    return max(int(n_points), 1)


class Layout:
    """What the continuation needs of a robot, gathered once per map: the IK unknowns of every
    chain side by side (``U`` columns), which of them are angles, and their scale (1/L for
    lengths, 1 for angles)."""

    def __init__(self, robot):
        self.L = float(robot.length_scale)
        self.unknowns = [np.asarray(c.ik_unknowns) for c in robot.chains]
        prismatic = [np.asarray(c.var_prismatic)[u] for c, u in zip(robot.chains, self.unknowns)]
        self.revolute = ~np.concatenate(prismatic) if prismatic else np.zeros(0, dtype=bool)
        self.scale = np.where(self.revolute, 1.0, 1.0 / self.L)
        self.names = [c.name for c in robot.chains]

    def gather(self, variables, rows=slice(None)):
        """(n, U) the unknowns of every chain at ``rows`` of a posture's ``variables``."""
        return np.concatenate([v[rows][:, u] for v, u in zip(variables, self.unknowns)], axis=1)

    def distance(self, a, b):
        """(n,) largest difference of the unknowns (n, U) a and b: lengths / L, angles in rad
        modulo 2 pi."""
        d = a - b
        d[:, self.revolute] = np.mod(d[:, self.revolute] + np.pi, 2 * np.pi) - np.pi
        return (np.abs(d) * self.scale).max(axis=1, initial=0.0)


def _n_anchors(n: int, S: int) -> int:
    """Anchors of a line of n points: 0, S, 2S, ... and n - 1."""
    return 1 if n <= 1 else -(-(n - 1) // S) + 1


_TABLES: dict = {}


def _line_table(k, n: int, S: int):
    """The stencils of the points k (T,) of a line of n points: (window (T, m) anchor positions
    along the line, weights (T, m) of the Lagrange interpolation through them, bracket weights
    (T, m): the linear interpolation between the two anchors around k, on the same window), m =
    min(4, anchors of the line). Every k must be a non-anchor point."""
    M = _n_anchors(n, S)
    m = min(M, 4)
    j = k // S                                          # the anchors j and j + 1 bracket k
    first = np.clip(j - 1, 0, M - m)
    pos = np.minimum((first[:, None] + np.arange(m)) * S, n - 1)
    t = k.astype(float)[:, None]
    nodes = pos.astype(float)
    w = np.ones(pos.shape)
    for a in range(m):
        for b in range(m):
            if a != b:
                w[:, a] *= (t[:, 0] - nodes[:, b]) / (nodes[:, a] - nodes[:, b])
    wb = np.zeros(pos.shape)
    lo = (j - first)[:, None] == np.arange(m)            # the bracket's lower anchor in the window
    hi = (j + 1 - first)[:, None] == np.arange(m)
    x0 = (nodes * lo).sum(axis=1, keepdims=True)
    x1 = (nodes * hi).sum(axis=1, keepdims=True)
    wb += lo * (x1 - t) / (x1 - x0) + hi * (t - x0) / (x1 - x0)
    return pos, w, wb


def _table(n: int, S: int):
    """:func:`_line_table` of every point of a grid line of n points (anchors get empty rows),
    cached: (is_anchor (n,), window, weights, bracket weights (n, m))."""
    key = (n, S)
    hit = _TABLES.get(key)
    if hit is None:
        k = np.arange(n)
        is_anchor = (k % S == 0) | (k == n - 1)
        m = min(_n_anchors(n, S), 4)
        pos, w, wb = (np.zeros((n, m), dtype=np.int64), np.zeros((n, m)), np.zeros((n, m)))
        if m >= 3:
            pos[~is_anchor], w[~is_anchor], wb[~is_anchor] = _line_table(k[~is_anchor], n, S)
        hit = (is_anchor, pos, w, wb)
        if len(_TABLES) > 64:
            _TABLES.clear()
        _TABLES[key] = hit
    return hit


#: grid lines up to this many points get a cached table; longer ones, and lists, are planned per
#: chunk (a list's table would grow with the list)
_TABLE_MAX = 1 << 14


class _Plan:
    """The IK plan of the chunk ``sl`` (module docs): lines of ``n`` points (``grid``: of a box or
    plane grid); ``check`` the stencils against the poses ``points``, ``rot`` (N, 3) (lists,
    per-point rotations), else (a grid with one rotation) they fit by construction.

    ``first`` : global indices solved independently at once: the anchors the chunk needs (its own
    and those of its first and last targets' stencils, ``A`` of them) and then the chunk's other
    points without a usable stencil (``direct``, local indices); ``own`` (local) and
    ``own_rows`` (rows of ``first``) are the chunk's own anchors; ``targets`` (T,) local indices of
    the points solved from a prediction, ``stencil`` (T, m) their anchors (rows of ``first``),
    ``w`` and ``wb`` (T, m) the interpolation and the linear (bracket) weights.
    """

    def __init__(self, points, rot, L, sl: slice, n: int, check: bool, grid: bool,
                 S: int = ANCHOR_SPACING):
        start, stop = sl.start, sl.stop
        idx = np.arange(start, stop)
        k = idx % n
        if grid and n <= _TABLE_MAX:
            is_anchor_line, pos_t, w_t, wb_t = _table(n, S)
            is_anchor = is_anchor_line[k]
            t = np.nonzero(~is_anchor)[0]
            m = pos_t.shape[1]
            pos, w, wb = pos_t[k[t]], w_t[k[t]], wb_t[k[t]]
        else:
            is_anchor = (k % S == 0) | (k == n - 1)
            t = np.nonzero(~is_anchor)[0]
            m = min(_n_anchors(n, S), 4)
            pos, w, wb = (_line_table(k[t], n, S) if m >= 3 else
                          (np.zeros((len(t), m), dtype=np.int64), np.zeros((len(t), m)),
                           np.zeros((len(t), m))))
        if m < 3:                       # a line of at most S + 1 points: no spread to judge by
            use = np.zeros(len(t), dtype=bool)
            stencil = np.zeros((len(t), m), dtype=np.int64)
        else:
            stencil = (idx[t] - k[t])[:, None] + pos       # global indices of the anchors
            use = (_stencil_fits(points, rot, L, idx[t], stencil, w) if check
                   else np.ones(len(t), dtype=bool))
        self.own = np.nonzero(is_anchor)[0]
        self.direct = t[~use]
        self.targets = t[use]
        stencil, self.w, self.wb = stencil[use], w[use], wb[use]
        # the anchors needed: every anchor from the lowest to the highest index used
        lo = min(start, int(stencil.min(initial=start)))
        hi = max(stop - 1, int(stencil.max(initial=stop - 1)))
        span = np.arange(lo, hi + 1)
        ks = span % n
        anchors = span[(ks % S == 0) | (ks == n - 1)]
        row = np.full(hi - lo + 1, -1, dtype=np.int64)
        row[anchors - lo] = np.arange(len(anchors))
        self.A = len(anchors)
        self.first = np.concatenate([anchors, start + self.direct])
        self.own_rows = row[idx[self.own] - lo]
        self.stencil = row[stencil - lo]


def _stencil_fits(points, rot, L, target, nodes, w):
    """(T,) True where the stencil (anchors ``nodes`` (T, m), weights ``w``) predicts the targets'
    positions (to POSE_TOL L) and rotations (POSE_TOL rad) and its consecutive anchors are at most
    ANCHOR_REACH apart."""
    if len(target) == 0:
        return np.zeros(0, dtype=bool)
    P, R = points[nodes], rot[nodes]                           # (T, m, 3)
    ep = np.abs(np.einsum("tm,tmi->ti", w, P) - points[target]).max(axis=1) / L
    er = np.abs(np.einsum("tm,tmi->ti", w, R) - rot[target]).max(axis=1)
    step = np.maximum(np.abs(np.diff(P, axis=1)).max(axis=(1, 2)) / L,
                      np.abs(np.diff(R, axis=1)).max(axis=(1, 2)))
    with np.errstate(invalid="ignore"):
        return (ep <= POSE_TOL) & (er <= POSE_TOL) & (step <= ANCHOR_REACH)


def _solve(robot, points, rot, options):
    """:func:`pkmstiff.posture.solve_posture` of the poses (n, 3), unreachable ones marked; a
    single pose is solved as a batch of two (the batched path, as every other pose)."""
    from ..posture import solve_posture

    n = len(points)
    if n != 1:
        return solve_posture(robot, points, rot, rotation_form="rotvec", on_unreachable="mark",
                             **options)
    pad = np.zeros(2, dtype=np.int64)
    init = options.get("initial")
    if isinstance(init, dict):
        options = {**options, "initial": {c: (v[pad] if np.ndim(v) == 2 else v)
                                          for c, v in init.items()}}
    post = solve_posture(robot, points[pad], rot[pad], rotation_form="rotvec",
                         on_unreachable="mark", **options)
    return post.select(np.arange(1))


def _predict(layout: Layout, U, plan: _Plan):
    """(prediction (T, U), spread (T,)) at the plan's targets from the anchors' unknowns U
    (A, U, anchors in index order): the stencil's Lagrange interpolation and the largest
    difference (lengths / L, rad) between it and the linear interpolation of the two anchors
    around the target. Angles are lifted along the stencil: each anchor by the multiple of 2 pi
    that brings it nearest to the one before it (only stencils crossing the +-pi seam change;
    the lift is a function of the stencil's own anchors, so of no chunk boundary)."""
    V = U[plan.stencil]                                        # (T, m, U)
    rev = layout.revolute
    if rev.any() and len(U) > 1:
        turns = np.round(np.diff(U[:, rev], axis=0) / (2 * np.pi))   # (A - 1, n_rev)
        cross = np.concatenate([[0], np.cumsum(np.any(turns != 0, axis=1))])
        hit = np.nonzero(cross[plan.stencil[:, -1]] > cross[plan.stencil[:, 0]])[0]
        if len(hit):
            lift = np.concatenate([np.zeros((1, turns.shape[1])), np.cumsum(turns, axis=0)])
            st = plan.stencil[hit]
            Vr = V[hit][:, :, rev]
            Vr -= (2 * np.pi) * (lift[st] - lift[st[:, :1]])
            sub = V[hit]
            sub[:, :, rev] = Vr
            V[hit] = sub
    pred = np.einsum("tm,tmu->tu", plan.w, V)
    lin = np.einsum("tm,tmu->tu", plan.wb, V)
    spread = (np.abs(pred - lin) * layout.scale).max(axis=1, initial=0.0)
    return pred, spread


def solve_chunk(robot, layout: Layout, points, rot, sl: slice, n_line: int, ik_options: dict,
                continuation: bool = True, check: bool = True, grid: bool = False):
    """The posture (a flat batch of the chunk's points) and the counts ``{"anchors", "direct",
    "continued", "fallback"}`` (and ``"method"`` (n,) int8 per point: 0 solved independently
    (anchor or no stencil), 1 continued, 2 continued but not accepted: solved again) of the chunk
    ``sl`` of the poses ``points``, ``rot`` (N, 3) (the
    whole point set, lines of ``n_line`` points), by continuation (module docs; ``check``: test
    the stencils against the poses; ``grid``: the lines are a grid's), or solved independently (``continuation`` False: today's
    way, one call)."""
    n = sl.stop - sl.start
    if not continuation:
        return _solve(robot, points[sl], rot[sl], ik_options), {
            "anchors": 0, "direct": n, "continued": 0, "fallback": 0,
            "method": np.zeros(n, dtype=np.int8)}
    plan = _Plan(points, rot, layout.L, sl, n_line, check, grid)
    A = plan.A
    p1 = _solve(robot, points[plan.first], rot[plan.first], ik_options)
    parts = [(np.concatenate([plan.own, plan.direct]), p1,
              np.concatenate([plan.own_rows, A + np.arange(len(plan.direct))]))]
    info = {"anchors": A, "direct": len(plan.direct), "continued": 0, "fallback": 0,
            "method": np.zeros(n, dtype=np.int8)}
    T = len(plan.targets)
    if T:
        go = p1.reachable[plan.stencil].all(axis=1)
        pred, spread = _predict(layout, layout.gather(p1.variables, slice(0, A)), plan)
        go &= spread <= BRANCH_TOL
        go = np.nonzero(go)[0]
        accepted = np.zeros(T, dtype=bool)
        if len(go):
            tg = sl.start + plan.targets[go]
            ref = plan.stencil[go, 0]
            initial, col = {}, 0
            for c, u in enumerate(layout.unknowns):
                x0 = p1.variables[c][ref]                       # the other variables: an anchor's
                x0[:, u] = pred[go, col:col + len(u)]
                initial[layout.names[c]] = x0
                col += len(u)
            opts = {**ik_options, "initial": initial,
                    "max_iter": min(int(ik_options.get("max_iter", 100)), CONTINUATION_MAX_ITER)}
            p2 = _solve(robot, points[tg], rot[tg], opts)
            radius = np.maximum(BRANCH_FACTOR * spread[go], BRANCH_FLOOR)
            good = np.asarray(p2.reachable, dtype=bool) & (
                layout.distance(layout.gather(p2.variables), pred[go]) <= radius)
            accepted[go[good]] = True
            parts.append((plan.targets[go[good]], p2, np.nonzero(good)[0]))
        back = np.nonzero(~accepted)[0]
        info["continued"], info["fallback"] = int(accepted.sum()), len(back)
        info["method"][plan.targets[accepted]] = 1
        info["method"][plan.targets[back]] = 2
        if len(back):
            tb = sl.start + plan.targets[back]
            parts.append((plan.targets[back], _solve(robot, points[tb], rot[tb], ik_options),
                          np.arange(len(back))))
    return _assemble(robot, n, parts), info


def _assemble(robot, n, parts):
    """The :class:`~pkmstiff.posture.Posture` of n points from ``parts`` [(local indices, posture,
    its rows)]."""
    from ..posture import LimitViolation, Posture

    if len(parts) == 1 and len(parts[0][0]) == n and np.array_equal(parts[0][0], parts[0][2]) \
            and len(parts[0][1]) == n:
        return parts[0][1]
    nc = len(robot.chains)
    position, rotation = np.empty((n, 3)), np.empty((n, 3))
    variables = [np.empty((n, c.n_vars)) for c in robot.chains]
    residual, reachable = np.empty((n, nc)), np.empty(n, dtype=bool)
    iterations = np.zeros(nc, dtype=int)
    violation = None   # a robot with joint limits: the parts' first violations, point by point
    if robot.has_joint_limits:
        violation = LimitViolation(robot, np.full(n, -1), np.full(n, -1), np.full(n, np.nan),
                                   np.zeros(n, dtype=int))
    for local, post, rows in parts:
        position[local], rotation[local] = post.position[rows], post.rotation[rows]
        for c in range(nc):
            variables[c][local] = post.variables[c][rows]
        residual[local], reachable[local] = post.residual[rows], post.reachable[rows]
        iterations = np.maximum(iterations, post.iterations)
        if violation is not None:
            v = post.limit_violation
            for name in ("chain", "variable", "value", "count"):
                getattr(violation, name)[local] = getattr(v, name)[rows]
    return Posture(robot, position, rotation, tuple(variables), residual, iterations, reachable,
                   (n,), violation)
