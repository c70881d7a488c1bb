"""The building blocks of the compiled kernels (numba): one posture's kinematics, load Hessian and
small dense linear algebra, on fixed-size scratch arrays; used by :mod:`pkmstiff._backends._nb_kernels`.

Chain description (:attr:`pkmstiff.model.Chain.kernel_pack`): ``axes`` (n_ops,) elementary op axes
(0-2 translation, 3-5 rotation about local x, y, z), ``consts`` (n_ops + 1, 4, 4) the constant
transforms C_0..C_n, ``moves`` (n_ops + 1,) whether C_k is not the identity, and the incidence
matrix as triplets ``top, tvar, tcoef`` (op, variable, coefficient).
"""

from __future__ import annotations

from math import sqrt, atan2

import numba
import numpy as np

from .._numerics import ROTVEC_NEAR_PI, ROTVEC_SMALL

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
    the quaternion of the largest diagonal, in scalars: nothing is allocated, so that loops
    compiled without reference counting can call it)."""
    v0 = 0.5 * (M[2, 1] - M[1, 2])
    v1 = 0.5 * (M[0, 2] - M[2, 0])
    v2 = 0.5 * (M[1, 0] - M[0, 1])
    s = sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    c = 0.5 * (M[0, 0] + M[1, 1] + M[2, 2] - 1.0)
    if c > -1.0 + ROTVEC_NEAR_PI:
        angle = atan2(s, c)
        f = 1.0 + angle * angle / 6.0 if s < ROTVEC_SMALL else angle / s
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
    ak = 0.5 * w
    ai = 0.5 * (M[i, k] + M[k, i]) / w
    aj = 0.5 * (M[j, k] + M[k, j]) / w
    if k == 0:
        a0, a1, a2 = ak, ai, aj
    elif k == 1:
        a0, a1, a2 = aj, ak, ai
    else:
        a0, a1, a2 = ai, aj, ak
    if a0 * v0 + a1 * v1 + a2 * v2 < 0.0:
        a0, a1, a2 = -a0, -a1, -a2
    n = sqrt(a0 * a0 + a1 * a1 + a2 * a2)
    angle = atan2(s, c)
    out[3] = a0 / n * angle
    out[4] = a1 / n * angle
    out[5] = a2 / n * angle


@_inline
def _pose_error(TP, TR, n, R, p, E, e, D):
    """The scaled pose error e (6,) of the tool frame R (3, 3), p (3,) against target n of
    TP (N, 3), TR (N, 3, 3): (target position - p, rotation vector of TR R^T), times the twist
    scale D (6,); E (3, 3) scratch. Returns |e|^2 (the IK's cost, the loaded residual's pose
    part squared)."""
    for i in range(3):
        e[i] = TP[n, i] - p[i]
        for j in range(3):
            E[i, j] = TR[n, i, 0] * R[j, 0] + TR[n, i, 1] * R[j, 1] + TR[n, i, 2] * R[j, 2]
    _rotvec(E, e)
    cost = 0.0
    for i in range(6):
        e[i] *= D[i]
        cost += e[i] * e[i]
    return cost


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


@_inline
def _kinematics_scratch(n_ops, nv):
    """Work arrays of one posture's forward pass and Jacobian (one set per kernel call): op values
    s, trig values CS, SN (n_ops, 1), op origins and axes, tool frame R, p, Jops, Jv."""
    return (np.empty(n_ops), np.empty((n_ops, 1)), np.empty((n_ops, 1)), np.empty((n_ops, 3)),
            np.empty((n_ops, 3)), np.empty((3, 3)), np.empty(3), np.empty((n_ops, 6)),
            np.empty((nv, 6)))


# -- load Hessian ----------------------------------------------------------------------------------

@_inline
def _hessian_scratch(n_ops, nf):
    """Work arrays of :func:`_load_hessian`: G, U, Fw, JT, Gv and the Hessian H (nf, nf)."""
    return (np.empty((n_ops, n_ops)), np.empty((n_ops, 3)), np.empty((n_ops, 3)),
            np.empty((6, n_ops)), np.empty((n_ops, nf)), np.empty((nf, nf)))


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
            if f != 0.0:        # M indexed in two dimensions, no row view (a view costs a
                for j in range(n):  # reference count in loops compiled with them: _nb_loaded)
                    M[i, c + 1 + j] -= f * prow[j]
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
