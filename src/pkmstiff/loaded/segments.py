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

from dataclasses import dataclass

import numpy as np

from .._numerics import twist_scale
from ..errors import ConvergenceError
from ..model import MAX_LINK_SEGMENTS, with_link_segments
from ..posture import Posture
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
                               source=robot.source)
    return cache[n]


def carry_posture(posture: Posture, robot) -> Posture:
    """``posture`` (of the robot with one segment per auto link) as a posture of its refined
    ``robot``: the same platform poses, actuated and passive coordinates; springs at zero."""
    if robot is posture.robot:
        return posture
    variables = []
    for x, old, new in zip(posture.variables, posture.robot.chains, robot.chains):
        y = np.zeros((len(x), new.n_vars))
        y[:, new.ik_unknowns] = x[:, old.ik_unknowns]
        variables.append(y)
    return Posture(robot=robot, position=posture.position, rotation=posture.rotation,
                   variables=tuple(variables), residual=posture.residual,
                   iterations=posture.iterations, reachable=posture.reachable,
                   batch_shape=posture.batch_shape)


def result_change(coarse, fine, prescribed: str = "displacement") -> np.ndarray:
    """(N,) per posture, the relative change from the ``coarse`` to the ``fine`` loaded result:
    the larger of the response's (the wrench for a prescribed displacement, the displacement for
    a prescribed wrench: relative change of its scaled norm) and the loaded compliance's (largest
    entry of the change of the scaled compliance over its largest entry; the scaled stiffness's
    where a stiffness is singular); inf where the two differ in stability. Moments and rotations
    are scaled by the robot's length scale."""
    D = twist_scale(fine.length_scale)
    if prescribed == "displacement":
        r0, r1 = coarse.wrench.reshape(-1, 6) / D, fine.wrench.reshape(-1, 6) / D
    else:
        r0, r1 = coarse.displacement.reshape(-1, 6) * D, fine.displacement.reshape(-1, 6) * D
    dr = np.linalg.norm(r1 - r0, axis=1) / np.maximum(np.linalg.norm(r1, axis=1),
                                                       np.finfo(float).tiny)
    S = np.outer(D, D)
    K0, K1 = coarse.stiffness.reshape(-1, 6, 6) / S, fine.stiffness.reshape(-1, 6, 6) / S
    dc = np.empty(len(K1))
    for i in range(len(K1)):
        A, B = K0[i], K1[i]
        try:
            A, B = np.linalg.inv(A), np.linalg.inv(B)
        except np.linalg.LinAlgError:
            pass  # compare the stiffnesses
        dc[i] = np.abs(B - A).max() / max(np.abs(B).max(), np.finfo(float).tiny)
    change = np.maximum(dr, dc)
    change[np.ravel(coarse.stable) != np.ravel(fine.stable)] = np.inf
    return np.where(np.isfinite(change), change, np.inf)


def solve_auto(robot, posture, link_tol, solve, *, given, load, on_unstable, options):
    """The loaded solve of a robot with auto links, per posture (module docstring).

    ``solve(robot, posture, **{given: load (n, 6)}, on_unstable=..., **options)`` is the solve of
    a robot as built; ``given`` "displacement" or "wrench"; ``load`` (N, 6) flat."""
    N = len(posture)
    taken = [None] * N  # per posture: (result, row) accepted
    nseg = np.zeros(N, dtype=np.int64)
    coarser = np.zeros(N, dtype=np.int64)
    error = np.full(N, np.inf)
    compare = "wrench" if given == "wrench" else "displacement"
    history = []

    def loads(rows):
        return {"displacement": None, "wrench": None, given: load[rows]}

    failures = {}  # posture -> its last level, while its levels fail in a row

    def level(n, rows):
        """The postures ``rows`` solved with n segments (None where the solve fails: a coarse
        model may fail where the beams do not, false buckling; two failed levels in a row are
        the model's, not the discretisation's: that error is raised)."""
        fine_robot = refined(robot, n)
        try:
            out = solve(fine_robot, carry_posture(posture, fine_robot).select(rows),
                        on_unstable="mark", **loads(rows), **options)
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
    # level predicted from its estimate (second order: 4x per doubling)
    base = {i: (FIRST_LEVEL, None) for i in range(N)}  # posture -> (n, its row result) solved
    first = level(FIRST_LEVEL, np.arange(N))
    if first is not None:
        base = {i: (FIRST_LEVEL, _rows(first, [i])) for i in range(N)}
    target = {i: 2 * FIRST_LEVEL for i in range(N)}
    while target:
        groups = {}
        for i, n in target.items():
            groups.setdefault(n, []).append(i)
        target = {}
        for n, rows in sorted(groups.items()):
            rows = np.array(rows)
            fine = level(n, rows)
            estimates = np.full(len(rows), np.inf)
            for j, i in enumerate(rows):
                m, coarse = base[i]
                if fine is not None and coarse is not None:
                    change = result_change(coarse, _rows(fine, [j]), compare)[0]
                    estimates[j] = change / ((n / m) ** 2 - 1.0)
            history.append((n, int(len(rows)), float(estimates.max())))
            for j, i in enumerate(rows):
                if estimates[j] <= link_tol:
                    taken[i], nseg[i], error[i] = (fine, j), n, estimates[j]
                    coarser[i] = base[i][0]
                    continue
                if n >= MAX_AUTO_SEGMENTS:
                    _not_converged(link_tol, n, rows[estimates > link_tol], history)
                base[i] = (n, None if fine is None else _rows(fine, [j]))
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


def _rows(result, rows):
    """The postures ``rows`` (flat indices) of a LoadedResult, as a flat batch."""
    rows = np.asarray(rows, dtype=np.int64)
    pick = (lambda a: None if a is None else np.asarray(a).reshape((-1,) + np.shape(a)[
        len(result.batch_shape):])[rows])
    chains = tuple(ChainEquilibrium(c.chain, c.variables[rows], c.wrench[rows], c.stiffness[rows],
                                    c.iterations[rows], c.residual[rows]) for c in result.chains)
    curve = None if result.curve is None else [
        LoadStep(s.load_factor, pick(s.wrench), pick(s.displacement), pick(s.stable))
        for s in result.curve]
    return LoadedResult(pick(result.displacement), pick(result.wrench), pick(result.stiffness),
                        pick(result.stable), pick(result.min_eigenvalue),
                        pick(result.weakest_direction), result.method, chains,
                        pick(result.iterations), pick(result.residual), curve, (len(rows),),
                        result.length_scale, pick(result.serial_compliance))


def _assemble(robot, posture, taken) -> LoadedResult:
    """One LoadedResult for the user's ``robot`` from each posture's accepted (result, row)."""
    N, shape = len(posture), posture.batch_shape
    first = taken[0][0] if N else None

    def gather(get):
        rows = [np.asarray(get(res))[j] for res, j in taken]
        return np.array(rows).reshape(shape + np.shape(rows[0]))

    chains = []
    for c, chain in enumerate(robot.chains):
        x = np.array([project_variables(chain, res.chains[c].chain, res.chains[c].variables[j])
                      for res, j in taken])
        chains.append(ChainEquilibrium(
            chain, x, *(np.array([getattr(res.chains[c], a)[j] for res, j in taken])
                        for a in ("wrench", "stiffness", "iterations", "residual"))))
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


def project_variables(chain, refined_chain, x) -> np.ndarray:
    """The variables (n_vars,) of the user's ``chain`` for the variables ``x`` of its
    ``refined_chain`` (auto links in segments): actuated, passive and other springs carried by
    label; an auto link's 6 spring coordinates the deflection of its tip relative to its root,
    composed from its segments (translation, then the rotation as Rx Ry Rz angles). Variables
    that no element owns (none, for chains of the builder) stay 0."""
    if refined_chain is chain:
        return np.array(x, dtype=float)
    out = np.zeros(chain.n_vars)
    for element, fine in zip(chain.elements, refined_chain.elements):
        mine = list(element.variables)
        if element.auto and fine.segments > 1:
            out[mine] = _tip_deflection(refined_chain, fine, x)
        else:  # the same element: its variables in the same order
            out[mine] = np.asarray(x)[list(fine.variables)]
    return out


def _tip_deflection(chain, element, x) -> np.ndarray:
    """(6,) the deflection of a segmented link's tip relative to its undeformed position."""
    n = element.segments
    theta = np.asarray(x)[list(element.variables)].reshape(n, 6)
    length = _link_length(chain, element)
    cuts = [length * i / n for i in range(n)] + [length]
    T = np.eye(4)
    for (a, b), V in zip(zip(cuts[:-1], cuts[1:]), _spring_transforms(theta)):
        T[:3, 3] += (b - a) * T[:3, 0]   # T Tx(b - a)
        T = T @ V
    T[0, 3] -= length  # Tx(-L) T: the tip relative to where the rigid link puts it
    R = T[:3, :3]  # = Rx(a) Ry(b) Rz(c)
    b = np.arctan2(R[0, 2], np.hypot(R[0, 0], R[0, 1]))
    a = np.arctan2(-R[1, 2], R[2, 2])
    c = np.arctan2(-R[0, 1], R[0, 0])
    return np.array([T[0, 3], T[1, 3], T[2, 3], a, b, c])


def _spring_transforms(theta) -> np.ndarray:
    """(n, 4, 4) the transforms Tx Ty Tz Rx Ry Rz of 6-dof spring deflections theta (n, 6)."""
    n = len(theta)
    c, s = np.cos(theta[:, 3:]), np.sin(theta[:, 3:])
    one, zero = np.ones(n), np.zeros(n)
    Rx = np.stack([one, zero, zero, zero, c[:, 0], -s[:, 0], zero, s[:, 0], c[:, 0]], 1)
    Ry = np.stack([c[:, 1], zero, s[:, 1], zero, one, zero, -s[:, 1], zero, c[:, 1]], 1)
    Rz = np.stack([c[:, 2], -s[:, 2], zero, s[:, 2], c[:, 2], zero, zero, zero, one], 1)
    V = np.zeros((n, 4, 4))
    V[:, :3, :3] = Rx.reshape(n, 3, 3) @ Ry.reshape(n, 3, 3) @ Rz.reshape(n, 3, 3)
    V[:, :3, 3] = theta[:, :3]
    V[:, 3, 3] = 1.0
    return V


def _link_length(chain, element) -> float:
    """The length of the link ``element`` of ``chain`` (from the builder call that made it)."""
    i = list(chain.elements).index(element)
    _, calls, _ = chain.recipe
    return float(calls[i][1][1].length if len(calls[i][1]) > 1 else calls[i][2]["link"].length)
