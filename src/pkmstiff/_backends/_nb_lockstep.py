"""Lockstep compiled kernels (numba) of the unloaded stiffness; called only by
:func:`pkmstiff._backends.numba.stiffness_chunk`.

The per-posture kernels of :mod:`pkmstiff._backends._nb_kernels` compute one posture at a time
on tiny matrices: their loops run over 2-13 entries and do not vectorize. These kernels run the
same steps on a tile of up to :data:`LANES` postures at once, every scratch array laid out with
the tile's postures last (``(..., LANES)``) and every step a loop over the tile's postures
innermost (no loop of variable length inside it), so that LLVM vectorizes across postures
(AVX2 / AVX-512: 4 / 8 postures per instruction). Choices that the per-posture kernels make by
branching on a posture's values (a pivot column, a zero op value or multiplier skipped) are made
per posture by selects, and every posture's arithmetic is the per-posture kernel's, operation for
operation in the same order (no fused multiply-add, no reassociation: numba compiles without
fastmath): the results equal the per-posture kernels' bit for bit, and a posture's result does
not depend on its position in the tile or on the other postures (tests/test_backends.py,
tests/test_fast_path.py, tests/test_single_posture.py). The batch-first inputs and outputs
(X, K_chain, K, C) are copied posture by posture between their contiguous rows and the tiles
(strided accesses across postures would be gathers and scatters, slow on AMD's AVX-512).

:func:`lockstep_stiffness` takes the whole robot as the arrays of :func:`_nb_robot.pack` (every
chain's constant spring factor) and works block by block of :data:`BLOCK` postures: every
chain's tiles, then the sum's and its inverse's, while the block's chain stiffnesses are in
cache. Robots with posture-dependent springs (or a chain with 6 or more passive joints) use the
per-posture kernels.

Where a posture is handed to the robust path (a basis pivot below 1e-300, a zero Jacobian of
the passive joints) the per-posture kernel stops and leaves garbage in its K; here the posture
goes on with garbage: the same flag, and the robust path overwrites both."""

from __future__ import annotations

from math import sqrt

import numba
import numpy as np

from .._numerics import BASIS_PIVOT_TOL, FAST_PIVOT_TOL
from ._nb_robot import (CONSTS, F_COL, F_CONSTS, F_D, F_LC, F_TCOEF, FACTOR, I_AXES, I_LI, I_LJ,
                        I_MOVES, I_PASSIVE, I_THETA, I_TOP, I_TVAR, NONZERO, OPS, PASSIVE, TERMS,
                        THETA, VARS, _floats, _ints, _offsets)

_jit = numba.njit(cache=True, nogil=True, error_model="numpy")
_inline = numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")

#: postures per tile (the scratch arrays of a tile stay in the first two cache levels)
LANES = 128
#: postures per block: every chain's tiles, then the sum's (the block's chain stiffnesses, 288
#: bytes per posture and chain, stay in the second cache level for the sum)
BLOCK = 512


@_inline
def _forward(axes, consts, moves, s, nz, CS, SN, n0, nt, Fr, org, ax):
    """Forward pass of a tile: the frame Fr (12, LANES) (rows 0-8 the rotation row by row, 9-11
    the position), each op's frame origin org (n_ops, 3, LANES) and world axis ax; the op values
    s (n_ops, LANES), nz[k]: some posture of the tile has a nonzero value of op k. As
    :func:`_nb_core._forward` per posture (ops with a zero value are skipped posture by posture)."""
    C = consts[0]
    for t in range(nt):
        Fr[0, t], Fr[1, t], Fr[2, t] = C[0, 0], C[0, 1], C[0, 2]
        Fr[3, t], Fr[4, t], Fr[5, t] = C[1, 0], C[1, 1], C[1, 2]
        Fr[6, t], Fr[7, t], Fr[8, t] = C[2, 0], C[2, 1], C[2, 2]
        Fr[9, t], Fr[10, t], Fr[11, t] = C[0, 3], C[1, 3], C[2, 3]
    for k in range(axes.shape[0]):
        a = axes[k]
        j = a % 3
        o, w = org[k], ax[k]
        for t in range(nt):
            o[0, t], o[1, t], o[2, t] = Fr[9, t], Fr[10, t], Fr[11, t]
            w[0, t], w[1, t], w[2, t] = Fr[j, t], Fr[3 + j, t], Fr[6 + j, t]
        if nz[k]:
            sk = s[k]
            if a < 3:
                for t in range(nt):
                    v = sk[t]
                    q0 = Fr[9, t] + w[0, t] * v
                    q1 = Fr[10, t] + w[1, t] * v
                    q2 = Fr[11, t] + w[2, t] * v
                    keep = v == 0.0
                    Fr[9, t] = Fr[9, t] if keep else q0
                    Fr[10, t] = Fr[10, t] if keep else q1
                    Fr[11, t] = Fr[11, t] if keep else q2
            else:
                # the two columns turned: (1, 2) about x, (2, 0) about y, (0, 1) about z
                i1 = 1 if a == 3 else (2 if a == 4 else 0)
                i2 = 2 if a == 3 else (0 if a == 4 else 1)
                ck, sn = CS[k], SN[k]
                for t in range(nt):
                    keep = sk[t] == 0.0
                    c, si = ck[n0 + t], sn[n0 + t]
                    for r in range(3):
                        u1, u2 = Fr[3 * r + i1, t], Fr[3 * r + i2, t]
                        v1 = c * u1 + si * u2
                        v2 = c * u2 - si * u1
                        Fr[3 * r + i1, t] = u1 if keep else v1
                        Fr[3 * r + i2, t] = u2 if keep else v2
        if moves[k + 1]:
            C = consts[k + 1]
            c00, c01, c02, c03 = C[0, 0], C[0, 1], C[0, 2], C[0, 3]
            c10, c11, c12, c13 = C[1, 0], C[1, 1], C[1, 2], C[1, 3]
            c20, c21, c22, c23 = C[2, 0], C[2, 1], C[2, 2], C[2, 3]
            for t in range(nt):
                for r in range(3):
                    r0, r1, r2 = Fr[3 * r, t], Fr[3 * r + 1, t], Fr[3 * r + 2, t]
                    Fr[9 + r, t] += r0 * c03 + r1 * c13 + r2 * c23
                    Fr[3 * r, t] = r0 * c00 + r1 * c10 + r2 * c20
                    Fr[3 * r + 1, t] = r0 * c01 + r1 * c11 + r2 * c21
                    Fr[3 * r + 2, t] = r0 * c02 + r1 * c12 + r2 * c22


@_inline
def _jacobian(axes, top, tvar, tcoef, nt, Fr, org, ax, Jv):
    """The variable Jacobian Jv (n_vars, 6, LANES) of a tile (one twist per variable, world frame,
    tool point) from the forward pass: :func:`_nb_core._jacobian`'s sums, per posture."""
    Jv[:, :, :nt] = 0.0
    for u in range(top.shape[0]):
        k, c = top[u], tcoef[u]
        J = Jv[tvar[u]]
        o, w = org[k], ax[k]
        if axes[k] < 3:
            for t in range(nt):
                J[0, t] += c * w[0, t]
                J[1, t] += c * w[1, t]
                J[2, t] += c * w[2, t]
                J[3, t] += c * 0.0
                J[4, t] += c * 0.0
                J[5, t] += c * 0.0
        else:
            for t in range(nt):
                a0, a1, a2 = w[0, t], w[1, t], w[2, t]
                r0, r1, r2 = Fr[9, t] - o[0, t], Fr[10, t] - o[1, t], Fr[11, t] - o[2, t]
                J[0, t] += c * (a1 * r2 - a2 * r1)
                J[1, t] += c * (a2 * r0 - a0 * r2)
                J[2, t] += c * (a0 * r1 - a1 * r0)
                J[3, t] += c * a0
                J[4, t] += c * a1
                J[5, t] += c * a2


@_inline
def _spring_rows(Jv, Lf, li, lj, theta, passive, col, D, nt, Jq, A, trace):
    """The scaled J_q^T into Jq (nq, 6, LANES), A = (J_theta chol(C_theta))^T (m, 6, LANES) and
    trace(A A^T) into trace (LANES,): :func:`_nb_kernels._spring_rows` per posture."""
    for i in range(passive.shape[0]):
        v = passive[i]
        cv = col[v]
        for r in range(6):
            dr = D[r]
            for t in range(nt):
                Jq[i, r, t] = Jv[v, r, t] * dr * cv
    A[:, :, :nt] = 0.0
    for u in range(li.shape[0]):
        i, j = li[u], lj[u]
        lij = Lf[i, j]
        Jr, Ar = Jv[theta[i]], A[j]
        for r in range(6):
            for t in range(nt):
                Ar[r, t] += lij * Jr[r, t]
    for t in range(nt):
        trace[t] = 0.0
    for j in range(theta.shape[0]):
        for r in range(6):
            dr = D[r]
            for t in range(nt):
                a = A[j, r, t] * dr
                A[j, r, t] = a
                trace[t] += a * a


@_inline
def _pivot_columns(Jr, k, nt, perm, top, ratio, dead, piv, big):
    """:func:`_nb_core._pivot_columns` of Jr (k, 6, LANES) per posture (the pivot column chosen
    and swapped posture by posture); the ratio into ``ratio`` (LANES,) (0 where the per-posture
    kernel returns 0: ``dead``). Scratch perm (6, LANES) int, top, piv, big (LANES,)."""
    m = 6
    for t in range(nt):
        for f in range(m):
            perm[f, t] = f
        top[t] = 0.0
        ratio[t] = np.inf
    for i in range(k):
        for f in range(m):
            for t in range(nt):
                top[t] = max(top[t], abs(Jr[i, f, t]))
    for t in range(nt):
        dead[t] = not top[t] > 0.0
    for c in range(k):
        for t in range(nt):
            piv[t] = c
            big[t] = abs(Jr[c, c, t])
        for f in range(c + 1, m):
            for t in range(nt):
                v = abs(Jr[c, f, t])
                better = v > big[t]
                piv[t] = f if better else piv[t]
                big[t] = v if better else big[t]
        for t in range(nt):
            ratio[t] = min(ratio[t], big[t] / top[t])
            dead[t] |= not big[t] > 1e-300
        for f in range(c + 1, m):
            for i in range(k):
                for t in range(nt):
                    swap = piv[t] == f
                    a, b = Jr[i, c, t], Jr[i, f, t]
                    Jr[i, c, t] = b if swap else a
                    Jr[i, f, t] = a if swap else b
            for t in range(nt):
                swap = piv[t] == f
                pa, pb = perm[c, t], perm[f, t]
                perm[c, t] = pb if swap else pa
                perm[f, t] = pa if swap else pb
        for t in range(nt):
            big[t] = 1.0 / Jr[c, c, t]      # now: the inverse pivot
        for f in range(c + 1, m):
            for t in range(nt):
                Jr[c, f, t] *= big[t]
        for i in range(c + 1, k):
            for f in range(c + 1, m):
                for t in range(nt):
                    l = Jr[i, c, t]
                    v = Jr[i, f, t]
                    w = v - l * Jr[c, f, t]
                    Jr[i, f, t] = v if l == 0.0 else w
    for t in range(nt):
        ratio[t] = 0.0 if dead[t] else ratio[t]


@_inline
def _null_coefficients_t(Jr, k, nt, G):
    """:func:`_nb_core._null_coefficients_t` per posture: G (k, 6 - k, LANES)."""
    mk = 6 - k
    for i in range(k - 1, -1, -1):
        for a in range(mk):
            for t in range(nt):
                G[i, a, t] = -Jr[i, k + a, t]
        for j in range(i + 1, k):
            for a in range(mk):
                for t in range(nt):
                    lji = Jr[i, j, t]
                    g = G[i, a, t]
                    h = g - lji * G[j, a, t]
                    G[i, a, t] = g if lji == 0.0 else h


@_inline
def _constraint_basis(A, Jq, nq, nt, perm, Gq, Q, B, trace, ratio_q, work, dead, piv, tmp):
    """:func:`_nb_kernels._constraint_basis` per posture: the basis Q (6, m, LANES), B = Q^T A^T
    (m, nth, LANES), the basis quality into ratio_q and the pivot reference into trace (in
    place). Scratch work, tmp, piv (LANES,), dead (LANES,) bool."""
    nth, m = A.shape[0], 6 - nq
    if nq == 0:
        for i in range(6):
            for j in range(6):
                for t in range(nt):
                    Q[i, j, t] = 1.0 if i == j else 0.0
        for i in range(6):
            for j in range(nth):
                for t in range(nt):
                    B[i, j, t] = A[j, i, t]
        for t in range(nt):
            ratio_q[t] = np.inf
            trace[t] = 0.0
        return
    _pivot_columns(Jq, nq, nt, perm, work, ratio_q, dead, piv, tmp)
    _null_coefficients_t(Jq, nq, nt, Gq)
    for t in range(nt):
        work[t] = 0.0                       # qn
    for a in range(m):
        for t in range(nt):
            tmp[t] = 1.0                    # the squared norm of column a
        for i in range(nq):
            for t in range(nt):
                g = Gq[i, a, t]
                tmp[t] += g * g
        for t in range(nt):
            work[t] = max(work[t], tmp[t])
        for r in range(6):
            for t in range(nt):
                Q[r, a, t] = 1.0 if perm[nq + a, t] == r else 0.0
            for i in range(nq):
                for t in range(nt):
                    Q[r, a, t] = Gq[i, a, t] if perm[i, t] == r else Q[r, a, t]
    for i in range(m):
        for j in range(nth):
            for t in range(nt):
                acc = 0.0
                for r in range(6):
                    acc += Q[r, i, t] * A[j, r, t]
                B[i, j, t] = acc
    for t in range(nt):
        trace[t] = trace[t] * work[t]


@_inline
def _cholesky(Am, Lm, reference, nt, top, ratio, tmp):
    """:func:`_nb_core._cholesky` per posture of Am (k, k, LANES) into Lm, with the reference
    (LANES,) per posture; the pivot ratio into ratio (LANES,). Scratch top, tmp (LANES,)."""
    k = Am.shape[0]
    for t in range(nt):
        top[t] = reference[t]
        ratio[t] = np.inf
    for j in range(k):
        for t in range(nt):
            d = Am[j, j, t]
            top[t] = d if d > top[t] else top[t]
    for t in range(nt):
        top[t] = top[t] if top[t] > 0.0 else 1.0
    Lm[:, :, :nt] = 0.0
    for j in range(k):
        for t in range(nt):
            tmp[t] = Am[j, j, t]
        for q in range(j):
            for t in range(nt):
                tmp[t] -= Lm[j, q, t] * Lm[j, q, t]
        for t in range(nt):
            d = tmp[t]
            r = d / top[t]
            ratio[t] = r if (r < ratio[t] or d != d) else ratio[t]
            Lm[j, j, t] = sqrt(d) if d > 0.0 else 1.0
        for i in range(j + 1, k):
            for t in range(nt):
                tmp[t] = Am[i, j, t]
            for q in range(j):
                for t in range(nt):
                    tmp[t] -= Lm[i, q, t] * Lm[j, q, t]
            for t in range(nt):
                Lm[i, j, t] = tmp[t] / Lm[j, j, t]


@_inline
def _spd_inverse(Lm, X, nt, Y, tmp):
    """:func:`_nb_core._spd_inverse` per posture: X (k, k, LANES) = (L L^T)^-1. Scratch Y
    (k, LANES), tmp (LANES,)."""
    k = Lm.shape[0]
    for i in range(k):
        for t in range(nt):
            Y[i, t] = 1.0 / Lm[i, i, t]
    for c in range(k):
        for t in range(nt):
            X[c, c, t] = Y[c, t]
        for i in range(c + 1, k):
            for t in range(nt):
                tmp[t] = 0.0
            for q in range(c, i):
                for t in range(nt):
                    tmp[t] -= Lm[i, q, t] * X[q, c, t]
            for t in range(nt):
                X[i, c, t] = tmp[t] * Y[i, t]
    for i in range(k):
        for j in range(i + 1):
            for t in range(nt):
                tmp[t] = 0.0
            for q in range(i, k):
                for t in range(nt):
                    tmp[t] += X[q, i, t] * X[q, j, t]
            for t in range(nt):
                X[j, i, t] = tmp[t]
    for i in range(k):
        for j in range(i):
            for t in range(nt):
                X[i, j, t] = X[j, i, t]


@_inline
def _chain_tiles(axes, consts, moves, top, tvar, tcoef, theta, passive, col, D, Lf, li, lj, X,
                 CS, SN, lo, hi, K_out, k0, slow_out):
    """The chain stiffness of postures lo..hi - 1 (rows of X (., n_vars), columns of CS, SN
    (n_ops, .)), tile by tile: as :func:`_nb_kernels.chain_stiffness` (the same results bit for
    bit) with the constant spring factor Lf (m, m) (nonzero at (li, lj)), into K_out[k0 + n]
    (unscaled); slow_out[n] |= the posture needs the robust path. Needs nq < 6."""
    n_ops, nv = axes.shape[0], col.shape[0]
    nth, nq = theta.shape[0], passive.shape[0]
    m = 6 - nq
    T = LANES
    s = np.empty((n_ops, T))
    nz = np.empty(n_ops, dtype=np.bool_)
    Fr = np.empty((12, T))
    org = np.empty((n_ops, 3, T))
    ax = np.empty((n_ops, 3, T))
    Jv = np.empty((nv, 6, T))
    A = np.empty((nth, 6, T))
    Jq = np.empty((max(nq, 1), 6, T))
    trace = np.empty(T)
    perm = np.empty((6, T), dtype=np.int64)
    piv = np.empty(T, dtype=np.int64)
    dead = np.empty(T, dtype=np.bool_)
    work = np.empty(T)
    tmp = np.empty(T)
    ratio_q = np.empty(T)
    ratio = np.empty(T)
    Gq = np.empty((max(nq, 1), m, T))
    Q = np.empty((6, m, T))
    B = np.empty((m, nth, T))
    Wm = np.empty((m, m, T))
    Lw = np.empty((m, m, T))
    Wi = np.empty((m, m, T))
    Y = np.empty((m, T))
    QW = np.empty((6, m, T))
    Kt = np.empty((6, 6, T))
    Xt = np.empty((X.shape[1], T))
    for n0 in range(lo, hi, T):
        nt = min(T, hi - n0)
        # op values s = P x, term by term as the per-posture kernel sums them
        for t in range(nt):                 # the tile's variables, batch last
            for v in range(nv):
                Xt[v, t] = X[n0 + t, v]
        s[:, :nt] = 0.0
        for u in range(top.shape[0]):
            k, v, c = top[u], tvar[u], tcoef[u]
            for t in range(nt):
                s[k, t] += c * Xt[v, t]
        for k in range(n_ops):
            any_nz = False
            for t in range(nt):
                any_nz |= s[k, t] != 0.0
            nz[k] = any_nz
        _forward(axes, consts, moves, s, nz, CS, SN, n0, nt, Fr, org, ax)
        _jacobian(axes, top, tvar, tcoef, nt, Fr, org, ax, Jv)
        _spring_rows(Jv, Lf, li, lj, theta, passive, col, D, nt, Jq, A, trace)
        _constraint_basis(A, Jq, nq, nt, perm, Gq, Q, B, trace, ratio_q, work, dead, piv, tmp)
        # W = B B^T, its Cholesky factor against the reference, (W)^-1, K = Q W^-1 Q^T
        for i in range(m):
            for j in range(i + 1):
                for t in range(nt):
                    tmp[t] = 0.0
                for c in range(nth):
                    for t in range(nt):
                        tmp[t] += B[i, c, t] * B[j, c, t]
                for t in range(nt):
                    Wm[i, j, t] = tmp[t]
                    Wm[j, i, t] = tmp[t]
        _cholesky(Wm, Lw, trace, nt, work, ratio, tmp)
        _spd_inverse(Lw, Wi, nt, Y, tmp)
        for r in range(6):
            for j in range(m):
                for t in range(nt):
                    QW[r, j, t] = 0.0
                for c in range(m):
                    for t in range(nt):
                        QW[r, j, t] += Q[r, c, t] * Wi[c, j, t]
        for r in range(6):
            for c in range(r + 1):
                drc = D[r] * D[c]
                for t in range(nt):
                    tmp[t] = 0.0
                for j in range(m):
                    for t in range(nt):
                        tmp[t] += QW[r, j, t] * Q[c, j, t]
                for t in range(nt):
                    acc = tmp[t] * drc
                    Kt[r, c, t] = acc
                    Kt[c, r, t] = acc
        # posture by posture: contiguous rows of K_out (scatters across the postures are slow)
        for t in range(nt):
            finite = True
            for r in range(6):
                for c in range(6):
                    acc = Kt[r, c, t]
                    K_out[k0 + n0 + t, r, c] = acc
                    finite &= np.isfinite(acc)
            dead[t] = not finite            # now: some entry of K is not finite
        for t in range(nt):
            ok = ratio[t] > FAST_PIVOT_TOL and ratio_q[t] > BASIS_PIVOT_TOL and not dead[t]
            slow_out[n0 + t] |= not ok


@_inline
def _sum_tiles(Kc, k0, D, lo, hi, K_out, C_out, slow_out):
    """:func:`_nb_kernels.sum_and_invert` of postures lo..hi - 1, tile by tile (the same
    results bit for bit): the sum K of the chains' Kc[:, k0 + n] (n_chain, ., 6, 6) into
    K_out[n], its inverse into C_out[n]; slow_out[n] |= its Cholesky pivot ratio in scaled
    coordinates is not above FAST_PIVOT_TOL, or an entry of K or C is not finite."""
    n_chain = Kc.shape[0]
    T = LANES
    Ks = np.empty((6, 6, T))
    Lk = np.empty((6, 6, T))
    Ci = np.empty((6, 6, T))
    Y = np.empty((6, T))
    zero = np.zeros(T)
    top = np.empty(T)
    tmp = np.empty(T)
    ratio = np.empty(T)
    bad = np.empty(T, dtype=np.bool_)
    Di = 1.0 / D
    for n0 in range(lo, hi, T):
        nt = min(T, hi - n0)
        # posture by posture (contiguous rows of Kc and K_out; strided accesses across the
        # postures would be gathers and scatters, slow)
        for t in range(nt):
            n = k0 + n0 + t
            b = False
            for i in range(6):
                di = Di[i]
                for j in range(6):
                    acc = Kc[0, n, i, j]
                    for c in range(1, n_chain):
                        acc += Kc[c, n, i, j]
                    K_out[n0 + t, i, j] = acc
                    Ks[i, j, t] = acc * di * Di[j]
                    b |= not np.isfinite(acc)
            bad[t] = b
        _cholesky(Ks, Lk, zero, nt, top, ratio, tmp)
        _spd_inverse(Lk, Ci, nt, Y, tmp)
        for i in range(6):
            for j in range(6):
                di, dj = Di[i], Di[j]
                for t in range(nt):
                    Ci[i, j, t] = Ci[i, j, t] * di * dj
        for t in range(nt):
            b = bad[t]
            for i in range(6):
                for j in range(6):
                    c_ij = Ci[i, j, t]
                    C_out[n0 + t, i, j] = c_ij
                    b |= not np.isfinite(c_ij)
            bad[t] = b
        for t in range(nt):
            # the per-posture kernel's ratio is NaN where K or C is not finite
            slow_out[n0 + t] |= bad[t] or not ratio[t] > FAST_PIVOT_TOL


@_jit
def lockstep_op_values(I, F, X, S):
    """The rotation ops' values S (n_ops total, N) = P x of every chain at X (N, n_vars total),
    as :func:`_nb_robot.robot_op_values` computes them (term by term in the incidence order,
    other ops 0), tile by tile with the postures innermost. Returns False where a value is not
    finite (set to 0 there; the caller leaves the batch to the per-chain path)."""
    N = X.shape[0]
    offsets = _offsets(I)
    axes, top, tvar = _ints(I, I_AXES), _ints(I, I_TOP), _ints(I, I_TVAR)
    tcoef = _floats(I, F, F_TCOEF)
    finite = True
    for n0 in range(0, N, LANES):
        nt = min(LANES, N - n0)
        for c in range(offsets.shape[0] - 1):
            o0, o1 = offsets[c, OPS], offsets[c + 1, OPS]
            t0, t1 = offsets[c, TERMS], offsets[c + 1, TERMS]
            v0 = offsets[c, VARS]
            for k in range(o0, o1):
                Sk = S[k]
                for t in range(nt):
                    Sk[n0 + t] = 0.0
            for u in range(t0, t1):
                k = o0 + top[u]
                if axes[k] >= 3:
                    Sk, v, w = S[k], v0 + tvar[u], tcoef[u]
                    for t in range(nt):
                        Sk[n0 + t] += w * X[n0 + t, v]
            for k in range(o0, o1):
                Sk = S[k]
                ok = True
                for t in range(nt):
                    ok &= np.isfinite(Sk[n0 + t])
                if not ok:
                    finite = False
                    for t in range(nt):
                        Sk[n0 + t] = Sk[n0 + t] if np.isfinite(Sk[n0 + t]) else 0.0
    return finite


@_jit
def lockstep_stiffness(I, F, X, CS, SN, K_chain, start, K, C, slow_out):
    """The fast path of the unloaded stiffness of every chain of a robot and their sum, block by
    block of :data:`BLOCK` postures (every chain's tiles, then the sum's, while the block's chain
    stiffnesses are in cache): the results of :func:`_nb_kernels.chain_stiffness` per chain into
    K_chain[c, start + n] (n_chain, ., 6, 6) and of :func:`_nb_kernels.sum_and_invert` into K, C
    (N, 6, 6), bit for bit. (I, F) the robot's arrays (:func:`_nb_robot.pack`, every chain's
    constant spring factor; every chain with fewer than 6 passive joints), X (N, n_vars total),
    CS, SN (n_ops total, N) the cosines and sines of the op values. slow_out (N,): True where a
    posture needs the robust path (a small pivot, a value that is not finite)."""
    N = X.shape[0]
    offsets = _offsets(I)
    n_chain = offsets.shape[0] - 1
    axes, moves, top, tvar = _ints(I, I_AXES), _ints(I, I_MOVES), _ints(I, I_TOP), _ints(I, I_TVAR)
    theta, passive, li, lj = _ints(I, I_THETA), _ints(I, I_PASSIVE), _ints(I, I_LI), _ints(I, I_LJ)
    consts = _floats(I, F, F_CONSTS).reshape((offsets[n_chain, CONSTS], 4, 4))
    tcoef, col, D = _floats(I, F, F_TCOEF), _floats(I, F, F_COL), _floats(I, F, F_D)
    Lc = _floats(I, F, F_LC)
    for n in range(N):
        slow_out[n] = False
    for b0 in range(0, N, BLOCK):
        b1 = min(N, b0 + BLOCK)
        for c in range(n_chain):
            o0, o1 = offsets[c, OPS], offsets[c + 1, OPS]
            k0, k1 = offsets[c, CONSTS], offsets[c + 1, CONSTS]
            t0, t1 = offsets[c, TERMS], offsets[c + 1, TERMS]
            v0, v1 = offsets[c, VARS], offsets[c + 1, VARS]
            h0, h1 = offsets[c, THETA], offsets[c + 1, THETA]
            q0, q1 = offsets[c, PASSIVE], offsets[c + 1, PASSIVE]
            f0, f1 = offsets[c, NONZERO], offsets[c + 1, NONZERO]
            m_th = h1 - h0
            L_c = Lc[offsets[c, FACTOR]:offsets[c + 1, FACTOR]].reshape((m_th, m_th))
            _chain_tiles(axes[o0:o1], consts[k0:k1], moves[k0:k1], top[t0:t1], tvar[t0:t1],
                         tcoef[t0:t1], theta[h0:h1], passive[q0:q1], col[v0:v1], D, L_c,
                         li[f0:f1], lj[f0:f1], X[:, v0:v1], CS[o0:o1], SN[o0:o1], b0, b1,
                         K_chain[c], start, slow_out)
        _sum_tiles(K_chain, start, D, b0, b1, K, C, slow_out)
