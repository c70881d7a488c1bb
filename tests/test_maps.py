"""Workspace stiffness maps (:mod:`pkmstiff.maps`) and the ``pkmstiff map`` command.

References are independent of the map code: the single-posture library results
(``robot.stiffness(robot.posture(p))``, ``robot.loaded(...)``) at sampled points, the 3-PUU's reach
written out from its geometry, the hexapod's singular base-plane posture, and statistics computed
by hand on small arrays.
"""

from __future__ import annotations

import io
import json
import os
import tracemalloc
import warnings
from pathlib import Path

import numpy as np
import pytest

import pkmstiff
from pkmstiff import PkmstiffError, UnreachablePoseError
from pkmstiff import maps as M
from pkmstiff.cli import main
from pkmstiff.maps import (INDEX_INFO, MATRICES, STATUS, PointSet, ProgressBar, StiffnessMap,
                           box_grid, index_ratio, load_map, load_points, plane_grid, stiffness_map)
from pkmstiff.maps import run as maps_run  # the module whose _evaluate_chunk stiffness_map calls

ROOT = Path(__file__).resolve().parents[1]
PUU = ROOT / "examples" / "orthoglide_3puu.yaml"
PRPAR = ROOT / "examples" / "orthoglide_3prpar.yaml"
HEXAPOD = ROOT / "examples" / "gough_stewart_6ups.yaml"

# Tolerances: a map evaluates each point with the same arithmetic as the single-posture calls it is
# compared with (batch-size independence), so the values are identical in practice (measured: 0
# difference on every BLAS kernel); the bounds (rtol 1e-9 with atol 1e-12 of the largest entry,
# rel 1e-9 for indices) leave room only for a different order of summation in the map's index
# computations (EPS cond, cond(K_scaled) ~ 5e3: ~ 1e-12). Loaded values: each equilibrium is
# solved to 1e-10 (pose, statics), so a different load path could move them by ~ 1e-9 relative,
# times cond for compliances: rtol 1e-7 / 1e-6.
LEG = 310.25  # the 3-PUU's leg: joint centre to joint centre (examples/orthoglide_3puu.yaml)
WRENCH = np.array([100.0, -50.0, 200.0, 2000.0, 0.0, -1000.0])


@pytest.fixture(scope="module", autouse=True)
def _one_backend():
    """Every map of this module on one backend (the pinned one, else numpy): the automatic
    choice may run a process's early maps on numpy and later ones on the kernels, which differ
    by round-off, and these tests compare maps made at different times bit for bit."""
    name = os.environ.get("PKMSTIFF_BACKEND", "auto")
    with pkmstiff.backend("numpy" if name == "auto" else name):
        yield


@pytest.fixture(scope="module")
def hexapod():
    return pkmstiff.load(HEXAPOD)


@pytest.fixture(scope="module")
def big_box():
    """A 5^3 box reaching beyond the 3-PUU's workspace (its corners are unreachable)."""
    return box_grid(-300, 300, -300, 300, -300, 300, 5)


@pytest.fixture(scope="module")
def box_map(puu, big_box):
    return stiffness_map(puu, big_box, wrench=WRENCH, chunk=1000)


def puu_reachable(p):
    """The 3-PUU reaches p (rotation 0) iff every leg spans the distance from its actuator line:
    chain x's first U joint moves on the x axis and its platform joint is at p - 30 e_x, so
    y^2 + z^2 <= LEG^2, and the same for the other two chains."""
    p = np.atleast_2d(p)
    d2 = np.stack([p[:, 1] ** 2 + p[:, 2] ** 2, p[:, 0] ** 2 + p[:, 2] ** 2,
                   p[:, 0] ** 2 + p[:, 1] ** 2], axis=1)
    return d2.max(axis=1) <= LEG ** 2


def assert_maps_identical(a: StiffnessMap, b: StiffnessMap, loaded_rtol=None):
    for name in ("points", "rotation", "evaluated", "reachable", "singular", "rank"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.indices.keys() == b.indices.keys()
    assert a.vectors.keys() == b.vectors.keys()
    assert a.matrices.keys() == b.matrices.keys()
    for group in ("indices", "vectors", "matrices"):
        for k, v in getattr(a, group).items():
            w = getattr(b, group)[k]
            if loaded_rtol is not None and k.startswith("loaded"):
                # the caller's bound for loaded values (equilibria solved to 1e-10, module note)
                np.testing.assert_allclose(v, w, rtol=loaded_rtol, atol=0, err_msg=k)
            else:
                assert np.array_equal(v, w, equal_nan=True), f"{group}/{k} differs"


# == point sets ====================================================================================
def test_box_grid_order_and_counts():
    ps = box_grid(-1.0, 1.0, 0.0, 2.0, 5.0, 5.0, (3, 2, 1))
    assert ps.kind == "box" and ps.shape == (3, 2, 1) and ps.points.shape == (6, 3)
    g = ps.points.reshape(3, 2, 1, 3)
    for i, x in enumerate([-1.0, 0.0, 1.0]):
        for j, y in enumerate([0.0, 2.0]):
            np.testing.assert_array_equal(g[i, j, 0], [x, y, 5.0])
    np.testing.assert_array_equal(ps.axes[0], [-1.0, 0.0, 1.0])
    assert box_grid(0, 1, 0, 1, 0, 1, 4).shape == (4, 4, 4)


@pytest.mark.parametrize("bad", [dict(n=0), dict(n=(2, 2)), dict(n=2.5)])
def test_box_grid_rejects_bad_counts(bad):
    with pytest.raises(PkmstiffError, match="n must be"):
        box_grid(0, 1, 0, 1, 0, 1, **bad)


def test_box_grid_rejects_decreasing_bounds():
    with pytest.raises(PkmstiffError, match="increasing"):
        box_grid(1, 0, 0, 1, 0, 1, 3)


@pytest.mark.parametrize("spec, axes, fixed", [("z=0", ("x", "y"), 2), ("y = -12.5", ("x", "z"), 1),
                                              ("X=3", ("y", "z"), 0)])
def test_plane_grid(spec, axes, fixed):
    ps = plane_grid(spec, (-1.0, 1.0, 10.0, 20.0), (3, 5))
    value = float(spec.split("=")[1])
    assert ps.kind == "plane" and ps.shape == (3, 5) and ps.axis_names == axes
    assert ps.plane == (axes and "xyz"[fixed], value)
    g = ps.points.reshape(3, 5, 3)
    a, b = ["xyz".index(n) for n in axes]
    np.testing.assert_array_equal(g[:, 0, a], [-1.0, 0.0, 1.0])
    np.testing.assert_array_equal(g[0, :, b], np.linspace(10.0, 20.0, 5))
    assert np.all(g[..., fixed] == value)


def test_plane_grid_takes_its_extent_from_a_box():
    ps = plane_grid("y=1", (-1, 1, -2, 2, -3, 3), 3)   # x and z ranges of the box
    np.testing.assert_array_equal(ps.axes[0], [-1, 0, 1])
    np.testing.assert_array_equal(ps.axes[1], [-3, 0, 3])


@pytest.mark.parametrize("spec", ["z", "w=0", "z=abc", "z=nan"])
def test_plane_grid_rejects_bad_planes(spec):
    with pytest.raises(PkmstiffError, match="plane"):
        plane_grid(spec, (0, 1, 0, 1), 3)


def test_load_points_formats(tmp_path):
    pts = np.array([[1.0, 2.0, 3.0], [-4.5, 0.25, 1e-3]])
    rot = np.array([[0.0, 0.1, 0.0], [0.0, 0.0, -0.2]])
    def row(values, sep):
        return sep.join(repr(float(v)) for v in values) + "\n"

    (tmp_path / "h.csv").write_text("# comment\nid, z [mm], x [mm], y, note\n"
                                    + "".join(f"{i}, " + row([p[2], p[0], p[1], 7], ", ")
                                              for i, p in enumerate(pts)))
    (tmp_path / "plain.txt").write_text("".join(row(p, " ") for p in pts))
    (tmp_path / "rot.csv").write_text("x;y;z;rx;ry;rz\n" + "".join(row(np.r_[p, r], ";")
                                                                  for p, r in zip(pts, rot)))
    (tmp_path / "six.dat").write_text("".join(row(np.r_[p, r], "\t") for p, r in zip(pts, rot)))
    np.save(tmp_path / "p.npy", pts)
    for name in ("h.csv", "plain.txt", "p.npy"):
        ps = load_points(tmp_path / name)
        np.testing.assert_array_equal(ps.points, pts, err_msg=name)
        assert ps.rotation is None and ps.kind == "points" and ps.shape == (2,)
    for name in ("rot.csv", "six.dat"):
        ps = load_points(tmp_path / name)
        np.testing.assert_array_equal(ps.points, pts)
        np.testing.assert_array_equal(ps.rotation, rot)


def test_load_points_errors(tmp_path):
    (tmp_path / "a.csv").write_text("x,y\n1,2\n")
    (tmp_path / "b.txt").write_text("1 2 3 4\n")
    (tmp_path / "c.csv").write_text("x,y,z\n1,2,oops\n")
    with pytest.raises(PkmstiffError, match="no column z"):
        load_points(tmp_path / "a.csv")
    with pytest.raises(PkmstiffError, match="3 columns"):
        load_points(tmp_path / "b.txt")
    with pytest.raises(PkmstiffError, match="cannot read"):
        load_points(tmp_path / "c.csv")
    with pytest.raises(PkmstiffError, match="not found"):
        load_points(tmp_path / "missing.csv")


def test_load_points_labels_separators_and_error_type(tmp_path):
    """The one points reader serves maps, studies and the report: labels on request ('LABEL X Y Z'
    or a label column; "Q<i>" otherwise), separators that differ between lines, the caller's
    error type, and a size limit."""
    from pkmstiff.errors import StudyFileError

    (tmp_path / "q.txt").write_text("# label x y z\nQ0 0 0 0\nA, 126.35, 126.35, 126.35\n1 2 3\n")
    ps = load_points(tmp_path / "q.txt", labels=True)
    assert ps.labels == ("Q0", "A", "Q2") and ps.points.tolist()[1] == [126.35] * 3
    with pytest.raises(PkmstiffError, match=r"line 2, column 1: cannot read 'Q0' as a number"):
        load_points(tmp_path / "q.txt")                    # labels only when asked for
    (tmp_path / "col.csv").write_text("label, x, y, z\nP, 1, 2, 3\n, 4, 5, 6\n")
    assert load_points(tmp_path / "col.csv", labels=True).labels == ("P", "Q1")
    assert load_points(tmp_path / "col.csv").points.tolist() == [[1, 2, 3], [4, 5, 6]]
    (tmp_path / "mix.csv").write_text("1,2,3\n4 5 6\n7;8;9\n")
    assert load_points(tmp_path / "mix.csv").points.tolist() == [[1, 2, 3], [4, 5, 6], [7, 8, 9]]
    (tmp_path / "bad.txt").write_text("1 2\n")
    with pytest.raises(PkmstiffError, match=r"line 1: expected 'X Y Z' or 'LABEL X Y Z'"):
        load_points(tmp_path / "bad.txt", labels=True)
    with pytest.raises(StudyFileError, match=r"s\.yaml: points\.file: .*bad\.txt.*3 columns"):
        load_points(tmp_path / "bad.txt",
                    error=lambda m: StudyFileError(m, file="s.yaml", key="points.file"))
    with pytest.raises(PkmstiffError, match=r"too large for the report \(at most 10 bytes\)"):
        load_points(tmp_path / "q.txt", max_bytes=10, purpose="the report")
    with pytest.raises(PkmstiffError, match="cannot read points file: not found"):
        load_points(tmp_path / "nofile.txt")


def test_load_points_yaml(tmp_path):
    (tmp_path / "p.yaml").write_text("- [1, 2, 3]\n- [4, 5, 7e4]\n")
    assert load_points(tmp_path / "p.yaml").points.tolist() == [[1, 2, 3], [4, 5, 7e4]]
    (tmp_path / "r.yml").write_text("points:\n  - {x: 1, y: 2, z: 3, rx: 90deg, ry: 0, rz: 0, "
                                    "label: A}\n  - [B, 4, 5, 6, 0, 0, 0.5]\n")
    ps = load_points(tmp_path / "r.yml", labels=True)
    assert ps.labels == ("A", "B") and ps.rotation.tolist() == [[np.pi / 2, 0, 0], [0, 0, 0.5]]
    for text, match in [("- [1, 2, 3]\n- [1, 2, 3, 4, 5, 6]\n", r"points\[1\]: 6 numbers"),
                        ("- {x: 1, y: 2, z: 3deg}\n", r"points\[0\]\.z: cannot read '3deg'"),
                        ("- {x: 1, y: 2, x: 3}\n", "appears twice"),
                        ("- [1, 2, .nan]\n", "NaN or inf at point 0"),
                        ("foo: 1\n", "a list of points or a mapping")]:
        (tmp_path / "e.yaml").write_text(text)
        with pytest.raises(PkmstiffError, match=match):
            load_points(tmp_path / "e.yaml")


# == values against the single-posture library =====================================================
def test_map_values_equal_single_posture_results(puu, box_map):
    m = box_map
    valid = np.nonzero(m.valid)[0]
    assert len(valid) >= 20
    for i in valid[np.linspace(0, len(valid) - 1, 6).astype(int)]:
        res = puu.stiffness(puu.posture(m.points[i]))
        C, K = res.compliance, res.stiffness
        # the same arithmetic as the map (identical in practice; the bounds: module note)
        np.testing.assert_allclose(m.matrices["compliance"][i], C, rtol=1e-9,
                                   atol=1e-12 * np.abs(C).max())
        np.testing.assert_allclose(m.matrices["stiffness"][i], K, rtol=1e-9,
                                   atol=1e-12 * np.abs(K).max())
        assert m.rank[i] == res.rank == 6
        for j, name in enumerate(("c_tx", "c_ty", "c_tz", "c_rx", "c_ry", "c_rz")):
            assert m.indices[name][i] == pytest.approx(C[j, j], rel=1e-9)
        eig_c = np.linalg.eigvalsh(C[:3, :3])
        assert m.indices["c_tran_max"][i] == pytest.approx(eig_c[-1], rel=1e-9)
        assert m.indices["c_rot_max"][i] == pytest.approx(np.linalg.eigvalsh(C[3:, 3:])[-1],
                                                          rel=1e-9)
        d = m.vectors["c_tran_max_dir"][i]
        # a normalised vector (a few ulps; measured 2e-16 off); an eigenvector of the largest
        # eigenvalue, residual ~ EPS |C| (eigh is backward stable): atol 1e-9 lambda_max is loose
        assert np.linalg.norm(d) == pytest.approx(1.0, rel=1e-12)
        np.testing.assert_allclose(C[:3, :3] @ d, eig_c[-1] * d, rtol=1e-6,
                                   atol=1e-9 * eig_c[-1])
        assert d[np.argmax(np.abs(d))] > 0
        eig_k = np.linalg.eigvalsh(K[:3, :3])
        assert m.indices["k_tran_min"][i] == pytest.approx(eig_k[0], rel=1e-9)
        assert m.indices["k_tran_cond"][i] == pytest.approx(eig_k[-1] / eig_k[0], rel=1e-9)
        deflection = C @ WRENCH
        np.testing.assert_allclose(m.vectors["deflection"][i], deflection, rtol=1e-9,
                                   atol=1e-12 * np.abs(deflection).max())
        assert m.indices["defl_t"][i] == pytest.approx(np.linalg.norm(deflection[:3]), rel=1e-9)
        assert m.indices["defl_r"][i] == pytest.approx(np.linalg.norm(deflection[3:]), rel=1e-9)


def test_posture_dependent_springs_match_too(prpar):
    pts = np.array([[0.0, 0.0, 0.0], [-73.65, -73.65, -73.65], [126.35, 126.35, 126.35],
                    [50.0, -20.0, 10.0]])
    m = stiffness_map(prpar, pts)
    assert m.valid.all()
    for i, p in enumerate(pts):
        C = prpar.stiffness(prpar.posture(p)).compliance
        # identical in practice (module note)
        np.testing.assert_allclose(m.matrices["compliance"][i], C, rtol=1e-9,
                                   atol=1e-12 * np.abs(C).max())


def test_unreachable_points_are_flagged(puu, box_map):
    m = box_map
    expected = puu_reachable(m.points)
    # the grid's d^2 values (sums of two of 0, 150^2, 300^2) are >= 6 % from LEG^2: no point is
    # near the boundary, where the IK's convergence would decide instead of the geometry
    assert 0 < expected.sum() < len(m)                      # the box reaches beyond the workspace
    np.testing.assert_array_equal(m.reachable, expected)
    assert m.evaluated.all()
    bad = np.nonzero(~m.reachable)[0]
    with pytest.raises(UnreachablePoseError):
        puu.posture(m.points[bad[0]])
    assert np.all(m.status[bad] == M.UNREACHABLE) and np.all(m.rank[bad] == -1)
    for k, v in m.indices.items():
        assert np.isnan(v[bad]).all(), k                    # no value invented there
        assert np.isfinite(v[m.valid]).all(), k
    assert np.isnan(m.matrices["compliance"][bad]).all()
    assert m.counts()["unreachable"] == len(bad)
    s = m.statistics()["c_tx"]
    assert s.count == int(m.valid.sum()) and np.isfinite([s.min, s.mean, s.max]).all()


def test_singular_points_are_flagged(hexapod):
    """The hexapod with its platform in the base plane is singular (rank 3)."""
    pts = np.array([[0.0, 0.0, 700.0], [0.0, 0.0, 0.0], [20.0, -10.0, 650.0], [5.0, 5.0, 0.0]])
    m = stiffness_map(hexapod, pts, wrench=WRENCH)
    ref = hexapod.stiffness(hexapod.posture(pts))
    np.testing.assert_array_equal(m.singular, ref.singular)
    np.testing.assert_array_equal(m.rank, ref.rank)
    assert list(m.singular) == [False, True, False, True]
    np.testing.assert_array_equal(m.status, [M.OK, M.SINGULAR, M.OK, M.SINGULAR])
    sing = m.singular
    assert np.isnan(m.matrices["compliance"][sing]).all()
    np.testing.assert_allclose(m.matrices["stiffness"][sing], ref.stiffness[sing], rtol=1e-9,
                               atol=1e-12 * np.abs(ref.stiffness).max())
    assert m.valid_mask("stiffness")[sing].all() and not m.valid_mask("compliance")[sing].any()
    assert_maps_identical(stiffness_map(hexapod, pts, wrench=WRENCH, chunk=1), m)
    for name, s in m.statistics().items():
        v = m.indices[name][~sing]
        assert s.count == 2
        assert (s.min, s.max) == (v.min(), v.max())
        # a mean of two positive numbers in another order: a few ulps (rel 1e-12)
        assert s.mean == pytest.approx(v.mean(), rel=1e-12)


# == chunking ======================================================================================
def test_chunked_and_unchunked_runs_agree_bit_for_bit(puu, big_box, box_map):
    """Chunks of 7 points (mixing reachable and unreachable points, the last one of 6) and all 125
    points at once give identical arrays."""
    assert_maps_identical(stiffness_map(puu, big_box, wrench=WRENCH, chunk=7), box_map)


def test_a_point_alone_gives_the_same_bits_as_in_a_batch(puu, box_map):
    """chunk=1 (every point evaluated alone) on some reachable and unreachable points of the box
    equals the values they got in the batch of 125."""
    idx = np.r_[np.nonzero(box_map.valid)[0][::6], np.nonzero(~box_map.reachable)[0][:2]]
    alone = stiffness_map(puu, box_map.points[idx], wrench=WRENCH, chunk=1)
    assert_maps_identical(alone, box_map.subset(idx))


def test_chunking_bit_identical_with_posture_dependent_springs(prpar):
    ps = box_grid(-150, 150, -150, 150, -100, 100, (4, 3, 2))
    a = stiffness_map(prpar, ps, chunk=5)
    b = stiffness_map(prpar, ps, chunk=1000)
    assert_maps_identical(a, b)


def test_plane_slice_of_a_box_equals_the_plane_map(puu, big_box, box_map):
    plane = box_map.slice_plane("z=0")
    direct = stiffness_map(puu, plane_grid("z=0", big_box.points[[0, -1]].T[:2].ravel(), 5),
                           wrench=WRENCH, chunk=3)
    assert plane.kind == "plane" and plane.shape == (5, 5) and plane.plane == ("z", 0.0)
    assert_maps_identical(plane, dataclass_like(direct, plane))


def dataclass_like(m, template):
    """m with the template's (bookkeeping) options, for comparing arrays only."""
    import dataclasses

    return dataclasses.replace(m, options=template.options, elapsed=template.elapsed)


# == statistics ====================================================================================
def hand_map(**over):
    """A 5-point map built by hand: point 1 unreachable, point 3 singular, point 4 not evaluated."""
    nan = np.nan
    fields = dict(
        points=np.arange(15.0).reshape(5, 3), rotation=np.zeros(3), shape=(5,), kind="points",
        axes=(), axis_names=(), plane=None,
        evaluated=np.array([1, 1, 1, 1, 0], bool), reachable=np.array([1, 0, 1, 1, 0], bool),
        singular=np.array([0, 0, 0, 1, 0], bool), rank=np.array([6, -1, 6, 5, -1], np.int8),
        indices={"c_tx": np.array([2.0, nan, 4.0, nan, nan]),
                 "k_tran_min": np.array([10.0, nan, 30.0, nan, nan])},
        vectors={}, matrices={}, robot_name="hand", units={"length": "m", "force": "kN"})
    fields.update(over)
    return StiffnessMap(**fields)


def test_statistics_over_valid_points_only():
    m = hand_map()
    s = m.statistics()
    assert (s["c_tx"].count, s["c_tx"].min, s["c_tx"].mean, s["c_tx"].max) == (2, 2.0, 3.0, 4.0)
    assert (s["c_tx"].argmin, s["c_tx"].argmax) == (0, 2)
    assert (s["k_tran_min"].min, s["k_tran_min"].mean, s["k_tran_min"].max) == (10.0, 20.0, 30.0)
    assert s["c_tx"].unit == "m/kN" and s["k_tran_min"].unit == "kN/m"
    np.testing.assert_array_equal(m.status, [M.OK, M.UNREACHABLE, M.OK, M.SINGULAR,
                                             M.NOT_EVALUATED])
    assert m.counts() == {"ok": 2, "not evaluated": 1, "unreachable": 1, "singular": 1,
                          "loaded unstable": 0, "loaded failed": 0}


def test_statistics_ignore_values_at_invalid_points():
    """A (wrong) finite value stored at an invalid point does not enter the statistics, and a valid
    point without a finite value is not counted either."""
    m = hand_map(indices={"c_tx": np.array([2.0, -100.0, 4.0, 1e9, 7.0]),
                          "k_tran_min": np.array([10.0, 1.0, np.nan, 1.0, 1.0])})
    s = m.statistics()
    assert (s["c_tx"].count, s["c_tx"].min, s["c_tx"].max) == (2, 2.0, 4.0)
    assert (s["k_tran_min"].count, s["k_tran_min"].mean) == (1, 10.0)


def test_statistics_of_an_empty_selection():
    m = hand_map(evaluated=np.zeros(5, bool))
    s = m.statistics()["c_tx"]
    assert s.count == 0 and np.isnan(s.mean) and s.argmin == -1
    assert "0" in m.summary()


def test_index_ratio(puu, prpar):
    pts = np.array([[0.0, 0.0, 0.0], [40.0, 0.0, -30.0], [400.0, 0.0, 0.0]])
    a, b = stiffness_map(puu, pts), stiffness_map(prpar, pts)
    r = index_ratio(a, b, "c_rx")
    assert np.isnan(r[2])                                   # unreachable for both
    for i in range(2):
        ca = puu.stiffness(puu.posture(pts[i])).compliance[3, 3]
        cb = prpar.stiffness(prpar.posture(pts[i])).compliance[3, 3]
        # a quotient of two identically computed values (see the module comment)
        assert r[i] == pytest.approx(ca / cb, rel=1e-9)
    with pytest.raises(PkmstiffError, match="same points"):
        index_ratio(a, stiffness_map(puu, pts[:2]), "c_rx")


# == loaded mode ===================================================================================
def test_loaded_deflection_matches_robot_loaded(puu):
    pts = np.array([[0.0, 0.0, 0.0], [-60.0, 40.0, 20.0], [100.0, 90.0, -50.0], [500.0, 0, 0]])
    w = np.array([100.0, -50.0, 200.0, 0.0, 0.0, 0.0])
    m = stiffness_map(puu, pts, wrench=w, loaded=True, matrices=MATRICES, chunk=3)
    assert list(m.reachable) == [True, True, True, False]
    assert (m.loaded_converged == m.reachable).all() and (m.stable == m.reachable).all()
    for i in range(3):
        ref = puu.loaded(puu.posture(pts[i]), wrench=w, steps=5)
        d = ref.displacement
        # the map runs the same 5-step solve: identical in practice (measured 0); the bounds allow
        # another load path's 1e-10 solver tolerance: ~ 1e-9 on displacements (rtol 1e-7), times
        # cond(K) ~ 5e3 on compliances and eigenvalues (rel 1e-6)
        np.testing.assert_allclose(m.vectors["loaded_displacement"][i], d, rtol=1e-7,
                                   atol=1e-9 * np.abs(d).max())
        assert m.indices["loaded_defl_t"][i] == pytest.approx(np.linalg.norm(d[:3]), rel=1e-7)
        assert m.indices["loaded_defl_r"][i] == pytest.approx(np.linalg.norm(d[3:]), rel=1e-6)
        CL = ref.compliance
        np.testing.assert_allclose(m.matrices["loaded_compliance"][i], CL, rtol=1e-6,
                                   atol=1e-9 * np.abs(CL).max())
        for j, ax in enumerate(("tx", "ty", "tz", "rx", "ry", "rz")):
            assert m.indices[f"loaded_c_{ax}"][i] == pytest.approx(CL[j, j], rel=1e-6)
        assert m.indices["loaded_min_eig"][i] == pytest.approx(float(ref.min_eigenvalue), rel=1e-6)
        np.testing.assert_allclose(m.matrices["loaded_stiffness"][i], ref.stiffness, rtol=1e-6,
                                   atol=1e-9 * np.abs(ref.stiffness).max())
    # the linear deflection differs from the loaded one, but not by much at this load (a physics
    # bound: the geometric stiffness at this load changes K by a few %)
    lin, ld = m.indices["defl_t"][:3], m.indices["loaded_defl_t"][:3]
    assert np.all(np.abs(ld / lin - 1) < 0.5)
    assert np.isnan(m.indices["loaded_defl_t"][3]) and m.status[3] == M.UNREACHABLE
    s = m.statistics()["loaded_defl_t"]
    assert s.count == 3


def test_loaded_results_agree_across_chunks_to_solver_tolerance(puu):
    """Unloaded quantities are bit-identical across chunk sizes; the loaded ones agree to the
    equilibrium tolerance only, because the library's platform Newton iteration stops when *all*
    postures of a batch have converged (so batch companions add iterations)."""
    pts = box_grid(-100, 100, -100, 100, -100, 100, 2)
    a = stiffness_map(puu, pts, wrench=WRENCH, loaded=True, chunk=3)
    b = stiffness_map(puu, pts, wrench=WRENCH, loaded=True, chunk=100)
    # each posture's platform Newton now stops on its own test (loaded._platform_newton), so the
    # chunk changes nothing (measured identical on every BLAS kernel tried); rtol 1e-8 would also
    # hold a companion's extra, quadratically converged iteration
    assert_maps_identical(a, b, loaded_rtol=1e-8)


def test_loaded_failure_marks_the_point_only(puu, monkeypatch):
    """A point whose loaded equilibrium cannot be found is marked 'loaded failed'; the other
    points of its chunk are still evaluated."""
    import pkmstiff.loaded as loaded_mod

    real = loaded_mod.solve_loaded
    target = np.array([60.0, 0.0, 0.0])

    def flaky(robot, posture, **kw):
        if np.any(np.all(posture.position == target, axis=1)):
            raise pkmstiff.ConvergenceError("no equilibrium (test)")
        return real(robot, posture, **kw)

    monkeypatch.setattr(loaded_mod, "solve_loaded", flaky)
    pts = np.array([[0.0, 0.0, 0.0], target, [-30.0, 10.0, 0.0], [20.0, 20.0, 20.0]])
    m = stiffness_map(puu, pts, wrench=WRENCH, loaded=True)
    np.testing.assert_array_equal(m.loaded_converged, [True, False, True, True])
    assert m.status[1] == M.LOADED_FAILED and m.valid[1] and not m.loaded_valid[1]
    assert np.isnan(m.indices["loaded_defl_t"][1]) and np.isfinite(m.indices["defl_t"][1])
    assert m.statistics()["loaded_defl_t"].count == 3 and m.statistics()["defl_t"].count == 4


def test_unstable_points_are_marked(puu, monkeypatch):
    """Points whose loaded equilibrium is unstable are marked 'loaded unstable' and left out of the
    loaded statistics (instability simulated: the library marks it, the map must pass it on)."""
    import dataclasses

    import pkmstiff.loaded as loaded_mod

    real = loaded_mod.solve_loaded

    def unstable_second(robot, posture, **kw):
        res = real(robot, posture, **kw)
        stable = np.array(res.stable, dtype=bool)
        stable[np.all(posture.position == [10.0, 0.0, 0.0], axis=1)] = False
        return dataclasses.replace(res, stable=stable)

    monkeypatch.setattr(loaded_mod, "solve_loaded", unstable_second)
    pts = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [0.0, 10.0, 0.0]])
    m = stiffness_map(puu, pts, wrench=WRENCH, loaded=True)
    np.testing.assert_array_equal(m.stable, [True, False, True])
    np.testing.assert_array_equal(m.status, [M.OK, M.UNSTABLE, M.OK])
    assert m.statistics()["loaded_defl_t"].count == 2
    assert "1 loaded unstable" in m.summary()


# == interruption and progress =====================================================================
class StopAfter:
    def __init__(self, k):
        self.k, self.calls = k, []

    def __call__(self, done, total):
        self.calls.append((done, total))
        if len(self.calls) == self.k:
            raise KeyboardInterrupt


def test_interrupt_keeps_the_points_done(puu, big_box, box_map):
    stop = StopAfter(3)
    with pytest.warns(RuntimeWarning, match="interrupted: 21 of 125"):
        m = stiffness_map(puu, big_box, wrench=WRENCH, chunk=7, progress=stop)
    assert stop.calls == [(7, 125), (14, 125), (21, 125)]
    assert m.interrupted and len(m) == 125
    done = np.arange(125) < 21
    np.testing.assert_array_equal(m.evaluated, done)
    np.testing.assert_array_equal(m.status[~done], M.NOT_EVALUATED)
    assert not m.reachable[~done].any() and np.all(m.rank[~done] == -1)
    for k, v in m.indices.items():
        assert np.array_equal(v[done], box_map.indices[k][done], equal_nan=True), k
        assert np.isnan(v[~done]).all()
    assert np.array_equal(m.matrices["compliance"][done], box_map.matrices["compliance"][done],
                          equal_nan=True)
    s = m.statistics()["c_tx"]
    assert s.count == int((box_map.valid & done).sum())
    assert "104 not evaluated" in m.summary()


def test_interrupt_during_a_chunk_discards_that_chunk(puu, monkeypatch):
    real = maps_run._evaluate_chunk
    calls = []

    def interrupt_third(*a, **kw):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(*a, **kw)

    monkeypatch.setattr(maps_run, "_evaluate_chunk", interrupt_third)
    pts = box_grid(-50, 50, -50, 50, 0, 0, (5, 2, 1))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        m = stiffness_map(puu, pts, chunk=3)
    np.testing.assert_array_equal(m.evaluated, np.arange(10) < 6)
    assert m.valid.sum() == 6


def test_interrupt_can_raise_with_the_partial_map(puu, big_box):
    with pytest.raises(KeyboardInterrupt) as exc:
        stiffness_map(puu, big_box, chunk=50, progress=StopAfter(1), on_interrupt="raise")
    partial = exc.value.partial_map
    assert partial.interrupted and partial.evaluated.sum() == 50


def test_saved_partial_map_round_trips(puu, big_box, tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        m = stiffness_map(puu, big_box, chunk=40, progress=StopAfter(2))
    back = load_map(m.save(tmp_path / "partial.npz"))
    assert back.interrupted and back.evaluated.sum() == 80
    assert_maps_identical(m, back)


def test_progress_bar_output():
    buf = io.StringIO()
    bar = ProgressBar(stream=buf, label="test", interval_file=0.0)
    for done in (10, 50, 100):
        bar(done, 100)
    lines = buf.getvalue().splitlines()
    assert len(lines) == 3
    assert "10/100" in lines[0] and "ETA" in lines[0] and "100.0%" in lines[-1]
    assert "#" * 30 in lines[-1]
    assert ProgressBar._clock(3725) == "1:02:05" and ProgressBar._clock(65) == "01:05"


def test_progress_true_draws_a_bar_on_stderr(puu, capsys):
    stiffness_map(puu, np.zeros((3, 3)), progress=True, chunk=2)
    err = capsys.readouterr().err
    assert "3/3" in err and "100.0%" in err


# == memory ========================================================================================
def test_memory_grows_by_the_stored_bytes_per_point_only(puu):
    """Peak traced memory for N1 and N2 points: the working memory of a chunk does not grow with N,
    and the increment per point is what is stored (float32 indices, no matrices: about 60 B, plus
    the 24 B of the input points). Extrapolated to 10 million points this stays within 2 GB."""
    rng = np.random.default_rng(1)

    def peak(n):
        pts = rng.uniform(-60.0, 110.0, size=(n, 3))   # inside the workspace
        tracemalloc.start()
        try:
            stiffness_map(puu, pts, chunk=256, matrices=(), dtype="float32")
            return tracemalloc.get_traced_memory()[1]
        finally:
            tracemalloc.stop()

    n1, n2 = 512, 2048
    p1, p2 = peak(n1), peak(n2)
    per_point = (p2 - p1) / (n2 - n1)
    stored = M.storage_per_point(matrices=(), dtype="float32")   # includes the 24 B of a point
    assert per_point + 24 <= stored * 1.1
    working = p1 - per_point * n1
    assert working < 64e6
    assert (per_point + 24) * 10_000_000 + working < 2e9
    assert stored * 10_000_000 < 1e9


def test_storage_estimate():
    assert M.storage_per_point(matrices=(), dtype="float32") < \
        M.storage_per_point(matrices=(), dtype="float64") < \
        M.storage_per_point(wrench=True) < M.storage_per_point(wrench=True, loaded=True,
                                                               matrices=MATRICES)
    f64 = M.storage_per_point()
    assert f64 >= 2 * 36 * 8                                # two 6x6 float64 matrices


# == files =========================================================================================
def test_npz_round_trip(box_map, tmp_path):
    path = box_map.save(tmp_path / "m.npz")
    back = load_map(path)
    assert_maps_identical(box_map, back)
    assert (back.kind, back.shape, back.robot_name, back.units) == \
        (box_map.kind, box_map.shape, box_map.robot_name, box_map.units)
    np.testing.assert_array_equal(back.wrench, box_map.wrench)
    for a, b in zip(back.axes, box_map.axes):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(back.status, box_map.status)


def test_csv_round_trip_and_header(box_map, tmp_path):
    path = box_map.to_csv(tmp_path / "m.csv")
    lines = path.read_text().splitlines()
    assert lines[0].startswith("# pkmstiff-map/1 ")
    meta = json.loads(lines[0][len("# pkmstiff-map/1 "):])
    assert meta["robot"] == box_map.robot_name and meta["shape"] == [5, 5, 5]
    header = lines[1].split(",")
    assert header[:4] == ["point", "x [mm]", "y [mm]", "z [mm]"]
    assert "c_tx [mm/N]" in header and "c_rx [rad/(N mm)]" in header
    assert "k_tran_min [N/mm]" in header and "defl_t [mm]" in header
    assert "deflection_rz [rad]" in header
    assert len(lines) == 2 + len(box_map)
    back = load_map(path)
    assert back.matrices == {}                                 # not written by default
    import dataclasses
    assert_maps_identical(dataclasses.replace(box_map, matrices={}), back)
    # with matrices; and any CSV reader that skips '#' comments reads it
    path2 = box_map.to_csv(tmp_path / "m2.csv", matrices=True)
    assert_maps_identical(box_map, load_map(path2))
    data = np.genfromtxt(path2, delimiter=",", comments="#", skip_header=2)
    assert data.shape == (125, len(lines[1].split(",")) + 72)
    # a map CSV is also a points file
    np.testing.assert_array_equal(load_points(path).points, box_map.points)


def test_float32_storage_round_trips(puu, tmp_path):
    m = stiffness_map(puu, plane_grid("z=0", (-320, 320, -320, 320), 4), dtype="float32",
                      matrices=("compliance",))
    assert m.indices["c_tx"].dtype == np.float32 and m.matrices["compliance"].dtype == np.float32
    assert m.points.dtype == np.float64
    ref = stiffness_map(puu, plane_grid("z=0", (-320, 320, -320, 320), 4))
    np.testing.assert_array_equal(m.indices["c_tx"], ref.indices["c_tx"].astype(np.float32))
    assert_maps_identical(m, load_map(m.to_csv(tmp_path / "f.csv", matrices=True)))
    assert_maps_identical(m, load_map(m.save(tmp_path / "f.npz")))


def test_load_map_errors(tmp_path):
    (tmp_path / "x.csv").write_text("x,y,z\n1,2,3\n")
    with pytest.raises(PkmstiffError, match="not a map CSV"):
        load_map(tmp_path / "x.csv")
    with pytest.raises(PkmstiffError, match="not found"):
        load_map(tmp_path / "none.npz")
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(PkmstiffError, match="not a readable"):
        load_map(tmp_path / "bad.npz")


# == options =======================================================================================
def test_rotation_per_point_and_constant(puu):
    pts = np.array([[0.0, 0.0, 0.0], [20.0, 10.0, 0.0]])
    rot = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    a = stiffness_map(puu, pts, rotation=rot)
    b = stiffness_map(puu, PointSet(pts, (2,), rotation=rot))
    c = stiffness_map(puu, pts)
    assert a.rotation.shape == (2, 3) and c.rotation.shape == (3,)
    assert np.array_equal(a.indices["c_tx"], c.indices["c_tx"])
    assert np.array_equal(b.indices["c_tx"], c.indices["c_tx"])
    # a rotated platform the 3-PUU cannot hold (its U-U legs keep the orientation): unreachable
    d = stiffness_map(puu, pts, rotation=[0.0, 0.0, 0.3])
    assert not d.reachable.any()


def test_batch_shaped_points_keep_their_shape(puu):
    pts = np.zeros((2, 3, 3))
    pts[..., 0] = np.arange(6.0).reshape(2, 3) * 10
    m = stiffness_map(puu, pts)
    assert m.shape == (2, 3) and m.grid("c_tx").shape == (2, 3)


@pytest.mark.parametrize("kwargs, match", [
    (dict(loaded=True), "needs a wrench"),
    (dict(wrench=[1, 2, 3]), "6 finite"),
    (dict(chunk=0), "chunk"),
    (dict(matrices=("nope",)), "unknown matrix"),
    (dict(matrices=("loaded_compliance",)), "needs loaded"),
    (dict(dtype="int32"), "dtype"),
    (dict(rotation=[[0, 0, 0]] * 3), "rotation"),
    (dict(on_interrupt="ignore"), "on_interrupt"),
])
def test_bad_options(puu, kwargs, match):
    with pytest.raises(PkmstiffError, match=match):
        stiffness_map(puu, np.zeros((2, 3)), **kwargs)


def test_unknown_index_names(box_map):
    with pytest.raises(PkmstiffError, match="no index named 'zz'"):
        box_map.index("zz")
    assert set(box_map.indices) <= set(INDEX_INFO)
    assert set(STATUS) == set(range(7))  # 6: out of limits (issue 14)


# == the command ===================================================================================
def run_cli(*argv):
    out = io.StringIO()
    code = main([str(a) for a in argv], out=out)
    return code, out.getvalue()


def test_cli_box_summary_and_files(box_map, tmp_path, capsys):
    code, text = run_cli("map", PUU, "--box", -300, 300, -300, 300, -300, 300, "--n", 5,
                         "--wrench", *WRENCH, "--chunk", 40, "-o", tmp_path / "m.npz",
                         "--csv", tmp_path / "m.csv", "--no-progress")
    assert code == 0, capsys.readouterr().err
    assert capsys.readouterr().err == ""
    m = load_map(tmp_path / "m.npz")
    ref = box_map                      # the same box and wrench through the library
    assert_maps_identical(dataclass_like(m, ref), ref)
    c = ref.counts()
    assert f"{c['unreachable']} unreachable" in text and f"{c['ok']} valid" in text
    s = ref.statistics()["c_tx"]
    row = next(line for line in text.splitlines() if line.strip().startswith("c_tx "))
    assert row.split()[1:] == ["mm/N", str(s.count), f"{s.min:.4g}", f"{s.mean:.4g}",
                               f"{s.max:.4g}"]
    assert "defl_t" in text and "wrote" in text
    assert load_map(tmp_path / "m.csv").shape == (5, 5, 5)


def test_cli_points_file_and_plane(puu, tmp_path):
    (tmp_path / "p.csv").write_text("x,y,z\n0,0,0\n10,20,30\n400,0,0\n")
    code, text = run_cli("map", PUU, "--points", tmp_path / "p.csv", "--no-progress",
                         "-o", tmp_path / "p.npz")
    assert code == 0
    m = load_map(tmp_path / "p.npz")
    assert list(m.reachable) == [True, True, False] and "1 unreachable" in text
    code, text = run_cli("map", PUU, "--plane", "y=10", "--extent", -50, 50, -40, 40, "--n", 3, 2,
                         "--no-progress", "-o", tmp_path / "pl.npz")
    assert code == 0
    m = load_map(tmp_path / "pl.npz")
    assert m.shape == (3, 2) and m.plane == ("y", 10.0) and np.all(m.points[:, 1] == 10.0)
    assert "grid on the plane y = 10" in text


def test_cli_index_computed_on_request(puu, tmp_path, capsys):
    """`--index k_rot_min` asks for an index maps compute only on request: it is in the file and
    equals the smallest eigenvalue of the rotational block of K from the library; a wrench index
    without --wrench is refused with a hint."""
    code, _ = run_cli("map", PUU, "--box", -20, 20, -20, 20, -20, 20, "--n", 2, "--index",
                      "k_rot_min", "--no-progress", "-o", tmp_path / "k.npz")
    assert code == 0
    m = load_map(tmp_path / "k.npz")
    K = puu.stiffness(puu.posture(m.points)).stiffness
    expected = np.linalg.eigvalsh(0.5 * (K[:, 3:, 3:] + np.swapaxes(K[:, 3:, 3:], 1, 2)))[:, 0]
    # the smallest eigenvalue of the same symmetrised 3x3 block: relative error <= EPS cond of the
    # block (~ 10) for any backward-stable solver (Weyl): rtol 1e-12 (measured identical)
    np.testing.assert_allclose(m.index("k_rot_min"), expected, rtol=1e-12)
    code, _ = run_cli("map", PUU, "--box", -1, 1, -1, 1, -1, 1, "--n", 2, "--index", "defl_tx",
                      "--no-progress")
    assert code == 2 and "add --wrench" in capsys.readouterr().err


def test_cli_progress_goes_to_stderr(tmp_path, capsys):
    code, _ = run_cli("map", PUU, "--plane", "z=0", "--extent", -10, 10, -10, 10, "--n", 2)
    assert code == 0
    assert "4/4" in capsys.readouterr().err


def test_cli_compare_and_plot(tmp_path, puu, prpar):
    pytest.importorskip("matplotlib")
    code, text = run_cli("map", PUU, "--plane", "z=0", "--extent", -100, 100, -100, 100,
                         "--n", 3, "--compare", PRPAR, "--plot", tmp_path / "c.png",
                         "--no-progress", "-o", tmp_path / "a.npz")
    assert code == 0
    assert (tmp_path / "c.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    a, b = load_map(tmp_path / "a.npz"), load_map(tmp_path / "a.compare.npz")
    assert a.robot_name == puu.name and b.robot_name == prpar.name
    r = index_ratio(a, b, "c_rx")
    row = next(line for line in text.splitlines() if line.strip().startswith("c_rx ")
               and "Comparison" not in line and len(line.split()) == 6)
    # the table prints 4 significant digits: rounding error <= 5e-4 relative (rel 1e-3)
    assert float(row.split()[3]) == pytest.approx(np.median(r[np.isfinite(r)]), rel=1e-3)


@pytest.mark.parametrize("argv, match", [
    ([], "say where to evaluate"),
    (["--box", 0, 1, 0, 1, 0, 1, "--points", "p.csv"], "cannot be combined"),
    (["--box", 0, 1, 0, 1, 0, 1, "--loaded"], "--loaded needs --wrench"),
    (["--box", 0, 1, 0, 1, 0, 1, "--index", "defl_t"], "no index 'defl_t'"),
    (["--box", 0, 1, 0, 1, 0, 1, "--n", 2, 2], "one number or three"),
    (["--extent", 0, 1, 0, 1], "--extent goes with --plane"),
    (["--plane", "q=1"], "x, y or z"),
    (["--box", 0, 1, 0, 1, 0, 1, "-o", "m.csv"], ".npz"),
    (["--points", "missing.csv"], "not found"),
])
def test_cli_errors_are_one_line(argv, match, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, _ = run_cli("map", PUU, "--no-progress", *argv)
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("pkmstiff: error: ") and match in err


def test_cli_interrupt_saves_the_partial_map(tmp_path, monkeypatch, capsys):
    real = maps_run._evaluate_chunk
    calls = []

    def interrupt_second(*a, **kw):
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*a, **kw)

    monkeypatch.setattr(maps_run, "_evaluate_chunk", interrupt_second)
    code, text = run_cli("map", PUU, "--box", -50, 50, -50, 50, -50, 50, "--n", 3, "--chunk", 10,
                         "--no-progress", "-o", tmp_path / "m.npz")
    assert code == 130
    assert "interrupted: Orthoglide 3-PUU: 10 of 27 points" in capsys.readouterr().err
    m = load_map(tmp_path / "m.npz")
    assert m.interrupted and m.evaluated.sum() == 10
    assert "17 not evaluated" in text


def test_points_header_never_drops_rotations_unseen(tmp_path):
    # rotations under other names: ignored as "other columns" by a map (a map CSV has index
    # columns), refused where other columns are not allowed (a study); a partial rx ry rz always
    from pkmstiff.maps import load_points

    other = tmp_path / "rpy.txt"
    other.write_text("x y z roll pitch yaw\n1 2 3 0.1 0 0\n")
    assert load_points(other).rotation is None
    with pytest.raises(pkmstiff.InputError, match="column 'roll', which is none of x, y, z"):
        load_points(other, other_columns=False)
    partial = tmp_path / "partial.txt"
    partial.write_text("x y z rx ry\n1 2 3 0.1 0\n")
    for strict in (True, False):
        with pytest.raises(pkmstiff.InputError, match="names rx, ry but not all of rx, ry, rz"):
            load_points(partial, other_columns=not strict)
    full = tmp_path / "full.txt"
    full.write_text("x y z rx ry rz\n1 2 3 0.1 0 0.2\n")
    np.testing.assert_array_equal(load_points(full, other_columns=False).rotation, [[0.1, 0, 0.2]])
