"""The backends' symmetric 3 x 3 eigensolver (``eigh_3x3``: LAPACK on numpy, cyclic Jacobi in the
numba kernel), used by the maps' indices, against LAPACK and against exact eigenvalues.

Tolerance (both methods are backward stable: the computed eigenvalues are exact for A + E):
LAPACK's ||E||_2 is a small multiple of n eps ||A||_2; the Jacobi method's is the sum of its
rotations' rounding, each a few eps ||A||_2 (Golub and Van Loan, "Matrix Computations",
section 8.5), over at most 5 sweeps x 3 rotations here. So eigenvalues agree to
TOL = 100 eps ||A||_2 (15 rotations x ~4 eps, plus LAPACK's ~3 n eps, rounded up), and the
eigenvector residuals ||A v - w v|| and orthonormality to the same."""

import numpy as np
import pytest

from pkmstiff import _backends

EPS = np.finfo(float).eps
TOL = 100 * EPS   # relative to ||A||_2: see the module docstring


def backends():
    names = ["numpy"]
    if _backends._numba_available():
        names.append("numba")
    return names


@pytest.fixture(params=backends())
def eigh(request):
    return _backends._module(request.param).eigh_3x3


def random_symmetric(n, seed):
    """Symmetric 3 x 3 matrices of many kinds: Gaussian, positive definite with condition numbers
    up to 1e12 (like the maps' compliance blocks), graded, with a double eigenvalue."""
    rng = np.random.default_rng(seed)
    Q = np.linalg.qr(rng.normal(size=(n, 3, 3)))[0]
    w = rng.uniform(-1, 1, (n, 3))
    w[n // 4:n // 2] = np.abs(w[n // 4:n // 2]) * 10.0 ** rng.uniform(-12, 0, (n // 2 - n // 4, 3))
    w[n // 2:3 * n // 4, 1] = w[n // 2:3 * n // 4, 0]                  # a double eigenvalue
    A = (Q * w[:, None, :]) @ np.swapaxes(Q, 1, 2)
    A[3 * n // 4:] = rng.normal(size=(n - 3 * n // 4, 3, 3)) * 10.0 ** rng.uniform(-8, 8)
    return 0.5 * (A + np.swapaxes(A, 1, 2))


def test_eigenvalues_and_vectors_against_lapack(eigh):
    A = random_symmetric(4000, seed=1)
    norm = np.linalg.norm(A, ord=2, axis=(1, 2))
    w, V = eigh(A, vectors=True)
    w_ref = np.linalg.eigvalsh(A)
    assert np.all(np.diff(w, axis=1) >= 0)                                 # ascending
    assert np.all(np.abs(w - w_ref) <= TOL * norm[:, None])
    residual = np.linalg.norm(A @ V - V * w[:, None, :], ord=2, axis=(1, 2))
    assert np.all(residual <= TOL * norm)
    gram = np.swapaxes(V, 1, 2) @ V - np.eye(3)
    assert np.abs(gram).max() <= TOL
    w_only, none = eigh(A)
    assert none is None and np.array_equal(w_only, w)                      # the same values


def test_exact_cases(eigh):
    A = np.array([np.diag([3.0, 1.0, 2.0]), np.zeros((3, 3)), np.eye(3),
                  np.diag([1e-300, 1.0, 1e300]),
                  [[2.0, 1.0, 0.0], [1.0, 2.0, 0.0], [0.0, 0.0, 5.0]]])   # eigenvalues 1, 3, 5
    w, V = eigh(A, vectors=True)
    assert np.array_equal(w[0], [1.0, 2.0, 3.0])
    assert np.array_equal(np.abs(V[0]), [[0, 0, 1], [1, 0, 0], [0, 1, 0]])
    assert np.array_equal(w[1], [0.0, 0.0, 0.0])
    assert np.array_equal(w[2], [1.0, 1.0, 1.0])
    assert np.all(np.abs(w[3] - [1e-300, 1.0, 1e300]) <= TOL * 1e300)
    assert np.all(np.abs(w[4] - [1.0, 3.0, 5.0]) <= TOL * 5.0)
    top = V[4][:, -1]
    assert np.allclose(np.abs(top), [0.0, 0.0, 1.0], rtol=0, atol=TOL)


def test_only_the_lower_triangle_is_read(eigh):
    A = random_symmetric(50, seed=2)
    garbage = A.copy()
    iu = np.triu_indices(3, 1)
    garbage[:, iu[0], iu[1]] = 1e30
    w, V = eigh(A, vectors=True)
    wg, Vg = eigh(garbage, vectors=True)
    assert np.array_equal(w, wg) and np.array_equal(V, Vg)


def test_not_finite_matrices_give_nan_and_leave_the_others_alone(eigh):
    A = random_symmetric(6, seed=3)
    bad = A.copy()
    bad[2, 1, 0] = np.nan
    bad[4, 2, 2] = np.inf
    w, V = eigh(A, vectors=True)
    wb, Vb = eigh(bad, vectors=True)
    assert np.isnan(wb[[2, 4]]).all() and np.isnan(Vb[[2, 4]]).all()
    keep = [0, 1, 3, 5]
    assert np.array_equal(wb[keep], w[keep]) and np.array_equal(Vb[keep], V[keep])


def test_numpy_backend_gives_lapacks_bits():
    A = random_symmetric(100, seed=4)
    w, V = _backends._module("numpy").eigh_3x3(A, vectors=True)
    assert np.array_equal(w, np.linalg.eigvalsh(A))
    assert np.array_equal(V, np.linalg.eigh(A)[1])


def test_a_result_does_not_depend_on_the_batch(eigh):
    A = random_symmetric(300, seed=5)
    w, V = eigh(A, vectors=True)
    w1, V1 = eigh(A[17:18], vectors=True)
    assert np.array_equal(w1[0], w[17]) and np.array_equal(V1[0], V[17])


def test_a_matrix_gives_the_same_bits_at_any_place_among_any_others(eigh):
    """The kernel works on tiles of matrices in lockstep: a matrix's result must not depend on
    its place in the tile or on its companions (ones that converge later, a NaN one)."""
    A = random_symmetric(300, seed=6)
    one = A[5].copy()
    w1, V1 = eigh(one[None], vectors=True)
    mixed = A.copy()
    mixed[[0, 63, 64, 130, 299]] = one
    mixed[1, 0, 0] = np.nan
    w, V = eigh(mixed, vectors=True)
    for i in (0, 63, 64, 130, 299):
        assert np.array_equal(w[i], w1[0]) and np.array_equal(V[i], V1[0])
