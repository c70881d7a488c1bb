"""The Python API keeps its promise (issue 10, sections 3-5): rotations given as matrices or scipy
``Rotation`` objects, ambiguous shapes refused with a way out, no silently coerced parameters
(``steps=2.5``, unknown chains in ``initial``, a wrapped displacement), our :class:`InputError`
(also a ``ValueError``) for every bad argument, empty batches all the way through, and a batch
with a NaN row that names the row or, with ``on_unreachable="mark"``, solves the other rows exactly
as if they were alone.

Where a result is produced it is checked against an independent truth: the requested pose through
the matrix-product forward kinematics of ``helpers.fk_reference`` and scipy's rotations, or the
same rows computed alone (bit for bit, on both backends).
"""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import pkmstiff
from pkmstiff import InputError
from pkmstiff.loaded import MAX_ITER as LOADED_MAX_ITER
from pkmstiff.loaded import MAX_STEPS, chain_equilibrium, solve_loaded
from pkmstiff.model import ChainBuilder
from pkmstiff.robot import Robot
from pkmstiff.posture import MAX_ITER, chain_ik, solve_posture
from pkmstiff.stiffness import manipulator_stiffness

from helpers import EXAMPLES, fk_reference

#: float64 machine epsilon, the unit of the round-off tolerances below
EPS = float(np.finfo(float).eps)
ROBOTS = ("orthoglide_3puu", "orthoglide_3prpar", "gough_stewart_6ups", "serial_arm")


@pytest.fixture(scope="module")
def robots():
    return {name: pkmstiff.load(EXAMPLES / f"{name}.yaml") for name in ROBOTS}


@pytest.fixture(scope="module")
def arm(robots):
    return robots["serial_arm"]


@pytest.fixture(scope="module")
def hexapod(robots):
    return robots["gough_stewart_6ups"]


@pytest.fixture(scope="module")
def puu(robots):
    return robots["orthoglide_3puu"]


def hexapod_poses(n, seed=0):
    """n poses around the hexapod's home (0, 0, 700), well inside its workspace."""
    rng = np.random.default_rng(seed)
    return (np.array([0.0, 0.0, 700.0]) + rng.uniform(-30.0, 30.0, (n, 3)),
            rng.uniform(-0.1, 0.1, (n, 3)))


def assert_reaches(robot, posture, R_expected):
    """Every chain's tool frame (independent matrix-product FK) is at the posture's position with
    the rotation matrices R_expected (N, 3, 3). The IK stops at a residual |(dp, L dphi)| <= 1e-10 L
    (its default tolerance), so position errors are below 1e-10 L and rotation errors below
    1e-10 rad; twice that leaves room for the round-off of the two FK computations (~100 eps)."""
    L = robot.length_scale
    for chain, x in zip(robot.chains, posture.variables):
        T = fk_reference(chain, x)
        assert np.abs(T[:, :3, 3] - posture.position).max() <= 2e-10 * L
        err = Rotation.from_matrix(R_expected @ np.swapaxes(T[:, :3, :3], 1, 2)).magnitude()
        assert err.max() <= 2e-10


# == rotations: matrices, Rotation objects, ambiguous shapes ========================================
def test_identity_matrix_is_one_pose_not_three(arm):
    """The reported case: a (3, 3) rotation with a single position is one rotation matrix."""
    post = arm.posture([700.0, 100.0, 350.0], rotation=np.eye(3))
    assert post.batch_shape == () and len(post) == 1
    np.testing.assert_array_equal(post.rotation, np.zeros((1, 3)))
    plain = arm.posture([700.0, 100.0, 350.0])
    for a, b in zip(post.variables, plain.variables):
        np.testing.assert_array_equal(a, b)   # the same rotation vector in: the same IK


@pytest.mark.parametrize("form", ["matrix", "Rotation", "Rotation stacked"])
def test_rotation_forms_give_the_rotvec_posture(hexapod, every_backend, form):
    p, r = hexapod_poses(4, seed=1)
    R = Rotation.from_rotvec(r)
    rotation = {"matrix": R.as_matrix(), "Rotation": R, "Rotation stacked": R}[form]
    if form == "Rotation":   # one Rotation broadcast against the four positions
        rotation, R = R[0], Rotation.from_rotvec(np.tile(r[0], (4, 1)))
    post = hexapod.posture(p, rotation=rotation)
    assert post.batch_shape == (4,)
    # the rotation read is scipy's rotation vector of the matrix (a conversion accurate to a few
    # eps of the angle, here <= 0.18 rad)
    np.testing.assert_allclose(post.rotation, R.as_rotvec(), rtol=0, atol=16 * EPS)
    assert_reaches(hexapod, post, R.as_matrix())


def test_single_matrix_broadcast_to_positions_and_one_per_pose(hexapod):
    p, r = hexapod_poses(2, seed=2)
    R = Rotation.from_rotvec(r).as_matrix()
    per_pose = hexapod.posture(p, rotation=R)           # (2, 3, 3) with (2, 3): one matrix each
    assert per_pose.batch_shape == (2,)
    assert_reaches(hexapod, per_pose, R)
    grid = hexapod.posture(p[None], rotation=R[:, None])  # (2, 1, 3, 3) with (1, 2, 3): (2, 2)
    assert grid.batch_shape == (2, 2)
    assert_reaches(hexapod, grid, np.repeat(R, 2, axis=0))


def test_ambiguous_rotation_shape_is_an_error_with_the_way_out(hexapod):
    """Three positions (3, 3) and np.eye(3): one matrix for all, or three rotation vectors?"""
    p = np.array([0.0, 0.0, 700.0]) + np.array([[5.0, 0, 0], [0, 5.0, 0], [0, 0, 5.0]])
    with pytest.raises(InputError, match="ambiguous") as info:
        hexapod.posture(p, rotation=np.eye(3))
    assert "rotation_form" in str(info.value) and "Rotation" in str(info.value)
    assert info.value.argument == "rotation"
    as_matrix = hexapod.posture(p, rotation=np.eye(3), rotation_form="matrix")
    np.testing.assert_array_equal(as_matrix.rotation, np.zeros((3, 3)))
    np.testing.assert_array_equal(
        hexapod.posture(p, rotation=Rotation.from_matrix(np.eye(3))).rotation, np.zeros((3, 3)))
    small = 0.05 * np.eye(3)     # as rotation vectors: 0.05 rad about x, y and z in turn
    as_rotvec = hexapod.posture(p, rotation=small, rotation_form="rotvec")
    np.testing.assert_array_equal(as_rotvec.rotation, small)
    assert_reaches(hexapod, as_rotvec, Rotation.from_rotvec(small).as_matrix())


def test_three_rotation_vectors_for_three_poses_still_work(hexapod):
    """Per-pose rotation vectors of shape (3, 3) that are no rotation matrix read as rotvecs."""
    p, r = hexapod_poses(3, seed=3)
    post = hexapod.posture(p, r)
    np.testing.assert_array_equal(post.rotation, r)
    assert_reaches(hexapod, post, Rotation.from_rotvec(r).as_matrix())


def test_matrices_that_are_no_rotation_are_refused(hexapod):
    p = [0.0, 0.0, 700.0]
    with pytest.raises(InputError, match="not orthonormal"):
        hexapod.posture(p, rotation=1.001 * np.eye(3))
    with pytest.raises(InputError, match="determinant"):
        hexapod.posture(p, rotation=np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(InputError, match=r"batch index \(1,\)"):
        hexapod.posture([p, p], rotation=np.stack([np.eye(3), 2 * np.eye(3)]))
    # round-off is not an error: a defect of ~2e-12 is far below the IK's rotation resolution
    # (tol / L = 1e-10 rad), the default limit
    rough = np.eye(3) + 1e-12 * np.array([[0, 1, 0], [0, 0, 0], [0, 0, 0.0]])
    assert hexapod.posture(p, rotation=rough).batch_shape == ()
    with pytest.raises(InputError, match="rotation_form"):
        hexapod.posture(p, rotation=np.eye(3), rotation_form="quaternion")
    with pytest.raises(InputError, match="applies to arrays"):
        hexapod.posture(p, rotation=Rotation.identity(), rotation_form="matrix")
    with pytest.raises(InputError, match=r"\(\.\.\., 3, 3\)"):
        hexapod.posture(p, rotation=[0.0, 0.0, 0.0], rotation_form="matrix")


# == accepted although invalid ========================================================================
@pytest.mark.parametrize("steps", [2.5, 2.0, 0, -1, True, "3", None, MAX_STEPS + 1, 99999999])
def test_invalid_steps_are_input_errors(puu, steps):
    posture = puu.posture([0.0, 0.0, 0.0])
    with pytest.raises(InputError, match="steps") as info:
        puu.loaded(posture, wrench=[10.0, 0, 0, 0, 0, 0], steps=steps)
    assert info.value.argument == "steps"
    with pytest.raises(InputError, match="steps"):
        puu.loaded(posture, displacement=[0.01, 0, 0, 0, 0, 0], steps=steps)


def test_steps_limit_is_documented_and_numpy_integers_accepted(puu):
    assert MAX_STEPS == 10_000
    with pytest.raises(InputError, match=f"at most {MAX_STEPS}"):
        puu.loaded(puu.posture([0.0, 0.0, 0.0]), wrench=[1.0, 0, 0, 0, 0, 0], steps=MAX_STEPS + 1)
    res = puu.loaded(puu.posture([0.0, 0.0, 0.0]), wrench=[1.0, 0, 0, 0, 0, 0], steps=np.int64(2))
    assert [s.load_factor for s in res.curve] == [0.5, 1.0]


def test_initial_with_an_unknown_chain_is_an_error(puu):
    with pytest.raises(InputError, match="'nochain'") as info:
        puu.posture([0.0, 0.0, 0.0], initial={"nochain": [0.0]})
    msg = str(info.value)
    assert "'x', 'y', 'z'" in msg and info.value.argument == "initial"
    n = puu.chain("x").n_vars
    with pytest.raises(InputError, match=rf"initial\['x'\] must have shape \({n},\)"):
        puu.posture([0.0, 0.0, 0.0], initial={"x": np.zeros(n + 1)})
    with pytest.raises(InputError, match="finite"):
        puu.posture([0.0, 0.0, 0.0], initial={"x": np.full(n, np.nan)})
    with pytest.raises(InputError, match="dict"):
        puu.posture([0.0, 0.0, 0.0], initial=[np.zeros(n)])
    # the valid forms: one row for all, one row per pose
    single = puu.posture([0.0, 0.0, 0.0], initial={"x": puu.chain("x").initial})
    per_pose = puu.posture([[0.0, 0.0, 0.0]] * 2, initial={"x": np.tile(puu.chain("x").initial,
                                                                        (2, 1))})
    for a, b in zip(single.variables, per_pose.variables):
        np.testing.assert_array_equal(np.repeat(a, 2, axis=0), b)


@pytest.mark.parametrize("angle", [10.0, -4.0, 2 * np.pi + 0.5])
def test_prescribed_displacement_is_returned_as_given(arm, every_backend, angle):
    """A rotation vector longer than pi is a valid rotation; the result's displacement is the
    input exactly (not wrapped to -2.566 rad), and the equilibrium pose is exp([phi]x) R0."""
    post = arm.posture([700.0, 100.0, 350.0])
    d = np.array([0.1, 0.2, -0.1, 0.0, 0.0, angle])
    res = arm.loaded(post, displacement=d)
    np.testing.assert_array_equal(res.displacement, d)
    T = fk_reference(arm.chains[0], res.chains[0].variables)[0]
    R_expected = Rotation.from_rotvec(d[3:]).as_matrix() @ Rotation.from_rotvec(post.rotation[0]).as_matrix()
    # the equilibrium holds the tool frame at the target to the solver's tolerance tol * L =
    # 1e-10 * 1250 mm (rotations weighed by L): 2x leaves room for the FK round-off
    L = arm.length_scale
    assert np.abs(T[:3, 3] - (post.position[0] + d[:3])).max() <= 2e-10 * L
    assert Rotation.from_matrix(R_expected @ T[:3, :3].T).magnitude() <= 2e-10
    # the same pose asked for with the wrapped vector: the same mechanics (the wrenches agree to
    # the equilibrium solver's relative tolerance 1e-10 times the conditioning of the stiff arm's
    # springs, ~1e3 here; 1e-6 leaves a wide margin while a different pose would differ at O(1))
    wrapped = Rotation.from_rotvec(d[3:]).as_rotvec()
    res_w = arm.loaded(post, displacement=np.concatenate([d[:3], wrapped]))
    np.testing.assert_allclose(res.wrench, res_w.wrench, rtol=0,
                               atol=1e-6 * np.abs(res_w.wrench).max())


def test_prescribed_displacement_batch_round_trip(puu):
    """Per-posture displacements come back exactly; the wrench they need, prescribed, gives them
    back (to the equilibrium tolerance: 1e-10 relative of a 0.5 mm displacement; 1e-8 mm)."""
    post = puu.posture([[0.0, 0.0, 0.0], [20.0, -10.0, 5.0]])
    d = np.array([[0.5, 0.5, 0.5, 0, 0, 0], [-0.2, 0.1, 0.3, 0, 0, 0]])
    res = puu.loaded(post, displacement=d)
    np.testing.assert_array_equal(res.displacement, d)
    back = puu.loaded(post, wrench=res.wrench, steps=2)
    np.testing.assert_allclose(back.displacement, d, rtol=0, atol=1e-8)


# == section 4: our error types =======================================================================
BAD_CALLS = {
    "position shape": lambda r, p: r.posture([0.0, 0.0]),
    "position strings": lambda r, p: r.posture(["a", "b", "c"]),
    "position complex": lambda r, p: r.posture([1j, 0, 0]),
    "position huge int": lambda r, p: r.posture([10 ** 400, 0, 0]),
    "position ragged": lambda r, p: r.posture([[0, 0, 0], [0, 0]]),
    "rotation shape": lambda r, p: r.posture([0, 0, 0], [0.0, 0.0]),
    "rotation broadcast": lambda r, p: r.posture([[0, 0, 0]] * 2, [[0.0, 0, 0]] * 4),
    "on_unreachable": lambda r, p: r.posture([0, 0, 0], on_unreachable="ignore"),
    "robot": lambda r, p: solve_posture(None, [0, 0, 0]),
    "unknown option": lambda r, p: r.posture([0, 0, 0], tolerance=1e-6),
    "method": lambda r, p: r.loaded(p, displacement=[0.1, 0, 0, 0, 0, 0], method="bfgs"),
    "on_unstable": lambda r, p: r.loaded(p, wrench=[1.0, 0, 0, 0, 0, 0], on_unstable="ignore"),
    "wrench nan": lambda r, p: r.loaded(p, wrench=[np.nan, 0, 0, 0, 0, 0]),
    "wrench inf": lambda r, p: r.loaded(p, wrench=[0, 0, np.inf, 0, 0, 0]),
    "displacement nan": lambda r, p: r.loaded(p, displacement=[0, 0, 0, 0, np.nan, 0]),
    "displacement shape": lambda r, p: r.loaded(p, displacement=[1.0, 2.0]),
    "wrench rows": lambda r, p: r.loaded(p, wrench=np.zeros((3, 6))),
    "neither": lambda r, p: r.loaded(p),
    "both": lambda r, p: r.loaded(p, wrench=np.zeros(6), displacement=np.zeros(6)),
    "stiffness None": lambda r, p: r.stiffness(None),
    "loaded None": lambda r, p: r.loaded(None, wrench=np.zeros(6)),
    "stiffness array": lambda r, p: r.stiffness(np.zeros(3)),
    "chunk": lambda r, p: r.stiffness(p, chunk=0),
    "check": lambda r, p: r.stiffness(p, check="yes"),
    "chain name": lambda r, p: r.chain("nope"),
    "actuated chain": lambda r, p: p.actuated("nope"),
    "passive index": lambda r, p: p.passive(7),
    "select range": lambda r, p: p.select([5]),
    "select mask": lambda r, p: p.select([True, False]),
}


@pytest.mark.parametrize("case", sorted(BAD_CALLS))
def test_bad_arguments_raise_input_error(puu, case):
    posture = puu.posture([0.0, 0.0, 0.0])
    with pytest.raises(InputError) as info:
        BAD_CALLS[case](puu, posture)
    assert isinstance(info.value, ValueError)       # `except ValueError` keeps working
    assert info.value.argument is not None
    assert "Traceback" not in str(info.value) and len(str(info.value)) < 500


def test_posture_of_another_robot(robots):
    puu, prpar = robots["orthoglide_3puu"], robots["orthoglide_3prpar"]
    posture = puu.posture([0.0, 0.0, 0.0])
    with pytest.raises(InputError, match="another robot"):
        prpar.stiffness(posture)
    with pytest.raises(InputError, match="another robot"):
        prpar.loaded(posture, displacement=[0.1, 0, 0, 0, 0, 0])
    # the same geometry read again (e.g. a robot differing in stiffness only) is fine
    again = pkmstiff.load(EXAMPLES / "orthoglide_3puu.yaml")
    np.testing.assert_array_equal(again.stiffness(posture).stiffness,
                                  puu.stiffness(posture).stiffness)


@pytest.mark.parametrize("name", ROBOTS)
@pytest.mark.parametrize("shape", [(0,), (2, 0)])
def test_empty_batch_works_all_the_way(robots, every_backend, name, shape):
    """A batch of zero poses is a batch: empty results of the batch's shape everywhere."""
    robot = robots[name]
    post = robot.posture(np.zeros(shape + (3,)))
    assert post.batch_shape == shape and len(post) == 0
    res = robot.stiffness(post)
    assert res.stiffness.shape == shape + (6, 6) and res.compliance.shape == shape + (6, 6)
    assert res.rank.shape == shape and res.singular.shape == shape
    assert all(c.stiffness.shape == (0, 6, 6) for c in res.chains)
    for kw in ({"displacement": [0.1, 0, 0, 0, 0, 0]}, {"wrench": [1.0, 0, 0, 0, 0, 0], "steps": 3}):
        ld = robot.loaded(post, **kw)
        assert ld.displacement.shape == shape + (6,) and ld.wrench.shape == shape + (6,)
        assert ld.stiffness.shape == shape + (6, 6) and ld.compliance.shape == shape + (6, 6)
        assert ld.stable.shape == shape and ld.min_eigenvalue.shape == shape
        assert ld.iterations.shape == shape and ld.residual.shape == shape
        assert [c.variables.shape for c in ld.chains] == [(0, c.n_vars) for c in robot.chains]
        if "wrench" in kw:
            assert [s.load_factor for s in ld.curve] == [1 / 3, 2 / 3, 1.0]
            assert all(s.displacement.shape == shape + (6,) for s in ld.curve)
        else:
            assert ld.curve is None


def test_nan_row_is_named(hexapod):
    p, r = hexapod_poses(5)
    p[3, 1] = np.nan
    with pytest.raises(InputError, match=r"pose row 3 is not finite: position \(.*nan") as info:
        hexapod.posture(p, r)
    assert list(info.value.rows) == [3] and "on_unreachable='mark'" in str(info.value)
    grid = np.array(p).reshape(5, 1, 3).repeat(2, axis=1)    # (5, 2): row 3 -> flat rows 6, 7
    with pytest.raises(InputError, match=r"pose row 6 \(index \(3, 0\)"):
        hexapod.posture(grid, r[:, None])


def test_marked_nan_rows_leave_the_others_identical(hexapod, every_backend):
    """With "mark", non-finite poses are marked unreachable and every other pose's posture,
    stiffness and loaded result are bit for bit those computed without them (as a batch and one
    pose at a time)."""
    p, r = hexapod_poses(6, seed=4)
    p[2, 1] = np.nan
    r[4, 0] = np.inf
    post = hexapod.posture(p, r, on_unreachable="mark")
    ok = np.array([True, True, False, True, False, True])
    np.testing.assert_array_equal(post.reachable, ok)
    assert np.all(np.isinf(post.residual[~ok])) and np.all(np.isfinite(post.residual[ok]))
    assert all(np.isfinite(x).all() for x in post.variables)
    batch = hexapod.posture(p[ok], r[ok])
    for a, b in zip(post.variables, batch.variables):
        np.testing.assert_array_equal(a[ok], b)
    stiff = hexapod.stiffness(post.select(post.reachable)).stiffness
    wrench = [100.0, -50.0, 200.0, 1e3, 0.0, -2e3]
    loaded = hexapod.loaded(post.select(post.reachable), wrench=wrench, steps=2)
    for j, i in enumerate(np.flatnonzero(ok)):
        alone = hexapod.posture(p[i], r[i])
        for a, b in zip(post.variables, alone.variables):
            np.testing.assert_array_equal(a[i], b[0])
        np.testing.assert_array_equal(stiff[j], hexapod.stiffness(alone).stiffness)
        one = hexapod.loaded(alone, wrench=wrench, steps=2)
        np.testing.assert_array_equal(loaded.displacement[j], one.displacement)
        np.testing.assert_array_equal(loaded.stiffness[j], one.stiffness)
    with pytest.raises(pkmstiff.SingularStiffnessError, match="unreachable"):
        hexapod.stiffness(post)


@pytest.mark.parametrize("value", [-1, 0, np.nan, np.inf, "1e-3", True, 1e-300])
def test_invalid_tolerances_are_input_errors(puu, value):
    with pytest.raises(InputError, match="tol") as info:
        puu.posture([10.0, 0.0, 0.0], tol=value)
    assert info.value.argument == "tol"
    posture = puu.posture([0.0, 0.0, 0.0])
    for kw in ({"wrench": [1.0, 0, 0, 0, 0, 0]}, {"displacement": [0.1, 0, 0, 0, 0, 0]}):
        with pytest.raises(InputError, match="tol"):
            puu.loaded(posture, tol=value, **kw)
    with pytest.raises(InputError, match="relative tolerance"):
        puu.loaded(posture, wrench=[1.0, 0, 0, 0, 0, 0], tol=0.5)


@pytest.mark.parametrize("value", [0, -3, 2.5, 2.0, "10", True, MAX_ITER + 1])
def test_invalid_iteration_limits_are_input_errors(puu, value):
    with pytest.raises(InputError, match="max_iter") as info:
        puu.posture([10.0, 0.0, 0.0], max_iter=value)
    assert info.value.argument == "max_iter"
    posture = puu.posture([0.0, 0.0, 0.0])
    assert LOADED_MAX_ITER == MAX_ITER
    for kw in ({"wrench": [1.0, 0, 0, 0, 0, 0]}, {"displacement": [0.1, 0, 0, 0, 0, 0]}):
        for method in ("newton", "fixed-point"):
            with pytest.raises(InputError, match="max_iter"):
                puu.loaded(posture, max_iter=value, method=method, **kw)


def test_lower_level_functions_check_their_parameters(puu):
    chain = puu.chain("x")
    post = puu.posture([0.0, 0.0, 0.0])
    x, p = post.variables[0], post.position
    R = np.eye(3)[None]
    L = puu.length_scale
    for kw, arg in (({"tol": -1.0}, "tol"), ({"max_iter": 0}, "max_iter"),
                    ({"length_scale": np.nan}, "length_scale")):
        with pytest.raises(InputError, match=arg):
            chain_ik(chain, p, R, **{"length_scale": L, **kw})
        with pytest.raises(InputError, match=arg):
            chain_equilibrium(chain, x, p, R, kw.get("length_scale", L),
                              **{k: v for k, v in kw.items() if k != "length_scale"})
    with pytest.raises(InputError, match="method"):
        chain_equilibrium(chain, x, p, R, L, method="bfgs")
    with pytest.raises(InputError, match="min_iter"):
        chain_equilibrium(chain, x, p, R, L, min_iter=-1)
    with pytest.raises(InputError, match="posture"):
        manipulator_stiffness(puu, "posture")
    with pytest.raises(InputError, match="robot"):
        solve_loaded(None, post, wrench=np.zeros(6))


# == model.py: ChainBuilder and Robot argument types ==================================================
BUILDER_CALLS = {
    "name": (lambda: ChainBuilder(3), "name"),
    "base shape": (lambda: ChainBuilder("c", base=np.eye(3)), "base"),
    "axis": (lambda: ChainBuilder("c").actuator("tw", stiffness=1.0), "axis"),
    "stiffness negative": (lambda: ChainBuilder("c").actuator("tx", stiffness=-1.0), "stiffness"),
    "stiffness nan": (lambda: ChainBuilder("c").spring1("rz", stiffness=np.nan), "stiffness"),
    "stiffness text": (lambda: ChainBuilder("c").actuator("tx", stiffness="stiff"), "stiffness"),
    "initial text": (lambda: ChainBuilder("c").actuator("tx", 1.0, initial="a"), "initial"),
    "fixed shape": (lambda: ChainBuilder("c").fixed(np.eye(3)), "T"),
    "fixed nan": (lambda: ChainBuilder("c").fixed(np.full((4, 4), np.nan)), "T"),
    "passive axis": (lambda: ChainBuilder("c").passive(["rz", "xx"]), "axes"),
    "passive initial": (lambda: ChainBuilder("c").passive(["rz", "ry"], initial=[0.1]), "initial"),
    "spring shape": (lambda: ChainBuilder("c").spring("s", np.eye(5)), "stiffness"),
    "spring name": (lambda: ChainBuilder("c").spring(None, np.eye(6)), "name"),
    "coupled ops": (lambda: ChainBuilder("c").coupled(["rz"]), "ops"),
    "coupled role": (lambda: ChainBuilder("c").coupled([("rz", 1.0)], role="spring"), "role"),
    "tool": (lambda: ChainBuilder("c").spring("s", np.eye(6)).build(tool=np.eye(2)), "tool"),
    "robot chains": (lambda: Robot("r", (np.eye(4),)), "chains"),
    "robot one chain": (lambda: Robot("r", ChainBuilder("c").spring("s", np.eye(6)).build()),
                        "chains"),
    "robot name": (lambda: Robot(None, (ChainBuilder("c").spring("s", np.eye(6)).build(),)),
                   "name"),
}


@pytest.mark.parametrize("case", sorted(BUILDER_CALLS))
def test_builder_and_robot_arguments(case):
    call, argument = BUILDER_CALLS[case]
    with pytest.raises(InputError) as info:
        call()
    assert info.value.argument == argument
    if case.split()[0] not in ("name", "robot"):
        assert "chain 'c', element " in str(info.value)


def test_builder_still_builds_what_it_built():
    """The checked builder makes the same chain (a passive joint with one value per axis, list
    chains given to Robot as a list)."""
    chain = (ChainBuilder("c").actuator("tx", np.float64(4000.0), initial=np.float64(1.0))
             .passive(["rz", "ry"], initial=np.array([0.1, -0.2]))
             .fixed(np.eye(4)).spring("s", np.eye(6)).build(tool=np.eye(4)))
    np.testing.assert_array_equal(chain.initial[[0, 2, 3]], [1.0, 0.1, -0.2])
    robot = Robot("r", [chain])
    assert isinstance(robot.chains, tuple) and robot.chain("c") is chain


def test_pose_beyond_the_float_range_is_unreachable_without_numpy_warnings(every_backend):
    """A target of 1e308 overflows the pose error (inf residual): reported as unreachable, with no
    RuntimeWarning printed on the way (the CLI's stderr is one line)."""
    import warnings

    robot = pkmstiff.load(EXAMPLES / "orthoglide_3puu.yaml")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(pkmstiff.UnreachablePoseError, match="cannot reach"):
            robot.posture([1e308, 0.0, 0.0])
        marked = robot.posture([[1e308, 0.0, 0.0], [0.0, 0.0, 0.0]], on_unreachable="mark")
    assert marked.reachable.tolist() == [False, True]
