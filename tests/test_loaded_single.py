"""The single-posture (small batch) path of the loaded mode (pkmstiff.loaded._small_batch): a
prescribed displacement with steps=1 and the default method at up to SMALL_BATCH postures, the
per-call Python work cut to what plain arguments need. Its contract: results, errors and reporting
identical to the general batched path, bit for bit, on every backend. The general path is reached
here by an argument the lean path leaves to it (``tol`` the default value as an ``np.float64``, not
a plain float), which changes nothing else, so each comparison is between the two paths on the
same inputs; a spy on ``_small_batch`` checks which path each call took."""

import dataclasses
import inspect
from pathlib import Path

import numpy as np
import pytest

import pkmstiff
from pkmstiff import loaded as loaded_module
from pkmstiff.errors import PkmstiffError
from pkmstiff.loaded import ChainEquilibrium, LoadedResult
from pkmstiff.model import ChainBuilder
from pkmstiff.posture import SMALL_BATCH
from pkmstiff.robot import Robot
from pkmstiff.transforms import elementary

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
ROBOTS = ["orthoglide_3puu.yaml", "orthoglide_3prpar.yaml", "gough_stewart_6ups.yaml",
          "serial_arm.yaml"]
# solve_loaded's default tolerance as an np.float64: the same value, declined by the lean path
DEFAULT_TOL = inspect.signature(loaded_module.solve_loaded).parameters["tol"].default
GENERAL = {"tol": np.float64(DEFAULT_TOL)}


@pytest.fixture(autouse=True)
def _backend(every_backend):
    """Every test on each backend (conftest.every_backend pins it)."""


@pytest.fixture(scope="module", params=ROBOTS)
def robot(request):
    return pkmstiff.load(EXAMPLES / request.param)


@pytest.fixture
def taken(monkeypatch):
    """The paths the calls took, in order: True where the lean path gave the result."""
    seen = []
    lean = loaded_module._small_batch

    def spy(*args, **kwargs):
        out = lean(*args, **kwargs)
        seen.append(out is not None)
        return out

    monkeypatch.setattr(loaded_module, "_small_batch", spy)
    return seen


def _home(robot):
    """The tool point of the first chain at its elements' initial values (springs at rest)."""
    from pkmstiff.kinematics import forward

    chain = robot.chains[0]
    x = np.array(chain.initial, dtype=float)
    x[chain.theta] = 0.0
    return forward(chain, x[None]).position[0]


def poses(robot, n, seed=0):
    """n reachable tool positions near the robot's home pose, spread over +-2 % of its length."""
    rng = np.random.default_rng(seed)
    return _home(robot) + 0.02 * robot.length_scale * rng.uniform(-1, 1, (n, 3))


def small_displacement(robot, rotation=0.0):
    """A displacement of about 1e-4 of the length scale, with rotations of about ``rotation``."""
    L = robot.length_scale
    return [1e-4 * L, -2e-4 * L, 0.5e-4 * L, rotation, -0.5 * rotation, 0.25 * rotation]


def bits(a):
    """An array (or numpy scalar) as (dtype, shape, its bytes): equal exactly when bit for bit the
    same."""
    a = np.asarray(a)
    return a.dtype, a.shape, a.tobytes()


def assert_same_value(x, y, what):
    if isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
        assert bits(np.asarray(x)) == bits(np.asarray(y)) and type(x) is type(y), what
    else:
        assert type(x) is type(y) and x == y, what


def assert_same_result(a, b, same_chains=True):
    """Every field of two LoadedResults (and of their chains) bit for bit the same (the chains
    the same objects, or with ``same_chains`` False of the same names)."""
    assert type(a) is type(b) is LoadedResult
    for f in dataclasses.fields(LoadedResult):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if f.name == "chains":
            assert len(x) == len(y)
            for ca, cb in zip(x, y):
                assert type(ca) is type(cb) is ChainEquilibrium
                assert ca.chain is cb.chain if same_chains else ca.name == cb.name
                for g in dataclasses.fields(ChainEquilibrium)[1:]:
                    assert_same_value(getattr(ca, g.name), getattr(cb, g.name), g.name)
        elif x is None or y is None or f.name == "curve":
            assert x is None and y is None, f.name
        else:
            assert_same_value(x, y, f.name)


def outcome(call):
    """("result", the LoadedResult) or ("error", its type, its message) of a call."""
    try:
        return "result", call()
    except PkmstiffError as exc:
        return "error", type(exc), str(exc)


def assert_same_outcome(a, b):
    assert a[0] == b[0], (a, b)
    if a[0] == "result":
        assert_same_result(a[1], b[1])
    else:
        assert a == b


def both(robot, posture, taken, lean_expected=True, **kw):
    """The loaded result by the default call and by the general path; checks the paths taken
    (``lean_expected`` None: the lean path where the result is stable, as it declines the rest)."""
    del taken[:]
    lean = robot.loaded(posture, **kw)
    general = robot.loaded(posture, **kw, **GENERAL)
    if lean_expected is None:
        lean_expected = bool(np.all(lean.stable))
    assert taken == [lean_expected, False]
    assert_same_result(lean, general)
    return lean


def test_one_posture_equals_the_general_path_bit_for_bit(robot, taken):
    for position in poses(robot, 3):
        posture = robot.posture(position)
        for dt in (small_displacement(robot), small_displacement(robot, 1e-4)):
            result = both(robot, posture, taken, displacement=dt)
            assert result.batch_shape == () and result.stiffness.shape == (6, 6)
            assert bool(result.stable)


def test_the_puu_issue_case(puu, taken):
    posture = puu.posture([10.0, 20.0, -5.0])
    result = both(puu, posture, taken, displacement=[0.5, 0.5, 0.5, 0, 0, 0])
    assert result.displacement.tolist() == [0.5, 0.5, 0.5, 0.0, 0.0, 0.0]
    assert result.compliance.shape == (6, 6)


@pytest.mark.parametrize("shape", [(1,), (3,), (2, 2), (SMALL_BATCH,)])
def test_small_batches_of_several_shapes(robot, taken, shape):
    n = int(np.prod(shape))
    posture = robot.posture(poses(robot, n, seed=2).reshape(shape + (3,)))
    dt = np.array(small_displacement(robot, 2e-4))
    rng = np.random.default_rng(3)
    per_posture = dt * (1.0 + 0.5 * rng.uniform(-1, 1, shape + (6,)))
    for given in (dt, dt.tolist(), tuple(dt), dt[None], per_posture, per_posture.reshape(n, 6),
                  dt.astype(np.float32)):
        result = both(robot, posture, taken, displacement=given)
        assert result.batch_shape == shape and result.stiffness.shape == shape + (6, 6)
        assert all(len(c.variables) == n for c in result.chains)


def test_integer_and_signed_zero_displacements(robot, taken):
    """An int displacement is read as floats; a -0.0 rotation takes matrix_from_rotvec (as in the
    general path) instead of the exact identity of +0 zeros."""
    posture = robot.posture(poses(robot, 1, seed=4)[0])
    both(robot, posture, taken, None, displacement=[1, 0, 0, 0, 0, 0])
    both(robot, posture, taken, displacement=[1e-4 * robot.length_scale, 0.0, 0.0, -0.0, 0.0, -0.0])


def test_a_one_posture_result_equals_that_posture_in_a_big_batch(robot, taken, every_backend):
    """Batch independence across the paths: a posture alone (lean) gives the bits of the same
    posture inside a batch larger than SMALL_BATCH (the general path). On the numpy backend the
    solver's residuals (norms, whose summation order numpy picks by the batch's layout) may differ
    in the last bit between a batch and one posture, on either path: not compared there."""
    exact_residual = every_backend == "numba"
    batch = poses(robot, SMALL_BATCH + 3, seed=1)
    dt = small_displacement(robot, 1e-4)
    del taken[:]
    big = robot.loaded(robot.posture(batch), displacement=dt)
    assert taken == [False]
    for i in (0, len(batch) - 1):
        del taken[:]
        one = robot.loaded(robot.posture(batch[i]), displacement=dt)
        assert taken == [True]
        for name in ("displacement", "wrench", "stiffness", "stable", "min_eigenvalue",
                     "weakest_direction", "iterations", "residual")[:7 + exact_residual]:
            assert bits(getattr(one, name)) == bits(getattr(big, name)[i]), name
        if one.serial_compliance is not None:
            assert bits(one.serial_compliance) == bits(big.serial_compliance[i])
        for ca, cb in zip(one.chains, big.chains):
            for name in ("variables", "wrench", "stiffness", "iterations",
                         "residual")[:4 + exact_residual]:
                assert bits(getattr(ca, name)[0]) == bits(getattr(cb, name)[i]), name


def test_other_options_take_the_general_path_with_its_result(puu, taken):
    posture = puu.posture([10.0, 20.0, -5.0])
    dt = [0.5, 0.5, 0.5, 0, 0, 0]
    lean = puu.loaded(posture, displacement=dt)
    for options in ({"steps": 2}, {"method": "fixed-point"}, {"max_iter": np.int64(50)},
                    {"on_unstable": np.str_("mark")}):
        del taken[:]
        other = puu.loaded(posture, displacement=dt, **options)
        assert taken == [False]
        assert isinstance(other, LoadedResult)
    del taken[:]
    # the options at their default values, given explicitly
    same = puu.loaded(posture, displacement=dt, max_iter=50, on_unstable="mark", tol=DEFAULT_TOL)
    assert taken == [True]
    assert_same_result(lean, same)


def test_nonconvergence_raises_the_same_error(puu, taken):
    posture = puu.posture([10.0, 20.0, -5.0])
    call = {"displacement": [5.0, 5.0, 5.0, 0, 0, 0], "max_iter": 1}
    del taken[:]
    lean = outcome(lambda: puu.loaded(posture, **call))
    general = outcome(lambda: puu.loaded(posture, **call, **GENERAL))
    assert taken == [False, False]
    assert lean[0] == "error" and "did not converge" in lean[2]
    assert lean == general


def test_an_unstable_equilibrium_is_the_general_paths_result(prpar, taken):
    """A prescribed displacement never raises: an unstable equilibrium is returned, marked. The
    lean path leaves it to the general one (here the 3-PRPaR moved by 1 mm, with the lean path's
    unloaded check passed and every solve converged: it declines at its stability test)."""
    posture = prpar.posture(poses(prpar, 1, seed=4)[0])
    result = both(prpar, posture, taken, lean_expected=False, displacement=[1.0, 0, 0, 0, 0, 0])
    assert not bool(result.stable)


def test_a_structure_the_unloaded_check_hands_to_the_robust_path(taken):
    """A bar compressed far beyond its buckling load with its end held, and stretched: springs 1e9
    apart send the unloaded check to the robust path, so the lean path leaves both to the general
    one; the compressed equilibrium is marked unstable."""
    k, L = 2.0e5, 150.0
    K = np.diag([1e9 * k / L**2] * 3 + [1e9 * k] * 2 + [k])
    b = ChainBuilder("bar")
    b.spring("joint", K).fixed(elementary(0, L))
    bar = Robot("bar", (b.build(),))
    posture = bar.posture([L, 0.0, 0.0])
    result = both(bar, posture, taken, lean_expected=False, displacement=[-1e-5, 0, 0, 0, 0, 0])
    assert not bool(result.stable)
    stretched = both(bar, posture, taken, lean_expected=False,
                     displacement=[1e-5, 0, 0, 0, 0, 0])
    assert bool(stretched.stable) and stretched.serial_compliance is not None


def test_unreachable_postures_raise_the_same_error(puu, taken):
    posture = puu.posture(np.array([[0.0, 0.0, 0.0], [1e4, 0.0, 0.0]]), on_unreachable="mark")
    dt = [0.5, 0.5, 0.5, 0, 0, 0]
    del taken[:]
    lean = outcome(lambda: puu.loaded(posture, displacement=dt))
    general = outcome(lambda: puu.loaded(posture, displacement=dt, **GENERAL))
    assert taken == [False, False]
    assert lean[0] == "error" and "unreachable" in lean[2]
    assert lean == general


def test_a_singular_posture_in_the_batch_gives_the_general_paths_outcome(taken):
    """The hexapod's platform in its base plane is a manipulator singularity: the unloaded check
    hands it to the robust path, so the lean path leaves the whole batch to the general one."""
    hexapod = pkmstiff.load(EXAMPLES / "gough_stewart_6ups.yaml")
    posture = hexapod.posture(np.array([[0.0, 0.0, 700.0], [0.0, 0.0, 0.0]]))
    dt = [0.05, 0.0, 0.05, 0, 0, 0]
    del taken[:]
    lean = outcome(lambda: hexapod.loaded(posture, displacement=dt))
    general = outcome(lambda: hexapod.loaded(posture, displacement=dt, **GENERAL))
    assert taken == [False, False]
    assert_same_outcome(lean, general)


@pytest.mark.parametrize("bad", [
    {"displacement": [np.nan, 0, 0, 0, 0, 0]}, {"displacement": [1e308, 1e308, 0, 0, 0, 0]},
    {"displacement": [1.0, 2.0]}, {"displacement": "east"}, {"displacement": [[0.1] * 6] * 4},
    {"displacement": [True] * 6}, {"displacement": [[0.1] * 6, [0.1] * 5]},
    {"displacement": 0.5}, {"displacement": [0.1] * 6, "wrench": [1.0] * 6},
    {"displacement": [0.1] * 6, "steps": 0}, {"displacement": [0.1] * 6, "tol": 1.0},
    {"displacement": [0.1] * 6, "method": "bfgs"}, {"displacement": [0.1] * 6, "max_iter": 0},
    {"displacement": [0.1] * 6, "on_unstable": "ignore"}, {}])
def test_bad_arguments_raise_the_general_paths_error(puu, taken, bad):
    posture = puu.posture([10.0, 20.0, -5.0])
    del taken[:]
    lean = outcome(lambda: puu.loaded(posture, **bad))
    general = outcome(lambda: loaded_module.solve_loaded(puu, posture, **{**GENERAL, **bad}))
    assert taken == [False, False]
    assert_same_outcome(lean, general)


def test_a_posture_of_another_robot_object_takes_the_general_path(puu, taken):
    other = pkmstiff.load(EXAMPLES / "orthoglide_3puu.yaml")
    posture = other.posture([10.0, 20.0, -5.0])
    del taken[:]
    result = puu.loaded(posture, displacement=[0.5, 0.5, 0.5, 0, 0, 0])
    assert taken == [False]
    assert_same_result(result, other.loaded(posture, displacement=[0.5, 0.5, 0.5, 0, 0, 0]),
                       same_chains=False)


def test_variables_changed_in_place_are_what_the_lean_path_reads(puu, taken):
    """A one-posture Posture's variables are views of its packed array (Posture._packed), which
    the lean path's unloaded check reads: a change made in place is seen, as for a posture built
    by hand with the same values (no packed array)."""
    from pkmstiff.posture import Posture

    lean = puu.posture([5.0, -3.0, 2.0])
    lean.variables[0][0, puu.chains[0].passive[0]] += 1e-3
    by_hand = Posture(puu, lean.position, lean.rotation, tuple(v.copy() for v in lean.variables),
                      lean.residual, lean.iterations, lean.reachable, lean.batch_shape)
    dt = [0.5, 0.5, 0.5, 0, 0, 0]
    del taken[:]
    a, b = puu.loaded(lean, displacement=dt), puu.loaded(by_hand, displacement=dt, **GENERAL)
    assert taken == [True, False]
    assert_same_result(a, b)


def test_the_lean_results_are_plain_dataclass_objects(puu):
    result = puu.loaded(puu.posture([5.0, -3.0, 2.0]), displacement=[0.5, 0.5, 0.5, 0, 0, 0])
    for obj, cls in [(result, LoadedResult)] + [(c, ChainEquilibrium) for c in result.chains]:
        assert type(obj) is cls
        assert list(vars(obj)) == [f.name for f in dataclasses.fields(cls)]
        with pytest.raises(dataclasses.FrozenInstanceError):
            obj.wrench = None
