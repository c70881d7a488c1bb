"""transforms: elementary ops, rotation vectors, inverse, adjoint and wrench map, checked against
scipy's Rotation, hand-derived values and the rigid-body velocity / moment formulas."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from pkmstiff import transforms as tf

from helpers import HYPOTHESIS, random_rigid, random_rotation, rigid

SEEDS = st.integers(0, 2**32 - 1)


@pytest.mark.parametrize("axis", range(6))
def test_elementary_matches_scipy_and_translation(axis):
    values = np.array([-2.0, -0.3, 0.0, 0.7, 3.0])
    T = tf.elementary(axis, values)
    assert T.shape == (5, 4, 4)
    for v, Tk in zip(values, T):
        expected = np.eye(4)
        if axis < 3:
            expected[axis, 3] = v
        else:
            expected[:3, :3] = Rotation.from_euler("xyz"[axis - 3], v).as_matrix()
        # entries are single sin/cos values (or copies) of size <= 3: a few ulps; 1e-15 = 4.5 EPS
        np.testing.assert_allclose(Tk, expected, atol=1e-15)


def test_elementary_rotation_hand_values():
    # a quarter turn about z takes x to y and y to -x (right-hand rule); entries are cos, sin of
    # pi/2 (cos(pi/2) = 6.1e-17 in float64, any libm or SIMD gives it to an ulp): atol 4.5 EPS
    T = tf.elementary(5, np.pi / 2)
    np.testing.assert_allclose(T[:3, :3] @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(T[:3, :3] @ [0, 1, 0], [-1, 0, 0], atol=1e-15)
    # about x: y -> z; about y: z -> x
    np.testing.assert_allclose(tf.elementary(3, np.pi / 2)[:3, :3] @ [0, 1, 0], [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(tf.elementary(4, np.pi / 2)[:3, :3] @ [0, 0, 1], [1, 0, 0], atol=1e-15)


def test_axis_names():
    assert [tf.axis_index(a) for a in ("tx", "ty", "tz", "rx", "ry", "rz")] == list(range(6))
    assert [tf.is_prismatic(i) for i in range(6)] == [True] * 3 + [False] * 3
    with pytest.raises(ValueError, match="unknown axis 'qx'"):
        tf.axis_index("qx")


def test_identity_shape():
    I = tf.identity((2, 3))
    assert I.shape == (2, 3, 4, 4)
    np.testing.assert_array_equal(I[1, 2], np.eye(4))


@HYPOTHESIS
@given(SEEDS)
def test_skew_is_cross_product(seed):
    rng = np.random.default_rng(seed)
    a, b = rng.normal(size=(2, 4, 3))
    # two products per entry of O(1) normal numbers: round-off ~ 1e-15, 1e-12 leaves 1000x
    np.testing.assert_allclose(np.einsum("nij,nj->ni", tf.skew(a), b), np.cross(a, b), atol=1e-12)


@HYPOTHESIS
@given(SEEDS)
def test_rotvec_round_trip_against_scipy(seed):
    rng = np.random.default_rng(seed)
    r = rng.normal(size=(2, 3, 3))
    r *= (rng.uniform(0, np.pi - 1e-3, (2, 3)) / np.linalg.norm(r, axis=-1))[..., None]
    R = tf.matrix_from_rotvec(r)
    assert R.shape == (2, 3, 3, 3)
    # exp map: O(1) entries from sin/cos of |r| <= pi, a few ulps each (1e-14 = 45 EPS); the log map
    # back is conditioned ~ |r| / (2 sin|r|) <= 1.6e3 for |r| <= pi - 1e-3: 1e-10 >> 1.6e3 * 45 EPS
    np.testing.assert_allclose(R, Rotation.from_rotvec(r.reshape(-1, 3)).as_matrix().reshape(R.shape),
                               atol=1e-14)
    np.testing.assert_allclose(tf.rotvec_from_matrix(R), r, atol=1e-10)


@pytest.mark.parametrize("shape", [(3,), (1, 3), (4, 3), (2, 5, 3)])
def test_zero_rotations_are_scipys_identity_exactly(shape):
    """matrix_from_rotvec answers +0 rotation vectors without scipy (its import costs 0.4 s):
    the result must be scipy's, bit for bit (the identity); with a -0.0 too (scipy's signed
    zeros)."""
    r = np.zeros(shape)
    if len(shape) > 1:
        r[0, 0] = -0.0          # scipy keeps the sign in its off-diagonal zeros
    R = tf.matrix_from_rotvec(r)
    ref = Rotation.from_rotvec(r.reshape(-1, 3)).as_matrix().reshape(shape[:-1] + (3, 3))
    assert R.shape == ref.shape and R.tobytes() == ref.tobytes()
    R[..., 0, 0] = 2.0                      # a fresh array each call, not a shared identity
    assert tf.matrix_from_rotvec(r)[..., 0, 0].tolist() == ref[..., 0, 0].tolist()


def test_pose_matrix_broadcasts():
    p = np.arange(6.0).reshape(2, 3)
    r = np.array([0.0, 0.0, np.pi / 2])
    T = tf.pose_matrix(p, r)
    assert T.shape == (2, 4, 4)
    np.testing.assert_allclose(T[1, :3, 3], p[1])   # copied: rtol 1e-7 (default), exact in fact
    # rotation vector (0, 0, pi/2) through the exp map: O(1) entries to a few ulps (4.5 EPS)
    np.testing.assert_allclose(T[0, :3, :3] @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(tf.pose_matrix([1.0, 2.0, 3.0]), rigid(p=[1, 2, 3]))


@HYPOTHESIS
@given(SEEDS)
def test_inverse(seed):
    rng = np.random.default_rng(seed)
    T = np.stack([random_rigid(rng, 2.0) for _ in range(3)])
    # translations ~ N(0, 2^2) (|p| < ~10): products of a few O(10) terms, round-off ~ 1e-14;
    # np.linalg.inv of a 4x4 with cond ~ |p|^2 < ~100 adds ~ 100 EPS: 1e-12 leaves > 40x
    np.testing.assert_allclose(T @ tf.inverse(T), np.broadcast_to(np.eye(4), T.shape), atol=1e-12)
    np.testing.assert_allclose(tf.inverse(T), np.linalg.inv(T), atol=1e-12)


@HYPOTHESIS
@given(SEEDS)
def test_adjoint_is_the_rigid_body_velocity_map(seed):
    """A body's twist t_B = (v_B, w_B) in frame B (v_B: velocity of the body point at B's origin, in
    B coordinates). In frame A (T_AB = (R, p)): w_A = R w_B, and the body point at A's origin moves
    with v_A = R v_B + w_A x (0 - p), because the point at B's origin (A coordinates p) has velocity
    R v_B."""
    rng = np.random.default_rng(seed)
    T = random_rigid(rng, 2.0)
    R, p = T[:3, :3], T[:3, 3]
    tB = rng.normal(size=6)
    wA = R @ tB[3:]
    vA = R @ tB[:3] + np.cross(wA, -p)
    # the same few products of O(10) numbers in another order: round-off ~ 1e-14, 1e-12 is 100x
    np.testing.assert_allclose(tf.adjoint(T) @ tB, np.concatenate([vA, wA]), atol=1e-12)


@HYPOTHESIS
@given(SEEDS)
def test_adjoint_against_finite_difference_of_a_motion(seed):
    """Displace a body by G(s) in B coordinates (rotation exp(s w_B) about B's origin, translation
    s v_B), i.e. by T_AB G(s) T_AB^-1 in A coordinates; the finite-difference velocity of the body
    point at A's origin and the angular velocity, in A, are Ad(T_AB) t_B."""
    rng = np.random.default_rng(seed)
    T_AB = random_rigid(rng, 2.0)
    tB = rng.normal(size=6)
    h = 1e-6

    def motion(s):
        # rigid motion expressed in B: rotate about B's origin with w_B, translate with v_B
        G = rigid(Rotation.from_rotvec(s * tB[3:]).as_matrix(), s * tB[:3])
        return T_AB @ G @ np.linalg.inv(T_AB)   # the same displacement in A coordinates

    Dp, Dm = motion(h), motion(-h)
    # velocity of the body point at A's origin, and angular velocity, in A
    vA = (Dp[:3, 3] - Dm[:3, 3]) / (2 * h)
    wA = Rotation.from_matrix(Dp[:3, :3] @ Dm[:3, :3].T).as_rotvec() / (2 * h)
    # central difference, h = 1e-6: truncation h^2 |t|^3 |p| / 6 ~ 1e-11, cancellation
    # EPS |p| / h ~ 1e-9 (|p| ~ 10): atol 1e-6 leaves > 100x
    np.testing.assert_allclose(tf.adjoint(T_AB) @ tB, np.concatenate([vA, wA]), atol=1e-6)


@HYPOTHESIS
@given(SEEDS)
def test_adjoint_group_properties(seed):
    rng = np.random.default_rng(seed)
    T1, T2 = random_rigid(rng, 2.0), random_rigid(rng, 2.0)
    # 6x6 products / inverse of adjoints with entries ~ |p| < ~10 (cond(Ad) ~ |p|^2): round-off
    # ~ 100 * 100 EPS = 2e-12 at worst, 1e-10 leaves 50x
    np.testing.assert_allclose(tf.adjoint(T1 @ T2), tf.adjoint(T1) @ tf.adjoint(T2), atol=1e-10)
    np.testing.assert_allclose(tf.adjoint(tf.inverse(T1)), np.linalg.inv(tf.adjoint(T1)), atol=1e-10)
    np.testing.assert_allclose(tf.adjoint(np.eye(4)), np.eye(6))


@HYPOTHESIS
@given(SEEDS)
def test_wrench_transform_moment_formula_and_power(seed):
    """Force f_B, moment m_B (about B's origin) in B: in A, f_A = R f_B and the moment about A's
    origin is m_A = R m_B + p x f_A. The power w . t is frame independent."""
    rng = np.random.default_rng(seed)
    T = random_rigid(rng, 2.0)
    R, p = T[:3, :3], T[:3, 3]
    wB, tB = rng.normal(size=(2, 6))
    fA = R @ wB[:3]
    mA = R @ wB[3:] + np.cross(p, fA)
    W = tf.wrench_transform(T)
    # as for the adjoint: O(10) entries, round-off ~ 1e-14 for the products (1e-12) and ~ 2e-12
    # for the power (a 6-term sum of O(100) products) and the 6x6 inverse (1e-10)
    np.testing.assert_allclose(W @ wB, np.concatenate([fA, mA]), atol=1e-12)
    np.testing.assert_allclose((W @ wB) @ (tf.adjoint(T) @ tB), wB @ tB, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(W, np.linalg.inv(tf.adjoint(T)).T, atol=1e-10)


def test_batched_adjoint_and_wrench_transform():
    rng = np.random.default_rng(3)
    T = np.stack([random_rigid(rng) for _ in range(6)]).reshape(2, 3, 4, 4)
    A, W = tf.adjoint(T), tf.wrench_transform(T)
    assert A.shape == W.shape == (2, 3, 6, 6)
    # the batch is computed elementwise like the single transform: identical up to rtol 1e-7
    np.testing.assert_allclose(A[1, 2], tf.adjoint(T[1, 2]))
    np.testing.assert_allclose(W[0, 1], tf.wrench_transform(T[0, 1]))


def test_random_rotation_helper_is_a_rotation():
    R = random_rotation(np.random.default_rng(0))
    # scipy's quaternion -> matrix is orthogonal to a few ulps; 1e-12 and approx's 1e-6 are loose
    # bounds (a non-rotation would be off by O(1))
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
