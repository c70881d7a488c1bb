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
                         LM_LAMBDA_MIN, LM_SHRINK, LM_TINY, PIVOT_TOL)
from ._nb_core import (_cholesky, _helper, _hessian_scratch, _inline, _jacobian,
                       _kinematics_scratch, _load_hessian, _lu_solve, _null_coefficients_t,
                       _pivot_columns, _rotvec, _spd_inverse, _trig)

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


# -- loaded mode (eq. 11-21) -----------------------------------------------------------------------

@_inline
def _newton_residuals(axes, consts, moves, top, tvar, tcoef, free, D, cf, Kn, x, w, TP, TR, n,
                      s, CS, SN, org, ax, R, p, Jops, Jv, E, e, r):
    """Kinematics at posture n and the residuals of one Newton iterate (x, w): the scaled pose
    error e (6,) and static residual r (nf,) written in place; returns (|e|, |r|, the largest
    scaled wrench entry)."""
    _trig(axes, top, tvar, tcoef, x, s, CS, SN)
    _jacobian(axes, consts, moves, top, tvar, tcoef, x, s, CS, SN, 0, org, ax, R, p, Jops, Jv)
    for i in range(3):
        e[i] = TP[n, i] - p[i]
        for j in range(3):
            E[i, j] = TR[n, i, 0] * R[j, 0] + TR[n, i, 1] * R[j, 1] + TR[n, i, 2] * R[j, 2]
    _rotvec(E, e)
    pose = 0.0
    for i in range(6):
        e[i] *= D[i]
        pose += e[i] * e[i]
    pose = sqrt(pose)
    stat = 0.0
    wmax = 0.0
    for i in range(6):
        wmax = max(wmax, abs(w[i] / D[i]))
    nf = free.shape[0]
    for f in range(nf):
        v = free[f]
        acc = 0.0
        for i in range(6):
            acc += Jv[v, i] * w[i]
        r[f] = acc
    for g in range(nf):      # r -= K x, column by column (KfT = K^T: rows)
        xg = x[free[g]]
        if xg != 0.0:
            for f in range(nf):
                r[f] -= Kn[g, f] * xg
    for f in range(nf):
        r[f] *= cf[f]
        stat += r[f] * r[f]
    return pose, sqrt(stat), wmax


@_inline
def _newton_matrices(Jops, Jv, w, top, tvar, tcoef, free, fpos, D, cf, Ksn, G, U, Fw, JT, Gv, H,
                     Jr, A):
    """The Newton matrix blocks at the current iterate: Jr (6, nf) the scaled J over the free
    variables and A (nf, nf) = H - K (scaled), H the load Hessian (zero without a load)."""
    nf = free.shape[0]
    loaded = False
    for i in range(6):
        if w[i] != 0.0:
            loaded = True
    if loaded:
        _load_hessian(Jops, w, top, tvar, tcoef, fpos, G, U, Fw, JT, Gv, H)
    else:
        H[:, :] = 0.0
    for f in range(nf):
        v = free[f]
        for i in range(6):
            Jr[i, f] = Jv[v, i] * D[i] * cf[f]
        for g in range(nf):
            A[f, g] = H[f, g] * cf[f] * cf[g] - Ksn[f, g]


@_inline
def _full_newton_step(Jv, free, D, cf, A, e, r, M, z, prow, x, w):
    """The Newton step by the full bordered system [J 0; A J^T] (nf + 6 unknowns), LU with
    partial pivoting, applied to x and w; returns False where the matrix is exactly singular."""
    nf = free.shape[0]
    M[:, :] = 0.0
    for f in range(nf):
        v = free[f]
        for i in range(6):
            jfs = Jv[v, i] * D[i] * cf[f]
            M[i, f] = jfs
            M[6 + f, nf + i] = jfs
        for g in range(nf):
            M[6 + f, g] = A[f, g]
    for i in range(6):
        z[i, 0] = e[i]
    for f in range(nf):
        z[6 + f, 0] = -r[f]
    if not _lu_solve(M, z, prow):
        return False
    for f in range(nf):
        x[free[f]] += z[f, 0] * cf[f]
    for i in range(6):
        w[i] += z[nf + i, 0] * D[i]
    return True


@_jit
def newton_equilibrium(axes, consts, moves, top, tvar, tcoef, free, fpos, col, D, KfT, Kfs, kref,
                       X, W, TP, TR, tol, max_iter, min_iter, it_out, res_out, conv_out,
                       singular_out):
    """Newton's method for the dual problem of one chain (eq. 11), per posture, in place on the
    variables X (N, n_vars) and wrenches W (N, 6): as :func:`pkmstiff.loaded.chain_equilibrium`
    with ``method="newton"``, each step by the null space of J (:func:`_reduced_newton_step`),
    or by the full bordered system where J has no 6 good pivots or nf <= 6.

    free (nf,) free variables (passive and springs), fpos (n_vars,) their positions (-1: actuated);
    KfT, Kfs (1 or N, nf, nf) spring stiffness over the free variables, unscaled and transposed,
    and scaled; kref
    (1 or N,) largest scaled diagonal; TP (N, 3), TR (N, 3, 3) target tool poses; tol, max_iter,
    min_iter as there. Outputs it_out (N,) iterations, res_out (N,) final residual, conv_out (N,),
    singular_out (N,): the Newton matrix was exactly singular (the numpy path, which falls back to
    least squares, must redo these postures).
    """
    N = X.shape[0]
    n_ops, nv, nf = axes.shape[0], X.shape[1], free.shape[0]
    L = D[3]
    tol_len = tol * L
    s, CS, SN, org, ax, R, p, Jops, Jv = _kinematics_scratch(n_ops, nv)
    G, U, Fw, JT, Gv, H = _hessian_scratch(n_ops, nf)
    E = np.empty((3, 3))
    e = np.empty(6)
    r = np.empty(nf)
    M = np.empty((nf + 6, nf + 6))
    z = np.empty((nf + 6, 1))
    prow = np.empty(nf + 6)
    nz = max(nf - 6, 1)
    Jr = np.empty((6, nf))
    A = np.empty((nf, nf))
    perm = np.empty(nf, dtype=np.int64)
    G6 = np.empty((6, nz))
    AZ = np.empty((nf, nz))
    Mr = np.empty((nz, nz))
    t = np.empty(nf)
    u = np.empty((nz, 1))
    dx = np.empty(nf)
    dW = np.empty(6)
    cf = np.empty(nf)
    for f in range(nf):
        cf[f] = col[free[f]]
    for n in range(N):
        x = X[n]
        w = W[n]
        Kn = KfT[0] if KfT.shape[0] == 1 else KfT[n]
        Ksn = Kfs[0] if Kfs.shape[0] == 1 else Kfs[n]
        kr = kref[0] if kref.shape[0] == 1 else kref[n]
        conv_out[n] = False
        singular_out[n] = False
        for it in range(max_iter + 1):
            pose, stat, wmax = _newton_residuals(axes, consts, moves, top, tvar, tcoef, free, D,
                                                 cf, Kn, x, w, TP, TR, n, s, CS, SN, org, ax, R,
                                                 p, Jops, Jv, E, e, r)
            tol_force = tol * max(wmax, kr * tol_len)
            finite = np.isfinite(pose) and np.isfinite(stat)
            res_out[n] = max(pose, stat) if finite else np.inf
            it_out[n] = it
            if finite and pose <= tol_len and stat <= tol_force and it >= min_iter:
                conv_out[n] = True
                break
            if not finite or it == max_iter:
                break
            _newton_matrices(Jops, Jv, w, top, tvar, tcoef, free, fpos, D, cf, Ksn, G, U, Fw, JT,
                             Gv, H, Jr, A)
            if nf > 6 and _reduced_newton_step(Jr, A, e, r, perm, G6, AZ, Mr, t, u, dx, dW, prow):
                for f in range(nf):
                    x[free[f]] += dx[f] * cf[f]
                for i in range(6):
                    w[i] += dW[i] * D[i]
                continue
            # the full bordered system (few free variables, or J without 6 good pivots)
            if not _full_newton_step(Jv, free, D, cf, A, e, r, M, z, prow, x, w):
                singular_out[n] = True
                break


@_helper
def _reduced_hessian(Jr, S, perm, G, SG, Mz):
    """Z^T S Z into Mz (nz, nz), nz = nf - 6, for a basis Z of the null space of J = Jr (6, nf)
    (destroyed) built from 6 pivot variables (:func:`_pivot_columns`,
    :func:`_null_coefficients_t`). Not orthonormal, but positive definiteness of Z^T S Z does not
    depend on the basis. S (nf, nf). Returns False where the pivots fail (use an orthonormal
    basis then)."""
    nz = Jr.shape[1] - 6
    if not _pivot_columns(Jr, perm) > PIVOT_TOL:
        return False
    _null_coefficients_t(Jr, G)
    # SG = S11 G + S12; Mz = S22 + S21 G + G^T SG
    for i in range(6):
        pi = perm[i]
        for a in range(nz):
            acc = S[pi, perm[6 + a]]
            for j in range(6):
                acc += S[pi, perm[j]] * G[j, a]
            SG[i, a] = acc
    for a in range(nz):
        pa = perm[6 + a]
        for b in range(nz):
            acc = S[pa, perm[6 + b]]
            for i in range(6):
                acc += S[pa, perm[i]] * G[i, b] + G[i, a] * SG[i, b]
            Mz[a, b] = acc
    return True


@_helper
def _reduced_newton_step(Jr, A, e, r, perm, G, AZ, Mr, t, u, dx, dW, prow):
    """Solve the Newton system  J dx = e,  A dx + J^T dW = -r  (J = Jr (6, nf), A (nf, nf)) by
    the null space of J: dx = dx_p + Z u with J dx_p = e from the 6 pivot variables, the reduced
    system (Z^T A Z) u = -Z^T (r + A dx_p) (nf - 6 unknowns instead of nf + 6), and dW from the
    pivot rows of J^T dW = -r - A dx. Jr is destroyed. Returns False where the pivots fail (J
    without 6 well-conditioned columns, or a singular reduced matrix): solve the full system then.
    """
    nf = Jr.shape[1]
    nz = nf - 6
    if not _pivot_columns(Jr, perm) > PIVOT_TOL:
        return False
    _null_coefficients_t(Jr, G)
    # J = U^T [L1^T L2^T] P: e_hat = U^-T e, then the pivot part of dx_p = L1^-T e_hat
    for i in range(6):
        acc = e[i]
        for m in range(i):
            acc -= Jr[i, m] * dW[m]
        dW[i] = acc / Jr[i, i]       # dW holds e_hat for now
    for i in range(5, -1, -1):
        acc = dW[i]
        for m in range(i + 1, 6):
            acc -= Jr[i, m] * dx[perm[m]]
        dx[perm[i]] = acc
    for a in range(nz):
        dx[perm[6 + a]] = 0.0
    # AZ = A Z (nf, nz); t = r + A dx_p
    for f in range(nf):
        for a in range(nz):
            AZ[f, a] = A[f, perm[6 + a]]
        acc = r[f]
        for i in range(6):
            pi = perm[i]
            ai = A[f, pi]
            acc += ai * dx[pi]
            for a in range(nz):
                AZ[f, a] += ai * G[i, a]
        t[f] = acc
    # Mr = Z^T AZ (nz, nz), u = -Z^T t
    for a in range(nz):
        pa = perm[6 + a]
        for b in range(nz):
            Mr[a, b] = AZ[pa, b]
        u[a, 0] = -t[pa]
    for i in range(6):
        pi = perm[i]
        for a in range(nz):
            g = G[i, a]
            u[a, 0] -= g * t[pi]
            for b in range(nz):
                Mr[a, b] += g * AZ[pi, b]
    if not _lu_solve(Mr, u, prow):
        return False
    # dx = dx_p + Z u
    for i in range(6):
        acc = 0.0
        for a in range(nz):
            acc += G[i, a] * u[a, 0]
        dx[perm[i]] += acc
    for a in range(nz):
        dx[perm[6 + a]] = u[a, 0]
    # J^T dW = q = -r - A dx on the pivot rows: L1 U dW = q_1
    for i in range(6):
        pi = perm[i]
        acc = -r[pi]
        for g in range(nf):
            acc -= A[pi, g] * dx[g]
        for m in range(i):
            acc -= Jr[m, i] * dW[m]
        dW[i] = acc                  # L1 y = q_1 (unit lower)
    for i in range(5, -1, -1):
        acc = dW[i]
        for m in range(i + 1, 6):
            acc -= Jr[m, i] * dW[m]
        dW[i] = acc / Jr[i, i]       # U dW = y
    return True


@_inline
def _eq21(Ksn, H, Jf, tpos, qpos, D, A, kJH, B, rhs, prow, K):
    """Eq. (21) at one posture, unscaled into K (6, 6): k = (K_theta - H_thth)^-1 applied to
    [J_theta^T, H_theta_q], then the 6x6 block of the inverse of the bordered matrix B. Ksn, H
    (nf, nf) scaled spring stiffness and load Hessian, Jf (nf, 6) scaled J over the free
    variables. Returns False where a matrix is exactly singular (K undefined)."""
    nth, nq = tpos.shape[0], qpos.shape[0]
    for a in range(nth):
        for b in range(nth):
            A[a, b] = Ksn[tpos[a], tpos[b]] - H[tpos[a], tpos[b]]
        for i in range(6):
            kJH[a, i] = Jf[tpos[a], i]
        for b in range(nq):
            kJH[a, 6 + b] = H[tpos[a], qpos[b]]
    if not _lu_solve(A, kJH, prow):
        return False
    B[:, :] = 0.0
    for a in range(nth):
        for i in range(6):
            v = Jf[tpos[a], i]
            for j in range(6 + nq):
                B[i, j] += v * kJH[a, j]
        for b in range(nq):
            v = H[qpos[b], tpos[a]]
            for j in range(6 + nq):
                B[6 + b, j] += v * kJH[a, j]
    for b in range(nq):
        for i in range(6):
            B[i, 6 + b] += Jf[qpos[b], i]
            B[6 + b, i] += Jf[qpos[b], i]
        for c in range(nq):
            B[6 + b, 6 + c] += H[qpos[b], qpos[c]]
    rhs[:, :] = 0.0
    for i in range(6):
        rhs[i, i] = 1.0
    if not _lu_solve(B, rhs, prow):
        return False
    for i in range(6):
        for j in range(6):
            K[i, j] = rhs[i, j] * D[i] * D[j]
    return True


@_inline
def _internal_stability(Ksn, H, Jf, Sf, Jr, perm, G6, SG, Mz, Lz):
    """Internal stability at one posture (nf > 6): the Cholesky pivot ratio of Z^T sym(K - H) Z
    over the motions Z that keep the tool frame, Z from pivoted Gaussian elimination of J
    (:func:`_reduced_hessian`). Returns (False, nan) where J has no 6 good pivots."""
    nf = Sf.shape[0]
    nz = Mz.shape[0]
    for f in range(nf):
        for g in range(nf):
            Sf[f, g] = Ksn[f, g] - 0.5 * (H[f, g] + H[g, f])   # sym(K - H)
        for i in range(6):
            Jr[i, f] = Jf[f, i]
    if not _reduced_hessian(Jr, Sf, perm, G6, SG, Mz):
        return False, np.nan
    for a in range(nz):
        for b in range(a):
            v = 0.5 * (Mz[a, b] + Mz[b, a])
            Mz[a, b] = v
            Mz[b, a] = v
    return True, _cholesky(Mz, Lz, 0.0)


@_jit
def loaded_stiffness(axes, consts, moves, top, tvar, tcoef, free, fpos, tpos, qpos, col, D, Kfs,
                     X, W, K_out, internal_out, fail_out):
    """Loaded stiffness K_i^F of one chain by eq. (21) and its internal stability, per posture:
    as :func:`pkmstiff.loaded.chain_loaded_stiffness` and
    :func:`pkmstiff.loaded.chain_internal_stability` (the latter with another basis of the
    motions that keep the tool frame, :func:`_reduced_hessian`: the same sign, another value).

    tpos, qpos : positions of the springs and passive joints among the free variables;
    Kfs (1 or N, nf, nf) scaled spring stiffness; X (N, n_vars), W (N, 6) the equilibrium.
    K_out (N, 6, 6) unscaled; internal_out (N,) Cholesky pivot ratio (+inf if nf <= 6);
    fail_out (N,): a matrix of eq. 21 was exactly singular, or J has no 6 well-conditioned pivot
    columns for the basis of the internal motions: the numpy path (least squares, an orthonormal
    basis) must redo these postures.
    """
    N = X.shape[0]
    n_ops, nv, nf = axes.shape[0], X.shape[1], free.shape[0]
    nth, nq = tpos.shape[0], qpos.shape[0]
    s, CS, SN, org, ax, R, p, Jops, Jv = _kinematics_scratch(n_ops, nv)
    G, U, Fw, JT, Gv, H = _hessian_scratch(n_ops, nf)
    Jf = np.empty((nf, 6))            # scaled J over the free variables, one row per variable
    A = np.empty((nth, nth))
    kJH = np.empty((nth, 6 + nq))
    B = np.empty((6 + nq, 6 + nq))
    rhs = np.empty((6 + nq, 6))
    prow = np.empty(max(nth, 6 + nq))
    nz = max(nf - 6, 1)
    Jr = np.empty((6, nf))
    Sf = np.empty((nf, nf))
    perm = np.empty(nf, dtype=np.int64)
    G6 = np.empty((6, nz))
    SG = np.empty((6, nz))
    Mz = np.empty((nz, nz))
    Lz = np.empty((nz, nz))
    cf = np.empty(nf)
    for f in range(nf):
        cf[f] = col[free[f]]
    for n in range(N):
        x = X[n]
        w = W[n]
        Ksn = Kfs[0] if Kfs.shape[0] == 1 else Kfs[n]
        fail_out[n] = False
        _trig(axes, top, tvar, tcoef, x, s, CS, SN)
        _jacobian(axes, consts, moves, top, tvar, tcoef, x, s, CS, SN, 0, org, ax, R, p, Jops, Jv)
        _load_hessian(Jops, w, top, tvar, tcoef, fpos, G, U, Fw, JT, Gv, H)
        for f in range(nf):
            for g in range(nf):
                H[f, g] *= cf[f] * cf[g]
            for i in range(6):
                Jf[f, i] = Jv[free[f], i] * D[i] * cf[f]
        if not _eq21(Ksn, H, Jf, tpos, qpos, D, A, kJH, B, rhs, prow, K_out[n]):
            fail_out[n] = True
            continue
        if nf <= 6:
            internal_out[n] = np.inf
            continue
        ok, internal_out[n] = _internal_stability(Ksn, H, Jf, Sf, Jr, perm, G6, SG, Mz, Lz)
        if not ok:
            fail_out[n] = True   # J without 6 well-conditioned pivots: the numpy path (QR basis)


# -- inverse kinematics ----------------------------------------------------------------------------

@_inline
def _ik_residual(axes, consts, moves, top, tvar, tcoef, unknown, col, D, x, TP, TR, n, s, CS, SN,
                 org, ax, R, p, Jops, Jv, E, e, Js):
    """Scaled pose error e (6,) of the tool frame at variables x against target n and the scaled
    Jacobian of the unknowns Js (n_u, 6) (one row per unknown); returns the cost |e|^2."""
    _trig(axes, top, tvar, tcoef, x, s, CS, SN)
    _jacobian(axes, consts, moves, top, tvar, tcoef, x, s, CS, SN, 0, org, ax, R, p, Jops, Jv)
    for i in range(3):
        e[i] = TP[n, i] - p[i]
        for j in range(3):
            E[i, j] = TR[n, i, 0] * R[j, 0] + TR[n, i, 1] * R[j, 1] + TR[n, i, 2] * R[j, 2]
    _rotvec(E, e)
    cost = 0.0
    for i in range(6):
        e[i] *= D[i]
        cost += e[i] * e[i]
    for u in range(unknown.shape[0]):
        v = unknown[u]
        for i in range(6):
            Js[u, i] = Jv[v, i] * D[i] * col[v]
    return cost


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
