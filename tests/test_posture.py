"""Inverse kinematics (posture.py): round trips checked with an independent matrix-product FK,
closed-form leg lengths of the 6-UPS, batch shapes, and the unreachable-pose error."""

import numpy as np
import pytest

import pkmstiff
from pkmstiff import UnreachablePoseError
from pkmstiff.model import ChainBuilder
from pkmstiff.robot import Robot
from pkmstiff.posture import check_round_trip, solve_posture
from pkmstiff.transforms import matrix_from_rotvec

from helpers import (EXAMPLES, eps_tol, fk_reference, gosselin_stiffness, orthoglide_x_geometry,
                     random_rigid, random_spring_stiffness, rotation_log, ups_geometry)


@pytest.fixture(autouse=True)
def _on_every_backend(every_backend):
    """Every test of this module runs on the numba kernels and on the pure-numpy path."""



@pytest.fixture(scope="module")
def orthoglide():
    return pkmstiff.load(EXAMPLES / "orthoglide_3puu.yaml")


@pytest.fixture(scope="module")
def hexapod():
    return pkmstiff.load(EXAMPLES / "gough_stewart_6ups.yaml")


def assert_fk_reaches(robot, posture, atol_rel=1e-9):
    """Every chain's tool frame, computed here as a product of matrices, is the requested pose.

    The IK stops at a residual |(dp, L dphi)| <= 1e-10 L, so the position is off by <= 1e-10 L and
    the rotation by <= 1e-10 rad; atol_rel = 1e-9 leaves 10x (the reference FK's round-off,
    ~ EPS |p| ~ 1e-13, is negligible)."""
    L = robot.length_scale
    R = matrix_from_rotvec(posture.rotation)
    for chain, x in zip(robot.chains, posture.variables):
        T = fk_reference(chain, x)
        np.testing.assert_allclose(T[:, :3, 3], posture.position, atol=atol_rel * L)
        np.testing.assert_allclose(rotation_log(R @ np.swapaxes(T[:, :3, :3], 1, 2)), 0.0,
                                   atol=atol_rel)


def test_orthoglide_round_trip_random_positions(orthoglide):
    rng = np.random.default_rng(1)
    p = rng.uniform(-100, 100, (40, 3))
    post = orthoglide.posture(p)
    assert post.reachable.all()
    # the IK's stated stopping tolerance; check_round_trip recomputes the residual from the
    # returned (angle-wrapped) variables, which adds round-off ~ EPS |p| (~ 1e-13 L)
    tol = 1e-10 * orthoglide.length_scale
    assert np.all(post.residual <= tol)
    assert np.all(check_round_trip(post) <= tol + eps_tol() * orthoglide.length_scale)
    assert_fk_reaches(orthoglide, post)
    # springs are at zero in the rigid model, revolute values wrapped to (-pi, pi]
    for chain, x in zip(orthoglide.chains, post.variables):
        np.testing.assert_array_equal(x[:, chain.theta], 0.0)
        rev = x[:, ~chain.var_prismatic]
        assert np.all((rev > -np.pi) & (rev <= np.pi))


def test_orthoglide_actuator_positions_closed_form(orthoglide):
    """The x chain, read from the file: base Tz(h), carriage (q, 0, h), foot arm Rz(180deg) Tx(f)
    back along the actuator axis to (q - f, 0, h), then Rz(180deg) Tz(-h) to the first U joint at
    (q - f, 0, 0) with the frame's orientation restored; the U-U leg of length L (q3 = -q2, q4 = -q1
    keep the platform's orientation) and the platform offset a along e_x reach
    p = (q - f + a + L u_x, L u_y, L u_z), so on the neutral branch (u_x > 0)
    q = p_x - a - sqrt(L^2 - p_y^2 - p_z^2) + f."""
    g = orthoglide_x_geometry(EXAMPLES / "orthoglide_3puu.yaml")
    assert g["offset"] == g["base_tz"]  # the foot's rigid offset cancels the base's
    f, a, L = g["foot"], g["platform"], g["leg"]

    def closed_form(px, py, pz):
        return px - a - np.sqrt(L**2 - py**2 - pz**2) + f

    rng = np.random.default_rng(4)
    p = rng.uniform(-100, 100, (10, 3))
    post = orthoglide.posture(p)
    # the IK stops at a residual of 1e-10 L (length units); q's gradient (1, p_y/s, p_z/s),
    # s = sqrt(L^2 - p_y^2 - p_z^2), has norm below 1.2 here, so q is good to ~1.2e-10 L: an absolute
    # tolerance (q can be small, so not a relative one) of 3e-10 L leaves margin
    atol = 3e-10 * orthoglide.length_scale
    np.testing.assert_allclose(post.actuated("x")[:, 0], closed_form(p[:, 0], p[:, 1], p[:, 2]),
                               rtol=0, atol=atol)
    # the y and z chains are the x chain after the cyclic map x -> y -> z -> x
    np.testing.assert_allclose(post.actuated("y")[:, 0], closed_form(p[:, 1], p[:, 2], p[:, 0]),
                               rtol=0, atol=atol)
    np.testing.assert_allclose(post.actuated(2)[:, 0], closed_form(p[:, 2], p[:, 0], p[:, 1]),
                               rtol=0, atol=atol)


def test_hexapod_round_trip_and_leg_lengths(hexapod):
    """6-UPS: the actuated coordinate of leg i is |p + R a_i - b_i| (closed-form IK)."""
    rng = np.random.default_rng(2)
    n = 30
    p = np.array([0, 0, 700.0]) + rng.uniform(-80, 80, (n, 3))
    r = rng.uniform(-0.2, 0.2, (n, 3))
    post = hexapod.posture(p, r)
    # stated IK tolerance 1e-10 L, plus the recomputation's round-off (~ EPS |p|, |p| ~ L)
    L = hexapod.length_scale
    assert np.all(check_round_trip(post) <= 1e-10 * L + eps_tol() * L)
    assert_fk_reaches(hexapod, post)
    b, a = np.array([ups_geometry(c) for c in hexapod.chains]).transpose(1, 0, 2)
    for i in range(n):
        _, _, lengths = gosselin_stiffness(b, a, np.ones(6), p[i], matrix_from_rotvec(r[i]))
        got = np.array([post.actuated(c.name)[i, 0] for c in hexapod.chains])
        # leg length l = |p + R a - b|: a pose error (dp, dphi) changes it by n . (dp + dphi x R a)
        # <= sqrt(1 + |a|^2 / L^2) |(dp, L dphi)| (Cauchy-Schwarz), and the IK's residual is
        # <= 1e-10 L. (rtol=1e-10 on l ~ 700 relied on the IK stopping well below its tolerance.)
        atol = np.sqrt(1 + (np.linalg.norm(a, axis=1).max() / L) ** 2) * 1e-10 * L
        np.testing.assert_allclose(got, lengths, rtol=0, atol=atol)


@pytest.mark.parametrize("seed", range(6))
def test_general_chain_ik_round_trip(seed):
    """A random chain with six single-axis joints (actuated and passive, generic axes) and springs:
    take a pose from the reference FK at random joint values, solve from nearby starting values."""
    rng = np.random.default_rng(seed)
    x0 = rng.uniform(-1.0, 1.0, 6)
    start = x0 + rng.uniform(-0.15, 0.15, 6)
    b = ChainBuilder("g", base=random_rigid(rng))
    for k in range(6):
        axis = str(rng.choice(["tx", "ty", "tz", "rx", "ry", "rz"]))
        if k % 2:
            b.passive(axis, initial=start[k])
        else:
            b.actuator(axis, stiffness=1.0, initial=start[k])
        if k == 2:
            b.spring("s", random_spring_stiffness(rng))
        b.fixed(random_rigid(rng))
    chain = b.build()
    x = np.zeros(chain.n_vars)
    x[chain.ik_unknowns] = x0
    T = fk_reference(chain, x)[0]
    robot = Robot("g", (chain,))
    post = robot.posture(T[:3, 3], rotation_log(T[:3, :3]))
    assert post.reachable.all()
    # stated IK tolerance plus the recomputation's round-off, as above
    L = robot.length_scale
    assert check_round_trip(post)[0] <= 1e-10 * L + eps_tol() * max(L, np.abs(T[:3, 3]).max())
    assert_fk_reaches(robot, post)


@pytest.mark.parametrize("shape", [(), (4,), (2, 3)])
def test_batch_shapes_and_single_equals_batch_element(orthoglide, shape):
    rng = np.random.default_rng(len(shape))
    p = rng.uniform(-80, 80, shape + (3,))
    post = orthoglide.posture(p)
    assert post.batch_shape == shape
    assert len(post) == int(np.prod(shape))
    assert post.actuated("x").shape == shape + (1,)
    assert post.passive("y").shape == shape + (4,)
    res = orthoglide.stiffness(post)
    assert res.stiffness.shape == shape + (6, 6)
    assert res.compliance.shape == shape + (6, 6)
    assert res.rank.shape == shape and res.singular.shape == shape
    idx = tuple(s - 1 for s in shape)   # the last element of the batch
    single = orthoglide.posture(p[idx])
    assert single.batch_shape == ()
    # batch-size independent by design (per-posture damping and stopping, elementwise arithmetic):
    # equal in practice. The bounds allow the one thing a different loop could change, the
    # iterate at which the IK stops: variables within the IK tolerance 1e-10 L mapped through
    # |dq/dp| (1 for the actuators, ~ 1/leg = 1/310 mm for the joint angles: 2e-10 rad); the
    # stiffness, a smooth function of the variables with relative sensitivity ~ L/leg ~ 2, to
    # ~ 1e-9 of its largest entry
    np.testing.assert_allclose(post.actuated("z")[idx], single.actuated("z"), rtol=0,
                               atol=1e-10 * orthoglide.length_scale)
    np.testing.assert_allclose(post.passive("x")[idx], single.passive("x"), rtol=0, atol=1e-9)
    res1 = orthoglide.stiffness(single)
    np.testing.assert_allclose(res.stiffness[idx], res1.stiffness, rtol=1e-9,
                               atol=1e-9 * np.abs(res1.stiffness).max())
    np.testing.assert_allclose(res.compliance[idx], res1.compliance, rtol=1e-9,
                               atol=1e-9 * np.abs(res1.compliance).max())


def test_rotation_broadcasts_against_positions(hexapod):
    p = np.array([[0, 0, 700.0], [20, 10, 690.0]])
    r = np.array([0.05, 0.0, -0.1])
    post = hexapod.posture(p, r)
    assert post.batch_shape == (2,)
    np.testing.assert_allclose(post.rotation, np.broadcast_to(r, (2, 3)))   # a copy
    one = hexapod.posture(p[1], r)
    # batch-size independent (equal in practice); bound: the IK tolerance, as leg lengths above
    np.testing.assert_allclose(post.actuated("leg3")[1], one.actuated("leg3"), rtol=0,
                               atol=2e-10 * hexapod.length_scale)


def test_initial_values_option(hexapod):
    p0, p1 = np.array([0, 0, 700.0]), np.array([3.0, -2.0, 702.0])
    near = hexapod.posture(p0)
    warm = hexapod.posture(p1, initial={c.name: x[0] for c, x in zip(hexapod.chains, near.variables)})
    cold = hexapod.posture(p1)
    assert np.all(warm.iterations <= cold.iterations)
    # two IK runs from different starts stop at different iterates: each within 1e-10 L of the
    # pose (|(dp, L dphi)| <= 1e-10 L), i.e. lengths within 2e-10 L = 1.6e-7 mm of each other
    # and joint angles within ~ 2e-10 L (1/L + 1/leg) ~ 5e-10 rad (legs ~ 700 mm): atol 1e-8
    # (20x) for the angles; the lengths need a bound in length units (1e-8 mm relied on both runs
    # stopping far below the tolerance)
    for chain, xa, xb in zip(hexapod.chains, warm.variables, cold.variables):
        lin = chain.var_prismatic
        np.testing.assert_allclose(xa[:, lin], xb[:, lin], rtol=0,
                                   atol=2e-10 * hexapod.length_scale)
        np.testing.assert_allclose(xa[:, ~lin], xb[:, ~lin], rtol=0, atol=1e-8)


def test_unreachable_position_names_chain_and_residual(orthoglide):
    """(2000, 0, 0): the x chain slides its carriage there, but the y and z legs (310.25 mm) cannot
    span 2000 mm from their rails; the y chain is tried first."""
    with pytest.raises(UnreachablePoseError) as exc:
        orthoglide.posture([2000.0, 0.0, 0.0])
    err = exc.value
    assert err.chain == "y"
    msg = str(err)
    assert "chain 'y'" in msg and "cannot reach" in msg and "residual" in msg
    assert "(2000, 0, 0)" in msg
    tol = 1e-10 * orthoglide.length_scale
    assert np.all(err.residual > tol)
    assert f"{err.residual[0]:.4g}" in msg
    assert isinstance(err, pkmstiff.ConvergenceError)


def test_unreachable_rotation(orthoglide):
    """The Orthoglide is a translational robot: a generic platform rotation is out of reach."""
    with pytest.raises(UnreachablePoseError) as exc:
        orthoglide.posture([0.0, 0.0, 0.0], [0.1, -0.2, 0.05])
    assert exc.value.chain in ("x", "y", "z")
    assert f"chain '{exc.value.chain}'" in str(exc.value)


def test_mark_unreachable(orthoglide):
    p = np.array([[0.0, 0, 0], [2000.0, 0, 0], [10.0, 20, 30]])
    post = orthoglide.posture(p, on_unreachable="mark")
    np.testing.assert_array_equal(post.reachable, [True, False, True])
    tol = 1e-10 * orthoglide.length_scale
    assert post.residual[1, 1] > tol and post.residual[1, 2] > tol
    assert np.all(post.residual[[0, 2]] <= tol)
    assert all(np.isfinite(x).all() for x in post.variables)
    good = orthoglide.posture(p[[0, 2]])
    # batch-size independent (equal in practice); bound: two IK solutions within 1e-10 L each of
    # the pose differ by <= 2e-10 L = 1.3e-7 mm in the carriage position (gradient 1) and by
    # ~ 2e-10 L / 310 mm ~ 4e-10 rad in the angles
    for chain, xa, xb in zip(orthoglide.chains, post.variables, good.variables):
        lin = chain.var_prismatic
        np.testing.assert_allclose(xa[[0, 2]][:, lin], xb[:, lin], rtol=0,
                                   atol=2e-10 * orthoglide.length_scale)
        np.testing.assert_allclose(xa[[0, 2]][:, ~lin], xb[:, ~lin], rtol=0, atol=2e-9)


def test_bad_arguments(orthoglide):
    with pytest.raises(ValueError, match="on_unreachable"):
        orthoglide.posture([0, 0, 0], on_unreachable="ignore")
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 3\)"):
        orthoglide.posture([0, 0])
    with pytest.raises(ValueError, match="rotation"):
        orthoglide.posture([0, 0, 0], [0, 0])
    with pytest.raises(ValueError, match="finite"):
        orthoglide.posture([0, np.nan, 0])


def test_solve_posture_is_the_robot_method(orthoglide):
    a = solve_posture(orthoglide, [5.0, -5.0, 10.0])
    b = orthoglide.posture([5.0, -5.0, 10.0])
    for xa, xb in zip(a.variables, b.variables):
        np.testing.assert_array_equal(xa, xb)


def test_select_reachable_postures():
    import pkmstiff

    robot = pkmstiff.load(EXAMPLES / "orthoglide_3puu.yaml")
    points = np.array([[0.0, 0, 0], [900.0, 0, 0], [50.0, -20.0, 10.0]])
    posture = robot.posture(points, on_unreachable="mark")
    assert posture.reachable.tolist() == [True, False, True]
    ok = posture.select(posture.reachable)
    assert len(ok) == 2 and ok.batch_shape == (2,)
    K = robot.stiffness(ok).stiffness
    for k, p in zip(K, points[[0, 2]]):
        np.testing.assert_array_equal(k, robot.stiffness(robot.posture(p)).stiffness)
    assert len(posture.select([2])) == 1
