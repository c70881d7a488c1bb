"""Preloaded springs: the assembled equilibrium with theta_0 != 0 (the paper's t = f(q_0, theta_0)).

A spring may carry a preload at assembly (:attr:`pkmstiff.model.SpringBlock.preload`, p = K theta_0:
positive in tension). With the tool at the asked pose and no external load, the assembled state is
an equilibrium of internal forces: chain wrenches W_i (what the platform applies to chain i at the
tool point) with

    sum_i W_i = 0,   J_q,i^T W_i = 0 (passive joints),   J_theta,b^T W_i = p_b (preloaded springs),

every spring deflected by ``theta = K^-1 J_theta^T W_i`` and each chain still closing at the pose
(its actuated and passive joints by inverse kinematics with those deflections: an actuator's setting
takes up its own spring's deflection). Where the preloads leave the internal forces undetermined (a
structure with more states of self-stress than preloads), the remaining ones are those of least
complementary energy of the other springs (Menabrea's theorem: the deformations then fit
together); actuator springs take no part in it, their deflection being absorbed by their setting.
Preloads that no state of self-stress carries (two opposed legs pulled with different forces) are
a :class:`PreloadError`.

The statics and kinematics depend on each other (the Jacobians at the deflected configuration): the
two are iterated to a fixed point (a few steps: the deflections are small against the robot). The
tangent stiffness of the state is eq. (21) of each chain at (x_i, W_i), summed
(:func:`pkmstiff.stiffness.manipulator_stiffness` of such a posture); it is checked for stability
as the loaded mode's equilibria are (:func:`check_stability`).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ._backends import numpy as _np_backend
from ._numerics import Scaled, twist_scale, variable_scale
from .errors import InputError, InstabilityError, NumericalError, PreloadError
from .kinematics import jacobian

__all__ = ["assemble", "preload_vectors", "MAX_ITER", "check_stability",
           "tangent_stiffness"]

#: fixed-point steps of statics and kinematics at most (each a few small solves per posture)
MAX_ITER = 50


def preload_vectors(chain):
    """The chain's preloaded blocks: [(block, theta indices (k,), preload (k,))] (chain order)."""
    return [(b, np.array(b.theta), np.asarray(b.preload, dtype=float))
            for b in chain.springs if b.preload is not None]


def _free_compliance(chain, Jts, col):
    """The scaled compliance (N, 6, 6) of the chain's springs that fit the deformations together:
    neither an actuator's (its setting takes up its deflection) nor preloaded."""
    out = np.zeros((len(Jts), 6, 6))
    for b in chain.springs:
        if b.kind == "actuator" or b.preload is not None:
            continue
        idx = np.array(b.theta)
        v = chain.theta[idx]
        Cb = np.linalg.inv(b.stiffness) / np.outer(col[v], col[v])
        J = Jts[:, :, idx]
        out += J @ Cb @ np.swapaxes(J, 1, 2)
    return out


def _self_stress(robot, xs, L):
    """The chain wrenches (n_chains, N, 6) of the assembled state at the configurations ``xs``,
    and the largest relative residual of the preload conditions (N,)."""
    D = twist_scale(L)
    n, N = len(robot.chains), len(xs[0])
    blocks, rows, rhs, C = [], [], [], np.zeros((N, 6 * n, 6 * n))
    for i, chain in enumerate(robot.chains):
        col = variable_scale(chain, L)
        _, J = jacobian(chain, xs[i])
        Js = J * D[None, :, None] * col[None, None, :]       # scaled: twist_s per variable_s
        C[:, 6 * i:6 * i + 6, 6 * i:6 * i + 6] = _free_compliance(chain, Js[:, :, chain.theta],
                                                                   col)
        for q in chain.passive:                               # J_q^T W_i = 0
            blocks.append((i, Js[:, :, q]))
            rhs.append(np.zeros(N))
        for _, idx, p in preload_vectors(chain):              # J_theta,b^T W_i = p_b
            for k, v in enumerate(chain.theta[idx]):
                blocks.append((i, Js[:, :, v]))
                rhs.append(np.full(N, p[k] * col[v]))
    m = 6 + len(blocks)
    A = np.zeros((N, m, 6 * n))
    for i in range(n):                                        # sum_i W_i = 0
        A[:, :6, 6 * i:6 * i + 6] = np.eye(6)
    for r, (i, row) in enumerate(blocks):
        A[:, 6 + r, 6 * i:6 * i + 6] = row
    b = np.zeros((N, m))
    b[:, 6:] = np.stack(rhs, axis=1) if rhs else 0.0
    # least complementary energy subject to the statics: the KKT system, by its pseudo-inverse
    # (the energy is only semi-definite: directions no free spring feels are left at least norm)
    M = np.zeros((N, 6 * n + m, 6 * n + m))
    M[:, :6 * n, :6 * n] = C
    M[:, :6 * n, 6 * n:] = np.swapaxes(A, 1, 2)
    M[:, 6 * n:, :6 * n] = A
    z = np.einsum("nij,nj->ni", np.linalg.pinv(M, rcond=1e-13), np.concatenate(
        [np.zeros((N, 6 * n)), b], axis=1))
    Ws = z[:, :6 * n]
    size = np.maximum(np.abs(b).max(axis=1), 1e-300)
    residual = np.abs(np.einsum("nij,nj->ni", A, Ws) - b).max(axis=1) / size
    W = Ws.reshape(N, n, 6) * D                               # unscaled: (force, moment)
    return np.swapaxes(W, 0, 1), residual


def _deflections(chain, x, W):
    """theta = K^-1 J_theta^T W (N, m) of the chain's springs at x under W."""
    _, J = jacobian(chain, x)
    g = np.einsum("nij,ni->nj", J[:, :, chain.theta], W)
    return g @ chain.spring_compliance.T


def assemble(robot, posture, *, tol=1e-12, on_unstable="raise"):
    """The assembled (preloaded) equilibrium at the poses of ``posture`` (the rigid model's, from
    :func:`pkmstiff.posture.solve_posture`): a :class:`~pkmstiff.posture.Posture` with the springs'
    deflections in ``variables`` and the chain wrenches in ``internal``. Unreachable postures are
    left as they are (``reachable`` False). ``on_unstable``: ``"raise"`` an
    :class:`~pkmstiff.errors.InstabilityError` where the preloaded state is unstable (a
    compressed leg buckles), or ``"mark"`` (see :func:`check_stability`).

    Raises :class:`PreloadError` where the preloads cannot be in equilibrium together, and
    :class:`~pkmstiff.errors.NumericalError` where the fixed point does not converge."""
    if on_unstable not in ("raise", "mark"):
        raise InputError(f"on_unstable must be 'raise' or 'mark', got {on_unstable!r}",
                         argument="on_unstable")
    if not robot.has_preloads:
        return posture
    L = robot.length_scale
    rows = np.nonzero(posture.reachable)[0]
    xs = [np.array(v[rows], dtype=float) for v in posture.variables]
    N = len(rows)
    internal = [np.zeros((len(posture), 6)) for _ in robot.chains]
    if N:
        from .transforms import matrix_from_rotvec

        p, R = posture.position[rows], matrix_from_rotvec(posture.rotation[rows])
        W = _fixed_point(robot, xs, p, R, L, tol, rows)
        for i in range(len(robot.chains)):
            internal[i][rows] = W[i]
    variables = []
    for i, v in enumerate(posture.variables):
        full = np.array(v, dtype=float)
        full[rows] = xs[i]
        variables.append(full)
    out = dataclasses.replace(posture, variables=tuple(variables), internal=tuple(internal))
    if N and on_unstable == "raise":
        stable, lam, direction, chain = check_stability(robot, out.select(rows))
        if not stable.all():
            j = int(np.nonzero(~stable)[0][0])
            what = (f"chain {chain[j]!r} buckles inside (its energy Hessian with the tool held "
                    f"has a negative eigenvalue)" if chain[j] is not None else
                    f"its tangent stiffness has the eigenvalue {lam[j]:.4g} (scaled, force/length) "
                    f"along the unit twist (tx ty tz rx ry rz) "
                    f"{np.array2string(direction[j], precision=3, suppress_small=True)}")
            raise InstabilityError(
                f"the preloaded state at posture index {int(rows[j])} is unstable: {what}; a "
                "compressive preload buckles the structure (use on_unstable='mark' to keep it)",
                step=0, load_factor=1.0, curve=[], eigenvalue=float(lam[j]),
                direction=direction[j], indices=rows[~stable], chain=chain[j])
    return out


def _fixed_point(robot, xs, p, R, L, tol, rows):
    """Statics and kinematics iterated in place on ``xs`` (per chain (N, n_vars)) until neither
    the wrenches nor the configurations change; returns the wrenches (n_chains, N, 6)."""
    W_prev = None
    for _ in range(MAX_ITER):
        W, residual = _self_stress(robot, xs, L)
        bad = ~(residual <= 1e-8)
        if bad.any():
            raise PreloadError(_incompatible(robot, residual, rows, bad))
        moved = 0.0
        for i, chain in enumerate(robot.chains):
            x = xs[i].copy()
            x[:, chain.theta] = _deflections(chain, x, W[i])
            x, res, _ = _np_backend.inverse_kinematics(chain, x, p, R, L, 1e-12 * L, 100)
            if not np.all(res <= 1e-10 * L):
                k = int(np.nonzero(~(res <= 1e-10 * L))[0][0])
                raise NumericalError(
                    f"chain {chain.name!r} does not close at the pose with its preloaded springs "
                    f"deflected (posture index {int(rows[k])}, residual {res[k]:.3g}): the "
                    "preloads deflect it beyond its reach", indices=rows[[k]], chain=chain.name)
            scale = variable_scale(chain, L)
            moved = max(moved, float(np.abs((x - xs[i]) / scale).max()))
            xs[i] = x
        if W_prev is not None:
            change = np.abs(W - W_prev).max() / max(np.abs(W).max(), 1e-300)
            if change <= tol and moved <= tol * L:
                return W
        W_prev = W
    raise NumericalError(f"the preloaded state did not converge in {MAX_ITER} steps of statics "
                         "and kinematics (preloads too large for the structure?)",
                         indices=np.asarray(rows))


def _incompatible(robot, residual, rows, bad) -> str:
    named = "; ".join(f"chain {c.name!r}: " + ", ".join(
        f"{b.name} {np.round(b.preload, 6).tolist()}" for b in c.springs if b.preload is not None)
        for c in robot.chains if any(b.preload is not None for b in c.springs))
    k = int(np.nonzero(bad)[0][0])
    return (f"the preloads cannot be in equilibrium together at the asked pose (posture index "
            f"{int(rows[k])}): no set of internal forces with the platform in equilibrium and the "
            f"passive joints free carries them (residual {residual[k]:.3g} relative); preloads: "
            f"{named}. Opposed members must carry equal forces (e.g. two legs in line: the same "
            "tension)")


def tangent_stiffness(robot, posture, internal=True):
    """The tangent stiffness (N, 6, 6) of an assembled posture: eq. (21) of each chain at its
    deflected variables and internal wrench, summed; and per chain its internal stability (list of
    (N,), or None without ``internal``)."""
    L = robot.length_scale
    K = np.zeros((len(posture), 6, 6))
    lams = []
    for i, chain in enumerate(robot.chains):
        Ki, lam = _np_backend.loaded_stiffness(chain, Scaled(chain, L), posture.variables[i],
                                               posture.internal[i], internal)
        K += Ki
        lams.append(lam)
    return K, (lams if internal else None)


#: a negative eigenvalue (relative to the largest) or internal-stability pivot ratio beyond this
#: is instability; nearer zero it is a direction of no stiffness (a mechanism: the free spin of a
#: leg between two ball joints, the platform's rotations on spherical joints), which is neutral,
#: reported as singular by the stiffness, not as buckling (RANK_TOL of the unloaded stiffness)
UNSTABLE_TOL = 1e-9


def check_stability(robot, posture):
    """Stability of assembled postures (N,): no eigenvalue of the symmetric part of the scaled
    tangent stiffness and no chain's internal stability below -UNSTABLE_TOL (relative): zero
    ones are mechanisms (neutral), negative ones buckling. Returns (stable (N,), smallest
    eigenvalue (N,) (scaled, force/length), its unit twist (N, 6), the name of an internally
    unstable chain or None (N,))."""
    K, lams = tangent_stiffness(robot, posture)
    D = twist_scale(robot.length_scale)
    Ks = K / np.outer(D, D)
    eig, vec = np.linalg.eigh(0.5 * (Ks + np.swapaxes(Ks, 1, 2)))
    direction = vec[:, :, 0] / D
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    chain = np.array([None] * len(K), dtype=object)
    for c, lam in zip(robot.chains, lams):
        chain[(lam < -UNSTABLE_TOL) & np.equal(chain, None)] = c.name
    stable = (eig[:, 0] >= -UNSTABLE_TOL * np.abs(eig).max(axis=1)) & np.equal(chain, None)
    return stable, eig[:, 0], direction, chain
