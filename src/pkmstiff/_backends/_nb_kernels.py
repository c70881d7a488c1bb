"""Compiled per-posture kernels (numba) of the hot paths; called only by :mod:`pkmstiff._backends.numba`.

Every kernel loops over the postures of a batch and computes each posture on its own, with
fixed-size scratch arrays, so that results do not depend on the batch size or composition (chunked
and unchunked evaluations agree bit for bit, like the numpy path). Most algorithms are the ones of
the numpy backend (:mod:`pkmstiff._backends.numpy`) in another loop order; three are not (the
basis of the constraint wrenches of eq. 9, the Newton step, the basis of the internal stability:
docs/architecture.md, "Compute backends", says exactly how), so the two backends agree to
round-off on regular postures, not bit for bit. Tolerances and the LM schedule come from
:mod:`pkmstiff._numerics` (read when a kernel compiles).

Chain description (:attr:`pkmstiff.model.Chain.kernel_pack`): ``axes`` (n_ops,) elementary op axes
(0-2 translation, 3-5 rotation about local x, y, z), ``consts`` (n_ops + 1, 4, 4) the constant
transforms C_0..C_n, ``moves`` (n_ops + 1,) whether C_k is not the identity, and the incidence
matrix as triplets ``top, tvar, tcoef`` (op, variable, coefficient). Scalings: ``col`` (n_vars,)
1 for lengths and 1/L for angles, ``D`` (6,) the twist scale (1, 1, 1, L, L, L).
"""

from __future__ import annotations

from math import sqrt

import numba
import numpy as np

from .._numerics import (BASIS_PIVOT_TOL, LM_FLOOR, LM_GROW, LM_LAMBDA0, LM_LAMBDA_MAX,
                         LM_LAMBDA_MIN, LM_SHRINK, LM_TINY)
from ._nb_core import (_cholesky, _forward, _inline, _jacobian, _kinematics_scratch,
                       _null_coefficients_t, _pivot_columns, _pose_error, _spd_inverse, _trig)
# the loaded mode (eq. 11-21) lives in _nb_loaded; its kernels are named here too (the numba
# backend calls them through this module)
from ._nb_loaded import free_ops, loaded_stiffness, newton_equilibrium, nonzero_rows  # noqa: F401

_jit = numba.njit(cache=True, nogil=True, error_model="numpy")

# -- unloaded stiffness (eq. 9) --------------------------------------------------------------------

@_inline
def _spring_rows(Jv, L, li, lj, theta, passive, col, D, Jq, A):
    """The scaled J_q^T into Jq (nq, 6) and A = (J_theta chol(C_theta))^T (m, 6) (scaled) from
    the variable Jacobian Jv (n_vars, 6) and the sparse factor L (nonzero at (li, lj)); returns
    trace(A A^T) = trace S, the reference of the Cholesky pivots."""
    nq, nth = passive.shape[0], A.shape[0]
    for i in range(nq):
        v = passive[i]
        for r in range(6):
            Jq[i, r] = Jv[v, r] * D[r] * col[v]
    A[:, :] = 0.0
    for t in range(li.shape[0]):
        i, j = li[t], lj[t]
        lij = L[i, j]
        v = theta[i]
        for r in range(6):
            A[j, r] += lij * Jv[v, r]
    trace = 0.0
    for j in range(nth):
        for r in range(6):
            A[j, r] *= D[r]
            trace += A[j, r] * A[j, r]
    return trace


@_inline
def _constraint_basis(A, Jq, permq, Gq, Q, B, trace, nq):
    """A basis Q (6, 6 - nq) of the constraint wrenches (the complement of range J_q; not
    orthonormal: K does not depend on the basis) from Gaussian elimination of J_q with column
    pivoting, and B = Q^T A^T (6 - nq, m). Returns the basis quality ratio (the smallest pivot
    over the largest entry of J_q; inf without passive joints) and the pivot reference: trace S
    times the largest squared column norm of Q (0 without passive joints, where the largest
    diagonal is the reference, as on the numpy path)."""
    nth, m = A.shape[0], Q.shape[1]
    if nq == 0:
        for i in range(6):
            for j in range(6):
                Q[i, j] = 1.0 if i == j else 0.0
        for i in range(6):
            for j in range(nth):
                B[i, j] = A[j, i]
        return np.inf, 0.0
    ratio_q = _pivot_columns(Jq, permq)
    _null_coefficients_t(Jq, Gq)
    Q[:, :] = 0.0
    qn = 0.0
    for a in range(m):
        Q[permq[nq + a], a] = 1.0
        col2 = 1.0
        for i in range(nq):
            Q[permq[i], a] = Gq[i, a]
            col2 += Gq[i, a] * Gq[i, a]
        qn = max(qn, col2)
    for i in range(m):
        for j in range(nth):
            acc = 0.0
            for r in range(6):
                acc += Q[r, i] * A[j, r]
            B[i, j] = acc
    return ratio_q, trace * qn


@_inline
def _stiffness_from_basis(B, Q, D, Wm, Lw, Wi, QW, Y, trace, K):
    """K = Q (B B^T)^-1 Q^T (6, 6), unscaled into K, exactly symmetric, by Cholesky of
    W = B B^T (6 - nq, 6 - nq); returns (the pivot ratio of W against ``trace``, whether every
    entry of K is finite)."""
    m, nth = B.shape[0], B.shape[1]
    for i in range(m):
        for j in range(i + 1):
            acc = 0.0
            for c in range(nth):
                acc += B[i, c] * B[j, c]
            Wm[i, j] = acc
            Wm[j, i] = acc
    ratio = _cholesky(Wm, Lw, trace)
    _spd_inverse(Lw, Wi, Y)
    for r in range(6):
        for j in range(m):
            acc = 0.0
            for c in range(m):
                acc += Q[r, c] * Wi[c, j]
            QW[r, j] = acc
    finite = True
    for r in range(6):
        for c in range(r + 1):
            acc = 0.0
            for j in range(m):
                acc += QW[r, j] * Q[c, j]
            acc *= D[r] * D[c]
            K[r, c] = acc
            K[c, r] = acc
            if not np.isfinite(acc):
                finite = False
    return ratio, finite


@_jit
def chain_stiffness(axes, consts, moves, top, tvar, tcoef, theta, passive, col, D, Lc, li, lj, X,
                    CS, SN, pivot_tol, K_out, ok_out):
    """Chain stiffness by null-space elimination of the bordered system, per posture (scaled
    coordinates): K = N (N^T A A^T N)^-1 N^T with A = J_theta chol(K_theta^-1) and N a basis of the
    complement of range J_q from pivoted Gaussian elimination (not orthonormal): the same K as
    :func:`pkmstiff._backends.numpy.chain_stiffness_fast` (Householder basis) to round-off.

    Lc : (1 or N, m, m) Cholesky factor of the scaled spring compliance with its rows multiplied by
    the spring variables' col (so that J_theta unscaled in the columns can be used), nonzero at
    (li, lj) only (the block structure of the springs); X : (N, n_vars) chain
    variables; CS, SN : (n_ops, N) cosines and sines of the op values
    (:func:`pkmstiff._backends.numba.op_trig`); K_out : (N, 6, 6) chain stiffness, unscaled (world frame,
    tool point); ok_out : (N,) bool, False where a pivot is small (robust path needed).
    """
    N = X.shape[0]
    n_ops, nv = axes.shape[0], col.shape[0]
    nth, nq = theta.shape[0], passive.shape[0]
    m = 6 - nq
    s = np.empty(n_ops)
    org = np.empty((n_ops, 3))
    ax = np.empty((n_ops, 3))
    R = np.empty((3, 3))
    p = np.empty(3)
    Jops = np.empty((n_ops, 6))
    Jv = np.empty((nv, 6))
    A = np.empty((nth, 6))      # (J_theta chol(C_theta))^T
    Jq = np.empty((max(nq, 1), 6))   # J_q^T, scaled
    if nq >= 6:
        for n in range(N):
            K_out[n] = 0.0
            ok_out[n] = False
        return
    Q = np.empty((6, m))
    permq = np.empty(6, dtype=np.int64)
    Gq = np.empty((max(nq, 1), m))
    Y = np.empty(6)
    B = np.empty((m, nth))
    Wm = np.empty((m, m))
    Lw = np.empty((m, m))
    Wi = np.empty((m, m))
    QW = np.empty((6, m))
    for n in range(N):
        _jacobian(axes, consts, moves, top, tvar, tcoef, X[n], s, CS, SN, n, org, ax, R, p, Jops, Jv)
        L = Lc[0] if Lc.shape[0] == 1 else Lc[n]
        trace = _spring_rows(Jv, L, li, lj, theta, passive, col, D, Jq, A)
        ratio_q, trace = _constraint_basis(A, Jq, permq, Gq, Q, B, trace, nq)
        ratio, finite = _stiffness_from_basis(B, Q, D, Wm, Lw, Wi, QW, Y, trace, K_out[n])
        ok_out[n] = ratio > pivot_tol and ratio_q > BASIS_PIVOT_TOL and finite


@_jit
def sum_and_invert(Kc, start, D, K_out, C_out, ratio_out):
    """K = sum of the chains' stiffness Kc[:, start:start + n] (n_chain, ., 6, 6) (unscaled), its
    Cholesky pivot ratio in scaled coordinates (twist scale D (6,)) and its inverse C, unscaled:
    K_out, C_out (n, 6, 6), ratio_out (n,); the ratio is NaN where an entry of K or C is not
    finite (a sum or an unscaling that overflows: the robust path must look at that posture)."""
    n_chain, N = Kc.shape[0], K_out.shape[0]
    Ks = np.empty((6, 6))
    Lk = np.empty((6, 6))
    Ci = np.empty((6, 6))
    Y = np.empty(6)
    Di = 1.0 / D
    for n in range(N):
        finite = True
        for i in range(6):
            for j in range(6):
                acc = Kc[0, start + n, i, j]
                for c in range(1, n_chain):
                    acc += Kc[c, start + n, i, j]
                K_out[n, i, j] = acc
                Ks[i, j] = acc * Di[i] * Di[j]
                finite &= np.isfinite(acc)
        ratio_out[n] = _cholesky(Ks, Lk, 0.0)
        _spd_inverse(Lk, Ci, Y)
        for i in range(6):
            for j in range(6):
                c_ij = Ci[i, j] * Di[i] * Di[j]
                C_out[n, i, j] = c_ij
                finite &= np.isfinite(c_ij)
        if not finite:
            ratio_out[n] = np.nan


# -- loaded mode (eq. 11-21): :mod:`pkmstiff._backends._nb_loaded` ---------------------------------

# -- inverse kinematics ----------------------------------------------------------------------------

@_inline
def _ik_residual(axes, consts, moves, top, tvar, tcoef, unknown, col, D, x, TP, TR, n, s, CS, SN,
                 org, ax, R, p, Jops, Jv, E, e, Js):
    """Scaled pose error e (6,) of the tool frame at variables x against target n and the scaled
    Jacobian of the unknowns Js (n_u, 6) (one row per unknown); returns the cost |e|^2.

    Only the unknowns' Jacobian rows are formed (a chain's spring variables, most of its
    variables, are not solved for): each as :func:`_nb_core._jacobian` forms it, the op twists of
    the variable's incidence terms summed in term order from zero, so the same bits. Jops and Jv
    are not written."""
    _trig(axes, top, tvar, tcoef, x, s, CS, SN)
    _forward(axes, consts, moves, top, tvar, tcoef, x, s, CS, SN, 0, org, ax, R, p)
    p0, p1, p2 = p[0], p[1], p[2]
    for u in range(unknown.shape[0]):
        v = unknown[u]
        j0 = j1 = j2 = j3 = j4 = j5 = 0.0
        for t in range(top.shape[0]):
            if tvar[t] == v:
                k, c = top[t], tcoef[t]
                a0, a1, a2 = ax[k, 0], ax[k, 1], ax[k, 2]
                if axes[k] < 3:
                    j0 += c * a0
                    j1 += c * a1
                    j2 += c * a2
                    j3 += c * 0.0
                    j4 += c * 0.0
                    j5 += c * 0.0
                else:
                    r0, r1, r2 = p0 - org[k, 0], p1 - org[k, 1], p2 - org[k, 2]
                    j0 += c * (a1 * r2 - a2 * r1)
                    j1 += c * (a2 * r0 - a0 * r2)
                    j2 += c * (a0 * r1 - a1 * r0)
                    j3 += c * a0
                    j4 += c * a1
                    j5 += c * a2
        cv = col[v]
        Js[u, 0] = j0 * D[0] * cv
        Js[u, 1] = j1 * D[1] * cv
        Js[u, 2] = j2 * D[2] * cv
        Js[u, 3] = j3 * D[3] * cv
        Js[u, 4] = j4 * D[4] * cv
        Js[u, 5] = j5 * D[5] * cv
    return _pose_error(TP, TR, n, R, p, E, e, D)


@_inline
def _lm_step(Js, e, lam, A, Lc, g, step):
    """The damped Gauss-Newton step into step (n_u,): (A + lam (diag A + floor)) step = Js e,
    A = Js Js^T (Js (n_u, 6) one row per unknown), by Cholesky (scratch A, Lc, g)."""
    nu = Js.shape[0]
    top_d = 0.0
    for a in range(nu):
        acc = 0.0
        for i in range(6):
            acc += Js[a, i] * e[i]
        g[a] = acc
        for b in range(a + 1):
            acc = 0.0
            for i in range(6):
                acc += Js[a, i] * Js[b, i]
            A[a, b] = acc
            A[b, a] = acc
        top_d = max(top_d, A[a, a])
    floor = LM_FLOOR * top_d + LM_TINY
    for a in range(nu):
        A[a, a] += lam * (A[a, a] + floor)
    _cholesky(A, Lc, 0.0)
    for a in range(nu):          # L y = g
        acc = g[a]
        for b in range(a):
            acc -= Lc[a, b] * step[b]
        step[a] = acc / Lc[a, a]
    for a in range(nu - 1, -1, -1):   # L^T step = y
        acc = step[a]
        for b in range(a + 1, nu):
            acc -= Lc[b, a] * step[b]
        step[a] = acc / Lc[a, a]


@_jit
def inverse_kinematics(axes, consts, moves, top, tvar, tcoef, unknown, col, D, X, TP, TR, tol,
                       max_iter, cost_out, it_out):
    """Levenberg-Marquardt inverse kinematics of one chain, per posture, in place on X (N, n_vars)
    (springs zero): as :func:`pkmstiff.posture.chain_ik` (same damping rule and acceptance test).

    unknown (n_u,) the variables solved for; TP (N, 3), TR (N, 3, 3) target tool poses; tol in
    length units. Outputs cost_out (N,) final squared residual, it_out (N,) LM steps taken.
    """
    N = X.shape[0]
    n_ops, nv, nu = axes.shape[0], X.shape[1], unknown.shape[0]
    s, CS, SN, org, ax, R, p, Jops, Jv = _kinematics_scratch(n_ops, nv)
    E = np.empty((3, 3))
    e = np.empty(6)
    Js = np.empty((nu, 6))
    e_t = np.empty(6)
    Js_t = np.empty((nu, 6))
    xt = np.empty(nv)
    A = np.empty((max(nu, 1), max(nu, 1)))
    Lc = np.empty((max(nu, 1), max(nu, 1)))
    g = np.empty(max(nu, 1))
    step = np.empty(max(nu, 1))
    for n in range(N):
        x = X[n]
        for v in range(nv):
            xt[v] = x[v]
        lam = LM_LAMBDA0
        it = 0
        cost = np.inf
        first = True
        while True:  # one evaluation site (the residual is inlined once)
            cost_t = _ik_residual(axes, consts, moves, top, tvar, tcoef, unknown, col, D, xt, TP,
                                  TR, n, s, CS, SN, org, ax, R, p, Jops, Jv, E, e_t, Js_t)
            if first or cost_t < cost:
                for v in range(nv):
                    x[v] = xt[v]
                for i in range(6):
                    e[i] = e_t[i]
                    for a in range(nu):
                        Js[a, i] = Js_t[a, i]
                if not first:
                    lam = max(lam / LM_SHRINK, LM_LAMBDA_MIN)
                cost = cost_t
                first = False
            else:
                lam *= LM_GROW
            if not (it < max_iter and nu > 0 and sqrt(cost) > tol and lam < LM_LAMBDA_MAX):
                break
            it += 1
            _lm_step(Js, e, lam, A, Lc, g, step)
            for v in range(nv):
                xt[v] = x[v]
            for a in range(nu):
                xt[unknown[a]] += step[a] * col[unknown[a]]
        cost_out[n] = cost
        it_out[n] = it
