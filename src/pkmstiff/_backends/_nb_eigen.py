"""Compiled eigen-decomposition of symmetric 3 x 3 matrices (numba); called only by
:func:`pkmstiff._backends.numba.eigh_3x3`.

The maps' indices (the largest translational and rotational compliance, the smallest
translational stiffness and its condition number, the direction of the largest compliance) need
the eigenvalues of three or four 3 x 3 blocks per point. LAPACK through ``numpy.linalg.eigh``
spends about 1 us per 3 x 3 matrix in its calling overhead, more than the stiffness of the point
itself; the cyclic Jacobi method on a 3 x 3 matrix converges in four or five sweeps of three
rotations, and run on tiles of matrices in lockstep (the matrices innermost, so that LLVM
vectorizes the square roots and divisions across them) it costs under 0.1 us a matrix
(benchmarks/README.md).

The method (Rutishauser's formulation of the cyclic Jacobi iteration, as in Golub and Van Loan,
"Matrix Computations", section 8.5): each rotation zeroes one off-diagonal entry with the
smaller of the two rotation angles, updating the diagonal by ``t a_pq``; an entry that no longer
changes the diagonal entries beside it in floating point (``|a_pp| + 100 |a_pq| == |a_pp|`` and
the same for ``a_qq``, after the first sweeps) is set to zero. It is backward stable: the
eigenvalues are those of A + E with ||E||_2 a small multiple of eps ||A||_2, like LAPACK's, so the
two agree to a few ulps of the largest eigenvalue, not bit for bit. Only the lower triangle of A
is read (as ``numpy.linalg.eigh`` reads it by default).
"""

from __future__ import annotations

from math import sqrt

import numba
import numpy as np

from ._nb_core import _inline

_jit = numba.njit(cache=True, nogil=True, error_model="numpy")

#: sweeps before a matrix counts as not converged (3 x 3 matrices converge in 3-5: quadratic
#: convergence from the second sweep on; the limit only stops a matrix that is not finite)
MAX_SWEEPS = 30
#: sweeps after which an off-diagonal entry negligible beside both diagonal entries is dropped
#: (earlier, a tiny entry may still matter: Golub and Van Loan's threshold strategy)
SKIP_AFTER = 3


#: matrices per tile (the scratch of a tile stays in the first cache level)
LANES = 64


@_jit
def eigh_3x3(A, w_out, V_out, vectors, ok_out):
    """Eigenvalues w_out (N, 3), ascending, and with ``vectors`` the unit eigenvectors as the
    columns of V_out (N, 3, 3) (column j for w_out[:, j]) of the symmetric matrices A (N, 3, 3)
    (their lower triangles). ok_out (N,): False where a matrix has an entry that is not finite
    or did not converge in :data:`MAX_SWEEPS` sweeps; its outputs are then NaN.

    Tiles of :data:`LANES` matrices in lockstep, the matrices innermost (LLVM vectorizes the
    square roots and divisions across them): each rotation is computed for every matrix of the
    tile and kept by a select where the matrix needs it, and a tile sweeps until its last matrix
    has converged; a matrix's own arithmetic does not depend on the others (a converged matrix's
    rotations are no-ops), so its result does not depend on the batch."""
    d = np.empty((3, LANES))       # the diagonal
    o = np.empty((3, LANES))       # a10, a20, a21
    v = np.empty((9, LANES))       # v[3 k + j] = V[k, j]
    finite = np.empty(LANES, dtype=np.bool_)
    N = A.shape[0]
    for n0 in range(0, N, LANES):
        nt = min(LANES, N - n0)
        for t in range(nt):
            M = A[n0 + t]
            d[0, t], d[1, t], d[2, t] = M[0, 0], M[1, 1], M[2, 2]
            o[0, t], o[1, t], o[2, t] = M[1, 0], M[2, 0], M[2, 1]
            ok = True
            for k in range(3):
                ok = ok and np.isfinite(d[k, t]) and np.isfinite(o[k, t])
            finite[t] = ok
            if not ok:      # converged at once; NaN out below
                for k in range(3):
                    d[k, t] = 0.0
                    o[k, t] = 0.0
            for k in range(9):
                v[k, t] = 1.0 if k % 4 == 0 else 0.0
        sweep = 0
        while True:
            busy = False
            for t in range(nt):
                busy |= o[0, t] != 0.0 or o[1, t] != 0.0 or o[2, t] != 0.0
            if not busy or sweep == MAX_SWEEPS:
                break
            may_skip = sweep >= SKIP_AFTER
            _rotate(d, o, v, nt, 0, 1, 0, 1, 2, may_skip, vectors)   # (p, q) = (0, 1), r = 2
            _rotate(d, o, v, nt, 0, 2, 1, 0, 2, may_skip, vectors)   # (0, 2), r = 1
            _rotate(d, o, v, nt, 1, 2, 2, 0, 1, may_skip, vectors)   # (1, 2), r = 0
            sweep += 1
        for t in range(nt):
            n = n0 + t
            done = finite[t] and o[0, t] == 0.0 and o[1, t] == 0.0 and o[2, t] == 0.0
            ok_out[n] = done
            if done:
                _sorted_out(d, v, t, n, w_out, V_out, vectors)
            else:
                for i in range(3):
                    w_out[n, i] = np.nan
                    if vectors:
                        for j in range(3):
                            V_out[n, i, j] = np.nan


@_inline
def _rotate(d, o, v, nt, p, q, opq, orp, orq, may_skip, vectors):
    """One Jacobi rotation in the plane (p, q) for every matrix of the tile (r the third index;
    o[opq] = a_pq, o[orp] = a_rp, o[orq] = a_rq), accumulated into the columns p, q of v with
    ``vectors``; kept only where the matrix needs it (a_pq not zero, nor negligible beside both
    diagonal entries after :data:`SKIP_AFTER` sweeps): a_pq is zero afterwards in every case."""
    for t in range(nt):
        apq, app, aqq = o[opq, t], d[p, t], d[q, t]
        g = 100.0 * abs(apq)
        keep = apq == 0.0 or (may_skip and abs(app) + g == abs(app)
                              and abs(aqq) + g == abs(aqq))
        h = aqq - app
        theta = 0.5 * h / apq                   # inf or NaN where kept: not used then
        tb = 1.0 / (abs(theta) + sqrt(1.0 + theta * theta))
        tb = -tb if theta < 0.0 else tb
        tt = apq / h if abs(h) + g == abs(h) else tb   # theta so large that t = 1 / (2 theta)
        c = 1.0 / sqrt(1.0 + tt * tt)
        s = tt * c
        tau = s / (1.0 + c)
        arp, arq = o[orp, t], o[orq, t]
        d[p, t] = app if keep else app - tt * apq
        d[q, t] = aqq if keep else aqq + tt * apq
        o[opq, t] = 0.0
        o[orp, t] = arp if keep else arp - s * (arq + tau * arp)
        o[orq, t] = arq if keep else arq + s * (arp - tau * arq)
        if vectors:
            for k in range(3):
                vkp, vkq = v[3 * k + p, t], v[3 * k + q, t]
                v[3 * k + p, t] = vkp if keep else vkp - s * (vkq + tau * vkp)
                v[3 * k + q, t] = vkq if keep else vkq + s * (vkp - tau * vkq)


@_inline
def _sorted_out(d, v, t, n, w_out, V_out, vectors):
    """Matrix t's diagonal in ascending order into w_out[n], its v columns in the same order into
    V_out[n] (with ``vectors``)."""
    i0, i1, i2 = 0, 1, 2
    if d[i1, t] < d[i0, t]:
        i0, i1 = i1, i0
    if d[i2, t] < d[i1, t]:
        i1, i2 = i2, i1
    if d[i1, t] < d[i0, t]:
        i0, i1 = i1, i0
    w_out[n, 0], w_out[n, 1], w_out[n, 2] = d[i0, t], d[i1, t], d[i2, t]
    if vectors:
        for k in range(3):
            V_out[n, k, 0] = v[3 * k + i0, t]
            V_out[n, k, 1] = v[3 * k + i1, t]
            V_out[n, k, 2] = v[3 * k + i2, t]
