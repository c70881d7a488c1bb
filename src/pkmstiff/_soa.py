"""Small dense linear algebra with the batch axis last ("structure of arrays").

A stack of N small k x k matrices is an array (k, k, N). Every step of the unrolled algorithms below is
one numpy operation on contiguous length-N vectors, which is far faster than calling a LAPACK routine
once per 6x6 matrix (numpy's batched ``linalg`` functions loop over the batch in C but pay a
per-matrix overhead of about a microsecond). Used by the hot paths of :mod:`pkmstiff.stiffness`.
"""

from __future__ import annotations

import numpy as np

__all__ = ["cholesky", "cho_solve", "spd_inverse", "matmul", "matmul_nt"]


def cholesky(A: np.ndarray):
    """Cholesky factors of symmetric (k, k, N) matrices, without pivoting.

    Returns
    -------
    L : (k, k, N) lower triangular with A = L L^T (garbage where a pivot failed).
    ratio : (N,) smallest ratio pivot^2 / A_jj over the columns: about 1 for a well-conditioned
        matrix, <= 0 where A is not positive definite, tiny where it is nearly singular.
    """
    k, _, n = A.shape
    L = np.zeros_like(A)
    ratio = np.full(n, np.inf)
    for j in range(k):
        d = A[j, j] - (L[j, :j] ** 2).sum(axis=0) if j else A[j, j].copy()
        scale = np.where(A[j, j] > 0, A[j, j], 1.0)
        ratio = np.minimum(ratio, d / scale)
        root = np.sqrt(np.where(d > 0, d, 1.0))
        L[j, j] = root
        for i in range(j + 1, k):
            off = A[i, j] - (L[i, :j] * L[j, :j]).sum(axis=0) if j else A[i, j]
            L[i, j] = off / root
    return L, ratio


def cho_solve(L: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Solve A X = B for X (k, r, N) with A = L L^T (L from :func:`cholesky`), B (k, r, N)."""
    k = L.shape[0]
    Y = np.empty_like(B)
    for i in range(k):  # L Y = B
        acc = B[i] - np.einsum("jn,jrn->rn", L[i, :i], Y[:i]) if i else B[i]
        Y[i] = acc / L[i, i]
    X = np.empty_like(B)
    for i in reversed(range(k)):  # L^T X = Y
        acc = Y[i] - np.einsum("jn,jrn->rn", L[i + 1:, i], X[i + 1:]) if i < k - 1 else Y[i]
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
    return np.einsum("ikn,kjn->ijn", A, B)


def matmul_nt(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """(i, k, N) x (j, k, N)^T -> (i, j, N)."""
    return np.einsum("ikn,jkn->ijn", A, B)
