"""The numpy backend, the reference: the :data:`pkmstiff._backends.INTERFACE` functions on
batched numpy arrays, always available.

The unloaded fast path and the inverse kinematics work on batch-last arrays
(:mod:`pkmstiff._backends._soa`: every step one numpy operation on contiguous length-N vectors);
the loaded mode on batch-first arrays with numpy's batched solvers. Every posture is computed on
its own (no reduction across the batch), so results do not depend on the batch size.

Also here, for the library's numpy-only paths: the fixed-point equilibrium of the paper
(:func:`fixed_point_equilibrium`), the eq. 21 stiffness and internal stability from given
Jacobians and load Hessians, and the batched solve with its least-squares fallback
(:func:`solve`).
"""

from __future__ import annotations

import numpy as np

from .. import _numerics as nx
from ..gravity import generalized_gravity
from ..kinematics import jacobian_fast, jacobian_t, load_hessian, rotvec_t
from . import _soa

__all__ = ["chain_stiffness", "stiffness_chunk", "newton_equilibrium", "loaded_stiffness",
           "inverse_kinematics", "robot_inverse_kinematics", "robot_stiffness",
           "chain_stiffness_fast", "fixed_point_equilibrium",
           "eigh_3x3", "loaded_terms", "eq21_stiffness", "internal_stability", "solve", "mv"]


# -- unloaded stiffness (eq. 9) -------------------------------------------------------------------

def chain_stiffness(chain, x, length_scale, spring_compliance_s=None, *, out):
    """Chain stiffness of the fast path (null-space elimination of eq. 9), written into out.

    x : (N, n_vars) chain variables; spring_compliance_s : (N, m, m) scaled K_theta^-1 (default:
    the chain's springs at x). Writes K into out (N, 6, 6), unscaled (world frame, tool point),
    exactly symmetric; returns ok (N,) bool, False where a pivot was too small (those postures
    need the robust :func:`pkmstiff.stiffness.chain_stiffness`)."""
    L = float(length_scale)
    Ks, ok = chain_stiffness_fast(chain, np.ascontiguousarray(np.asarray(x, dtype=float).T), L,
                                  spring_compliance_s)
    outer = np.outer(nx.twist_scale(L), nx.twist_scale(L))
    with np.errstate(all="ignore"):
        out[:] = np.moveaxis(Ks, -1, 0) * outer
    return ok


def chain_stiffness_fast(chain, xT, length_scale: float, spring_compliance_s=None):
    """Chain stiffness by the null-space elimination of the bordered system, batch axis last.

    The second block row of eq. (9), J_q^T F = 0, says that the chain's wrench lies in the
    constraint space spanned by the columns of N (an orthonormal basis of the complement of
    range J_q, from a Householder QR of J_q). Writing F = N f, the first row projected on N gives
    N^T S N f = N^T dt, so the bordered system's 6x6 block is::

        K = N (N^T S N)^-1 N^T,        S = J_theta K_theta^-1 J_theta^T,

    and N^T S N is positive definite exactly when springs and passive joints span all six twist
    directions. Computed with unrolled Householder and Cholesky steps on (k, k, N) arrays
    (:mod:`pkmstiff._backends._soa`); S itself is never formed (N^T S N = (N^T A)(N^T A)^T with
    A = J_theta chol(K_theta^-1)).

    Parameters
    ----------
    chain : Chain
    xT : (n_vars, N) chain variables, batch last.
    length_scale : float
    spring_compliance_s : optional (N, m, m) scaled K_theta^-1 (default: the chain's at xT).

    Returns
    -------
    Ks : (6, 6, N) chain stiffness in scaled coordinates (wrench (f, m/L) per twist (v, L w)).
    ok : (N,) bool, False where a pivot was too small (rigid direction, dependent passive joints,
        or a very ill-conditioned chain): those postures need the robust path.
    """
    with np.errstate(all="ignore"):  # overflow, NaN: the postures go to the robust path, which
        return _chain_stiffness_fast(chain, xT, length_scale, spring_compliance_s)  # explains


def _spring_factor_product(chain, Jt, xT, col, spring_compliance_s):
    """A = J_theta chol(K_theta^-1) (6, m, N) in scaled coordinates, so that S = A A^T; raises
    LinAlgError where the scaled compliance overflows or is not numerically positive definite."""
    th = chain.theta
    if spring_compliance_s is not None:
        Lc = np.linalg.cholesky(spring_compliance_s)
        return _soa.matmul(Jt, np.ascontiguousarray(np.moveaxis(Lc, 0, -1)))
    if chain.posture_dependent:
        Lc = np.linalg.cholesky(chain.spring_matrices(xT.T)[1] / np.outer(col[th], col[th]))
        return _soa.matmul(Jt, np.ascontiguousarray(np.moveaxis(Lc, 0, -1)))
    Lc = np.linalg.cholesky(chain.spring_compliance / np.outer(col[th], col[th]))
    return _soa.matmul_const(Jt, Lc)


def _chain_stiffness_fast(chain, xT, length_scale: float, spring_compliance_s=None):
    L = float(length_scale)
    scale = nx.twist_scale(L)
    col = nx.variable_scale(chain, L)
    J = jacobian_t(chain, xT) * scale[:, None, None] * col[None, :, None]
    th, qp = chain.theta, chain.passive
    try:
        A = _spring_factor_product(chain, J[:, th], xT, col, spring_compliance_s)
    except np.linalg.LinAlgError:  # the scaled compliance overflows or is not numerically PD
        return np.zeros((6, 6, J.shape[2])), np.zeros(J.shape[2], dtype=bool)
    if len(qp) == 0:
        Ls, ratio = _soa.cholesky(_soa.matmul_nt(A, A))             # S = A A^T
        K = _soa.spd_inverse(Ls)
        return K, (ratio > nx.FAST_PIVOT_TOL) & np.isfinite(K).all(axis=(0, 1))
    if len(qp) >= 6:  # no constraint wrench unless the passive joints are dependent: robust path
        return np.zeros((6, 6, J.shape[2])), np.zeros(J.shape[2], dtype=bool)
    Nc, ratio_q = _soa.complement_basis(J[:, qp])               # constraint wrenches (6, 6-n, N)
    B = _soa.matmul_tn(Nc, A)                                   # N^T A
    W = _soa.matmul_nt(B, B)                                    # N^T S N, (6-n, 6-n, N)
    Lw, ratio = _soa.cholesky(W, reference=_soa._sum0(_soa._sum0(A ** 2)))  # vs trace S
    K = _soa.matmul_nt(_soa.matmul(Nc, _soa.spd_inverse(Lw)), Nc)
    K = 0.5 * (K + np.swapaxes(K, 0, 1))
    ok = ((ratio > nx.FAST_PIVOT_TOL) & (ratio_q > nx.BASIS_PIVOT_TOL)
          & np.isfinite(K).all(axis=(0, 1)))
    return K, ok


def stiffness_chunk(chains, xs, length_scale, K_chain, start, K, C):
    """The fast path of the unloaded stiffness for a chunk of n postures.

    chains : the robot's chains; xs : their variables, (n, n_vars) each; writes the chain
    stiffnesses K_chain[:, start:start + n] (K_chain (n_chain, N, 6, 6)), their sum K and its
    inverse C (n, 6, 6), unscaled and exactly symmetric; returns the postures (n,) bool that need
    the robust path (a small pivot, or a value that is not finite)."""
    L = float(length_scale)
    n = len(xs[0])
    Ks_sum = np.zeros((6, 6, n))
    slow = np.zeros(n, dtype=bool)
    fast = []
    for c, x in zip(chains, xs):
        Ks, ok = chain_stiffness_fast(c, np.ascontiguousarray(x.T), L)
        fast.append(Ks)
        slow |= ~ok
        Ks_sum += Ks
    with np.errstate(all="ignore"):  # non-finite values: those postures go to the robust path
        Lk, ratio = _soa.cholesky(Ks_sum)
        slow |= ~(ratio > nx.FAST_PIVOT_TOL)
        C_fast = _soa.spd_inverse(Lk)
        outer = np.outer(nx.twist_scale(L), nx.twist_scale(L))
        K_chain[:, start:start + n] = np.moveaxis(np.array(fast), -1, 1) * outer
        Ks = np.moveaxis(Ks_sum, -1, 0)
        K[:] = 0.5 * (Ks + np.swapaxes(Ks, 1, 2)) * outer
        C[:] = np.moveaxis(C_fast, -1, 0) / outer
    # a sum or an unscaling that overflows (a finite Cholesky pivot ratio says nothing about it)
    return slow | nx.not_finite(K) | nx.not_finite(C)


# -- loaded mode: the dual problem (eq. 11) -------------------------------------------------------

def mv(M, v):
    """Batched matrix-vector product (N|1, a, b) x (N, b) -> (N, a), each row reduced on its own
    (einsum and broadcast matmul choose loop orders, and so roundings, by the batch size)."""
    return np.sum(M * v[:, None, :], axis=-1)


def solve(M, rhs):
    """Batched solve of (N, k, k) systems, falling back to least squares for the (numerically)
    singular ones, matrix by matrix (so that a singular posture does not change the others).
    A system with a NaN or inf entry (an iterate that overflowed), or one whose least-squares SVD
    does not converge, gets a NaN solution: the callers treat non-finite values as a failed
    posture (not converged), never as a result."""
    vector = rhs.ndim == M.ndim - 1
    b = rhs[..., None] if vector else rhs
    with np.errstate(all="ignore"):
        try:
            z = np.linalg.solve(M, b)
        except np.linalg.LinAlgError:
            z = np.empty(np.broadcast_shapes(M.shape[:-2], b.shape[:-2]) + b.shape[-2:])
            M, b = np.broadcast_to(M, z.shape[:-2] + M.shape[-2:]), np.broadcast_to(b, z.shape)
            for i in np.ndindex(z.shape[:-2]):
                try:
                    z[i] = np.linalg.solve(M[i], b[i])
                except np.linalg.LinAlgError:
                    z[i] = np.nan
                    if np.isfinite(M[i]).all() and np.isfinite(b[i]).all():
                        try:
                            z[i] = np.linalg.pinv(M[i]) @ b[i]
                        except np.linalg.LinAlgError:  # SVD did not converge: extreme entries
                            pass
    return z[..., 0] if vector else z


def _residuals(chain, sc, x, W, target_p, target_R, g=None):
    """Scaled pose error (N, 6), scaled static residual (N, nf), op Jacobian and J; ``g``
    (N, n_vars): the dead loads' generalized forces (:mod:`pkmstiff.gravity`), added to J^T W."""
    R, p, J, Jops = jacobian_fast(chain, x)
    e = np.empty((len(x), 6))
    e[:, :3] = target_p - p
    e[:, 3:] = rotvec_t(np.moveaxis(target_R @ np.swapaxes(R, 1, 2), 0, -1)).T
    e *= sc.D
    Jf = J[:, :, sc.free]
    r = mv(np.swapaxes(Jf, 1, 2), W) - mv(sc.K_free, x[:, sc.free])
    if g is not None:
        r = r + g[:, sc.free]
    return e, r * sc.col[sc.free], Jops, J


def _tolerances(sc, W, tol, g=None):
    """The pose tolerance (length units) and the static one (N,) (force units): relative to the
    wrench, and to the dead loads' generalized forces ``g`` (N, n_vars, scaled like the static
    residual) where there are any (under gravity alone a chain's wrench may be near zero)."""
    tol_len = tol * sc.L
    Ws = W / sc.D
    size = np.maximum(np.abs(Ws).max(axis=1), sc.k_ref * tol_len)
    if g is not None:
        size = np.maximum(size, np.abs(g[:, sc.free] * sc.col[sc.free]).max(axis=1))
    return tol_len, tol * size


def _power_of_two(v) -> np.ndarray:
    """The power of two at or below each positive finite v (1 elsewhere): an exact scale."""
    v = np.asarray(v, dtype=float)
    ok = np.isfinite(v) & (v > 0)
    _, e = np.frexp(np.where(ok, v, 1.0))
    return np.where(ok, np.ldexp(1.0, e - 1), 1.0)


def _newton_step(chain, sc, x, W, e, r, frames, J, gravity=None):
    """One Newton step on all of (x, W) by the full bordered system (KKT matrix), LU;
    ``gravity`` (g, H_g) the dead loads' terms (:func:`_iterate`)."""
    if W.any():
        H = load_hessian(chain, frames, W, sc.free)
    else:  # no load yet (the first step from the unloaded posture): no geometric stiffness
        H = np.zeros((len(x), sc.nf, sc.nf))
    if gravity is not None:
        H = H + gravity[1]
    cf = sc.col[sc.free]
    N, nf = len(x), sc.nf
    Jfs = J[:, :, sc.free] * sc.D[:, None] * cf
    # the statics rows and the wrench unknowns in units of the stiffest spring (an exact power of
    # two): the LU of this KKT matrix pivots on the O(1) Jacobian entries, and a spring block of
    # 1e-100 beside them would be lost to round-off (the motions along J's null space, which only
    # the springs fix); so scaled, the solve does not depend on the springs' magnitude (the
    # compiled kernel eliminates J's null space instead, which needs no such scaling)
    k = _power_of_two(sc.k_ref)[:, None, None]
    M = np.zeros((N, nf + 6, nf + 6))
    M[:, :6, :nf] = Jfs
    M[:, 6:, :nf] = (H * np.outer(cf, cf) - sc.K_free_s) / k
    M[:, 6:, nf:] = np.swapaxes(Jfs, 1, 2)
    dz = solve(M, np.concatenate([e, -r / k[:, :, 0]], axis=1))
    x = x.copy()
    x[:, sc.free] += dz[:, :nf] * cf
    return x, W + dz[:, nf:] * k[:, :, 0] * sc.D


def _fixed_point_step(chain, sc, x, W, e, r, frames, J, gravity=None):
    """One step of the paper's scheme (eq. 14-15): kinematics linearised, statics solved with the
    Jacobians of the previous iterate (and the dead loads' generalized forces ``gravity[0]`` of
    the previous iterate: theta = K^-1 (J_theta^T W + g_theta), J_q^T W = -g_q)."""
    th, qp = chain.theta, chain.passive
    col = sc.col
    Jts = J[:, :, th] * sc.D[:, None] * col[th]
    Jqs = J[:, :, qp] * sc.D[:, None] * col[qp]
    Cs = np.linalg.inv(sc.K_theta_s)
    S = Jts @ Cs @ np.swapaxes(Jts, 1, 2)
    N, n = len(x), len(qp)
    A = np.zeros((N, 6 + n, 6 + n))
    A[:, :6, :6] = S
    A[:, :6, 6:] = Jqs
    A[:, 6:, :6] = np.swapaxes(Jqs, 1, 2)
    theta_s = x[:, th] / col[th]
    rhs = np.zeros((N, 6 + n))
    rhs[:, :6] = e + mv(Jts, theta_s)
    g_th = 0.0
    if gravity is not None:
        g_th, g_q = gravity[0][:, th] * col[th], gravity[0][:, qp] * col[qp]
        rhs[:, :6] -= mv(Jts, mv(Cs, g_th))
        rhs[:, 6:] = -g_q
    z = solve(A, rhs)
    Ws = z[:, :6]
    x = x.copy()
    x[:, qp] += z[:, 6:] * col[qp]
    x[:, th] = mv(Cs, mv(np.swapaxes(Jts, 1, 2), Ws) + g_th) * col[th]
    return x, Ws * sc.D


def _iterate(step, chain, sc_all, x, W, target_position, target_rotation, tol, max_iter,
             min_iter, dead=None):
    """The equilibrium iteration shared by both methods, in place on x (N, n_vars), W (N, 6):
    each posture until its own pose and static residuals meet the tolerances; ``dead`` the
    chain's dead loads (:class:`pkmstiff.gravity.DeadLoad`) or None."""
    N = len(x)
    iterations = np.zeros(N, dtype=int)
    residual = np.full(N, np.inf)
    converged = np.zeros(N, dtype=bool)
    active = np.arange(N)
    for it in range(max_iter + 1):
        xa, Wa = x[active], W[active]
        sc = sc_all.subset(active)
        grav = g = None
        if dead is not None:
            g, Hg = generalized_gravity(chain, xa, dead.rows(active))
            grav = (g, Hg[:, sc.free][:, :, sc.free])
        e, r, frames, J = _residuals(chain, sc, xa, Wa, target_position[active],
                                     target_rotation[active], g)
        tol_len, tol_force = _tolerances(sc, Wa, tol, g)
        with np.errstate(over="ignore", invalid="ignore"):  # a diverging posture: inf, refused
            pose_res = np.linalg.norm(e, axis=1)                # below as not finite, no warning
            stat_res = np.linalg.norm(r, axis=1)
        finite = np.isfinite(pose_res) & np.isfinite(stat_res)
        residual[active] = np.where(finite, np.maximum(pose_res, stat_res), np.inf)
        done = finite & (pose_res <= tol_len) & (stat_res <= tol_force) & (it >= min_iter)
        converged[active[done]] = True
        iterations[active] = it
        keep = ~done & finite
        if not keep.any() or it == max_iter:
            break
        active = active[keep]
        x[active], W[active] = step(chain, sc.subset(keep), xa[keep], Wa[keep], e[keep], r[keep],
                                    frames[keep], J[keep],
                                    *(() if grav is None else ((grav[0][keep], grav[1][keep]),)))
    return x, W, iterations, residual, converged


def newton_equilibrium(chain, sc, x0, W0, target_position, target_rotation, tol, max_iter,
                       min_iter, dead=None):
    """Newton's method for one chain's dual problem (eq. 11), each step the full bordered system.

    sc : the chain's :class:`pkmstiff._numerics.Scaled`; x0 (N, n_vars), W0 (N, 6) the start;
    target_position (N, 3), target_rotation (N, 3, 3); tol, max_iter, min_iter as
    :func:`pkmstiff.loaded.chain_equilibrium`; ``dead`` the chain's dead loads under gravity
    (:class:`pkmstiff.gravity.DeadLoad`; numpy only). Returns x, W, iterations (N,), residual
    (N,), converged (N,)."""
    return _iterate(_newton_step, chain, sc, np.array(x0, dtype=float),
                    np.array(W0, dtype=float), target_position, target_rotation, tol, max_iter,
                    min_iter, dead)


def fixed_point_equilibrium(chain, sc, x0, W0, target_position, target_rotation, tol,
                            max_iter, min_iter, dead=None):
    """:func:`newton_equilibrium` by the paper's fixed-point scheme (numpy only)."""
    return _iterate(_fixed_point_step, chain, sc, np.array(x0, dtype=float),
                    np.array(W0, dtype=float), target_position, target_rotation, tol, max_iter,
                    min_iter, dead)


# -- loaded mode: stiffness (eq. 21) and internal stability -------------------------------------

def loaded_terms(chain, x, W, dead=None):
    """Geometric Jacobian (N, 6, n_vars) and load Hessian over the free variables
    (N, n_free, n_free), passive and springs in chain order, at (x, W); with ``dead`` (the
    chain's :class:`pkmstiff.gravity.DeadLoad`) the dead loads' Hessian added."""
    _, _, J, Jops = jacobian_fast(chain, x)
    free = nx.free_layout(chain)[0]
    H = load_hessian(chain, Jops, W, free)
    if dead is not None:
        H = H + generalized_gravity(chain, x, dead, free)[1]
    return J, H


def loaded_stiffness(chain, sc, x, W, internal=True, dead=None):
    """Loaded stiffness K_i^F (N, 6, 6) of one chain at its equilibrium (x, W) by eq. (21), and
    its internal stability (N,) (:func:`internal_stability`; None without ``internal``).

    sc : the chain's :class:`pkmstiff._numerics.Scaled` (its K_theta for these postures);
    ``dead`` the chain's dead loads (:class:`pkmstiff.gravity.DeadLoad`) or None."""
    J, H = loaded_terms(chain, x, W, dead)
    K = eq21_stiffness(chain, sc, J, H)
    return K, (internal_stability(chain, sc, J, H) if internal else None)


def eq21_stiffness(chain, sc, J, H):
    """Eq. (21) from the Jacobian J (N, 6, n_vars) and load Hessian H (N, nf, nf): K (N, 6, 6)."""
    col, D = sc.col, sc.D
    th, qp = chain.theta, chain.passive
    cf = col[sc.free]
    Hs = H * np.outer(cf, cf)
    t, q = np.searchsorted(sc.free, th), np.searchsorted(sc.free, qp)  # positions among the free
    Jt = J[:, :, th] * D[:, None] * col[th]
    Jq = J[:, :, qp] * D[:, None] * col[qp]
    A = sc.K_theta_s - Hs[:, t][:, :, t]              # (K_theta - H_thth), scaled
    H_tq, H_qt, H_qq = Hs[:, t][:, :, q], Hs[:, q][:, :, t], Hs[:, q][:, :, q]
    N, n = len(J), len(qp)
    kJH = solve(A, np.concatenate([np.swapaxes(Jt, 1, 2), H_tq], axis=2))
    kJ, kH = kJH[:, :, :6], kJH[:, :, 6:]             # k Jt^T (m, 6), k H_thq (m, n)
    B = np.zeros((N, 6 + n, 6 + n))
    B[:, :6, :6] = Jt @ kJ
    B[:, :6, 6:] = Jq + Jt @ kH
    B[:, 6:, :6] = np.swapaxes(Jq, 1, 2) + H_qt @ kJ
    B[:, 6:, 6:] = H_qq + H_qt @ kH
    rhs = np.zeros((N, 6 + n, 6))
    rhs[:, :6] = np.eye(6)
    Ks = solve(B, rhs)[:, :6]
    return Ks * np.outer(D, D)


def internal_stability(chain, sc, J, H):
    """Internal stability (N,) from J (N, 6, n_vars) and H (N, nf, nf): the Cholesky pivot ratio
    of the symmetric part of Z^T (K - H) Z, Z an orthonormal basis (complete QR of J_f^T) of the
    motions that keep the tool frame (+inf where there are none)."""
    cf = sc.col[sc.free]
    Jfs = J[:, :, sc.free] * sc.D[:, None] * cf
    if sc.nf <= 6:
        return np.full(len(J), np.inf)
    Q, _ = np.linalg.qr(np.swapaxes(Jfs, 1, 2), mode="complete")
    Z = Q[:, :, 6:]  # (N, nf, nf - 6): motions that keep the tool frame (J has rank 6 here)
    H = H * np.outer(cf, cf)
    M = np.swapaxes(Z, 1, 2) @ (sc.K_free_s - H) @ Z
    with np.errstate(all="ignore"):  # an overflowing posture: a NaN ratio, as the kernel gives it
        return _soa.cholesky(np.ascontiguousarray(np.moveaxis(0.5 * (M + np.swapaxes(M, 1, 2)),
                                                              0, -1)))[1]


# -- inverse kinematics ---------------------------------------------------------------------------

def inverse_kinematics(chain, x0, position, rotation_matrix, length_scale, tol, max_iter):
    """Levenberg-Marquardt inverse kinematics of one chain, batch last, each posture with its own
    damping (schedule: :mod:`pkmstiff._numerics`, ``LM_*``) until its residual is below tol.

    x0 (N, n_vars) start (springs zero); position (N, 3), rotation_matrix (N, 3, 3) targets; tol
    in length units. Returns x (N, n_vars) (angles not wrapped), residual (N,) (length units),
    iterations (the most LM steps of any posture)."""
    N = len(position)
    L = float(length_scale)
    rows, cols = nx.twist_scale(L), nx.variable_scale(chain, L)
    unknown = chain.ik_unknowns
    n_u = len(unknown)
    xT = x0.T.copy()
    pT = np.ascontiguousarray(position.T)
    RT = np.ascontiguousarray(np.moveaxis(rotation_matrix, 0, -1))
    cu = cols[unknown][:, None]

    def evaluate(xv, sel):
        """Scaled pose error (6, n) and scaled Jacobian of the unknowns (6, n_u, n)."""
        J, R, p = jacobian_t(chain, xv, with_pose=True)
        e = np.empty((6, xv.shape[1]))
        e[:3] = pT[:, sel] - p
        e[3:] = rotvec_t(_soa.matmul_nt(RT[:, :, sel], R))
        return e * rows[:, None], J[:, unknown] * rows[:, None, None] * cu[None]

    e, Js = evaluate(xT, slice(None))
    cost = _soa._sum0(e ** 2)
    lam = np.full(N, nx.LM_LAMBDA0)
    iterations = 0
    while iterations < max_iter and n_u:
        active = (np.sqrt(cost) > tol) & (lam < nx.LM_LAMBDA_MAX)
        if not active.any():
            break
        iterations += 1
        idx = np.nonzero(active)[0]
        step = _lm_step(Js[:, :, idx], e[:, idx], lam[idx], n_u)
        trial = xT[:, idx]
        trial[unknown] += step * cu
        e_t, Js_t = evaluate(trial, idx)
        cost_t = _soa._sum0(e_t ** 2)
        better = cost_t < cost[idx]
        acc = idx[better]
        xT[:, acc], e[:, acc], Js[:, :, acc] = trial[:, better], e_t[:, better], Js_t[:, :, better]
        cost[acc] = cost_t[better]
        lam[acc] = np.maximum(lam[acc] / nx.LM_SHRINK, nx.LM_LAMBDA_MIN)
        lam[idx[~better]] *= nx.LM_GROW
    return xT.T.copy(), np.sqrt(cost), iterations


def _lm_step(Ja, ea, lam, n_u):
    """The damped Gauss-Newton step (n_u, n) for scaled Jacobians Ja (6, n_u, n) and errors
    ea (6, n): (A + lam (diag A + floor)) step = Ja^T ea, A = Ja^T Ja, by Cholesky."""
    A = _soa.matmul_tn(Ja, Ja)
    g = _soa._sum0(Ja * ea[:, None])
    diag = A[np.arange(n_u), np.arange(n_u)]
    floor = nx.LM_FLOOR * diag.max(axis=0) + nx.LM_TINY
    A[np.arange(n_u), np.arange(n_u)] += lam * (diag + floor)
    with np.errstate(all="ignore"):  # an overflowing pose: a non-finite step, never accepted
        Lc, _ = _soa.cholesky(A)     # (its trial cost is not below the current one)
        return _soa.cho_solve(Lc, g[:, None, :])[:, 0, :]


# -- robot-level: every chain in one call (small batches, one posture) --------------------------

def robot_stiffness(robot, X, K_chain, K, C):
    """The fast path of the unloaded stiffness of every chain of ``robot`` and its sum: the
    robot-level form of :func:`stiffness_chunk` (the same results, bit for bit).

    X : (N, n_vars total) the chains' variables side by side
    (:attr:`pkmstiff.robotpack.RobotPack.var_slices`); writes the chain stiffnesses K_chain
    (n_chain, N, 6, 6), their sum K and its inverse C (N, 6, 6), unscaled and exactly symmetric.
    Returns None where every posture took the fast path, else the postures (N,) bool that need
    the robust path."""
    slow = stiffness_chunk(robot.chains, [X[:, s] for s in robot.kernel_pack.var_slices],
                           robot.length_scale, K_chain, 0, K, C)
    return slow if slow.any() else None


def robot_inverse_kinematics(robot, X, position, rotation_matrix, tol, max_iter):
    """Inverse kinematics of every chain of ``robot``: :func:`inverse_kinematics` per chain, in
    place on X (N, n_vars total) (the starting values in, springs zero; the solution out, revolute
    variables wrapped to (-pi, pi] as :func:`pkmstiff.posture.chain_ik` wraps them).

    position (N, 3), rotation_matrix (N, 3, 3) targets; tol in length units. Returns the residual
    (N, n_chain) (length units), the iterations (n_chain,) int64 (the most LM steps of any
    posture per chain) and whether every residual is at most tol. A pose far outside the float
    range overflows the pose error: its residual is inf (the caller reports it unreachable),
    without a warning."""
    pack = robot.kernel_pack
    res = np.empty((len(X), len(robot.chains)))
    it = np.empty(len(robot.chains), dtype=np.int64)
    with np.errstate(over="ignore", invalid="ignore"):
        for i, (chain, s) in enumerate(zip(robot.chains, pack.var_slices)):
            x, res[:, i], it[i] = inverse_kinematics(chain, X[:, s], position, rotation_matrix,
                                                     robot.length_scale, tol, max_iter)
            revolute = ~chain.var_prismatic
            x[:, revolute] = np.mod(x[:, revolute] + np.pi, 2 * np.pi) - np.pi
            X[:, s] = x
    return res, it, bool((res <= tol).all())


# -- symmetric 3 x 3 eigenproblems (the maps' indices) --------------------------------------------

def eigh_3x3(A, vectors=False):
    """Eigenvalues (N, 3), ascending, of the symmetric matrices A (N, 3, 3) (their lower
    triangles), and with ``vectors`` their unit eigenvectors as the columns of (N, 3, 3) (else
    None). Here by LAPACK: the values from ``numpy.linalg.eigvalsh``, the vectors from
    ``numpy.linalg.eigh`` (two calls, so that the values are eigvalsh's bits, as maps stored them
    before the kernels had this function). A matrix with an entry that is not finite (in its lower
    triangle) gets NaN."""
    A = np.asarray(A, dtype=float)
    finite = np.isfinite(np.tril(A)).all(axis=(1, 2))
    if not finite.all():
        w, V = np.full((len(A), 3), np.nan), np.full((len(A), 3, 3), np.nan)
        if finite.any():
            w[finite], V_ok = eigh_3x3(A[finite], vectors)
            if vectors:
                V[finite] = V_ok
        return w, (V if vectors else None)
    w = np.linalg.eigvalsh(A)
    return w, (np.linalg.eigh(A)[1] if vectors else None)
