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

from . import _backends
from ._backends import numpy as _np_backend
from ._numerics import Scaled, twist_scale, variable_scale
from .errors import InputError, InstabilityError, NumericalError, PreloadError
from .kinematics import jacobian

__all__ = ["assemble", "preload_vectors", "MAX_ITER", "check_stability",
           "tangent_stiffness", "uncommanded_twists"]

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


def _self_stress(robot, xs, L, gaps=None, U=None):
    """The chain wrenches (n_chains, N, 6) of the assembled state at the configurations ``xs``,
    and the largest relative residuals (N,) of the statics (the preload conditions) and of the
    compatibility of the deformations.

    Unknowns: the wrenches W_i and the motions that take up the free springs' deformations
    C_i W_i: the passive joints, the actuators' settings (every actuator is set where its chain,
    deformed, reaches the pose) and the platform's twist t in the directions its actuators do
    not command (:func:`uncommanded_twists`: the pose is held where the actuators hold it, and
    settles elsewhere). A preloaded spring that is no actuator keeps its deflection K^-1 p and
    moves nothing. The equations: the statics (sum_i W_i = 0, J_q^T W_i = 0,
    J_theta,b^T W_i = p_b) and the compatibility C_i W_i = t + J_q dq_i + J_a da_i (to first
    order about ``xs``, Newton's step: at a configuration already deflected by theta_f (the free
    springs) and missing the platform by the twists ``gaps`` (per chain (N, 6), what takes its
    tool to the platform), C_i W_i = t + J_q dq_i + J_a da_i + J_f theta_f + gap_i, t in the
    span of ``U`` (N, 6, 6) (default: at ``xs``); Menabrea's
    least complementary energy of the free springs where every preload is an actuator's).
    Returns the wrenches, the platform twists t (N, 6) (length and rad, world frame), the
    passive and actuated joints' steps (per chain (N, n_vars), zero for the springs) and the
    relative residuals of the statics and the compatibility."""
    D = twist_scale(L)
    n, N = len(robot.chains), len(xs[0])
    statics, rhs, motions = [], [], []
    C = np.zeros((N, 6 * n, 6 * n))
    side = np.zeros((N, 6 * n))                               # the compatibility's right side
    for i, chain in enumerate(robot.chains):
        col = variable_scale(chain, L)
        _, J = jacobian(chain, xs[i])
        Js = J * D[None, :, None] * col[None, None, :]       # scaled: twist_s per variable_s
        C[:, 6 * i:6 * i + 6, 6 * i:6 * i + 6] = _free_compliance(chain, Js[:, :, chain.theta],
                                                                   col)
        free = _free_thetas(chain)
        side[:, 6 * i:6 * i + 6] = np.einsum("nij,nj->ni", J[:, :, free], xs[i][:, free]) * D
        if gaps is not None:
            side[:, 6 * i:6 * i + 6] += gaps[i] * D
        for q in chain.passive:                               # J_q^T W_i = 0; free motion
            statics.append((i, Js[:, :, q]))
            rhs.append(np.zeros(N))
            motions.append((i, q, Js[:, :, q], col[q]))
        for a in chain.actuated:                              # an actuator's setting: free
            motions.append((i, a, Js[:, :, a], col[a]))
        for _, idx, p in preload_vectors(chain):              # J_theta,b^T W_i = p_b
            for k, v in enumerate(chain.theta[idx]):
                statics.append((i, Js[:, :, v]))
                rhs.append(np.full(N, p[k] * col[v]))
    if U is None:                                             # (N, 6, 6): columns, some zero
        U = uncommanded_twists(robot, xs, L)
    ms, mm = 6 + len(statics), 6 + len(motions)
    S = np.zeros((N, ms, 6 * n))
    M = np.zeros((N, 6 * n, mm))
    for i in range(n):                                        # sum_i W_i = 0; the common twist
        S[:, :6, 6 * i:6 * i + 6] = np.eye(6)
        M[:, 6 * i:6 * i + 6, :6] = U
    for r, (i, row) in enumerate(statics):
        S[:, 6 + r, 6 * i:6 * i + 6] = row
    for r, (i, _, column, _) in enumerate(motions):
        M[:, 6 * i:6 * i + 6, 6 + r] = column
    b = np.zeros((N, ms))
    b[:, 6:] = np.stack(rhs, axis=1) if rhs else 0.0
    Ws, twist = np.empty((N, 6 * n)), np.empty((N, 6))
    steps = [np.zeros((N, c.n_vars)) for c in robot.chains]   # the joints' Newton steps
    residual, misfit = np.empty(N), np.empty(N)
    for k in range(N):
        Ws[k], m, residual[k], misfit[k] = _statics_then_fit(S[k], b[k], C[k], M[k], side[k])
        twist[k] = U[k] @ m[:6]
        for r, (i, v, _, scale) in enumerate(motions):
            steps[i][k, v] = -m[6 + r] * scale                 # C W = ... - J_u du: du = -m
    W = Ws.reshape(N, n, 6) * D                               # unscaled: (force, moment)
    return np.swapaxes(W, 0, 1), twist / D, steps, residual, misfit


def uncommanded_twists(robot, xs, L):
    """(N, 6, 6): per posture, orthonormal columns spanning the platform twists (scaled by
    :func:`~pkmstiff._numerics.twist_scale`) that the actuators do not command, zero columns
    padding: the complement of (the mobility with the actuators free) minus (the mobility with
    them locked), :func:`~pkmstiff.kinematics.mobility_projector`. A 3-PUU's actuators command
    the three translations: its rotations settle."""
    from .kinematics import mobility_projector

    free = mobility_projector(robot.chains, xs, L, lambda c: c.ik_unknowns)
    locked = mobility_projector(robot.chains, xs, L, lambda c: c.passive)
    lam, vec = np.linalg.eigh(np.eye(6) - (free - locked))   # a projector: eigenvalues 0 or 1
    return np.where(lam[:, None, :] > 0.5, vec, 0.0)


def _free_thetas(chain) -> np.ndarray:
    """Variable indices of the chain's free springs (neither an actuator's nor preloaded)."""
    out = [chain.theta[np.array(b.theta)] for b in chain.springs
           if b.kind != "actuator" and b.preload is None]
    return np.concatenate(out).astype(int) if out else np.zeros(0, dtype=int)


def _statics_then_fit(S, b, C, M, r):
    """One posture's wrenches (6 n,): the statics S W = b solved (any solution: W_p + Z y, Z the
    null space of S, the states of self-stress), then the compatibility C W = M m + r fitted by
    least squares over (y, m) (least norm where it leaves them free). Returns the wrenches, the
    motions m and the relative residuals of the statics and of the compatibility."""
    U, sv, Vt = np.linalg.svd(S)
    rank = int(np.sum(sv > 1e-12 * max(sv[0], 1e-300))) if sv.size else 0
    W = Vt[:rank].T @ ((U[:, :rank].T @ b) / sv[:rank])
    residual = np.abs(S @ W - b).max() / max(np.abs(b).max(), 1e-300)
    Z = Vt[rank:].T
    if Z.shape[1]:
        G = np.concatenate([C @ Z, -M], axis=1)
        z, *_ = np.linalg.lstsq(G, r - C @ W, rcond=1e-13)
        W = W + Z @ z[:Z.shape[1]]
        m = z[Z.shape[1]:]
    else:
        m, *_ = np.linalg.lstsq(M, C @ W - r, rcond=1e-13)
    deformation = C @ W
    size = max(np.abs(deformation).max(), np.abs(r).max())
    misfit = np.abs(deformation - M @ m - r).max() / size if size > 0 else 0.0
    return W, m, residual, misfit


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
    position, rotation = np.array(posture.position), np.array(posture.rotation)
    if N:
        from .transforms import matrix_from_rotvec, rotvec_from_matrix

        p, R = posture.position[rows], matrix_from_rotvec(posture.rotation[rows])
        W, p, R = _fixed_point(robot, xs, p, R, L, tol, rows)
        for i in range(len(robot.chains)):
            internal[i][rows] = W[i]
        position[rows], rotation[rows] = p, rotvec_from_matrix(R)
    variables = []
    for i, v in enumerate(posture.variables):
        full = np.array(v, dtype=float)
        full[rows] = xs[i]
        variables.append(full)
    out = dataclasses.replace(posture, position=position, rotation=rotation,
                              variables=tuple(variables), internal=tuple(internal))
    if N and on_unstable == "raise":
        stable, lam, direction, chain = _finite_or_raise(
            lambda: check_stability(robot, out.select(rows)), rows)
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
    """Newton's method on ``xs`` (per chain (N, n_vars), in place) and the pose: each step solves
    the statics and the linearised compatibility at the current configurations and their gaps to
    the platform (:func:`_self_stress`), moves the joints and the platform by its result, sets
    the springs to the new wrenches' deflections and measures the new gaps by forward kinematics
    (where the gaps grew in a step, each chain is closed by inverse kinematics instead); until
    the wrenches and the configurations no longer change and every chain closes (the load
    Hessian is left out of the step: the convergence is linear, at the ratio of the internal
    forces' geometric stiffness to the springs'). Returns the wrenches (n_chains, N, 6) and the
    settled pose (positions (N, 3), rotation matrices (N, 3, 3)): the asked one where the
    actuators hold it, moved elsewhere."""
    from .kinematics import forward, pose_error
    from .transforms import matrix_from_rotvec

    W_prev, gaps, worst, slow = None, None, None, False
    U = _finite_or_raise(lambda: uncommanded_twists(robot, xs, L), rows)
    for _ in range(MAX_ITER):
        W, twist, steps, residual, misfit = _finite_or_raise(
            lambda: _self_stress(robot, xs, L, gaps, U), rows)
        bad = ~(residual <= 1e-8)
        if bad.any():
            raise PreloadError(_incompatible(robot, residual, rows, bad))
        bad = ~(misfit <= 1e-8)
        if bad.any():
            raise PreloadError(_unfitting(robot, misfit, rows, bad))
        p = p + twist[:, :3]
        R = matrix_from_rotvec(twist[:, 3:]) @ R
        moved = max(float(np.abs(twist[:, :3]).max()), float(np.abs(twist[:, 3:]).max()) * L)
        gaps, res = [], np.zeros(len(p))
        for i, chain in enumerate(robot.chains):
            with np.errstate(all="ignore"):
                x = xs[i] + steps[i]
                x[:, chain.theta] = _deflections(chain, x, W[i])
                if slow and np.isfinite(x).all():   # the steps stopped closing: close by IK
                    x, _, _ = _backends.function("inverse_kinematics", len(x))(
                        chain, x, p, R, L, 1e-12 * L, 100)
            gap = None
            if np.isfinite(x).all():
                gap = _finite_or_raise(lambda: pose_error(forward(chain, x), p, R), rows)
            if gap is None:
                k = int(np.nonzero(~np.isfinite(x).all(axis=1))[0][0])
                raise NumericalError(
                    f"chain {chain.name!r}: the preloaded springs' deflections leave the float "
                    f"range at posture index {int(rows[k])} (preloads far too large for the "
                    "springs' stiffness?)", indices=rows[[k]], chain=chain.name)
            gaps.append(gap)
            res = np.maximum(res, np.abs(gap[:, :3]).max(axis=1) +
                             L * np.abs(gap[:, 3:]).max(axis=1))
            scale = variable_scale(chain, L)
            moved = max(moved, float(np.abs((x - xs[i]) / scale).max()))
            xs[i] = x
        closed = bool(np.all(res <= 1e-10 * L))
        slow = worst is not None and float(res.max()) > worst
        worst = float(res.max())
        if W_prev is not None and closed:
            change = np.abs(W - W_prev).max() / max(np.abs(W).max(), 1e-300)
            if change <= tol and moved <= tol * L:
                return W, p, R
        W_prev = W
    k = int(np.argmax(res))
    raise NumericalError(f"the preloaded state did not converge in {MAX_ITER} steps of statics "
                         f"and kinematics (posture index {int(rows[k])}: the chains miss the "
                         f"platform by {res[k]:.3g}; preloads too large for the structure?)",
                         indices=np.asarray(rows))


def _finite_or_raise(compute, rows):
    """``compute()``, or a NumericalError where its linear algebra meets numbers out of the float
    range (an SVD that does not converge, results not finite)."""
    try:
        with np.errstate(all="ignore"):
            out = compute()
    except np.linalg.LinAlgError as exc:
        out, why = None, str(exc)
    else:
        flat = []
        for a in (out if isinstance(out, tuple) else (out,)):
            flat.extend(a if isinstance(a, list) else [a])
        parts = [a for a in flat if np.asarray(a).dtype.kind == "f"]
        why = None if all(np.isfinite(a).all() for a in parts) else "values not finite"
    if why is not None:
        raise NumericalError(f"the preloaded state could not be computed ({why}): the preloads or "
                             "the springs' stiffnesses are out of the range the float numbers "
                             "can solve", indices=np.asarray(rows))
    return out


def _named_preloads(robot) -> str:
    return "preloads: " + "; ".join(f"chain {c.name!r}: " + ", ".join(
        f"{b.name} {np.round(b.preload, 6).tolist()}" for b in c.springs if b.preload is not None)
        for c in robot.chains if any(b.preload is not None for b in c.springs))


def _incompatible(robot, residual, rows, bad) -> str:
    named = _named_preloads(robot)
    k = int(np.nonzero(bad)[0][0])
    return (f"the preloads cannot be in equilibrium together at the asked pose (posture index "
            f"{int(rows[k])}): no set of internal forces with the platform in equilibrium and the "
            f"passive joints free carries them (residual {residual[k]:.3g} relative); {named}. "
            "Opposed members must carry equal forces (e.g. two legs in line: the same tension)")


def _unfitting(robot, misfit, rows, bad) -> str:
    k = int(np.nonzero(bad)[0][0])
    return (f"the preloaded springs cannot be assembled at the asked pose (posture index "
            f"{int(rows[k])}): the deformations their preloads cause do not fit together with "
            f"the passive joints free, the actuators set to the pose and the platform free where "
            f"they do not hold it (misfit {misfit[k]:.3g} relative); {_named_preloads(robot)}. A "
            "spring preloaded where no actuator, passive joint or free platform motion takes up "
            "its deformation cannot carry a prescribed preload: preload an actuator or a member "
            "in a loop that one closes")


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
