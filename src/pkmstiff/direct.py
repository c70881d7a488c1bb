"""Postures from joint values: the forward kinematics of a serial robot and the direct kinematics
of a parallel one (the platform pose and the passive joints from the actuated joints).

The result is an ordinary :class:`~pkmstiff.posture.Posture`, as the inverse kinematics gives, so
that ``robot.stiffness`` and ``robot.loaded`` take it. The direct kinematics solves the closure
equations of every chain at once (the rigid model, springs at zero): for each chain c the pose
error ``e_c = pose_error(FK_c(q_c, passive_c), p, R)`` between its tool frame and the platform
pose (p, R), 6 equations per chain, for the unknowns (p, R) and every passive joint, by the
Levenberg-Marquardt schedule of the inverse kinematics (:mod:`pkmstiff._numerics`), in the same
scaled coordinates (rotations weighed by the robot's length scale L).
"""

from __future__ import annotations

import numpy as np

from . import _numerics as nx
from ._util.checks import choice, positive_int, short_repr
from .errors import ConvergenceError, InputError, UnreachablePoseError
from .kinematics import forward, jacobian, pose_error
from .model import RobotModel
from .posture import (MAX_ITER, Posture, _fmt, _ik_tolerance, _real_array, limits_check,
                      require_posture)
from .transforms import matrix_from_rotvec, rotvec_from_matrix

__all__ = ["solve_direct", "n_actuated", "is_serial"]


def n_actuated(robot) -> int:
    """The number of actuated joints of ``robot``, over all its chains."""
    return sum(len(c.actuated) for c in robot.chains)


def is_serial(robot) -> bool:
    """True for a robot of one chain without passive joints: its posture from the actuated
    joints is the chain's forward kinematics (no equation to solve)."""
    return len(robot.chains) == 1 and len(robot.chains[0].passive) == 0


def solve_direct(robot, actuated, *, initial=None, tol=None, max_iter=100,
                 on_unreachable="raise"):
    """The postures of the rigid model at given actuated joint values.

    Parameters
    ----------
    robot : Robot
    actuated : array_like (..., n_actuated)
        The actuated joint values (length unit, or rad for revolute joints), chain after chain
        in the robot's chain order and, within a chain, in its variable order: the columns of
        ``posture.actuated(chain)`` of the chains, concatenated.
    initial : Posture, optional
        Where the direct kinematics starts (one posture, or one per row of ``actuated``): its
        platform pose and passive joints, e.g. a posture of the intended assembly mode from
        ``robot.posture(position)``. Default: the passive joints at the elements' ``initial``
        values and the platform at the mean of the chains' tool points there (the rotation of
        the first chain's tool frame).
    tol : float, optional
        Closure tolerance of every chain, ``|(dp, L * dphi)|`` in length units (default 1e-10 L,
        as the inverse kinematics).
    max_iter : int, 1 to :data:`pkmstiff.posture.MAX_ITER`
    on_unreachable : ``"raise"`` (default) or ``"mark"``
        ``"raise"``: a :class:`ConvergenceError` where the chains do not close (naming the
        posture, the residual reached and the chain farthest from closing), an
        :class:`UnreachablePoseError` where the solution puts a joint outside its limits
        (naming the chain, the joint, its value and its limits). ``"mark"``: ``reachable``
        False there (and ``out_of_limits`` True for the second).

    Returns
    -------
    Posture
        ``position`` (N, 3) and ``rotation`` (N, 3) the platform pose (world frame, tool point,
        rotation vectors), ``variables`` the chains' variables (the actuated ones as given, the
        passive ones solved, revolute passive joints wrapped to (-pi, pi], springs zero),
        ``residual`` (N, n_chains) each chain's final closure residual, ``iterations``
        (n_chains,) the iterations of the solve (the same for every chain: 0 for a serial
        robot, whose forward kinematics is exact).

    Raises
    ------
    InputError
        A bad argument (shape, type, not finite), naming it.
    """
    if not isinstance(robot, RobotModel):
        raise InputError(f"robot must be a pkmstiff Robot (pkmstiff.load or Robot(...)), got "
                         f"{short_repr(robot)}", argument="robot")
    choice(on_unreachable, "on_unreachable", ("raise", "mark"))
    L = robot.length_scale
    tol = _ik_tolerance(tol, L)
    max_iter = positive_int(max_iter, "max_iter", maximum=MAX_ITER)
    q, batch_shape = _actuated_values(robot, actuated)
    x = _start(robot, q, initial)
    if is_serial(robot):
        posture = _forward(robot, x[0], batch_shape)
    else:
        posture = _direct(robot, x, q, tol, max_iter, on_unreachable, batch_shape, initial)
    return _limits(posture, tol, on_unreachable)


def _actuated_values(robot, actuated):
    """``actuated`` as a flat (N, n_actuated) array and its batch shape, checked."""
    n = n_actuated(robot)
    q = _real_array(actuated, "actuated")
    if q.shape[-1:] != (n,):
        per = ", ".join(f"{c.name!r}: {len(c.actuated)}" for c in robot.chains[:12])
        raise InputError(f"actuated must have shape (..., {n}): one value per actuated joint, "
                         f"chain after chain ({per}), got shape {q.shape}", argument="actuated")
    batch_shape = q.shape[:-1]
    q = q.reshape(int(np.prod(batch_shape, dtype=np.int64)), n)  # (-1, 0) is ambiguous for numpy
    bad = np.flatnonzero(~np.isfinite(q).all(axis=1))
    if bad.size:
        raise InputError(f"actuated row {int(bad[0])} is not finite: {_fmt(q[bad[0]])}; joint "
                         "values must be finite numbers", argument="actuated", rows=bad)
    return q, tuple(batch_shape)


def _start(robot, q, initial):
    """The starting variables of each chain, a list of (N, n_vars): the actuated columns from q
    (N, n_actuated), the passive ones from ``initial`` (a Posture) or the chains' ``initial``,
    springs zero (the platform's start is :func:`_pose0`'s)."""
    N = len(q)
    if initial is not None:
        require_posture(robot, initial, "initial")
        if len(initial) not in (1, N):
            raise InputError(f"initial must be one posture or one per row of actuated ({N}), "
                             f"got {len(initial)}", argument="initial")
    x, col = [], 0
    for c, chain in enumerate(robot.chains):
        xc = np.empty((N, chain.n_vars))
        xc[:] = chain.initial if initial is None else initial.variables[c]
        xc[:, chain.theta] = chain.preload_deflection
        k = len(chain.actuated)
        xc[:, chain.actuated] = q[:, col:col + k]
        col += k
        x.append(xc)
    return x


def _forward(robot, x, batch_shape) -> Posture:
    """The posture of a serial robot (one chain, no passive joint) at its variables x (N, n_vars):
    the tool frame by forward kinematics, residual zero."""
    frames = forward(robot.chains[0], x)
    N = len(x)
    return Posture(robot, frames.position.copy(), rotvec_from_matrix(frames.rotation), (x,),
                   np.zeros((N, 1)), np.zeros(1, dtype=int), np.ones(N, dtype=bool), batch_shape)


def _pose0(robot, x, initial):
    """The platform's starting pose: ``initial``'s (position (N, 3), rotation matrices
    (N, 3, 3)), else the mean of the chains' tool points at x and the first chain's rotation."""
    N = len(x[0])
    if initial is not None:
        p = np.broadcast_to(initial.position, (N, 3)).copy()
        return p, matrix_from_rotvec(np.broadcast_to(initial.rotation, (N, 3)))
    frames = [forward(c, xc) for c, xc in zip(robot.chains, x)]
    p = np.mean([f.position for f in frames], axis=0)
    return p, frames[0].rotation.copy()


def _closure(robot, x, p, R, L, jac=True):
    """The scaled closure residuals r (N, 6 n_chains) (each chain's pose error, rotations times
    L), their per-chain norms (N, n_chains) and, with ``jac``, the scaled Jacobian
    A (N, 6 n_chains, 6 + n_passive) with respect to the platform twist (dp, L domega) and the
    passive joints (lengths, and angles times L)."""
    chains = robot.chains
    N, nc = len(p), len(chains)
    n_pass = sum(len(c.passive) for c in chains)
    r = np.empty((N, 6 * nc))
    A = np.zeros((N, 6 * nc, 6 + n_pass)) if jac else None
    col = 6
    for c, (chain, xc) in enumerate(zip(chains, x)):
        rows = slice(6 * c, 6 * c + 6)
        if jac:
            frames, J = jacobian(chain, xc)
        else:
            frames = forward(chain, xc)
        e = pose_error(frames, p, R)
        e[:, 3:] *= L
        r[:, rows] = e
        if jac:
            A[:, rows, :6] = np.eye(6)
            k = len(chain.passive)
            Jq = J[:, :, chain.passive]
            Jq[:, 3:] *= L                                   # rows: rotations times L
            Jq = Jq / np.where(chain.var_prismatic[chain.passive], 1.0, L)  # columns: angles * L
            A[:, rows, col:col + k] = -Jq
            col += k
    norms = np.linalg.norm(r.reshape(N, nc, 6), axis=2)
    return r, norms, A


def _step(robot, x, p, R, du, L):
    """The trial variables, platform position and rotation after the scaled step du
    (N, 6 + n_passive)."""
    p2 = p + du[:, :3]
    R2 = matrix_from_rotvec(du[:, 3:6] / L) @ R
    x2, col = [], 6
    for chain, xc in zip(robot.chains, x):
        k = len(chain.passive)
        xn = xc.copy()
        xn[:, chain.passive] += du[:, col:col + k] * np.where(
            chain.var_prismatic[chain.passive], 1.0, 1.0 / L)
        x2.append(xn)
        col += k
    return x2, p2, R2


def _lm(robot, x, p, R, L, tol, max_iter):
    """Levenberg-Marquardt on the closure equations, batched with per-posture damping (the
    schedule of the inverse kinematics): variables, platform pose, per-chain residuals
    (N, n_chains) and the iterations used."""
    N = len(p)
    lam = np.full(N, nx.LM_LAMBDA0)
    r, norms, A = _closure(robot, x, p, R, L)
    cost = np.einsum("ni,ni->n", r, r)
    it = 0
    active = ~(norms.max(axis=1) <= tol)
    while active.any() and it < max_iter:
        it += 1
        idx = np.flatnonzero(active)
        Aa, ra = A[idx], r[idx]
        M = np.einsum("nij,nik->njk", Aa, Aa)
        g = np.einsum("nij,ni->nj", Aa, ra)
        d = np.einsum("njj->nj", M)
        floor = nx.LM_FLOOR * d.max(axis=1, keepdims=True) + nx.LM_TINY
        M = M + (lam[idx, None] * (d + floor))[:, :, None] * np.eye(M.shape[1])
        du = -np.linalg.solve(M, g[:, :, None])[:, :, 0]
        xs, ps, Rs = _step(robot, [xc[idx] for xc in x], p[idx], R[idx], du, L)
        r2, n2, A2 = _closure(robot, xs, ps, Rs, L)
        c2 = np.einsum("ni,ni->n", r2, r2)
        ok = c2 < cost[idx]
        acc = idx[ok]
        for xc, xn in zip(x, xs):
            xc[acc] = xn[ok]
        p[acc], R[acc], r[acc], norms[acc], A[acc], cost[acc] = (
            ps[ok], Rs[ok], r2[ok], n2[ok], A2[ok], c2[ok])
        lam[acc] = np.maximum(lam[acc] / nx.LM_SHRINK, nx.LM_LAMBDA_MIN)
        lam[idx[~ok]] *= nx.LM_GROW
        active = ~(norms.max(axis=1) <= tol) & (lam < nx.LM_LAMBDA_MAX)
    return x, p, R, norms, it


def _direct(robot, x, q, tol, max_iter, on_unreachable, batch_shape, initial) -> Posture:
    """The posture of a robot with passive joints or several chains, by :func:`_lm` from the
    variables x (a list of (N, n_vars)) and the platform pose of ``initial`` (or :func:`_pose0`'s
    default)."""
    L = robot.length_scale
    p, R = _pose0(robot, x, initial)
    with np.errstate(over="ignore", invalid="ignore"):
        x, p, R, residual, it = _lm(robot, x, p, R, L, tol, max_iter)
    converged = residual.max(axis=1) <= tol
    if on_unreachable == "raise" and not converged.all():
        _raise_not_converged(robot, q, residual, converged, it, tol, L)
    x = [_wrap_passive(chain, xc) for chain, xc in zip(robot.chains, x)]
    nc = len(robot.chains)
    return Posture(robot, p, rotvec_from_matrix(R), tuple(x), residual,
                   np.full(nc, it, dtype=int), converged, batch_shape)


def _wrap_passive(chain, x):
    """x (N, n_vars) with the revolute passive joints wrapped to (-pi, pi] (the actuated ones as
    given)."""
    rev = chain.passive[~chain.var_prismatic[chain.passive]]
    x[:, rev] = np.mod(x[:, rev] + np.pi, 2 * np.pi) - np.pi
    return x


def _raise_not_converged(robot, q, residual, converged, it, tol, L):
    """A ConvergenceError for the first posture whose chains do not close."""
    bad = np.flatnonzero(~converged)
    i = int(bad[0])
    c = int(np.argmax(residual[i]))
    where = f" (row {i} of {len(q)})" if len(q) > 1 else ""
    raise ConvergenceError(
        f"direct kinematics did not converge for the actuated joint values {_fmt(q[i])}{where}: "
        f"after {it} iterations chain {robot.chains[c].name!r} is {residual[i, c]:.4g} from "
        f"closing (|(dp, L dphi)| in length units, L = {L:.4g}; tolerance {tol:.3g}); "
        f"{bad.size} of {len(q)} rows did not converge. The joint values may lie outside the "
        "workspace, or the start is too far: pass initial=robot.posture(position) near the "
        "expected pose (on_unreachable='mark' marks such rows and solves the others)",
        iterations=it, residual=residual[bad], indices=bad, chain=robot.chains[c].name)


def _limits(posture, tol, on_unreachable) -> Posture:
    """``posture`` with its joints checked against their limits (reachable False and
    ``limit_violation`` set where one lies outside); raised under ``on_unreachable="raise"``."""
    robot = posture.robot
    violation = limits_check(robot, posture.variables, posture.reachable, tol)
    if violation is None:
        return posture
    out = violation.chain >= 0
    if on_unreachable == "raise" and out.any():
        i = int(np.flatnonzero(out)[0])
        chain = robot.chains[int(violation.chain[i])]
        v = int(violation.variable[i])
        where = f" (row {i} of {len(posture)})" if len(posture) > 1 else ""
        err = UnreachablePoseError(
            f"the joint values{where} put the platform at position {_fmt(posture.position[i])}, "
            f"rotation {_fmt(posture.rotation[i])}, out of the joint limits: "
            f"{violation.describe(i)}; {int(out.sum())} of {len(posture)} rows out of limits "
            "(on_unreachable='mark' marks them in posture.out_of_limits)",
            residual=posture.residual[out], indices=np.flatnonzero(out), chain=chain.name)
        err.joint, err.value = chain.variables[v].label, float(violation.value[i])
        err.limits = tuple(float(b[v]) for b in chain.joint_limits)
        raise err
    return Posture(robot, posture.position, posture.rotation, posture.variables,
                   posture.residual, posture.iterations, posture.reachable & ~out,
                   posture.batch_shape, violation)
