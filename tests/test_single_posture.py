"""The single-posture (small batch) path of ``robot.posture`` and ``robot.stiffness``: one
robot-level call of the backend per step (pkmstiff.posture._small_batch,
pkmstiff.stiffness._small_batch). Its contract: results, errors and reporting identical to the
general batched path, bit for bit, on every backend. The general path is reached here by an
argument the lean path leaves to it (``rotation_form="rotvec"``, ``check=np.True_``), which
changes nothing else, so each comparison is between the two paths on the same inputs."""

from pathlib import Path

import numpy as np
import pytest

import pkmstiff
from pkmstiff import posture as posture_module
from pkmstiff.errors import InputError, UnreachablePoseError

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
ROBOTS = ["orthoglide_3puu.yaml", "orthoglide_3prpar.yaml", "gough_stewart_6ups.yaml",
          "serial_arm.yaml"]


@pytest.fixture(autouse=True)
def _backend(every_backend):
    """Every test on each backend (conftest.every_backend pins it)."""


@pytest.fixture(scope="module", params=ROBOTS)
def robot(request):
    return pkmstiff.load(EXAMPLES / request.param)


def poses(robot, n, seed=0):
    """n reachable tool positions near the robot's home pose (its tool point at the elements'
    initial values), spread over +-2 % of its length scale."""
    rng = np.random.default_rng(seed)
    centre = _home(robot)
    return centre + 0.02 * robot.length_scale * rng.uniform(-1, 1, (n, 3))


def _home(robot):
    """The tool point of the first chain at its elements' initial values (springs at rest)."""
    from pkmstiff.kinematics import forward

    chain = robot.chains[0]
    x = np.array(chain.initial, dtype=float)
    x[chain.theta] = 0.0
    return forward(chain, x[None]).position[0]


def general_posture(robot, position, **kw):
    """The general path of robot.posture: ``rotation_form="rotvec"`` (what the default "auto"
    reads a (3,) rotation as) is an argument the lean path leaves to it."""
    return posture_module.solve_posture(robot, position, rotation_form="rotvec", **kw)


def assert_same_posture(a, b):
    assert a.batch_shape == b.batch_shape
    for name in ("position", "rotation", "residual", "iterations", "reachable"):
        x, y = np.asarray(getattr(a, name)), np.asarray(getattr(b, name))
        assert x.shape == y.shape and x.dtype == y.dtype, name
        assert np.array_equal(x, y), name
    assert len(a.variables) == len(b.variables)
    for x, y in zip(a.variables, b.variables):
        assert x.shape == y.shape and x.dtype == y.dtype
        assert np.array_equal(x, y)


def assert_same_stiffness(a, b):
    assert a.batch_shape == b.batch_shape
    for name in ("stiffness", "rank", "singular", "_compliance"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape and x.dtype == y.dtype, name
        assert np.array_equal(x, y), name
    assert a.unconstrained.keys() == b.unconstrained.keys()
    for ca, cb in zip(a.chains, b.chains):
        assert ca.name == cb.name
        assert np.array_equal(ca.stiffness, cb.stiffness)
        assert ca.passive_rank.dtype == cb.passive_rank.dtype
        assert np.array_equal(ca.passive_rank, cb.passive_rank)


def home_ok(robot):
    """Whether the robot's home pose is reachable (all examples: yes); skips otherwise."""
    p = robot.posture(_home(robot), on_unreachable="mark")
    if not p.reachable.all():
        pytest.skip("home pose not reachable")


def test_one_posture_equals_the_general_path_bit_for_bit(robot):
    home_ok(robot)
    for position in poses(robot, 3):
        lean = robot.posture(position)
        general = general_posture(robot, position)
        assert_same_posture(lean, general)
        assert_same_stiffness(robot.stiffness(lean), robot.stiffness(general, check=np.True_))


def test_a_one_posture_result_equals_that_posture_in_a_big_batch(robot):
    """Batch independence across the paths: a posture alone (lean) gives the bits of the same
    posture inside a batch larger than SMALL_BATCH (the general, chunked path)."""
    home_ok(robot)
    batch = poses(robot, posture_module.SMALL_BATCH + 3, seed=1)
    big = robot.posture(batch)
    K_big = robot.stiffness(big)
    for i in (0, len(batch) - 1):
        one = robot.posture(batch[i])
        for x, y in zip(one.variables, big.variables):
            assert np.array_equal(x[0], y[i])
        assert np.array_equal(robot.stiffness(one).stiffness, K_big.stiffness[i])


def test_small_batches_and_shapes(robot):
    home_ok(robot)
    batch = poses(robot, 5, seed=2)
    for given in (batch, batch.tolist(), batch[:1], batch[0].tolist()):
        lean = robot.posture(given)
        assert_same_posture(lean, general_posture(robot, given))
        assert_same_stiffness(robot.stiffness(lean),
                              robot.stiffness(general_posture(robot, given), check=np.True_))


def test_a_fixed_rotation_equals_the_general_path(robot):
    home_ok(robot)
    position = poses(robot, 1, seed=3)[0]
    rotation = np.zeros(3)  # the examples' platforms only translate in the workspace
    lean = robot.posture(position, rotation)
    assert_same_posture(lean, general_posture(robot, position, rotation=rotation))


# [1e308, 1e308, 0]: the lean path's finiteness test sums the numbers, and a sum that overflows
# (finite inputs) only sends the pose to the general path, which then decides (unreachable)
@pytest.mark.parametrize("far", [[1e4, 0.0, 0.0], [1e308, 1e308, 0.0]])
def test_unreachable_pose_raises_the_same_error(puu, far):
    with pytest.raises(UnreachablePoseError) as lean:
        puu.posture(far)
    with pytest.raises(UnreachablePoseError) as general:
        general_posture(puu, far)
    assert str(lean.value) == str(general.value)


def test_unreachable_pose_marked_equals_the_general_path(puu):
    batch = np.array([[0.0, 0.0, 0.0], [1e4, 0.0, 0.0], [5.0, -3.0, 2.0]])
    lean = puu.posture(batch, on_unreachable="mark")
    general = general_posture(puu, batch, on_unreachable="mark")
    assert_same_posture(lean, general)
    assert lean.reachable.tolist() == [True, False, True]


@pytest.mark.parametrize("bad", [[np.nan, 0.0, 0.0], [0.0, np.inf, 0.0], [0.0, 0.0],
                                 "origin", [[0.0, 0.0, 0.0], [0.0, 0.0]]])
def test_bad_positions_raise_the_general_paths_error(puu, bad):
    with pytest.raises(InputError) as lean:
        puu.posture(bad)
    with pytest.raises(InputError) as general:
        posture_module.solve_posture(puu, bad, rotation_form="rotvec")
    assert str(lean.value) == str(general.value)


def test_a_singular_posture_takes_the_robust_path_with_the_same_result():
    """The hexapod's platform in its base plane is a manipulator singularity (rank 3): the fast
    path hands it over, and a small batch holding it with a regular posture gives the general
    path's result, rank and unconstrained directions included."""
    hexapod = pkmstiff.load(EXAMPLES / "gough_stewart_6ups.yaml")
    batch = np.array([[0.0, 0.0, 700.0], [0.0, 0.0, 0.0]])
    lean = hexapod.stiffness(hexapod.posture(batch))
    general = hexapod.stiffness(general_posture(hexapod, batch), check=np.True_)
    assert_same_stiffness(lean, general)
    assert lean.rank.tolist() == [6, 3]
    assert np.array_equal(lean.unconstrained[1], general.unconstrained[1])


def test_stiffness_sees_variables_changed_in_place(puu):
    """A one-posture Posture's variables are views of the packed array the stiffness reads
    (Posture._packed): a change made in place through ``variables`` is what the stiffness sees,
    exactly as for a posture built by hand with the same values; a Posture replaced by hand
    (dataclasses.replace) does not carry the packed array."""
    import dataclasses

    lean = puu.posture([5.0, -3.0, 2.0])
    chain = puu.chains[0]
    lean.variables[0][0, chain.passive[0]] += 0.01
    by_hand = posture_module.Posture(puu, lean.position, lean.rotation,
                                     tuple(v.copy() for v in lean.variables), lean.residual,
                                     lean.iterations, lean.reachable, lean.batch_shape)
    assert by_hand._packed is None and lean._packed is not None
    assert_same_stiffness(puu.stiffness(lean), puu.stiffness(by_hand, check=np.True_))
    replaced = dataclasses.replace(lean, variables=by_hand.variables)
    assert replaced._packed is None


def test_the_lean_chain_results_are_plain_chain_stiffness(puu):
    import dataclasses

    from pkmstiff.stiffness import ChainStiffness

    result = puu.stiffness(puu.posture([5.0, -3.0, 2.0]))
    from pkmstiff.posture import Posture
    from pkmstiff.stiffness import StiffnessResult   # the results themselves: every field, frozen

    posture = result.posture
    assert type(posture) is Posture
    assert [f.name for f in dataclasses.fields(posture)] == list(vars(posture))
    with pytest.raises(dataclasses.FrozenInstanceError):
        posture.reachable = None

    assert type(result) is StiffnessResult
    assert [f.name for f in dataclasses.fields(result)] == list(vars(result))
    with pytest.raises(dataclasses.FrozenInstanceError):
        result.rank = None
    for cs in result.chains:
        assert type(cs) is ChainStiffness
        made = ChainStiffness(cs.name, cs.stiffness, cs.passive_rank, None)
        assert vars(made).keys() == vars(cs).keys()
        assert [f.name for f in dataclasses.fields(cs)] == list(vars(cs))
        assert cs.constraint is None and cs.error is None
        with pytest.raises(dataclasses.FrozenInstanceError):
            cs.name = "other"


def test_posture_repr_is_a_summary(puu):
    text = repr(puu.posture(np.zeros((2, 3, 3)), on_unreachable="mark"))
    assert text == "Posture(robot='Orthoglide 3-PUU', postures=6, batch_shape=(2, 3), " \
                   "reachable=6 of 6)"
