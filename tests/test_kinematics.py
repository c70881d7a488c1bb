"""Forward kinematics and analytic geometric Jacobians (kinematics.py) against an independent
matrix-product FK and central finite differences, on many random chains (hypothesis)."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from pkmstiff import _backends
from pkmstiff.kinematics import forward, jacobian, pose_error
from pkmstiff.model import ChainBuilder
from pkmstiff.transforms import elementary

from helpers import (HYPOTHESIS, fd_jacobian, fd_twist, fk_reference, random_chains, random_rigid,
                     rigid)


def library_fk(chain, x):
    return forward(chain, x).matrix


# -- the finite-difference helpers themselves, on cases with a known answer -----------------------
@pytest.mark.parametrize("s0", [0.4, 1.3, -2.0])
def test_fd_twist_known_answer_world_frame(s0):
    """Helix p(s) = (a cos s, a sin s, c s) with R(s) = Rz(s) Ry(s). The world angular velocity is
    e_z + Rz(s) e_y (not the body-frame one), the point velocity (-a sin s, a cos s, c)."""
    a, c = 1.5, 0.3

    def pose(d):
        s = s0 + d
        R = Rotation.from_euler("ZY", [s, s]).as_matrix()  # intrinsic: Rz(s) @ Ry(s)
        return np.array([a * np.cos(s), a * np.sin(s), c * s]), R

    expected = np.array([-a * np.sin(s0), a * np.cos(s0), c,
                         -np.sin(s0), np.cos(s0), 1.0])
    # central difference, h = 1e-6: truncation h^2 |p'''| / 6 ~ 3e-13, cancellation EPS |p| / h
    # ~ 4e-10 (|p| ~ 2): atol 1e-8 leaves 25x
    np.testing.assert_allclose(fd_twist(pose, 1e-6), expected, atol=1e-8)
    # it is not the body-frame angular velocity (this is what makes the check meaningful)
    R0 = pose(0.0)[1]
    assert not np.allclose(R0.T @ expected[3:], expected[3:], atol=1e-3)


@pytest.mark.parametrize("q", [0.0, 0.7, -2.5])
def test_fd_jacobian_known_answer(q):
    """One revolute joint about z followed by an arm of length 2: column (-2 sin q, 2 cos q, 0, 0, 0, 1)."""
    chain = ChainBuilder("r").passive("rz").fixed(rigid(p=[2.0, 0, 0])).build()
    expected = np.array([[-2 * np.sin(q)], [2 * np.cos(q)], [0], [0], [0], [1]])
    # as above (|p| = 2, h = 1e-6): cancellation ~ 4e-10, atol 1e-8
    np.testing.assert_allclose(fd_jacobian(chain, np.array([q])), expected, atol=1e-8)
    np.testing.assert_allclose(fd_jacobian(chain, np.array([q]), fk=library_fk), expected, atol=1e-8)


# -- forward kinematics -----------------------------------------------------------------------------
@HYPOTHESIS
@given(random_chains())
def test_forward_matches_matrix_product(data):
    chain, x = data
    frames = forward(chain, x)
    T = fk_reference(chain, x)[0]
    # <= 8 elements, O(1) rotations and translations ~ N(0, 0.5^2): products of <= 20 4x4
    # matrices with entries < ~5, round-off < ~ 20 * 5 EPS ~ 2e-14; 1e-12 leaves 50x
    np.testing.assert_allclose(frames.rotation[0], T[:3, :3], atol=1e-12)
    np.testing.assert_allclose(frames.position[0], T[:3, 3], atol=1e-12)
    np.testing.assert_allclose(frames.matrix[0], T, atol=1e-12)


def test_forward_of_a_hand_chain():
    """tx 1, rz 90deg (passive), tx 2: the tool is at (1, 2, 0) with its x axis along world y."""
    chain = ChainBuilder("h").fixed(elementary(0, 1.0)).passive("rz").fixed(elementary(0, 2.0)).build()
    f = forward(chain, [np.pi / 2])
    # entries 1, 2 and cos(pi/2) = 6e-17 times 2: a few ulps of O(1) values (1e-15 = 4.5 EPS)
    np.testing.assert_allclose(f.position[0], [1, 2, 0], atol=1e-15)
    np.testing.assert_allclose(f.rotation[0] @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(f.op_origin[0, 0], [1, 0, 0])
    np.testing.assert_allclose(f.op_axis[0, 0], [0, 0, 1])


def test_forward_rejects_wrong_shape():
    chain = ChainBuilder("bad").passive(["rz", "ry"]).build()
    with pytest.raises(ValueError, match="chain 'bad'.*\\(N, 2\\)"):
        forward(chain, np.zeros(3))


# -- analytic Jacobians against finite differences -------------------------------------------------
@HYPOTHESIS
@given(random_chains())
def test_jacobian_matches_finite_differences(data):
    """Every column (actuated, its spring, passive U/S entries, 6-dof and 1-dof springs, coupled
    parallelogram variables) against FD of the library's forward kinematics."""
    chain, x = data
    _, J = jacobian(chain, x)
    assert J.shape == (1, 6, chain.n_vars)
    J_fd = fd_jacobian(chain, x, 1e-6, fk=library_fk)
    # central difference, h = 1e-6: cancellation EPS |T| / h ~ 1e-9 (|T| < ~5), truncation
    # h^2 |J|^3 / 6 ~ 1e-12 |J|^3; 1e-6 (1 + |J|) leaves > 100x (a wrong column is off by O(|J|))
    np.testing.assert_allclose(J[0], J_fd, atol=1e-6 * (1 + np.abs(J_fd).max()))


@HYPOTHESIS
@given(random_chains(kinds=("passive", "spring", "fixed"), min_size=3, max_size=6))
def test_jacobian_matches_finite_differences_of_reference_fk(data):
    chain, x = data
    _, J = jacobian(chain, x)
    # as above (h = 1e-6): > 100x margin
    np.testing.assert_allclose(J[0], fd_jacobian(chain, x), atol=1e-6 * (1 + np.abs(J).max()))


@pytest.mark.parametrize("seed", range(3))
def test_jacobian_batch_equals_rows(seed):
    rng = np.random.default_rng(seed)
    b = ChainBuilder("b", base=random_rigid(rng)).actuator("tz", 3.0).fixed(random_rigid(rng))
    chain = b.passive(["rz", "ry"]).spring("s", np.eye(6)).fixed(random_rigid(rng)).passive(
        ["rx", "ry", "rz"]).spring1("ty", 2.0).build(tool=random_rigid(rng))
    X = rng.uniform(-1, 1, (5, chain.n_vars))
    frames, J = jacobian(chain, X)
    assert J.shape == (5, 6, chain.n_vars)
    for n in range(5):
        f1, J1 = jacobian(chain, X[n])
        # the same arithmetic per row (batch-size independent by design): round-off-sized at most
        # (O(1) entries, ~ 1e-15), 1e-12 leaves 1000x
        np.testing.assert_allclose(J[n], J1[0], atol=1e-12)
        np.testing.assert_allclose(frames.position[n], f1.position[0], atol=1e-12)


@pytest.mark.parametrize("q1,q2", [(0.0, 0.0), (0.3, 1.1), (-2.0, 0.5)])
def test_planar_2r_closed_form(q1, q2):
    """Planar 2R arm (l1, l2): J = [[-l1 s1 - l2 s12, -l2 s12], [l1 c1 + l2 c12, l2 c12]], w_z = 1."""
    l1, l2 = 0.7, 0.4
    chain = (ChainBuilder("2r").passive("rz").fixed(elementary(0, l1)).passive("rz")
             .fixed(elementary(0, l2)).build())
    _, J = jacobian(chain, [q1, q2])
    s1, c1, s12, c12 = np.sin(q1), np.cos(q1), np.sin(q1 + q2), np.cos(q1 + q2)
    expected = np.zeros((6, 2))
    expected[0] = [-l1 * s1 - l2 * s12, -l2 * s12]
    expected[1] = [l1 * c1 + l2 * c12, l2 * c12]
    expected[5] = [1.0, 1.0]
    # O(1) entries from a few sin/cos and products: a few ulps; 1e-14 = 45 EPS
    np.testing.assert_allclose(J[0], expected, atol=1e-14)


def test_actuator_and_its_spring_share_a_column():
    """V_a(q0 + theta0): the actuated coordinate and its spring move the same op."""
    rng = np.random.default_rng(7)
    chain = (ChainBuilder("a", base=random_rigid(rng)).actuator("ry", 5.0).fixed(random_rigid(rng))
             .build())
    _, J = jacobian(chain, rng.uniform(-1, 1, chain.n_vars))
    # one column computed once and used twice: identical (default rtol 1e-7 is only a bound)
    np.testing.assert_allclose(J[0, :, chain.actuated[0]], J[0, :, chain.theta[0]])


def test_spring_columns_at_zero_are_the_spring_frame_axes():
    """A 6-dof spring at frame F (R_F, o_F): at theta = 0 its translation columns are (R_F e_k, 0),
    its rotation columns (R_F e_k x (p - o_F), R_F e_k)."""
    rng = np.random.default_rng(11)
    F, tool = random_rigid(rng), random_rigid(rng)
    chain = ChainBuilder("s", base=F).spring("s", np.eye(6)).build(tool=tool)
    _, J = jacobian(chain, np.zeros(6))
    R, o = F[:3, :3], F[:3, 3]
    p = (F @ tool)[:3, 3]
    # O(1) entries (translations ~ N(0, 0.5^2)), a couple of products each: 1e-14 = 45 EPS
    for k in range(3):
        np.testing.assert_allclose(J[0, :, k], np.concatenate([R[:, k], np.zeros(3)]), atol=1e-14)
        np.testing.assert_allclose(J[0, :, 3 + k], np.concatenate([np.cross(R[:, k], p - o), R[:, k]]),
                                   atol=1e-14)


def test_pose_error_hand_values():
    chain = ChainBuilder("e").passive("tx").build()
    frames = forward(chain, [0.0])
    target_R = Rotation.from_rotvec([0, 0, 0.3]).as_matrix()[None]
    e = pose_error(frames, np.array([[1.0, 2.0, 3.0]]), target_R)
    # exact differences and the log of Rz(0.3) (a few ulps of 0.3): 1e-15 = 18 ulps of 0.3
    np.testing.assert_allclose(e[0], [1, 2, 3, 0, 0, 0.3], atol=1e-15)
    frames = forward(chain, [1.0])  # now the tool is at (1, 0, 0)
    np.testing.assert_allclose(pose_error(frames, np.array([[1.0, 0, 0]]), np.eye(3)[None]),
                               np.zeros((1, 6)), atol=1e-15)


@HYPOTHESIS
@given(random_chains(), st.floats(1e-4, 1e-3))
def test_pose_error_is_first_order_twist(data, eps):
    """Target = FK at x + eps dx: pose_error ~= eps J dx (to second order in eps)."""
    chain, x = data
    rng = np.random.default_rng(0)
    dx = rng.uniform(-1, 1, chain.n_vars)
    frames, J = jacobian(chain, x)
    T = fk_reference(chain, x + eps * dx)
    e = pose_error(frames, T[:, :3, 3], T[:, :3, :3])[0]
    scale = 1 + np.abs(J).max()
    # Taylor remainder: |e - eps J dx| <= eps^2 / 2 |d2 pose / dx2| |dx|^2, |dx_k| <= 1 and the
    # second derivatives bounded by ~ scale^2 per variable pair; the factor 10 n_vars covers the
    # pairs' sum (n_vars^2 / 2 terms of mostly smaller size); round-off (~1e-15) is far below
    np.testing.assert_allclose(e, eps * J[0] @ dx, atol=10 * eps**2 * scale**2 * chain.n_vars)


@pytest.mark.skipif(not _backends._numba_available(), reason="numba not installed")
def test_kernel_rotation_vector_near_a_half_turn_against_scipy():
    """The kernels' rotation vector of a matrix (pkmstiff._backends._nb_core._rotvec) on angles
    within 1e-3 of pi, where it takes the axis from the symmetric part: the rotation it gives is
    the matrix's. Its axis comes from sqrt(1 + M_kk - M_ii - M_jj) >= 2/sqrt(3) (the largest
    diagonal) and the angle from atan2: each a few EPS, so the rebuilt O(1) matrix entries agree
    to a few EPS; 1e-13 (450 EPS) leaves a wide margin."""
    import numba

    from pkmstiff._backends import _nb_core

    @numba.njit
    def rotvec(M):
        out = np.zeros(6)
        _nb_core._rotvec(M, out)
        return out[3:]

    rng = np.random.default_rng(3)
    axes = rng.normal(size=(200, 3))
    axes /= np.linalg.norm(axes, axis=1)[:, None]
    angles = np.pi - rng.uniform(0.0, 1e-3, 200)
    angles[:5] = np.pi
    for a, t in zip(axes, angles):
        M = Rotation.from_rotvec(a * t).as_matrix()
        r = rotvec(np.ascontiguousarray(M))
        # the angle is atan2 of entries of M rounded to eps, the axis their ratios: a few eps
        # (the bound: 450 eps, for the axis's normalisation and scipy's own round-off)
        assert abs(np.linalg.norm(r) - t) <= 450 * np.finfo(float).eps
        assert np.abs(Rotation.from_rotvec(r).as_matrix() - M).max() <= 450 * np.finfo(float).eps
