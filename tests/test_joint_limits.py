"""Joint limits (issue 14, item 3): the robot file's ``limits`` keys, ``Chain.joint_limits``, the
inverse kinematics marking or raising out-of-limits poses with the joint named, the numbers of
within-limit postures unchanged bit for bit, and maps counting out-of-limits points apart."""

import numpy as np
import pytest

import pkmstiff
from pkmstiff import RobotFileError, SingularStiffnessError, UnreachablePoseError
from pkmstiff.maps import OUT_OF_LIMITS, STATUS, box_grid, load_map, stiffness_map
from pkmstiff.model import ChainBuilder

from helpers import EXAMPLES

PUU = EXAMPLES / "orthoglide_3puu.yaml"
#: the foot's U joint in the example file, a line to append limits to
FOOT_U = ("      - passive: [ry, rz]                  "
          "# U joint at the foot (first axis across the offset)")
#: the actuator range given to every 3-PUU chain below (mm): the carriage is at -168.89 at Q0,
#: so poses that move a carriage more than ~29 mm outward or ~21 mm inward leave it
ACTUATOR_RANGE = (-190.0, -140.0)


@pytest.fixture(autouse=True)
def _on_every_backend(every_backend):
    """Every test of this module runs on the numba kernels and on the pure-numpy path."""


def limited_puu(tmp_path, extra="        limits: [-190, -140]\n"):
    """The 3-PUU example with ``extra`` added to its actuator element (the YAML anchor shares
    it with the three chains)."""
    start = "        initial: -168.89"
    text = PUU.read_text().replace(start, extra + start, 1)
    path = tmp_path / "puu_limits.yaml"
    path.write_text(text)
    return pkmstiff.load(path)


@pytest.fixture(scope="module")
def puu():
    return pkmstiff.load(PUU)


@pytest.fixture
def limited(tmp_path):
    return limited_puu(tmp_path)


# -- the robot file and the chain ------------------------------------------------------------------
def test_file_limits_reach_the_chain(tmp_path):
    robot = limited_puu(tmp_path, "        limits: [-190, -140]\n")
    chain = robot.chain("x")
    lower, upper = chain.joint_limits
    q = chain.actuated[0]
    assert (lower[q], upper[q]) == ACTUATOR_RANGE
    others = np.setdiff1d(np.arange(chain.n_vars), [q])
    assert np.all(lower[others] == -np.inf) and np.all(upper[others] == np.inf)
    assert chain.limited.tolist() == [q]
    assert chain.joint_limits is chain.joint_limits          # cached
    assert robot.has_joint_limits and not pkmstiff.load(PUU).has_joint_limits


def test_passive_limits_per_axis_with_angles_and_open_sides(tmp_path):
    text = PUU.read_text().replace(
        FOOT_U,
        "      - passive: [ry, rz]\n        limits: [[-30deg, 30deg], [null, 0.5]]", 1)
    path = tmp_path / "p.yaml"
    path.write_text(text)
    chain = pkmstiff.load(path).chain("y")
    lower, upper = chain.joint_limits
    u = chain.passive[:2]
    np.testing.assert_array_equal(lower[u], [-np.pi / 6, -np.inf])
    np.testing.assert_array_equal(upper[u], [np.pi / 6, 0.5])


@pytest.mark.parametrize("value, match", [
    ("[1]", r"limits of axis tx must be a pair \[lower, upper\], got \[1\]"),
    ("[-100, -200]", r"the lower bound -100 is above the upper bound -200"),
    ("[[1, 2], [3, 4]]", r"limits needs \[lower, upper\]"),
    ("[a, 1]", r"expected a number, got 'a'"),
    ("[10deg, 20deg]", r"cannot read|expected a number"),       # angle strings: not for lengths
])
def test_bad_limits_name_the_place(tmp_path, value, match):
    with pytest.raises(RobotFileError, match=match) as info:
        limited_puu(tmp_path, f"        limits: {value}\n")
    e = info.value
    assert (e.chain, e.element, e.key) == ("x", 0, "limits")
    assert str(e).startswith(f"{tmp_path / 'puu_limits.yaml'}, chain 'x', element 0, key 'limits'")


def test_one_pair_for_a_u_joint_is_refused(tmp_path):
    text = PUU.read_text().replace(
        FOOT_U,
        "      - passive: [ry, rz]\n        limits: [-1, 1]", 1)
    path = tmp_path / "p.yaml"
    path.write_text(text)
    with pytest.raises(RobotFileError, match=r"one \[lower, upper\] pair per axis \(2: ry, rz\)"):
        pkmstiff.load(path)


# -- the inverse kinematics ------------------------------------------------------------------------
def test_out_of_limits_pose_raises_with_the_joint_named(limited):
    with pytest.raises(UnreachablePoseError, match=r"chain 'x' needs joint 'actuator tx' at "
                       r"-208\.89\d*, outside its limits \[-190, -140\]") as info:
        limited.posture([-40.0, 0.0, 0.0])
    e = info.value
    assert e.chain == "x" and e.joint == "actuator tx" and e.limits == ACTUATOR_RANGE
    # the carriage follows the platform along x at Q0's orientation: -168.8926 - 40
    assert e.value == pytest.approx(-208.8926, abs=1e-6)  # the file's 7 digits of -168.8926


def test_marked_postures_and_unchanged_numbers(limited, puu):
    rng = np.random.default_rng(7)
    P = rng.uniform(-40.0, 40.0, (300, 3))
    post = limited.posture(P, on_unreachable="mark")
    free = puu.posture(P, on_unreachable="mark")
    assert free.reachable.all()                                    # all inside the workspace
    q = np.concatenate([free.actuated(c) for c in ("x", "y", "z")], axis=1)
    outside = ((q < ACTUATOR_RANGE[0]) | (q > ACTUATOR_RANGE[1])).any(axis=1)
    assert 0 < outside.sum() < len(P)                              # the test covers both cases
    np.testing.assert_array_equal(post.out_of_limits, outside)
    np.testing.assert_array_equal(post.reachable, ~outside)
    for a, b in zip(post.variables, free.variables):               # the same solutions, bit for bit
        assert a.tobytes() == b.tobytes()
    v = post.limit_violation
    for i in np.flatnonzero(outside)[:20]:
        chain = int(v.chain[i])
        lo, hi = ACTUATOR_RANGE
        assert q[i, chain] == v.value[i] and not lo <= v.value[i] <= hi
        assert (q[i, :chain] >= lo).all() and (q[i, :chain] <= hi).all()   # the first one named
        assert "outside its limits [-190, -140]" in v.describe(i)
    sub = post.select(post.reachable)
    assert not sub.out_of_limits.any() and len(sub) == (~outside).sum()
    k = limited.stiffness(sub).compliance
    k0 = puu.stiffness(free.select(~outside)).compliance
    assert k.tobytes() == k0.tobytes()


def test_single_fast_path_equals_general_path_within_limits(limited, puu):
    for p in ([0.0, 0.0, 0.0], [5.0, -3.0, 2.0]):
        a, b = limited.posture(p), puu.posture(p)
        assert not a.out_of_limits.any() and a.reachable.all()
        assert all(x.tobytes() == y.tobytes() for x, y in zip(a.variables, b.variables))
    marked = limited.posture([-40.0, 0.0, 0.0], on_unreachable="mark")
    assert marked.out_of_limits.tolist() == [True] and marked.reachable.tolist() == [False]


def test_a_value_at_its_bound_is_within():
    """A joint exactly at its limit is inside: the IK resolution (tol) is the slack."""
    b = ChainBuilder("c").actuator("tx", 1e4, limits=(0.0, 10.0)).passive(["ty", "tz"]) \
        .actuator("rx", 1e6, limits=(-0.5, 0.5)).passive(["ry", "rz"]) \
        .spring("s", np.eye(6) * 1e5)
    robot = pkmstiff.Robot("cartesian", (b.build(),))
    ok = robot.posture([[10.0, 1.0, 2.0], [0.0, 0.0, 0.0]], np.zeros(3))
    assert ok.reachable.all()
    bad = robot.posture([[10.001, 1.0, 2.0], [-1e-3, 0, 0]], on_unreachable="mark")
    assert bad.out_of_limits.tolist() == [True, True]


def test_revolute_limits_are_compared_modulo_two_pi():
    """Limits [0, 270deg] hold a revolute joint that the IK reports at -100deg (= 260deg)."""
    b = ChainBuilder("arm").actuator("rz", 1e6, limits=(0.0, np.deg2rad(270))) \
        .fixed(np.diag([1.0, 1.0, 1.0, 1.0]) @ _tx(100.0)).spring("s", np.eye(6) * 1e5)
    robot = pkmstiff.Robot("r", (b.build(),))
    a = np.deg2rad([-100.0, -45.0])
    P = np.stack([100 * np.cos(a), 100 * np.sin(a), 0 * a], axis=1)
    post = robot.posture(P, np.stack([0 * a, 0 * a, a], axis=1), on_unreachable="mark")
    np.testing.assert_allclose(post.actuated("arm")[:, 0], a, atol=1e-9)  # IK tol (1e-10 L / L)
    assert post.out_of_limits.tolist() == [False, True]


def _tx(d):
    T = np.eye(4)
    T[0, 3] = d
    return T


# -- maps ------------------------------------------------------------------------------------------
def test_map_counts_out_of_limits_points_apart(limited, puu, tmp_path):
    grid = box_grid(-60, 60, -60, 60, -60, 60, n=5)
    m = stiffness_map(limited, grid, continuation=False)
    ref = stiffness_map(puu, grid, continuation=False)
    assert ref.counts()["unreachable"] == 0 and "out of limits" not in ref.counts()
    q = np.concatenate([puu.posture(grid.points).actuated(c) for c in ("x", "y", "z")], axis=1)
    outside = ((q < ACTUATOR_RANGE[0]) | (q > ACTUATOR_RANGE[1])).any(axis=1)
    c = m.counts()
    assert c["out of limits"] == outside.sum() > 0 and c["ok"] == (~outside).sum() > 0
    assert STATUS[OUT_OF_LIMITS] == "out of limits"
    np.testing.assert_array_equal(m.status == OUT_OF_LIMITS, outside)
    np.testing.assert_array_equal(m.out_of_limits, outside)
    assert not m.valid[outside].any() and np.isnan(m.indices["c_tx"][outside]).all()
    ok = ~outside
    assert m.indices["c_tx"][ok].tobytes() == ref.indices["c_tx"][ok].tobytes()
    stats = m.statistics()["c_tx"]
    assert stats.count == ok.sum()
    assert f"{c['out of limits']} out of limits" in m.summary()
    m.save(tmp_path / "m.npz")
    m.to_csv(tmp_path / "m.csv")
    for back in (load_map(tmp_path / "m.npz"), load_map(tmp_path / "m.npz", mmap=True),
                 load_map(tmp_path / "m.csv")):
        assert back.counts() == c
        np.testing.assert_array_equal(back.status, m.status)
    streamed = stiffness_map(limited, grid, continuation=False, out=tmp_path / "s.npz")
    assert streamed.counts() == c and load_map(tmp_path / "s.npz").counts() == c
    assert m.subset(np.flatnonzero(outside)).counts()["out of limits"] == outside.sum()


def test_continued_map_marks_the_same_points(limited):
    grid = box_grid(-60, 60, -60, 60, -60, 60, n=5)
    a = stiffness_map(limited, grid)                   # IK by grid continuation
    b = stiffness_map(limited, grid, continuation=False)
    np.testing.assert_array_equal(a.status, b.status)
    # continuation starts some points elsewhere: the same solutions within the IK tolerance
    # (1e-10 L), which moves a compliance by about its condition number (~10 here) times that
    np.testing.assert_allclose(a.indices["c_tx"], b.indices["c_tx"], rtol=1e-8)


# -- reports ---------------------------------------------------------------------------------------
def test_report_point_out_of_limits_says_which_joint(limited):
    from pkmstiff.report.analysis import PointAnalysis, _unloaded_at

    pa = PointAnalysis("far", np.array([-40.0, 0.0, 0.0]))
    assert _unloaded_at(limited, pa) is None and not pa.reachable
    assert pa.error == ("out of the joint limits: chain 'x' needs joint 'actuator tx' at "
                        "-208.893, outside its limits [-190, -140]")
    pa = PointAnalysis("Q0", np.zeros(3))
    assert _unloaded_at(limited, pa) is not None and pa.error is None


# -- robot.stiffness / robot.loaded refuse out-of-limits postures, naming the joint ---------------
#: (40, 0, 0) moves chain x's carriage from -168.8926 (Q0) to -128.8926 mm, above the file's
#: upper limit -140 (the message prints 6 digits: -128.893)
OUT_NAMED = (r"1 of them out of the joint limits \(posture\.out_of_limits; the first, posture "
             r"index 1: chain 'x' needs joint 'actuator tx' at -128\.893, outside its limits "
             r"\[-190, -140\]\)")


def test_stiffness_and_loaded_name_the_out_of_limits_joint(limited):
    post = limited.posture([[0.0, 0.0, 0.0], [40.0, 0.0, 0.0]], on_unreachable="mark")
    assert post.out_of_limits.tolist() == [False, True]
    with pytest.raises(SingularStiffnessError, match=r"^1 posture\(s\) of the batch are "
                       r"unreachable \(posture\.reachable is False\), " + OUT_NAMED
                       + r"; select the reachable ones") as info:
        limited.stiffness(post)
    assert info.value.indices.tolist() == [1]
    for load in ({"wrench": [10.0, 0, 0, 0, 0, 0]}, {"displacement": [0.01, 0, 0, 0, 0, 0]}):
        with pytest.raises(SingularStiffnessError, match=r"^some postures of the batch are "
                           r"unreachable, " + OUT_NAMED + r"; select the reachable ones first$") \
                as info:
            limited.loaded(post, **load)
        assert info.value.indices.tolist() == [1]
    # the postures within the limits are computed as before
    ok = post.select(post.reachable)
    assert limited.stiffness(ok).stiffness.shape == (1, 6, 6)


def test_unreachable_but_within_limits_keeps_the_message(limited, puu):
    """A pose the IK cannot reach is no limits matter: the message of a robot without limits."""
    for robot in (limited, puu):
        post = robot.posture([[0.0, 0.0, 0.0], [1000.0, 0.0, 0.0]], on_unreachable="mark")
        assert not post.out_of_limits.any()
        with pytest.raises(SingularStiffnessError, match=r"^1 posture\(s\) of the batch are "
                           r"unreachable \(posture\.reachable is False\); select") as info:
            robot.stiffness(post)
        assert "limits" not in str(info.value)
        with pytest.raises(SingularStiffnessError, match=r"^some postures of the batch are "
                           r"unreachable; select the reachable ones first$"):
            robot.loaded(post, wrench=[10.0, 0, 0, 0, 0, 0])
