"""The fast (null-space / Cholesky, batch-last) path of the unloaded stiffness against the robust
bordered solve of eq. (9) (SVD of J_q), and the hand-over between them."""

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given

import pkmstiff
from helpers import HYPOTHESIS, random_chains, spanning_chains
from pkmstiff._backends import _soa
from pkmstiff.model import ChainBuilder
from pkmstiff.robot import Robot
from pkmstiff._backends.numpy import chain_stiffness_fast
from pkmstiff.stiffness import chain_stiffness
from pkmstiff.transforms import elementary

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def scaled(K, L):
    D = np.array([1, 1, 1, L, L, L.__float__()])
    return K / np.outer(D, D)


@HYPOTHESIS
@given(spanning_chains())
def test_fast_equals_bordered_on_random_chains(case):
    chain, x, _ = case
    L = 2.0
    Ks, ok = chain_stiffness_fast(chain, x[:, None], L)
    K_ref = scaled(chain_stiffness(chain, x[None], L).stiffness[0], L)
    # two solution methods (Schur form with Cholesky, bordered SVD solve) of the same system:
    # round-off EPS cond, cond < ~1e2 for these draws (measured <= 6e-15 over the draws); the
    # fast path only says ok with pivots above FAST_PIVOT_TOL = 1e-9 (cond < 1e9), and 1e-8
    # bounds its error for cond up to ~1e6 normwise
    if ok[0]:
        assert np.abs(Ks[:, :, 0] - K_ref).max() <= 1e-8 * max(1.0, np.abs(K_ref).max())


@HYPOTHESIS
@given(random_chains())
def test_fast_path_never_returns_garbage_silently(case):
    """Whatever the chain, where the fast path says ok it agrees with the robust solve."""
    chain, x = case
    L = 1.5
    Ks, ok = chain_stiffness_fast(chain, x[:, None], L)
    if not ok[0]:
        return
    try:
        K_ref = chain_stiffness(chain, x[None], L, check=True).stiffness[0]
    except pkmstiff.ChainRigidityError:
        raise AssertionError("fast path accepted a chain that does not span all twists")
    # as above, for any chain the fast path accepts (pivot ratio > 1e-9): its error is at most
    # ~ EPS / 1e-9 ~ 2e-7 relative in the worst accepted case; 1e-7 with the max(1, ...) floor
    # (measured <= 2e-15)
    assert np.abs(Ks[:, :, 0] - scaled(K_ref, L)).max() <= 1e-7 * max(1.0, np.abs(scaled(K_ref, L)).max())


def test_chain_singular_posture_is_handed_to_the_robust_path():
    """Two collinear passive revolute axes: J_q loses rank, the fast path declines, and the
    manipulator result equals the one with the redundant joint removed."""
    K6 = np.diag([1e4, 2e4, 3e4, 1e7, 2e7, 3e7])

    def robot(extra):
        b = ChainBuilder("c").spring("s", K6).fixed(elementary(0, 100.0)).passive("rz")
        if extra:
            b.passive("rz")  # collinear with the first: dependent
        return Robot("r", (b.fixed(elementary(0, 50.0)).build(),))

    r2, r1 = robot(True), robot(False)
    x2 = np.zeros((1, r2.chains[0].n_vars))
    _, ok = chain_stiffness_fast(r2.chains[0], x2.T, r2.length_scale)
    assert not ok[0]
    p2 = r2.posture([150.0, 0, 0])
    p1 = r1.posture([150.0, 0, 0])
    K2, K1 = r2.stiffness(p2).stiffness, r1.stiffness(p1).stiffness
    # diagonal springs and axis-aligned geometry: round-off only (measured ~ 1e-17 |K|); 1e-9
    # also absorbs the IK's 1e-10 L stopping tolerance of the two postures
    assert np.allclose(K2, K1, rtol=1e-9, atol=1e-9 * np.abs(K1).max())


@pytest.mark.parametrize("example", ["orthoglide_3puu.yaml", "orthoglide_3prpar.yaml"])
def test_orthoglide_batch_fast_and_robust_agree(example):
    """3-PRPaR: posture-dependent (parallelogram) springs through the fast path too."""
    robot = pkmstiff.load(EXAMPLES / example)
    rng = np.random.default_rng(4)
    posture = robot.posture(rng.uniform(-70, 120, (50, 3)))
    L = robot.length_scale
    for chain, x in zip(robot.chains, posture.variables):
        Ks, ok = chain_stiffness_fast(chain, np.ascontiguousarray(x.T), L)
        assert ok.all()
        K_ref = chain_stiffness(chain, x, L).stiffness
        ref = np.stack([scaled(k, L) for k in K_ref], axis=-1)
        # the same chain variables, two methods: round-off EPS cond(K_scaled) with cond ~ 5e3
        # for the Orthoglide chains, ~ 1e-12 (measured 4e-13); 1e-9 leaves > 1000x
        assert np.abs(Ks - ref).max() <= 1e-9 * np.abs(ref).max()


def test_chunk_size_does_not_change_a_bit():
    robot = pkmstiff.load(EXAMPLES / "orthoglide_3puu.yaml")
    rng = np.random.default_rng(5)
    posture = robot.posture(rng.uniform(-70, 120, (37, 3)))
    b = robot.stiffness(posture, chunk=1000)
    for chunk in (1, 2, 5):
        a = robot.stiffness(posture, chunk=chunk)
        assert np.array_equal(a.stiffness, b.stiffness)
        assert np.array_equal(a.compliance, b.compliance)
    # the inverse kinematics too: a batch of one gives the bits of the same pose in a batch
    points = posture.position
    one = np.concatenate([robot.posture(p[None]).variables[0] for p in points[:6]])
    assert np.array_equal(one, posture.variables[0][:6])


def test_soa_linear_algebra_against_numpy():
    rng = np.random.default_rng(0)
    M = rng.normal(size=(7, 6, 6))
    A = M @ np.swapaxes(M, 1, 2) + 0.1 * np.eye(6)
    At = np.moveaxis(A, 0, -1).copy()
    Lc, ratio = _soa.cholesky(At)
    # cond(A) <= 2e2 (eigenvalues of M M^T + 0.1, |M| ~ N(0, 1)): Cholesky, inverse and solve
    # are within ~ 100 cond EPS ~ 5e-12 of numpy's; np.allclose's defaults (rtol 1e-5, atol
    # 1e-8) are loose bounds (measured 2e-8 of them); the complement basis is orthonormal and
    # orthogonal to J to a few EPS |J| (atol 1e-12 = 4500 EPS)
    assert np.allclose(np.moveaxis(Lc, -1, 0), np.linalg.cholesky(A))
    assert (ratio > 0).all()
    assert np.allclose(np.moveaxis(_soa.spd_inverse(Lc), -1, 0), np.linalg.inv(A))
    B = rng.normal(size=(6, 3, 7))
    X = _soa.cho_solve(Lc, B)
    assert np.allclose(np.einsum("nij,jrn->irn", A, X), B)
    J = rng.normal(size=(6, 4, 7))
    Nc, rq = _soa.complement_basis(J)
    assert Nc.shape == (6, 2, 7) and (rq > 1e-3).all()
    assert np.allclose(np.einsum("ikn,ijn->kjn", Nc, J), 0.0, atol=1e-12)
    assert np.allclose(np.einsum("ikn,iln->kln", Nc, Nc), np.eye(2)[:, :, None], atol=1e-12)
    # a singular matrix is flagged
    S = At.copy()
    S[:, 0, :] = S[:, 1, :]
    S[0, :, :] = S[1, :, :]
    # an exactly singular matrix: its last pivot is round-off, |ratio| ~ EPS cond-free (measured
    # <= 2e-16), far below the 1e-9 = FAST_PIVOT_TOL used to decline (regular ones: >= 0.04)
    assert (_soa.cholesky(S)[1] < 1e-9).all()
