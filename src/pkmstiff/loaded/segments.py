"""``segments: auto`` links in the loaded mode: the discretisation chosen by successive doubling.

A ``link`` element built with ``segments="auto"`` has one segment in the robot (the unloaded
results do not depend on the number). The loaded mode solves each posture with every auto link in
2 and 4 segments (the same number for all auto links of a posture), then at the level its
estimate predicts, and accepts the first level n whose results (the response and the loaded
compliance) changed from the previous level m by at most ``((n/m)^2 - 1) tol`` relative: a
posture's result does not depend on the batch it is in. The discretisation error falls as
``1/n^2`` (measured: about 4x per doubling, docs/validation.md), so the change from m to n is
about ``(n/m)^2 - 1`` times the error left at n: :attr:`LinkDiscretisation.estimated_error` (the
change over that factor) is below ``tol``. The next level after an estimate e at n is
``n 2^k`` with the smallest k >= 1 that brings ``e / 4^k`` below ``tol``.

The results are given for the robot as the user built it: each chain's equilibrium
(:class:`~pkmstiff.loaded.ChainEquilibrium`) is that of the user's chain, whose auto link springs
hold the deflection of the link's tip relative to its root, composed from the segments (the
6 coordinates of the lumped spring, ``Tx Ty Tz Rx Ry Rz``), so the chain's forward kinematics at
those variables is the segmented chain's deformed pose.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from .._numerics import twist_scale
from ..errors import ConvergenceError
from ..model import MAX_LINK_SEGMENTS, frozen_record, with_link_segments
from ..transforms import SEGMENT_ORDERS
from ..posture import Posture
from .chain import _relative_tolerance
from .results import ChainEquilibrium, LoadedResult, LoadStep

__all__ = ["LinkDiscretisation", "has_auto_links", "refined", "carry_posture", "result_change",
           "LINK_TOL", "MAX_AUTO_SEGMENTS"]

#: the default relative tolerance of ``segments: auto`` on the loaded wrench and compliance
LINK_TOL = 1e-3
#: the first level of the doubling: one segment per link is the lumped model, whose geometric
#: artefacts (false buckling of a leg in tension) make it a poor start
FIRST_LEVEL = 2
#: the most segments auto reaches: each segment adds a 6-dof spring (6 chain variables); 32
#: segments of two links make ~390 (linear time on numba, the sweep; cubic on numpy)
MAX_AUTO_SEGMENTS = min(32, MAX_LINK_SEGMENTS)
#: the first level's equilibrium tolerance, relative to ``link_tol`` (when the caller's ``tol``
#: is tighter): that level is only compared with, and its error enters a finer level's estimate
#: over (n/m)^2 - 1 >= 3, so a Newton error of 1e-3 link_tol (times the chain's conditioning,
#: the same for both levels) moves an estimate by ~3e-4 of the tolerance it is tested against,
#: while Newton stops one iteration earlier (2 instead of 3 for most postures)
FIRST_LEVEL_TOL = 1e-3


@dataclass(frozen=True)
class LinkDiscretisation:
    """How the ``segments: auto`` links of a loaded solve were discretised.

    segments : (...,) int per posture, the number of segments of its auto links.
    estimated_error : (...,) per posture, the estimated relative error of the results against the
        continuous beams: the change of the response and the loaded compliance from the level it
        was compared with, m, over (segments / m)^2 - 1.
    tolerance : the tolerance it was chosen for.
    history : ((n, postures solved with n, largest estimated error among them), ...) for each n
        solved after the first.
    compared_with : (...,) int per posture, that level m (segments / 2, or segments / 4 and less
        where the estimate at m predicted a jump).
    """

    segments: int
    estimated_error: np.ndarray
    tolerance: float
    history: tuple
    compared_with: np.ndarray = None


def has_auto_links(robot) -> bool:
    """True if some chain of ``robot`` has a ``segments="auto"`` link."""
    return any(e.auto for c in robot.chains for e in c.elements)


def refined(robot, n: int):
    """``robot`` with its auto links in ``n`` segments (of the robot's own type; built once)."""
    if n == 1:
        return robot
    cache = robot.kernel_cache.setdefault("link segments", {})
    if n not in cache:
        chains = tuple(with_link_segments(c, n) for c in robot.chains)
        cache[n] = type(robot)(name=robot.name, chains=chains, units=robot.units,
                               source=robot.source, payload=robot.payload)
    return cache[n]


def carry_posture(posture: Posture, robot) -> Posture:
    """``posture`` (of the robot with one segment per auto link) as a posture of its refined
    ``robot``: the same platform poses, actuated and passive coordinates; springs at zero."""
    if robot is posture.robot:
        return posture
    variables = []
    for x, old, new in zip(posture.variables, posture.robot.chains, robot.chains):
        key = ("carried from", id(old))
        hit = new.kernel_cache.get(key)
        if hit is None or hit[0] is not old:
            hit = new.kernel_cache[key] = (old, old.ik_unknowns, new.ik_unknowns)
        y = np.zeros((len(x), new.n_vars))
        y[:, hit[2]] = x[:, hit[1]]
        variables.append(y)
    return Posture(robot=robot, position=posture.position, rotation=posture.rotation,
                   variables=tuple(variables), residual=posture.residual,
                   iterations=posture.iterations, reachable=posture.reachable,
                   batch_shape=posture.batch_shape)


def result_change(coarse, fine, prescribed: str = "displacement", coarse_rows=None,
                  fine_rows=None) -> np.ndarray:
    """(N,) per posture, the relative change from the ``coarse`` to the ``fine`` loaded result
    (at their flat postures ``coarse_rows`` and ``fine_rows``, default all, in pairs):
    the larger of the response's (the wrench for a prescribed displacement, the displacement for
    a prescribed wrench: relative change of its scaled norm) and the loaded compliance's (largest
    entry of the change of the scaled compliance over its largest entry; the scaled stiffness's
    where a stiffness is singular); inf where the two differ in stability. Moments and rotations
    are scaled by the robot's length scale."""
    def pick(a, rows, tail):
        a = np.asarray(a).reshape((-1,) + tail)
        return a if rows is None else a[rows]

    D = twist_scale(fine.length_scale)
    response = "wrench" if prescribed == "displacement" else "displacement"
    r0 = pick(getattr(coarse, response), coarse_rows, (6,))
    r1 = pick(getattr(fine, response), fine_rows, (6,))
    r0, r1 = (r0 / D, r1 / D) if response == "wrench" else (r0 * D, r1 * D)
    dr = np.linalg.norm(r1 - r0, axis=1) / np.maximum(np.linalg.norm(r1, axis=1),
                                                       np.finfo(float).tiny)
    S = np.outer(D, D)
    K0 = pick(coarse.stiffness, coarse_rows, (6, 6)) / S
    K1 = pick(fine.stiffness, fine_rows, (6, 6)) / S
    try:  # the compliances, all at once
        A, B = np.linalg.inv(K0), np.linalg.inv(K1)
    except np.linalg.LinAlgError:  # some stiffness is singular: posture by posture
        A, B = np.array(K0), np.array(K1)
        for i in range(len(K1)):
            try:
                A[i], B[i] = np.linalg.inv(K0[i]), np.linalg.inv(K1[i])
            except np.linalg.LinAlgError:
                pass  # compare the stiffnesses
    dc = np.abs(B - A).max(axis=(1, 2)) / np.maximum(np.abs(B).max(axis=(1, 2)),
                                                      np.finfo(float).tiny)
    change = np.maximum(dr, dc)
    change[pick(coarse.stable, coarse_rows, ()) != pick(fine.stable, fine_rows, ())] = np.inf
    return np.where(np.isfinite(change), change, np.inf)


def solve_auto(robot, posture, link_tol, solve, *, given, load, on_unstable, options):
    """The loaded solve of a robot with auto links, per posture (module docstring).

    ``solve(robot, posture, **{given: load (n, 6)}, on_unstable=..., internal=..., **options)``
    is the solve of a robot as built (``internal`` False: without the chains' internal stability,
    for a prescribed displacement); ``given`` "displacement" or "wrench"; ``load`` (N, 6) flat."""
    N = len(posture)
    taken = [None] * N  # per posture: (result, row) accepted
    nseg = np.zeros(N, dtype=np.int64)
    coarser = np.zeros(N, dtype=np.int64)
    error = np.full(N, np.inf)
    compare = "wrench" if given == "wrench" else "displacement"
    history = []
    tol = _relative_tolerance(options["tol"])    # (the InputError of a bad one, as the solve's)
    first_tol = FIRST_LEVEL_TOL * link_tol

    def loads(rows):
        return {"displacement": None, "wrench": None, given: load[rows]}

    failures = {}  # posture -> its last level, while its levels fail in a row

    def level(n, rows):
        """The postures ``rows`` solved with n segments (None where the solve fails: a coarse
        model may fail where the beams do not, false buckling; two failed levels in a row are
        the model's, not the discretisation's: that error is raised)."""
        fine_robot = refined(robot, n)
        try:
            # the first level is only ever compared with: its chains' internal stability, the
            # costliest part of a level (~3/4 of eq. 21's kernel), is left out (its ``stable``
            # is the platform's; a finer level that is unstable then counts as a change, inf);
            # the finer levels' unloaded model is the first's (exact composition): checked once
            carried = carry_posture(posture, fine_robot)
            if len(rows) != N or not np.array_equal(rows, np.arange(N)):
                carried = carried.select(rows)
            level_options = options
            if n == FIRST_LEVEL and first_tol > tol:
                level_options = dict(options, tol=first_tol)
            out = solve(fine_robot, carried,
                        on_unstable="mark", internal=n > FIRST_LEVEL,
                        unloaded_check=n == FIRST_LEVEL, **loads(rows), **level_options)
        except ConvergenceError as exc:
            before = [failures[int(i)] for i in rows if int(i) in failures]
            if before:
                raise ConvergenceError(
                    f"segments: auto: the loaded solve fails with {before[0]} and {n} segments "
                    f"per link: {exc}", iterations=exc.iterations, residual=exc.residual,
                    indices=np.asarray(rows), chain=exc.chain) from exc
            failures.update((int(i), n) for i in rows)
            return None
        for i in rows:
            failures.pop(int(i), None)
        return out

    # the first pair, FIRST_LEVEL and twice it, for every posture; then each posture's next
    # level predicted from its estimate (second order: 4x per doubling). base: posture -> (n,
    # the level's result or None where it failed, the posture's row in it)
    first = level(FIRST_LEVEL, np.arange(N))
    base = {i: (FIRST_LEVEL, first, i) for i in range(N)}
    target = {i: 2 * FIRST_LEVEL for i in range(N)}
    while target:
        groups = {}
        for i, n in target.items():
            groups.setdefault(n, []).append(i)
        target = {}
        for n, rows in sorted(groups.items()):
            rows = np.array(rows)
            fine = level(n, rows)
            estimates = _estimates(base, rows, fine, n, compare)
            history.append((n, int(len(rows)), float(estimates.max())))
            for j, i in enumerate(rows):
                if estimates[j] <= link_tol:
                    taken[i], nseg[i], error[i] = (fine, j), n, estimates[j]
                    coarser[i] = base[i][0]
                    continue
                if n >= MAX_AUTO_SEGMENTS:
                    _not_converged(link_tol, n, rows[estimates > link_tol], history)
                base[i] = (n, fine, j)
                target[i] = min(MAX_AUTO_SEGMENTS, n * _jump(estimates[j], link_tol))
    result = _assemble(robot, posture, taken)
    if on_unstable == "raise" and given == "wrench" and not all(
            np.all(step.stable) for step in result.curve):
        first = int(np.nonzero(~np.all([np.ravel(s.stable) for s in result.curve], axis=0))[0][0])
        fine_robot = refined(robot, int(nseg[first]))
        solve(fine_robot, carry_posture(posture, fine_robot).select([first]), on_unstable="raise",
              **loads([first]), **options)  # raises the InstabilityError of the structure
    shape = posture.batch_shape
    return _replace(result, discretisation=LinkDiscretisation(
        segments=nseg.reshape(shape), estimated_error=error.reshape(shape), tolerance=link_tol,
        history=tuple(history), compared_with=coarser.reshape(shape)))


def _estimates(base, rows, fine, n, compare) -> np.ndarray:
    """(len(rows),) the estimated errors of the postures ``rows`` solved with n segments in
    ``fine`` (None: failed): their change from their previous level m (``base``) over
    (n/m)^2 - 1; inf where a level failed. The postures of one previous result at once."""
    estimates = np.full(len(rows), np.inf)
    if fine is None:
        return estimates
    by_coarse = {}
    for j, i in enumerate(rows):
        m, coarse, k = base[int(i)]
        if coarse is not None:
            _, _, js, ks = by_coarse.setdefault(id(coarse), (m, coarse, [], []))
            js.append(j)
            ks.append(k)
    for m, coarse, js, ks in by_coarse.values():
        change = result_change(coarse, fine, compare, coarse_rows=np.array(ks),
                               fine_rows=np.array(js))
        estimates[js] = change / ((n / m) ** 2 - 1.0)
    return estimates


def _jump(estimate, tol) -> int:
    """The factor (a power of 2, at least 2) by which the segments must grow for an error
    ``estimate`` to fall below ``tol`` at second order (the error over 4 per doubling)."""
    if not np.isfinite(estimate):
        return 2
    k = int(np.ceil(np.log(estimate / tol) / np.log(4.0)))
    return 2 ** min(max(k, 1), 5)


def _not_converged(link_tol, n, rows, history):
    worst = history[-1][2]
    raise ConvergenceError(
        f"segments: auto did not converge to link_tol = {link_tol:.3g} within "
        f"{MAX_AUTO_SEGMENTS} segments per link at {len(rows)} posture(s) (first: flat index "
        f"{int(rows[0])}); the largest estimated error at {n} segments is {worst:.3g} (largest "
        f"estimated relative errors by segments: "
        f"{', '.join(f'{k}: {x:.3g}' for k, _, x in history)}). Give the links a fixed number "
        "of segments, or a larger link_tol", iterations=n, residual=worst, indices=np.asarray(rows))


def _replace(result, **fields):
    import dataclasses

    return dataclasses.replace(result, **fields)


def _assemble(robot, posture, taken) -> LoadedResult:
    """One LoadedResult for the user's ``robot`` from each posture's accepted (result, row)."""
    N, shape = len(posture), posture.batch_shape
    first = taken[0][0] if N else None

    whole = (all(res is first for res, _ in taken)
             and [j for _, j in taken] == list(range(len(first.chains[0].variables))))

    def gather(get):
        if whole:  # one level solved every posture, in order: its arrays as they are
            a = np.asarray(get(first))
            return np.array(a).reshape(shape + a.shape[1:])
        rows = [np.asarray(get(res))[j] for res, j in taken]
        return np.array(rows).reshape(shape + np.shape(rows[0]))

    projected = []  # the user's chains' variables, computed on first access, for all at once

    def variables(c):
        if not projected:
            xs = [np.empty((N, chain.n_vars)) for chain in robot.chains]
            for res in {id(res): res for res, _ in taken}.values():  # a level's postures at once
                mine = [i for i, (r, _) in enumerate(taken) if r is res]
                rows = [taken[i][1] for i in mine]
                for x, y in zip(xs, project_variables(
                        robot.chains, [e.chain for e in res.chains],
                        [e.variables[rows] for e in res.chains])):
                    x[mine] = y
            projected.extend(xs)
        return projected[c]

    fields = ("wrench", "stiffness", "iterations", "residual")
    chains = [frozen_record(_ProjectedEquilibrium, chain=chain, _project=functools.partial(
        variables, c), **{a: np.array(getattr(first.chains[c], a)) if whole else np.array(
            [getattr(res.chains[c], a)[j] for res, j in taken]) for a in fields})
        for c, chain in enumerate(robot.chains)]
    curve = None if first.curve is None else [
        LoadStep(step.load_factor, gather(lambda r, k=k: r.curve[k].wrench.reshape(-1, 6)),
                 gather(lambda r, k=k: r.curve[k].displacement.reshape(-1, 6)),
                 gather(lambda r, k=k: np.ravel(r.curve[k].stable)))
        for k, step in enumerate(first.curve)]
    flat = {name: (lambda r, name=name: np.asarray(getattr(r, name)).reshape(
        (-1,) + np.shape(getattr(r, name))[len(r.batch_shape):]))
        for name in ("displacement", "wrench", "stiffness", "stable", "min_eigenvalue",
                     "weakest_direction", "iterations", "residual")}
    serial = None if first.serial_compliance is None else gather(
        lambda r: np.asarray(r.serial_compliance).reshape(-1, 6, 6))
    return LoadedResult(gather(flat["displacement"]), gather(flat["wrench"]),
                        gather(flat["stiffness"]), gather(flat["stable"]),
                        gather(flat["min_eigenvalue"]), gather(flat["weakest_direction"]),
                        first.method, tuple(chains), gather(flat["iterations"]),
                        gather(flat["residual"]), curve, shape, first.length_scale, serial)


class _ProjectedEquilibrium(ChainEquilibrium):
    """A :class:`ChainEquilibrium` of the user's chain whose ``variables`` (the segmented links'
    solution projected onto the chain: :func:`project_variables`) are computed on first access,
    for every chain of the result at once: most callers read the wrench and the stiffness only
    (the projection is ~15 % of a one-posture auto solve). The same numbers as computed eagerly;
    copies and pickles carry the computed array."""

    @functools.cached_property
    def variables(self) -> np.ndarray:
        """(N, n_vars) the chain's variables at the equilibrium (see :class:`ChainEquilibrium`)."""
        out = self.__dict__["_project"]()
        del self.__dict__["_project"]
        return out

    def __getstate__(self):
        state = dict(self.__dict__, variables=self.variables)
        state.pop("_project", None)
        return state


def project_variables(chains, refined_chains, xs) -> list:
    """The variables (N, n_vars) of each of the user's ``chains`` for the variables ``xs`` (one
    (N, n_vars) per chain) of its ``refined_chains`` (auto links in segments): actuated, passive
    and other springs carried by label; an auto link's 6 spring coordinates the deflection of its
    tip relative to its root, composed from its segments (translation, then the rotation as
    Rx Ry Rz angles; every auto link of all chains in one vectorized composition). Variables that
    no element owns (none, for chains of the builder) stay 0."""
    outs, links = [], {}  # links: n -> [(out, its 6 columns, segment columns, length)]
    for chain, fine_chain, x in zip(chains, refined_chains, xs):
        x = np.asarray(x, dtype=float)
        if fine_chain is chain:
            outs.append(np.array(x))
            continue
        dst, src, auto = _projection_map(chain, fine_chain)
        out = np.zeros((len(x), chain.n_vars))
        out[:, dst] = x[:, src]
        for mine, cols, n, length in auto:
            links.setdefault(n, []).append((out, mine, x[:, cols], length))
        outs.append(out)
    for n, group in links.items():
        theta = np.concatenate([t for _, _, t, _ in group])
        length = np.concatenate([np.full(len(t), L) for _, _, t, L in group])
        tips = _tip_deflections(theta.reshape(len(theta), n, 6), length)
        start = 0
        for out, mine, t, _ in group:
            out[:, mine] = tips[start:start + len(t)]
            start += len(t)
    return outs


def _projection_map(chain, fine_chain):
    """(dst, src, auto) for :func:`project_variables`, kept in the refined chain's cache: the
    user chain's columns ``dst`` taken from the refined chain's ``src``; per segmented auto link
    (its 6 columns, its segments' 6 n columns in Tx .. Rz order per segment, n, its length)."""
    key = ("projection", id(chain))
    hit = fine_chain.kernel_cache.get(key)
    if hit is not None and hit[0] is chain:
        return hit[1]
    dst, src, auto = [], [], []
    for element, fine in zip(chain.elements, fine_chain.elements):
        if element.auto and fine.segments > 1:
            auto.append((np.array(element.variables), np.array(fine.variables), fine.segments,
                         _link_length(fine_chain, fine)))
        else:  # the same element: its variables in the same order
            dst += list(element.variables)
            src += list(fine.variables)
    made = (np.array(dst, dtype=np.int64), np.array(src, dtype=np.int64), tuple(auto))
    fine_chain.kernel_cache[key] = (chain, made)
    return made


def _tip_deflections(theta, length) -> np.ndarray:
    """(M, 6) the deflections of the tips of M segmented links relative to their undeformed
    positions, for their segments' spring coordinates ``theta`` (M, n, 6, ``Tx .. Rz``) and
    lengths ``length`` (M,): the segments composed as the builder made them (half the segment's
    length h, its spring V = (R, t) in its op order, the other half;
    :func:`pkmstiff.transforms.segment_spring`): with R_i the rotation up to segment i's spring
    included, the tip is at sum_i R_{i-1} (h e_x + t_i) + R_i h e_x, turned by R_n."""
    M, n = theta.shape[:2]
    half = 0.5 * length / n  # equal segments (the builder's cuts L i / n, to rounding)
    Ri = _segment_rotations(theta[..., 3:])
    R = np.empty((M, n + 1, 3, 3))
    R[:, 0] = np.eye(3)
    for i in range(n):
        np.matmul(R[:, i], Ri[:, i], out=R[:, i + 1])
    arm = theta[..., :3].copy()
    arm[..., 0] += half[:, None]
    p = (R[:, :-1] @ arm[..., None]).sum(axis=1)[..., 0] + half[:, None] * R[:, 1:, :, 0].sum(
        axis=1)
    Rn = R[:, -1]  # = Rx(a) Ry(b) Rz(c)
    b = np.arctan2(Rn[:, 0, 2], np.hypot(Rn[:, 0, 0], Rn[:, 0, 1]))
    a = np.arctan2(-Rn[:, 1, 2], Rn[:, 2, 2])
    c = np.arctan2(-Rn[:, 0, 1], Rn[:, 0, 0])
    # Tx(-L) T: the tip relative to where the rigid link puts it
    return np.stack([p[:, 0] - length, p[:, 1], p[:, 2], a, b, c], axis=1)


def _segment_rotations(angles) -> np.ndarray:
    """(M, n, 3, 3) the rotations of the n segment springs of M links for their rotation
    coordinates ``angles`` (M, n, 3: about x, y, z), in each segment's op order
    (:data:`pkmstiff.transforms.SEGMENT_ORDERS`: Rx Ry Rz on the 1st, 3rd, ..., Rz Ry Rx on the
    others). Few numpy calls (one posture is a few small arrays): the elementary rotations filled
    by one indexed assignment, then each order's product on its segments."""
    c, s = np.cos(angles), np.sin(angles)
    E = np.zeros(angles.shape[:-1] + (27,))  # Rx, Ry, Rz, each row-major 3x3
    E[..., _ROT_ONE] = 1.0
    E[..., _ROT_COS] = c[..., :, None]
    E[..., _ROT_SIN] = s[..., :, None]
    E[..., _ROT_NSIN] = -s[..., :, None]
    E = E.reshape(angles.shape[:-1] + (3, 3, 3))
    R = np.empty(angles.shape[:-1] + (3, 3))
    for parity, order in enumerate(SEGMENT_ORDERS):
        a, b, c = (E[:, parity::2, k - 3] for k in order[3:])
        R[:, parity::2] = a @ b @ c
    return R


# flat (axis, 3x3) positions of the elementary rotations' entries: about axis k the entry (k, k)
# is 1, (i, i) and (j, j) cos, (j, i) sin and (i, j) -sin, (i, j) the axes after k in cyclic order
_ROT_ONE = np.array([k * 9 + 4 * k for k in range(3)])
_ROT_COS = np.array([[k * 9 + 4 * ((k + 1) % 3), k * 9 + 4 * ((k + 2) % 3)] for k in range(3)])
_ROT_SIN = np.array([[k * 9 + 3 * ((k + 2) % 3) + (k + 1) % 3] for k in range(3)])
_ROT_NSIN = np.array([[k * 9 + 3 * ((k + 1) % 3) + (k + 2) % 3] for k in range(3)])


def _link_length(chain, element) -> float:
    """The length of the link ``element`` of ``chain`` (from the builder call that made it)."""
    i = list(chain.elements).index(element)
    _, calls, _ = chain.recipe
    return float(calls[i][1][1].length if len(calls[i][1]) > 1 else calls[i][2]["link"].length)
