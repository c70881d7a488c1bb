"""Compiled per-posture kernels (numba) of the hot paths; imported only through :mod:`pkmstiff._kernels`.

Every kernel loops over the postures of a batch and computes each posture on its own, with
fixed-size scratch arrays, so that results do not depend on the batch size or composition (chunked
and unchunked evaluations agree bit for bit, like the numpy path). The algorithms are the ones of
the numpy path (:mod:`pkmstiff._soa`, :func:`pkmstiff.stiffness.chain_stiffness_fast`,
:mod:`pkmstiff.loaded`); only the loop order differs, so the two backends agree to round-off, not
bit for bit.

Chain description (from :func:`pkmstiff._kernels.pack`): ``axes`` (n_ops,) elementary op axes
(0-2 translation, 3-5 rotation about local x, y, z), ``consts`` (n_ops + 1, 4, 4) the constant
transforms C_0..C_n, ``moves`` (n_ops + 1,) whether C_k is not the identity, and the incidence
matrix as triplets ``top, tvar, tcoef`` (op, variable, coefficient). Scalings: ``col`` (n_vars,)
1 for lengths and 1/L for angles, ``D`` (6,) the twist scale (1, 1, 1, L, L, L).
"""

from __future__ import annotations

from math import sqrt, atan2

import numba
import numpy as np

_jit = numba.njit(cache=True, nogil=True, error_model="numpy")
#: smallest pivot of :func:`_pivot_columns` (relative) for the null-space forms of the loaded mode
PIVOT_TOL = 1e-10
#: small helpers called once or more per posture: inlined (a call passing a dozen arrays costs as
#: much as a forward pass); the larger helpers (``_helper``) stay calls: inlining them too would
#: double the one-time compilation (about 60 s instead of 30 s of CPU) for a few per cent
_inline = numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")
_helper = numba.njit(cache=True, nogil=True, error_model="numpy")


# -- kinematics ------------------------------------------------------------------------------------

@_inline
def _forward(axes, consts, moves, top, tvar, tcoef, x, s, CS, SN, n, org, ax, R, p):
    """Forward pass at posture n with variables x (n_vars,): op values s = P x (n_ops, scratch);
    the cosines and sines of the rotation ops' values are read from CS, SN (n_ops, N), computed for
    the whole batch by numpy's vectorized functions (much faster than scalar calls):
    tool rotation R (3, 3), position p (3,), and each op's frame origin org (n_ops, 3) and world
    axis ax (n_ops, 3). The frame is kept in scalars (registers) along the chain."""
    for k in range(axes.shape[0]):
        s[k] = 0.0
    for t in range(top.shape[0]):
        s[top[t]] += tcoef[t] * x[tvar[t]]
    C = consts[0]
    r00, r01, r02 = C[0, 0], C[0, 1], C[0, 2]
    r10, r11, r12 = C[1, 0], C[1, 1], C[1, 2]
    r20, r21, r22 = C[2, 0], C[2, 1], C[2, 2]
    p0, p1, p2 = C[0, 3], C[1, 3], C[2, 3]
    for k in range(axes.shape[0]):
        a = axes[k]
        org[k, 0], org[k, 1], org[k, 2] = p0, p1, p2
        if a % 3 == 0:
            ax[k, 0], ax[k, 1], ax[k, 2] = r00, r10, r20
        elif a % 3 == 1:
            ax[k, 0], ax[k, 1], ax[k, 2] = r01, r11, r21
        else:
            ax[k, 0], ax[k, 1], ax[k, 2] = r02, r12, r22
        v = s[k]
        if v != 0.0:
            if a < 3:
                p0 += ax[k, 0] * v
                p1 += ax[k, 1] * v
                p2 += ax[k, 2] * v
            else:
                c, si = CS[k, n], SN[k, n]
                if a == 3:    # columns 1, 2
                    r01, r02 = c * r01 + si * r02, c * r02 - si * r01
                    r11, r12 = c * r11 + si * r12, c * r12 - si * r11
                    r21, r22 = c * r21 + si * r22, c * r22 - si * r21
                elif a == 4:  # columns 2, 0
                    r02, r00 = c * r02 + si * r00, c * r00 - si * r02
                    r12, r10 = c * r12 + si * r10, c * r10 - si * r12
                    r22, r20 = c * r22 + si * r20, c * r20 - si * r22
                else:         # columns 0, 1
                    r00, r01 = c * r00 + si * r01, c * r01 - si * r00
                    r10, r11 = c * r10 + si * r11, c * r11 - si * r10
                    r20, r21 = c * r20 + si * r21, c * r21 - si * r20
        if moves[k + 1]:
            C = consts[k + 1]
            p0 += r00 * C[0, 3] + r01 * C[1, 3] + r02 * C[2, 3]
            p1 += r10 * C[0, 3] + r11 * C[1, 3] + r12 * C[2, 3]
            p2 += r20 * C[0, 3] + r21 * C[1, 3] + r22 * C[2, 3]
            r00, r01, r02 = (r00 * C[0, 0] + r01 * C[1, 0] + r02 * C[2, 0],
                             r00 * C[0, 1] + r01 * C[1, 1] + r02 * C[2, 1],
                             r00 * C[0, 2] + r01 * C[1, 2] + r02 * C[2, 2])
            r10, r11, r12 = (r10 * C[0, 0] + r11 * C[1, 0] + r12 * C[2, 0],
                             r10 * C[0, 1] + r11 * C[1, 1] + r12 * C[2, 1],
                             r10 * C[0, 2] + r11 * C[1, 2] + r12 * C[2, 2])
            r20, r21, r22 = (r20 * C[0, 0] + r21 * C[1, 0] + r22 * C[2, 0],
                             r20 * C[0, 1] + r21 * C[1, 1] + r22 * C[2, 1],
                             r20 * C[0, 2] + r21 * C[1, 2] + r22 * C[2, 2])
    R[0, 0], R[0, 1], R[0, 2] = r00, r01, r02
    R[1, 0], R[1, 1], R[1, 2] = r10, r11, r12
    R[2, 0], R[2, 1], R[2, 2] = r20, r21, r22
    p[0], p[1], p[2] = p0, p1, p2


@_inline
def _jacobian(axes, consts, moves, top, tvar, tcoef, x, s, CS, SN, n, org, ax, R, p, Jops, Jv):
    """Forward pass plus the op Jacobian Jops (n_ops, 6) and the variable Jacobian Jv (n_vars, 6),
    one twist per row (world frame, tool point): :func:`pkmstiff.kinematics.jacobian_t` at one
    posture, transposed."""
    _forward(axes, consts, moves, top, tvar, tcoef, x, s, CS, SN, n, org, ax, R, p)
    p0, p1, p2 = p[0], p[1], p[2]
    for k in range(axes.shape[0]):
        a0, a1, a2 = ax[k, 0], ax[k, 1], ax[k, 2]
        if axes[k] < 3:
            Jops[k, 0], Jops[k, 1], Jops[k, 2] = a0, a1, a2
            Jops[k, 3], Jops[k, 4], Jops[k, 5] = 0.0, 0.0, 0.0
        else:
            r0, r1, r2 = p0 - org[k, 0], p1 - org[k, 1], p2 - org[k, 2]
            Jops[k, 0] = a1 * r2 - a2 * r1
            Jops[k, 1] = a2 * r0 - a0 * r2
            Jops[k, 2] = a0 * r1 - a1 * r0
            Jops[k, 3], Jops[k, 4], Jops[k, 5] = a0, a1, a2
    Jv[:, :] = 0.0
    for t in range(top.shape[0]):
        v, k, c = tvar[t], top[t], tcoef[t]
        for i in range(6):
            Jv[v, i] += c * Jops[k, i]


@_inline
def _rotvec(M, out):
    """Rotation vector of a rotation matrix M (3, 3) into out[3:6] (angles up to pi; near pi by
    the quaternion of the largest diagonal)."""
    v0 = 0.5 * (M[2, 1] - M[1, 2])
    v1 = 0.5 * (M[0, 2] - M[2, 0])
    v2 = 0.5 * (M[1, 0] - M[0, 1])
    s = sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    c = 0.5 * (M[0, 0] + M[1, 1] + M[2, 2] - 1.0)
    if c > -1.0 + 5e-7:
        angle = atan2(s, c)
        f = 1.0 + angle * angle / 6.0 if s < 1e-8 else angle / s
        out[3], out[4], out[5] = v0 * f, v1 * f, v2 * f
        return
    # near pi: axis from the symmetric part, sign from the skew part
    k = 0
    if M[1, 1] > M[k, k]:
        k = 1
    if M[2, 2] > M[k, k]:
        k = 2
    i, j = (k + 1) % 3, (k + 2) % 3
    w = sqrt(max(1.0 + M[k, k] - M[i, i] - M[j, j], 0.0))
    a = np.zeros(3)
    a[k] = 0.5 * w
    a[i] = 0.5 * (M[i, k] + M[k, i]) / w
    a[j] = 0.5 * (M[j, k] + M[k, j]) / w
    skew = np.array([v0, v1, v2])
    if a[0] * skew[0] + a[1] * skew[1] + a[2] * skew[2] < 0.0:
        a = -a
    n = sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2])
    angle = atan2(s, c)
    for m in range(3):
        out[3 + m] = a[m] / n * angle


# -- small dense linear algebra (one matrix) -------------------------------------------------------

@_inline
def _cholesky(A, L, reference):
    """A = L L^T for symmetric A (k, k); returns the smallest pivot^2 over max(max diag, reference)
    (<= 0 where A is not positive definite). Failed pivots are replaced by 1 (garbage L)."""
    k = A.shape[0]
    top = reference
    for j in range(k):
        if A[j, j] > top:
            top = A[j, j]
    if not top > 0.0:
        top = 1.0
    ratio = np.inf
    L[:, :] = 0.0
    for j in range(k):
        d = A[j, j]
        for m in range(j):
            d -= L[j, m] * L[j, m]
        if d / top < ratio or d != d:
            ratio = d / top
        root = sqrt(d) if d > 0.0 else 1.0
        L[j, j] = root
        for i in range(j + 1, k):
            off = A[i, j]
            for m in range(j):
                off -= L[i, m] * L[j, m]
            L[i, j] = off / root
    return ratio


@_inline
def _spd_inverse(L, X, Y):
    """X = (L L^T)^-1 (k, k), symmetric, from the lower triangular L: X = L^-T L^-1 with
    M = L^-1 by forward substitution (scratch Y (k,): the reciprocal diagonal)."""
    k = L.shape[0]
    for i in range(k):
        Y[i] = 1.0 / L[i, i]
    # X's lower triangle holds M = L^-1 first
    for c in range(k):
        X[c, c] = Y[c]
        for i in range(c + 1, k):
            acc = 0.0
            for m in range(c, i):
                acc -= L[i, m] * X[m, c]
            X[i, c] = acc * Y[i]
    # X = M^T M, lower triangle row by row from the top (entries of M already used are kept)
    for i in range(k):
        for j in range(i + 1):
            acc = 0.0
            for m in range(i, k):
                acc += X[m, i] * X[m, j]
            X[j, i] = acc  # upper triangle first: M's entries below the diagonal still needed
    for i in range(k):
        for j in range(i):
            X[i, j] = X[j, i]


@_helper
def _lu_solve(M, B, prow):
    """Solve M Z = B in place (B (k, r) becomes Z) by Gaussian elimination with partial pivoting;
    M (k, k) is destroyed, prow (k,) scratch. Returns False if a pivot is exactly zero (B is then
    undefined; the callers leave such rare postures to the numpy path's least squares)."""
    k = M.shape[0]
    r = B.shape[1]
    for c in range(k):
        piv, big = c, abs(M[c, c])
        for i in range(c + 1, k):
            if abs(M[i, c]) > big:
                piv, big = i, abs(M[i, c])
        if big == 0.0 or big != big:
            return False
        if piv != c:
            for j in range(k):
                M[c, j], M[piv, j] = M[piv, j], M[c, j]
            for j in range(r):
                B[c, j], B[piv, j] = B[piv, j], B[c, j]
        inv = 1.0 / M[c, c]
        n = k - c - 1
        for j in range(n):      # the pivot row in a separate array: the row updates vectorize
            prow[j] = M[c, c + 1 + j]
        for i in range(c + 1, k):
            f = M[i, c] * inv
            if f != 0.0:
                Mi = M[i, c + 1:]
                for j in range(n):
                    Mi[j] -= f * prow[j]
                for j in range(r):
                    B[i, j] -= f * B[c, j]
    for i in range(k - 1, -1, -1):   # column-oriented back substitution
        inv = 1.0 / M[i, i]
        for j in range(r):
            B[i, j] *= inv
        for m in range(i):
            f = M[m, i]
            if f != 0.0:
                for j in range(r):
                    B[m, j] -= f * B[i, j]
    return True


# -- unloaded stiffness (eq. 9) --------------------------------------------------------------------

@_jit
def chain_stiffness(axes, consts, moves, top, tvar, tcoef, theta, passive, col, D, Lc, li, lj, X,
                    CS, SN, pivot_tol, K_out, ok_out):
    """Chain stiffness by null-space elimination of the bordered system, per posture (scaled
    coordinates): K = N (N^T A A^T N)^-1 N^T with A = J_theta chol(K_theta^-1) and N a basis of the
    complement of range J_q. As :func:`pkmstiff.stiffness.chain_stiffness_fast`.

    Lc : (1 or N, m, m) Cholesky factor of the scaled spring compliance with its rows multiplied by
    the spring variables' col (so that J_theta unscaled in the columns can be used), nonzero at
    (li, lj) only (the block structure of the springs); X : (N, n_vars) chain
    variables; CS, SN : (n_ops, N) cosines and sines of the op values
    (:func:`pkmstiff._kernels.op_trig`); K_out : (N, 6, 6) chain stiffness, unscaled (world frame,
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
        if nq == 0:
            ratio_q = np.inf
            for i in range(6):
                for j in range(6):
                    Q[i, j] = 1.0 if i == j else 0.0
            for i in range(6):
                for j in range(nth):
                    B[i, j] = A[j, i]
            trace = 0.0  # compared with the largest diagonal only, as the numpy path
        else:
            # a basis of the constraint wrenches (the complement of range J_q, not orthonormal:
            # K does not depend on the basis) from Gaussian elimination of J_q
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
            trace *= qn
            for i in range(m):
                for j in range(nth):
                    acc = 0.0
                    for r in range(6):
                        acc += Q[r, i] * A[j, r]
                    B[i, j] = acc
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
                K_out[n, r, c] = acc
                K_out[n, c, r] = acc
                if not np.isfinite(acc):
                    finite = False
        ok_out[n] = ratio > pivot_tol and ratio_q > 1e-6 and finite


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
def _kinematics_scratch(n_ops, nv):
    """Work arrays of one posture's forward pass and Jacobian (one set per kernel call): op values
    s, trig values CS, SN (n_ops, 1), op origins and axes, tool frame R, p, Jops, Jv."""
    return (np.empty(n_ops), np.empty((n_ops, 1)), np.empty((n_ops, 1)), np.empty((n_ops, 3)),
            np.empty((n_ops, 3)), np.empty((3, 3)), np.empty(3), np.empty((n_ops, 6)),
            np.empty((nv, 6)))


@_inline
def _hessian_scratch(n_ops, nf):
    """Work arrays of :func:`_load_hessian`: G, U, Fw, JT, Gv and the Hessian H (nf, nf)."""
    return (np.empty((n_ops, n_ops)), np.empty((n_ops, 3)), np.empty((n_ops, 3)),
            np.empty((6, n_ops)), np.empty((n_ops, nf)), np.empty((nf, nf)))


@_inline
def _trig(axes, top, tvar, tcoef, x, s, CS, SN):
    """Cosines and sines (column 0 of CS, SN) of the rotation ops' values at variables x."""
    for k in range(axes.shape[0]):
        s[k] = 0.0
    for t in range(top.shape[0]):
        s[top[t]] += tcoef[t] * x[tvar[t]]
    for k in range(axes.shape[0]):
        if axes[k] >= 3 and s[k] != 0.0:
            CS[k, 0] = np.cos(s[k])
            SN[k, 0] = np.sin(s[k])


@_helper
def _load_hessian(Jops, w, top, tvar, tcoef, fpos, G, U, Fw, JT, Gv, H):
    """Load Hessian H (nf, nf) = d(J_f^T W)/dx_f over the free variables (fpos[v]: position of
    variable v among them, -1 if not free), W = w (6,) fixed in the world frame; op-space form
    of :func:`pkmstiff.kinematics.load_hessian`, G = the op-space matrix (n_ops, n_ops), then
    H = P_f^T G P_f through Gv = G P_f (n_ops, nf). Scratch U, Fw (n_ops, 3), JT (6, n_ops)."""
    n_ops = Jops.shape[0]
    nf = H.shape[0]
    f0, f1, f2, m0, m1, m2 = w[0], w[1], w[2], w[3], w[4], w[5]
    for k in range(n_ops):
        l0, l1, l2 = Jops[k, 0], Jops[k, 1], Jops[k, 2]
        a0, a1, a2 = Jops[k, 3], Jops[k, 4], Jops[k, 5]
        for i in range(6):
            JT[i, k] = Jops[k, i]
        U[k, 0] = l1 * f2 - l2 * f1 + a1 * m2 - a2 * m1   # l_k x f + w_k x m
        U[k, 1] = l2 * f0 - l0 * f2 + a2 * m0 - a0 * m2
        U[k, 2] = l0 * f1 - l1 * f0 + a0 * m1 - a1 * m0
        Fw[k, 0] = f1 * a2 - f2 * a1                         # f x w_k
        Fw[k, 1] = f2 * a0 - f0 * a2
        Fw[k, 2] = f0 * a1 - f1 * a0
    for k in range(n_ops):
        u0, u1, u2 = U[k, 0], U[k, 1], U[k, 2]
        for j in range(k):              # op j before op k: w_j . (l_k x f + w_k x m)
            G[k, j] = JT[3, j] * u0 + JT[4, j] * u1 + JT[5, j] * u2
        c0, c1, c2 = Fw[k, 0], Fw[k, 1], Fw[k, 2]
        for j in range(k, n_ops):       # op j at or after op k: l_j . (f x w_k)
            G[k, j] = JT[0, j] * c0 + JT[1, j] * c1 + JT[2, j] * c2
    Gv[:, :] = 0.0
    for u in range(top.shape[0]):
        b = fpos[tvar[u]]
        if b >= 0:
            c, j = tcoef[u], top[u]
            for k in range(n_ops):
                Gv[k, b] += c * G[k, j]
    H[:, :] = 0.0
    for t in range(top.shape[0]):
        a = fpos[tvar[t]]
        if a >= 0:
            c, k = tcoef[t], top[t]
            for b in range(nf):
                H[a, b] += c * Gv[k, b]


@_jit
def newton_equilibrium(axes, consts, moves, top, tvar, tcoef, free, fpos, col, D, KfT, Kfs, kref,
                       X, W, TP, TR, tol, max_iter, min_iter, it_out, res_out, conv_out,
                       singular_out):
    """Newton's method for the dual problem of one chain (eq. 11), per posture, in place on the
    variables X (N, n_vars) and wrenches W (N, 6): as :func:`pkmstiff.loaded.chain_equilibrium`
    with ``method="newton"``.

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
            stat = sqrt(stat)
            tol_force = tol * max(wmax, kr * tol_len)
            finite = np.isfinite(pose) and np.isfinite(stat)
            res_out[n] = max(pose, stat) if finite else np.inf
            it_out[n] = it
            if finite and pose <= tol_len and stat <= tol_force and it >= min_iter:
                conv_out[n] = True
                break
            if not finite or it == max_iter:
                break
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
            if nf > 6 and _reduced_newton_step(Jr, A, e, r, perm, G6, AZ, Mr, t, u, dx, dW, prow):
                for f in range(nf):
                    x[free[f]] += dx[f] * cf[f]
                for i in range(6):
                    w[i] += dW[i] * D[i]
                continue
            # the full bordered system (few free variables, or J without 6 good pivots)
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
                singular_out[n] = True
                break
            for f in range(nf):
                x[free[f]] += z[f, 0] * cf[f]
            for i in range(6):
                w[i] += z[nf + i, 0] * D[i]


@_helper
def _pivot_columns(Jr, perm):
    """Gaussian elimination with column pivoting of Jr (k, m), k < m, in place: with Jc = Jr^T,
    P Jc = [L1; L2] U, L1 (k, k) unit lower triangular, L2 (m - k, k), U (k, k) upper triangular,
    perm (m,) the column order of Jr (the first k: the pivot columns). Afterwards Jr holds the
    factors transposed: Jr[i, f] = L[f, i] for f > i (L = [L1; L2]), Jr[i, f] = U[f, i] for f <= i.
    Returns the smallest |pivot| over the largest entry of Jr (0 where a row of Jr is
    (numerically) dependent on the ones before it)."""
    k, m = Jr.shape
    top = 0.0
    for f in range(m):
        perm[f] = f
    for i in range(k):
        for f in range(m):
            top = max(top, abs(Jr[i, f]))
    if not top > 0.0:
        return 0.0
    ratio = np.inf
    for c in range(k):
        piv, big = c, abs(Jr[c, c])
        for f in range(c + 1, m):
            if abs(Jr[c, f]) > big:
                piv, big = f, abs(Jr[c, f])
        ratio = min(ratio, big / top)
        if not big > 1e-300:
            return 0.0
        if piv != c:
            for i in range(k):
                Jr[i, c], Jr[i, piv] = Jr[i, piv], Jr[i, c]
            perm[c], perm[piv] = perm[piv], perm[c]
        inv = 1.0 / Jr[c, c]
        for f in range(c + 1, m):
            Jr[c, f] *= inv
        for i in range(c + 1, k):
            l = Jr[i, c]
            if l != 0.0:
                for f in range(c + 1, m):
                    Jr[i, f] -= l * Jr[c, f]
    return ratio


@_helper
def _null_coefficients_t(Jr, G):
    """G = -L1^-T L2^T (k, m - k) from the factors of :func:`_pivot_columns`: the null space of
    Jr (the complement of the column space of Jr^T) is spanned by the columns of
    Z = P^T [G; I] (pivot columns first)."""
    k, m = Jr.shape
    for i in range(k - 1, -1, -1):
        for a in range(m - k):
            G[i, a] = -Jr[i, k + a]
        for j in range(i + 1, k):
            lji = Jr[i, j]
            if lji != 0.0:
                for a in range(m - k):
                    G[i, a] -= lji * G[j, a]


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
        # eq. 21: k = (K_theta - H_thth)^-1 applied to [J_theta^T, H_theta_q]
        for a in range(nth):
            for b in range(nth):
                A[a, b] = Ksn[tpos[a], tpos[b]] - H[tpos[a], tpos[b]]
            for i in range(6):
                kJH[a, i] = Jf[tpos[a], i]
            for b in range(nq):
                kJH[a, 6 + b] = H[tpos[a], qpos[b]]
        if not _lu_solve(A, kJH, prow):
            fail_out[n] = True
            continue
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
            fail_out[n] = True
            continue
        for i in range(6):
            for j in range(6):
                K_out[n, i, j] = rhs[i, j] * D[i] * D[j]
        # internal stability: Z^T (K - H) Z over the motions Z that keep the tool frame
        if nf <= 6:
            internal_out[n] = np.inf
            continue
        for f in range(nf):
            for g in range(nf):
                Sf[f, g] = Ksn[f, g] - 0.5 * (H[f, g] + H[g, f])   # sym(K - H)
            for i in range(6):
                Jr[i, f] = Jf[f, i]
        if not _reduced_hessian(Jr, Sf, perm, G6, SG, Mz):
            fail_out[n] = True   # J without 6 well-conditioned pivots: the numpy path (QR basis)
            continue
        for a in range(nz):
            for b in range(a):
                v = 0.5 * (Mz[a, b] + Mz[b, a])
                Mz[a, b] = v
                Mz[b, a] = v
        internal_out[n] = _cholesky(Mz, Lz, 0.0)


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
        lam = 1e-3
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
                    lam = max(lam / 3.0, 1e-9)
                cost = cost_t
                first = False
            else:
                lam *= 4.0
            if not (it < max_iter and nu > 0 and sqrt(cost) > tol and lam < 1e12):
                break
            it += 1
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
            floor = 1e-6 * top_d + 1e-300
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
            for v in range(nv):
                xt[v] = x[v]
            for a in range(nu):
                xt[unknown[a]] += step[a] * col[unknown[a]]
        cost_out[n] = cost
        it_out[n] = it
