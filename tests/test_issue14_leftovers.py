"""Issue 14's leftovers: out-of-limits points counted apart in a design study's ``.npz`` and
summary, drawn apart in the comparison plot's ratio panel and the HTML report's figures, and the
robot file's errors for absurd lengths naming the element (or DH row) and key.

The truths these tests check against are computed apart from the code under test: joint values
of the robot without limits compared with the limits by hand, the float64 range, the DH table
written out by hand."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

import pkmstiff
from pkmstiff.maps import plane_grid, stiffness_map
from pkmstiff.sweep import run_study, study_from_dict

ROOT = Path(__file__).resolve().parents[1]
PUU = ROOT / "examples" / "orthoglide_3puu.yaml"
PRPAR = ROOT / "examples" / "orthoglide_3prpar.yaml"
ARM = ROOT / "examples" / "serial_arm.yaml"
#: the actuator's IK start in examples/orthoglide_3puu.yaml (the line the limits go before)
START = "        initial: -168.89"
#: the 3-PUU's actuator range (mm; the file's YAML anchor gives every chain the same element):
#: the carriages are at -168.89 at Q0 and follow the platform along their axis
LOWER = -190.0


def limited_puu(tmp_path, upper=-140.0, lower=LOWER) -> Path:
    """The example 3-PUU with limits [lower, upper] on every actuator."""
    path = tmp_path / f"puu_limits_{-lower:g}.yaml"
    path.write_text(PUU.read_text().replace(
        START, f"        limits: [{lower}, {upper}]\n" + START, 1))
    return path


def free_actuated(robot, points):
    """(reachable (P,), actuated values (P, 3)) of the 3-PUU without limits at ``points``."""
    free = robot.posture(points, on_unreachable="mark")
    q = np.concatenate([free.actuated(c) for c in ("x", "y", "z")], axis=1)
    return free.reachable, q


# -- 1. design studies: the .npz and the summary count the out-of-limits points apart -------------
#: a line through Q0 along x (the chain x's carriage follows it: out of [-190, upper] at its ends
#: for the tighter uppers) and a point far outside the workspace (unreachable for every variant)
STUDY_POINTS = [[x, 0.0, 0.0] for x in range(-60, 81, 20)] + [[1000.0, 0.0, 0.0]]
#: the design variable: the actuators' upper limit (mm), one count of out-of-limits points each
UPPERS = [-100.0, -140.0, -160.0]


@pytest.fixture(scope="module")
def limits_study(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("study")
    study = study_from_dict({
        "format": "pkmstiff-study/1", "name": "limits", "robot": str(limited_puu(tmp)),
        "variables": [{"name": "upper", "path": "chains[0].elements[0].limits[1]",
                       "values": UPPERS}],
        "points": {"list": STUDY_POINTS}, "indices": ["c_tran_max"], "chunk": 4,
    }, source=str(tmp / "s.yaml"))
    return run_study(study), tmp


def expected_counts():
    """Per variant (n_valid, n_unreachable, n_out_of_limits) from the robot without limits: its
    joint values compared with [LOWER, upper] here, and its stiffness's singular flag."""
    robot = pkmstiff.load(PUU)
    points = np.array(STUDY_POINTS)
    reach, q = free_actuated(robot, points)
    singular = np.zeros(len(points), dtype=bool)
    singular[reach] = robot.stiffness(robot.posture(points[reach])).singular
    out = []
    for upper in UPPERS:
        outside = reach & ((q < LOWER) | (q > upper)).any(axis=1)
        out.append((int((reach & ~outside & ~singular).sum()), int((~reach).sum()),
                    int(outside.sum())))
    return out


def test_study_npz_counts_out_of_limits_points_per_variant(limits_study):
    result, tmp = limits_study
    truth = expected_counts()
    # the three variants differ, and each has valid, unreachable and out-of-limits points
    assert len(set(truth)) == 3 and all(min(t) > 0 for t in truth[1:]), truth
    result.save_npz(tmp / "r.npz")
    with np.load(tmp / "r.npz") as npz:
        for key in ("n_valid", "n_unreachable", "n_out_of_limits", "n_singular", "n_evaluated"):
            assert npz[key].shape == (len(UPPERS),) and npz[key].dtype == np.int64, key
        got = list(zip(npz["n_valid"].tolist(), npz["n_unreachable"].tolist(),
                       npz["n_out_of_limits"].tolist()))
        assert got == truth
        assert npz["n_evaluated"].tolist() == [len(STUDY_POINTS)] * len(UPPERS)
        # a point is in one count only: the counts add up to the evaluated points
        total = (npz["n_valid"] + npz["n_unreachable"] + npz["n_out_of_limits"]
                 + npz["n_singular"])
        np.testing.assert_array_equal(total, npz["n_evaluated"])
        # the per-point status agrees with its counts
        np.testing.assert_array_equal((npz["status"] == 6).sum(axis=1), npz["n_out_of_limits"])
    doc = result.to_json()   # the JSON summary: the same counts, variant by variant
    assert [(v["n_valid"], v["n_unreachable"], v["n_out_of_limits"])
            for v in doc["variants"]] == truth
    s = result.summary()
    assert list(zip(s["n_valid"].tolist(), s["n_unreachable"].tolist(),
                    s["n_out_of_limits"].tolist())) == truth


def test_study_npz_of_a_robot_without_limits_counts_zero(tmp_path):
    study = study_from_dict({
        "format": "pkmstiff-study/1", "name": "free", "robot": str(PUU),
        "variables": [{"name": "k", "path": "chains[0].elements[0].stiffness",
                       "values": [5000.0, 8000.0]}],
        "points": {"list": STUDY_POINTS}, "indices": ["c_tran_max"]}, source=str(tmp_path / "s"))
    result = run_study(study)
    result.save_npz(tmp_path / "r.npz")
    reach, _ = free_actuated(pkmstiff.load(PUU), np.array(STUDY_POINTS))
    with np.load(tmp_path / "r.npz") as npz:
        assert npz["n_out_of_limits"].tolist() == [0, 0]
        assert npz["n_unreachable"].tolist() == [int((~reach).sum())] * 2
    assert "n_out_of_limits" not in result.to_json()["variants"][0]   # the JSON as before


# -- 2. the comparison plot's ratio panel and the report's figures mark them apart -----------------
pytest.importorskip("matplotlib")

from matplotlib.colors import to_rgba  # noqa: E402

from pkmstiff import plots  # noqa: E402
from pkmstiff.report import analysis as report_analysis  # noqa: E402
from pkmstiff.report import figures as report_figures  # noqa: E402

#: the z = 0 plane, to the workspace and beyond (step 30 mm): valid, unreachable and
#: out-of-limits points of the 3-PUU limited to PLANE_LIMITS (x or y outside about [-61, 29] mm)
PLANE = ("z=0", (-330, 330, -330, 330), 23)
PLANE_LIMITS = (-230.0, -140.0)


def quad_meshes(ax):
    return [c for c in ax.collections if type(c).__name__ == "QuadMesh"]


def out_of_limits_mesh(ax):
    """The mesh of ``ax`` drawn in the out-of-limits colour (one at most)."""
    meshes = [c for c in quad_meshes(ax) if c.cmap.N == 1
              and c.cmap(0.5) == to_rgba(plots.OUT_OF_LIMITS_COLOR)]
    assert len(meshes) <= 1
    return meshes[0] if meshes else None


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    """Maps on PLANE of the limited 3-PUU (A) and the 3-PRPaR (B), and the points A reaches only
    outside its limits: from the unlimited 3-PUU's joint values against PLANE_LIMITS."""
    tmp = tmp_path_factory.mktemp("compare")
    grid = plane_grid(*PLANE)
    lo, hi = PLANE_LIMITS
    a = stiffness_map(pkmstiff.load(limited_puu(tmp, upper=hi, lower=lo)), grid)
    b = stiffness_map(pkmstiff.load(PRPAR), grid)
    reach, q = free_actuated(pkmstiff.load(PUU), grid.points)
    expected = reach & ((q < lo) | (q > hi)).any(axis=1)
    return a, b, expected


def test_compare_ratio_panel_marks_out_of_limits_points(compared, tmp_path):
    a, b, expected = compared
    np.testing.assert_array_equal(a.out_of_limits, expected)     # what the robot file says
    both = a.valid & b.valid
    assert expected.sum() > 10 and both.sum() > 4 and (~a.reachable & ~expected).any()
    fig = plots.plot_compare(a, b, "c_tran_max", path=tmp_path / "c.png")
    ratio_ax = fig.axes[2]
    assert ratio_ax.get_title() == "ratio A / B"
    ratio_mesh = quad_meshes(ratio_ax)[0]
    ratio_shown = ~np.ma.getmaskarray(ratio_mesh.get_array()).ravel()
    # the ratio is drawn at the points valid in both maps only: never at an out-of-limits one
    np.testing.assert_array_equal(ratio_shown, both & (b.index("c_tran_max") != 0))
    assert not (ratio_shown & expected).any()
    limits = out_of_limits_mesh(ratio_ax)
    assert limits is not None
    np.testing.assert_array_equal(~np.ma.getmaskarray(limits.get_array()).ravel(), expected)
    legend = ratio_ax.get_legend()
    assert [t.get_text() for t in legend.get_texts()] == [plots.OUT_OF_LIMITS_LABEL]
    assert legend.legend_handles[0].get_facecolor() == to_rgba(plots.OUT_OF_LIMITS_COLOR)
    # the two maps' panels mark them too (as plot_plane does), A's only: B has no limits
    assert out_of_limits_mesh(fig.axes[0]) is not None and out_of_limits_mesh(fig.axes[1]) is None
    # the title counts them apart from the compared points
    title = fig._suptitle.get_text()
    assert f"{int(both.sum())} points; " \
           f"{int(expected.sum())} out of joint limits, not compared" in title


def test_compare_without_limits_has_no_such_marks(compared):
    _, b, _ = compared
    grid = plane_grid(*PLANE)
    c = stiffness_map(pkmstiff.load(PUU), grid)
    fig = plots.plot_compare(c, b, "c_tran_max")
    assert out_of_limits_mesh(fig.axes[2]) is None and fig.axes[2].get_legend() is None
    assert "out of joint limits" not in fig._suptitle.get_text()


@pytest.fixture
def captured(monkeypatch):
    """The report's figures, kept as matplotlib figures when they are embedded."""
    figs = []

    def keep(fig, dpi=110):
        figs.append(fig)
        return "data:image/png;base64,"

    monkeypatch.setattr(report_figures, "_png_data_uri", keep)
    return figs


#: the report's points: Q0 within the limits, P1 beyond the upper limit of chain x (its carriage
#: at about -168.89 + 40 > -140) and P2 beyond that of chain y; the maps' plane is z = 0
REPORT_POINTS = [("Q0", (0.0, 0.0, 0.0)), ("P1", (40.0, 0.0, 0.0)), ("P2", (0.0, 40.0, 0.0))]


def report_analyses(tmp_path, paths):
    robots = [pkmstiff.load(p) for p in paths]
    return [report_analysis.RobotAnalysis(
        r, report_analysis.analyze_points(r, REPORT_POINTS, None), None) for r in robots]


def test_report_map_figures_mark_out_of_limits_points(tmp_path, captured):
    analyses = report_analyses(tmp_path, [limited_puu(tmp_path), PRPAR])
    html = report_figures._maps_html(analyses, {"map_n": 11})
    a, b = (ra.maps["plane"] for ra in analyses)
    reach, q = free_actuated(pkmstiff.load(PUU), a.points)
    expected = reach & ((q < LOWER) | (q > -140.0)).any(axis=1)
    assert expected.any() and a.valid.any()
    np.testing.assert_array_equal(a.out_of_limits, expected)
    compare = [f for f in captured if len(f.axes) >= 3 and f.axes[2].get_title() == "ratio A / B"]
    assert len(compare) == len(report_figures.MAP_FIGURES)
    for fig in compare:
        for ax in (fig.axes[0], fig.axes[2]):   # A's map and the ratio
            mesh = out_of_limits_mesh(ax)
            assert mesh is not None
            np.testing.assert_array_equal(~np.ma.getmaskarray(mesh.get_array()).ravel(), expected)
            values = quad_meshes(ax)[0]
            assert not (~np.ma.getmaskarray(values.get_array()).ravel() & expected).any()
    # the caption names the colour, the statistics count them apart from the valid points
    assert f"{plots.OUT_OF_LIMITS_COLOR_NAME}: out of the joint limits" in html
    assert (f"A: {len(a)} points, {int(a.valid.sum())} valid, "
            f"{int((~a.reachable & ~expected).sum())} unreachable, "
            f"{int(expected.sum())} out of joint limits") in html


def test_report_single_robot_map_and_bars_mark_out_of_limits_points(tmp_path, captured):
    analyses = report_analyses(tmp_path, [limited_puu(tmp_path)])
    # the points out of limits: from the unlimited robot's joint values
    reach, q = free_actuated(pkmstiff.load(PUU), np.array([p for _, p in REPORT_POINTS]))
    out = reach & ((q < LOWER) | (q > -140.0)).any(axis=1)
    assert out.tolist() == [False, True, True]
    assert [p.out_of_limits for p in analyses[0].points] == out.tolist()
    assert [p.ok for p in analyses[0].points] == [True, False, False]
    fig = report_figures._diagonal_bars_figure(analyses)
    for ax in fig.axes[:2]:
        ticks = ax.get_xticklabels()
        assert [t.get_text() for t in ticks] == [
            "Q0", f"P1\n{plots.OUT_OF_LIMITS_LABEL}", f"P2\n{plots.OUT_OF_LIMITS_LABEL}"]
        assert [to_rgba(t.get_color()) == to_rgba(plots.OUT_OF_LIMITS_COLOR) for t in ticks] \
            == out.tolist()
        # no bar at a point out of limits (NaN height: nothing drawn, never a value)
        for bars in ax.containers:
            heights = np.array([r.get_height() for r in bars])
            assert np.isfinite(heights).tolist() == (~out).tolist()
    report_figures._maps_html(analyses, {"map_n": 11})
    planes = [f for f in captured if f.axes and "c_tran_max" in f.axes[0].get_title()
              or f.axes and "c_rot_max" in f.axes[0].get_title()]
    assert planes and all(out_of_limits_mesh(f.axes[0]) is not None for f in planes)


# -- 3. absurd lengths and DH initial values: errors naming the element (row) and the key ----------
#: the largest float64 and the largest length whose square (a moment arm times the length scale)
#: is still one: computed here from the float format, apart from the reader's constant
FLOAT_MAX = float(np.finfo(np.float64).max)
SQRT_MAX = math.sqrt(FLOAT_MAX)


def arm_with(change):
    """examples/serial_arm.yaml's contents with ``change(data)`` applied."""
    data = yaml.safe_load(ARM.read_text())
    change(data)
    return data


def set_fixed(value):
    def change(d):
        d["chains"][0]["elements"][1] = {"fixed": value}   # the column, J1 to J2
    return change


def set_chain_key(key, value):
    def change(d):
        d["chains"][0][key] = value
    return change


def matrix(t):
    return {"matrix": [[1, 0, 0, t], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}


@pytest.mark.parametrize("change, element, key", [
    (set_fixed({"tz": 1e300}), 1, "fixed.tz"),
    (set_fixed({"tz": -1e300}), 1, "fixed.tz"),
    (set_fixed({"tx": 1.01 * SQRT_MAX}), 1, "fixed.tx"),       # 1 % beyond: the float's square
    (set_fixed([{"rz": "90deg"}, {"ty": 1e200}]), 1, "fixed[1].ty"),
    (set_fixed(matrix(1e300)), 1, "fixed.matrix"),
    (set_chain_key("tool", {"tx": 1e300}), None, "tool.tx"),
    (set_chain_key("base", [{"tz": 1e300}]), None, "base[0].tz"),
])
def test_absurd_lengths_name_the_element_and_key(change, element, key):
    with pytest.raises(pkmstiff.RobotFileError) as info:
        pkmstiff.robot_from_dict(arm_with(change), source="arm.yaml")
    exc = info.value
    assert (exc.file, exc.chain, exc.element, exc.key) == ("arm.yaml", "arm", element, key)
    assert "too large a length" in exc.reason and f"{SQRT_MAX:.4g}" in exc.reason, exc.reason
    assert "cannot check the chain's structure" not in str(exc)


def test_lengths_below_the_bound_are_read():
    """Just below sqrt(float max) a translation is accepted by the reader (the bound is where
    products of two lengths overflow, no tighter); the serial arm still loads with it."""
    robot = pkmstiff.robot_from_dict(arm_with(set_fixed({"tz": 0.99 * SQRT_MAX})), "arm.yaml")
    assert robot.chains[0].length_scale() >= 0.99 * SQRT_MAX
    # and the product that bound keeps finite: (0.99 sqrt(max))^2 < max < (1.01 sqrt(max))^2
    below, above = 0.99 * SQRT_MAX, 1.01 * SQRT_MAX
    assert math.isfinite(below * below) and above * above == math.inf


#: a 6-dof spring at the tool (N/m, N m/rad; the model's units are the file's: m, N here)
TIP = np.diag([1e7] * 3 + [1e5] * 3)


def dh_arm(rows):
    """A chain of a 0.1 m column, a DH table and a tip spring."""
    return {"format": "pkmstiff/1", "units": {"length": "m", "force": "N"},
            "springs": {"tip": {"stiffness": TIP.tolist()}},
            "chains": [{"name": "arm", "elements": [
                {"fixed": {"tz": 0.1}}, {"dh": {"convention": "standard", "rows": rows}},
                {"spring": "tip"}]}]}


def rr_table(initial):
    """A revolute row, then a prismatic one started at ``initial`` (the revolute joint's lever
    on the tip spring grows with it)."""
    return [{"a": 0.3, "alpha": 1.0, "d": 0.2, "stiffness": 1e3},
            {"a": 0.3, "alpha": 1.0, "d": 0.2, "stiffness": 2e3, "joint": "prismatic",
             "initial": initial}]


@pytest.mark.parametrize("initial", [6e8, -6e8, 3e9, 1e12, 1e300])  # 3e9: rigid before
def test_dh_prismatic_initial_far_beyond_the_table_names_the_row(initial):
    with pytest.raises(pkmstiff.RobotFileError) as info:
        pkmstiff.robot_from_dict(dh_arm(rr_table(initial)), source="dh.yaml")
    exc = info.value
    assert not isinstance(exc, pkmstiff.ChainRigidityError)
    assert (exc.file, exc.chain, exc.element, exc.key) == ("dh.yaml", "arm", 1,
                                                           "dh.rows[1].initial")
    # beyond what the structure check can judge, or (1e300) beyond any length
    assert ("dh row 1" in exc.reason and "structure check" in exc.reason
            or "too large a length" in exc.reason), exc.reason


def test_dh_prismatic_initial_within_the_bound_loads_with_finite_compliance():
    """A prismatic joint started at 1e4 table sizes (absurd, but within the bound) still loads
    and its tool compliance is the tip spring's and the joints' in series: finite, positive."""
    from pkmstiff.robotfile.dh import MAX_INITIAL_RATIO

    # the bound is 1 / (rank tolerance sqrt(most columns)), the tolerance 1e-9 and 1000 columns
    assert math.isclose(MAX_INITIAL_RATIO, 1e9 / math.sqrt(1000), rel_tol=1e-12)  # exact formula
    robot = pkmstiff.robot_from_dict(dh_arm(rr_table(1e4)), source="dh.yaml")
    res = robot.stiffness(robot.posture(actuated=[[0.0, 1e4]]))
    C = np.asarray(res.compliance)[0]
    assert np.isfinite(C).all() and np.all(np.linalg.eigvalsh(0.5 * (C + C.T)) > 0)


@pytest.mark.parametrize("key, value", [("a", 1e300), ("d", -1e200), ("offset", 1e300)])
def test_dh_absurd_lengths_name_the_row_and_key(key, value):
    rows = rr_table(0.0)
    rows[1][key] = value
    with pytest.raises(pkmstiff.RobotFileError) as info:
        pkmstiff.robot_from_dict(dh_arm(rows), source="dh.yaml")
    exc = info.value
    assert (exc.element, exc.key) == (1, f"dh.rows[1].{key}")
    assert "too large a length" in exc.reason


def test_dh_revolute_offset_is_an_angle_not_a_length():
    rows = rr_table(0.0)
    rows[0]["offset"] = 1e300     # rad: any finite angle is a rotation, not refused as a length
    robot = pkmstiff.robot_from_dict(dh_arm(rows), source="dh.yaml")
    assert robot.chains[0].n_vars > 0
