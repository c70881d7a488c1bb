"""Small dense linear algebra with the batch axis last ("structure of arrays").

A stack of N small k x k matrices is an array (k, k, N). Every step of the unrolled algorithms below is
one numpy operation on contiguous length-N vectors, which is far faster than calling a LAPACK routine
once per 6x6 matrix (numpy's batched ``linalg`` functions loop over the batch in C but pay a
per-matrix overhead of about a microsecond). Used by the hot paths of :mod:`pkmstiff.stiffness`.

Determinism: every result entry of a posture is computed by the same sequence of elementwise
multiplications and additions whatever the batch size N (sums run over a non-contiguous axis, one
term after the other; no einsum, whose vectorised inner loops round differently for the tail of a
batch), so that chunked and unchunked evaluations agree bit for bit.
"""

from __future__ import annotations

import numpy as np

__all__ = ["cholesky", "cho_solve", "spd_inverse", "matmul", "matmul_nt", "matmul_tn",
           "matmul_const", "complement_basis"]


def _sum0(X: np.ndarray) -> np.ndarray:
    """Sum over the first axis, one term after the other (numpy's own reductions switch to
    pairwise summation when the reduced axis is contiguous, e.g. for a batch of one)."""
    if len(X) == 0:
        return np.zeros(X.shape[1:])
    out = X[0].copy()
    for term in X[1:]:
        out += term
    return out


def cholesky(A: np.ndarray, reference=None):
    """Cholesky factors of symmetric (k, k, N) matrices, without pivoting.

    ``reference`` (N,), optional: a scale that the pivots are compared with, when the largest
    diagonal entry of A is not a safe one (e.g. a projected matrix that may be all round-off).

    Returns
    -------
    L : (k, k, N) lower triangular with A = L L^T (garbage where a pivot failed).
    ratio : (N,) smallest pivot^2 over the largest diagonal entry of A: of the order of the
        inverse condition number; <= 0 where A is not positive definite, tiny where it is nearly
        singular (relative to the largest diagonal, so that round-off-sized rows count as zero).
    """
    k, _, n = A.shape
    L = np.zeros_like(A)
    ratio = np.full(n, np.inf)
    top = np.max(A[np.arange(k), np.arange(k)], axis=0)
    if reference is not None:
        top = np.maximum(top, reference)
    top = np.where(top > 0, top, 1.0)
    for j in range(k):
        d = A[j, j] - _sum0(L[j, :j] ** 2) if j else A[j, j].copy()
        ratio = np.minimum(ratio, d / top)
        root = np.sqrt(np.where(d > 0, d, 1.0))
        L[j, j] = root
        for i in range(j + 1, k):
            off = A[i, j] - _sum0(L[i, :j] * L[j, :j]) if j else A[i, j]
            L[i, j] = off / root
    return L, ratio


def cho_solve(L: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Solve A X = B for X (k, r, N) with A = L L^T (L from :func:`cholesky`), B (k, r, N)."""
    k = L.shape[0]
    Y = np.empty_like(B)
    for i in range(k):  # L Y = B
        acc = B[i] - _sum0(L[i, :i, None] * Y[:i]) if i else B[i]
        Y[i] = acc / L[i, i]
    X = np.empty_like(B)
    for i in reversed(range(k)):  # L^T X = Y
        acc = Y[i] - _sum0(L[i + 1:, i, None] * X[i + 1:]) if i < k - 1 else Y[i]
        X[i] = acc / L[i, i]
    return X


def spd_inverse(L: np.ndarray) -> np.ndarray:
    """Inverse (k, k, N) of A = L L^T, symmetrized."""
    k, _, n = L.shape
    eye = np.broadcast_to(np.eye(k)[:, :, None], (k, k, n))
    X = cho_solve(L, np.ascontiguousarray(eye))
    return 0.5 * (X + np.swapaxes(X, 0, 1))


def matmul(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """(i, k, N) x (k, j, N) -> (i, j, N)."""
    return _sum0(np.moveaxis(A, 1, 0)[:, :, None] * B[:, None])


def matmul_nt(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """(i, k, N) x (j, k, N)^T -> (i, j, N)."""
    return _sum0(np.moveaxis(A, 1, 0)[:, :, None] * np.moveaxis(B, 1, 0)[:, None])


def matmul_tn(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """(k, i, N)^T x (k, j, N) -> (i, j, N)."""
    return _sum0(A[:, :, None] * B[:, None])


def matmul_const(A: np.ndarray, M: np.ndarray) -> np.ndarray:
    """(i, k, N) x constant (k, l) -> (i, l, N), skipping the zero entries of M."""
    out = np.zeros((A.shape[0], M.shape[1], A.shape[2]))
    for k, l in zip(*np.nonzero(M)):
        out[:, l] += A[:, k] * M[k, l]
    return out


def complement_basis(A: np.ndarray):
    """Orthonormal basis of the orthogonal complement of the column space of A (m, n, N), n < m.

    Householder QR without pivoting: the last m - n columns of Q.

    Returns
    -------
    Nc : (m, m - n, N) orthonormal columns, orthogonal to every column of A.
    ratio : (N,) smallest |R_kk| / (norm of column k of A, at least 1): tiny where the columns of A
        are (nearly) dependent, so that the complement is larger than m - n.
    """
    m, n, N = A.shape
    A = np.array(A, dtype=float)
    norms = np.maximum(np.sqrt(_sum0(A ** 2)), 1.0)  # (n, N)
    ratio = np.full(N, np.inf)
    reflectors = []
    for k in range(n):
        x = A[k:, k]
        nx = np.sqrt(_sum0(x ** 2))
        ratio = np.minimum(ratio, nx / norms[k])
        alpha = np.where(x[0] >= 0, -nx, nx)
        v = x.copy()
        v[0] = v[0] - alpha
        vv = _sum0(v ** 2)
        beta = np.where(vv > 0, 2.0 / np.where(vv > 0, vv, 1.0), 0.0)
        for j in range(k + 1, n):
            A[k:, j] -= v * (beta * _sum0(v * A[k:, j]))
        reflectors.append((k, v, beta))
    Q = np.zeros((m, m - n, N))
    for j in range(m - n):
        Q[n + j, j] = 1.0
    for k, v, beta in reversed(reflectors):
        Q[k:] -= v[:, None, :] * (beta * _sum0(v[:, None, :] * Q[k:]))[None]
    return Q, ratio
