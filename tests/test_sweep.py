"""Design studies (``pkmstiff sweep``): study parsing and errors, values against direct library calls,
per-variant statistics, determinism in-process vs on a Dask LocalCluster of worker processes, the CLI.

The reference values are computed here without the sweep module: the robot file is read with
``yaml.safe_load``, the design values are written into the dict by hand, and the indices are taken
from ``robot.stiffness(robot.posture(p)).compliance`` (one pose at a time) with numpy. A study's
result arrays are also pinned, bit for bit, to :func:`pkmstiff.maps.stiffness_map` of each variant,
whose index table (:data:`pkmstiff.maps.INDEX_INFO`) and box grid the study format shares.
"""

from __future__ import annotations

import csv
import io
import json
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

import pkmstiff
from pkmstiff import PkmstiffError, UnreachablePoseError, robot_from_dict
from pkmstiff import maps
from pkmstiff import sweep as S
from pkmstiff.cli import main
from pkmstiff.sweep import (
    DaskUnavailableError,
    NothingReachableError,
    ParameterPathError,
    StudyFileError,
    SweepError,
    SweepInterrupted,
    box_grid,
    load_study,
    parse_path,
    run_study,
    set_parameter,
    study_from_dict,
)

ROOT = Path(__file__).resolve().parents[1]
ORTHOGLIDE = ROOT / "examples" / "orthoglide_3puu.yaml"
EXAMPLE_STUDY = ROOT / "examples" / "study_leg_diameter.yaml"

LEG_D = [12.0, 20.0]
K_ACT = [3000.0, 5000.0]
WRENCH = [100.0, -50.0, 30.0, 2000.0, 0.0, -1000.0]
#: tool points (mm); the last one is far outside the workspace
POINTS = [[0.0, 0.0, 0.0], [60.0, -40.0, 20.0], [-80.0, 50.0, 90.0], [120.0, 100.0, -60.0],
          [-30.0, -90.0, -100.0], [1000.0, 0.0, 0.0]]
UNREACHABLE = 5
INDICES = ["c_tx", "c_ty", "c_tz", "c_rx", "c_ry", "c_rz", "c_tran_max", "c_rot_max", "k_tran_min",
           "k_rot_min", "k_tran_cond", "defl_tx", "defl_ty", "defl_tz", "defl_rx", "defl_ry",
           "defl_rz", "defl_t", "defl_r"]


def study_dict(**changes) -> dict:
    d = {
        "format": "pkmstiff-study/1",
        "name": "test study",
        "robot": str(ORTHOGLIDE),
        "variables": [
            {"name": "leg_d", "path": "springs.leg.beam.section.circle.diameter", "values": LEG_D},
            {"name": "k_act", "path": "chains[0].elements[0].stiffness", "values": K_ACT},
        ],
        "points": {"list": POINTS},
        "wrench": WRENCH,
        "indices": INDICES,
        "chunk": 4,
    }
    d.update(changes)
    return d


@pytest.fixture(scope="module", autouse=True)
def _one_backend():
    """The module's runs compare bits across runs, chunkings and schedulers: all on one backend
    (under the automatic choice a later run of a process may take the other one, whose bits
    differ by round-off; user guide, "The automatic choice")."""
    from pkmstiff import _backends

    with _backends.backend("numba" if _backends._numba_available() else "numpy"):
        yield


@pytest.fixture(scope="module")
def study():
    return study_from_dict(study_dict(), source=str(ROOT / "tests" / "study.yaml"))


@pytest.fixture(scope="module")
def local(study):
    return run_study(study)


def reference(leg_d, k_act, point):
    """Index values at one (variant, point) by direct library calls on a hand-edited robot dict."""
    data = yaml.safe_load(ORTHOGLIDE.read_text())
    data["springs"]["leg"]["beam"]["section"]["circle"]["diameter"] = leg_d
    for chain in data["chains"]:  # the three chains alias one element list; set it for each anyway
        chain["elements"][0]["stiffness"] = k_act
    robot = robot_from_dict(data, str(ORTHOGLIDE))
    result = robot.stiffness(robot.posture(np.array(point)))
    C, K = result.compliance, result.stiffness
    d = C @ np.array(WRENCH)
    ct, kt, kr = (np.linalg.eigvalsh(M) for M in (C[:3, :3], K[:3, :3], K[3:, 3:]))
    values = dict(zip(("c_tx", "c_ty", "c_tz", "c_rx", "c_ry", "c_rz"), np.diag(C)))
    values.update(c_tran_max=ct[-1], c_rot_max=np.linalg.eigvalsh(C[3:, 3:])[-1], k_tran_min=kt[0],
                  k_rot_min=kr[0], k_tran_cond=kt[-1] / kt[0], defl_t=np.linalg.norm(d[:3]),
                  defl_r=np.linalg.norm(d[3:]))
    values.update(zip(("defl_tx", "defl_ty", "defl_tz", "defl_rx", "defl_ry", "defl_rz"), d))
    return np.array([values[name] for name in INDICES])


# -- study files ----------------------------------------------------------------------------------
def test_example_study_parses():
    s = load_study(EXAMPLE_STUDY)
    assert s.robot_source == str(ORTHOGLIDE)
    assert [v.name for v in s.variables] == ["leg_d", "k_act"]
    assert s.variables[1].values == tuple(np.linspace(2000, 6000, 3))
    variants = s.variants()
    assert len(variants) == 3 * 3
    assert variants[:4] == [(12.0, 2000.0), (12.0, 4000.0), (12.0, 6000.0), (15.6, 2000.0)]
    assert s.points.shape == (125, 3) and s.rotation.shape == (125, 3)
    assert len({tuple(p) for p in s.points}) == 125
    assert np.array_equal(np.unique(s.points[:, 0]), np.linspace(-100, 100, 5))
    assert s.wrench is not None and s.chunk == 32


def test_box_grid_order_and_degenerate_axis():
    pts = box_grid([0, 1, 10, 20, 5, 5], [2, 3, 4])
    assert pts.shape == (2 * 3 * 1, 3)  # z0 == z1: one value
    assert pts[:3].tolist() == [[0, 10, 5], [0, 15, 5], [0, 20, 5]]  # x slowest, z fastest
    assert pts[3].tolist() == [1, 10, 5]


def test_box_grid_is_the_maps_grid_with_one_point_on_flat_axes():
    box, n = [-100, 100, -50, 80, -30, 0], [5, 4, 3]
    assert box_grid(box, n).tobytes() == maps.box_grid(*box, n).points.tobytes()
    assert box_grid(box, 4).tobytes() == maps.box_grid(*box, 4).points.tobytes()
    # an axis with x0 == x1: one value whatever its n (maps.box_grid repeats it n times)
    flat = [-100, 100, 7, 7, -30, 0]
    assert box_grid(flat, 5).tobytes() == maps.box_grid(*flat, [5, 1, 5]).points.tobytes()
    assert len(maps.box_grid(*flat, 5)) == 125 and len(box_grid(flat, 5)) == 25
    # n = 1 on an axis with x0 < x1: its lower bound, as in maps.box_grid
    assert box_grid(box, [1, 1, 1]).tolist() == [[-100, -50, -30]]
    # the study's box is this grid
    s = study_from_dict(study_dict(points={"box": flat, "n": [3, 4, 2]}))
    assert s.points.tobytes() == box_grid(flat, [3, 4, 2]).tobytes()
    assert s.points.tolist() == maps.box_grid(*flat, [3, 1, 2]).points.tolist()


# -- the index table, shared with pkmstiff.maps ----------------------------------------------------
def test_study_indices_are_the_maps_table():
    assert set(S.INDICES) == set(INDICES)  # every name the study format documents
    for name, (meaning, unit, needs_wrench) in S.INDICES.items():
        group, maps_unit, maps_meaning = maps.INDEX_INFO[name]
        assert (meaning, unit, needs_wrench) == (maps_meaning, maps_unit, group == "wrench")
    assert not [k for k, (g, _, _) in maps.INDEX_INFO.items()
                if g in ("unloaded", "wrench") and k not in S.INDICES]
    assert set(S.DEFAULT_INDICES) | set(S.DEFAULT_WRENCH_INDICES) <= set(S.INDICES)
    assert all(S.INDICES[k][2] for k in S.DEFAULT_WRENCH_INDICES)
    assert S.STATUS == {0: "ok", 1: "not evaluated", 2: "unreachable", 3: "singular",
                        6: "out of limits"}
    assert all(maps.STATUS[code] == name for code, name in S.STATUS.items())
    s = study_from_dict(study_dict(robot=str(ROOT / "examples" / "gough_stewart_6ups.yaml"),
                                   variables=[]))
    assert s.index_units() == tuple(maps.index_unit(k, {"length": "mm", "force": "N"})
                                    for k in INDICES)
    assert dict(zip(INDICES, s.index_units()))["k_rot_min"] == "N mm/rad"


def test_optional_indices_of_a_map(puu):
    pts = np.array(POINTS[:3] + POINTS[UNREACHABLE:])
    plain = maps.stiffness_map(puu, pts, wrench=WRENCH)
    assert not set(maps.OPTIONAL_INDICES) & set(plain.indices)   # a map keeps them only on request
    m = maps.stiffness_map(puu, pts, wrench=WRENCH, extra_indices=maps.OPTIONAL_INDICES)
    assert list(m.indices) == [k for k in maps.INDEX_INFO if k in plain.indices
                               or k in maps.OPTIONAL_INDICES]
    for k in plain.indices:
        assert m.indices[k].tobytes() == plain.indices[k].tobytes(), k
    for j, c in enumerate(("tx", "ty", "tz", "rx", "ry", "rz")):
        assert m.indices[f"defl_{c}"].tobytes() == m.vectors["deflection"][:, j].tobytes()
    ok = m.valid
    K = m.matrices["stiffness"][ok]
    # numpy's eigvalsh to the bit on the numpy backend; the compiled backend's 3x3 eigen-solver
    # (taken once the kernels are in use in the process) agrees to a few eps of the block's norm
    ref = np.linalg.eigvalsh(K[:, 3:, 3:])[:, 0]
    np.testing.assert_allclose(m.indices["k_rot_min"][ok], ref, rtol=0,
                               atol=16 * np.finfo(float).eps * np.abs(K[:, 3:, 3:]).max())  # solvers' rounding
    # another eigen-solver (general, not symmetric) on the same 3x3 blocks: the smallest
    # eigenvalue to EPS cond(K_rot) relative (cond ~ 10 here): rtol 1e-12
    np.testing.assert_allclose(m.indices["k_rot_min"][ok],
                               [np.linalg.eigvals(k[3:, 3:]).real.min() for k in K], rtol=1e-12)
    assert np.isnan(m.indices["k_rot_min"][~ok]).all() and (~ok).sum() == 1
    assert m.unit("k_rot_min") == "N mm/rad" and m.unit("defl_rz") == "rad"
    assert maps.storage_per_point(wrench=True, extra_indices=maps.OPTIONAL_INDICES) == \
        maps.storage_per_point(wrench=True) + 8 * len(maps.OPTIONAL_INDICES)
    with pytest.raises(PkmstiffError, match="index 'defl_tx' needs a wrench"):
        maps.stiffness_map(puu, pts, extra_indices=["defl_tx"])
    with pytest.raises(PkmstiffError, match="'c_tx' is not an index computed on request"):
        maps.stiffness_map(puu, pts, extra_indices=["c_tx"])


def test_evaluate_points_checks_index_names(puu):
    with pytest.raises(SweepError, match="unknown index 'loaded_defl_t'; known: c_tx, c_ty"):
        S.evaluate_points(puu, POINTS[:1], indices=["loaded_defl_t"])
    with pytest.raises(SweepError, match="index 'defl_r' needs a wrench"):
        S.evaluate_points(puu, POINTS[:1], indices=["c_tx", "defl_r"])
    values, status = S.evaluate_points(puu, np.zeros((0, 3)), wrench=WRENCH, indices=INDICES)
    assert values.shape == (0, len(INDICES)) and status.shape == (0,) and status.dtype == np.int8
    values, status = S.evaluate_points(puu, POINTS, rotation=np.zeros((len(POINTS), 3)),
                                       indices=["k_rot_min"])
    assert status.tolist() == [0, 0, 0, 0, 0, 2] and values.dtype == np.float64
    assert np.isfinite(values[:UNREACHABLE]).all() and np.isnan(values[UNREACHABLE]).all()


def test_zip_and_rotation_and_points_file(tmp_path):
    (tmp_path / "pts.csv").write_text("x,y,z,rx,ry,rz\n0,0,0,0,0,0.1\n# a comment\n10,0,0,0,0.05,0\n")
    s = study_from_dict(study_dict(combine="zip", points={"file": "pts.csv"}),
                        source=str(tmp_path / "s.yaml"))
    assert s.variants() == [(12.0, 3000.0), (20.0, 5000.0)]
    assert s.points.tolist() == [[0, 0, 0], [10, 0, 0]]
    assert s.rotation.tolist() == [[0, 0, 0.1], [0, 0.05, 0]]
    s = study_from_dict(study_dict(rotation=[0, 0, 0.2], points={"box": [0, 10, 0, 0, 0, 0], "n": 3}))
    assert s.points.tolist() == [[0, 0, 0], [5, 0, 0], [10, 0, 0]]
    assert np.all(s.rotation == [0, 0, 0.2])


def test_parameter_paths_follow_yaml_aliases():
    assert parse_path("chains[0].elements[2].stiffness") == ("chains", 0, "elements", 2, "stiffness")
    data = yaml.safe_load(ORTHOGLIDE.read_text())
    set_parameter(data, "chains[0].elements[0].stiffness", 1234.5)
    robot = robot_from_dict(data, str(ORTHOGLIDE))
    for chain in robot.chains:  # one assignment, every chain that aliases the element list
        actuator = [b for b in chain.springs if b.kind == "actuator"]
        assert [float(b.stiffness[0, 0]) for b in actuator] == [1234.5]


BAD = [
    ({"format": "pkmstiff/1"}, StudyFileError, "format: expected format: pkmstiff-study/1"),
    ({"varaibles": []}, StudyFileError, "did you mean 'variables'"),
    ({"robot": "no/such/robot.yaml"}, StudyFileError, "robot: cannot read robot file"),
    ({"variables": [{"path": "springs.leg.beam.section.circel.diameter", "values": [1]}]},
     ParameterPathError, "'springs.leg.beam.section.circel.diameter': springs.leg.beam.section has "
                         "no key 'circel' (did you mean 'circle'?)"),
    ({"variables": [{"path": "chains[7].elements[0].stiffness", "values": [1]}]},
     ParameterPathError, "chains has 3 items, no [7]"),
    ({"variables": [{"path": "springs.leg.beam.length.x", "values": [1]}]},
     ParameterPathError, "springs.leg.beam.length is a float, not a mapping"),
    ({"variables": [{"path": "chains..elements", "values": [1]}]}, ParameterPathError,
     "malformed parameter path"),
    ({"variables": [{"path": "springs.leg.beam.length", "values": []}]}, StudyFileError,
     "variables[0].values: values must not be empty"),
    ({"variables": [{"path": "springs.leg.beam.length", "values": {"linspace": [1, 2]}}]},
     StudyFileError, "linspace is [start, stop, num]"),
    ({"combine": "zip",
      "variables": [{"name": "a", "path": "springs.leg.beam.length", "values": [1, 2]},
                    {"name": "b", "path": "springs.foot.beam.length", "values": [1]}]},
     StudyFileError, "the same number of values"),
    ({"indices": ["c_tran_mx"]}, StudyFileError, "did you mean 'c_tran_max'"),
    ({"wrench": None, "indices": ["defl_t"]}, StudyFileError, "needs a wrench"),
    ({"points": {"box": [1, 0, 0, 0, 0, 0], "n": 2}}, StudyFileError, "x0 <= x1"),
    ({"points": {"box": [0, 1, 0, 1, 0, 1]}}, StudyFileError, "a box needs n"),
    ({"points": {"box": [0, 1, 0, 1, 0, 1], "n": 2, "list": [[0, 0, 0]]}}, StudyFileError,
     "exactly one of box, file or list"),
    ({"chunk": 0}, StudyFileError, "chunk: must be positive"),
]


@pytest.mark.parametrize("change, error, text", BAD)
def test_bad_studies(change, error, text):
    with pytest.raises(error) as info:
        study_from_dict(study_dict(**change), source="s.yaml")
    assert text in str(info.value)


def test_bad_variant_value_names_the_variant():
    s = study_from_dict(study_dict(variables=[
        {"name": "leg_d", "path": "springs.leg.beam.section.circle.diameter", "values": [15.0, -1.0]}]))
    with pytest.raises(StudyFileError, match=r"variant 1 \(leg_d = -1\) does not give a valid robot"):
        run_study(s)


def test_nothing_reachable_and_bad_run_options(study):
    s = study_from_dict(study_dict(points={"list": [[900, 900, 900]]}, variables=[]))
    with pytest.raises(NothingReachableError, match="no point of any variant is reachable"):
        run_study(s)
    with pytest.raises(SweepError, match="not both"):
        run_study(study, scheduler="tcp://127.0.0.1:1", workers=2)
    with pytest.raises(SweepError, match="chunk must be a positive integer"):
        run_study(study, chunk=0)
    with pytest.raises(SweepError, match="looks like tcp://host:8786"):
        run_study(study, scheduler="127.0.0.1:8786")


def test_unreachable_scheduler_is_a_clear_error(study):
    pytest.importorskip("dask.distributed")
    with pytest.raises(SweepError, match="cannot connect to the Dask scheduler at tcp://127.0.0.1:1"):
        run_study(study, scheduler="tcp://127.0.0.1:1", connect_timeout=0.5)


HINGE = """\
format: pkmstiff/1
name: hinge, a 6-dof spring then a free rz joint (rank 5 at every posture)
springs:
  s:
    stiffness: [[1000, 0, 0, 0, 0, 0], [0, 2000, 0, 0, 0, 0], [0, 0, 3000, 0, 0, 0],
                [0, 0, 0, 4e5, 0, 0], [0, 0, 0, 0, 5e5, 0], [0, 0, 0, 0, 0, 6e5]]
chains:
  - name: only
    elements:
      - fixed: {tx: 100}
      - spring: s
      - passive: rz
"""


def test_singular_points_are_marked(tmp_path):
    (tmp_path / "hinge.yaml").write_text(HINGE)
    s = study_from_dict(study_dict(robot="hinge.yaml", wrench=None, indices=["c_tx"], variables=[
        {"name": "kx", "path": "springs.s.stiffness[0][0]", "values": [1000, 1500]}],
        points={"list": [[100, 0, 0], [0, 0, 0]]}), source=str(tmp_path / "s.yaml"))
    assert s.robot(s.variants()[1]).chains[0].springs[0].stiffness[0, 0] == 1500
    with pytest.raises(NothingReachableError, match="unreachable or singular") as info:
        run_study(s)
    assert info.value.result.status.tolist() == [[3, 2], [3, 2]]  # singular, unreachable
    assert np.all(np.isnan(info.value.result.values))


def test_dask_missing_is_a_clear_error(study, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # makes `import distributed` fail
    monkeypatch.setitem(sys.modules, "dask.distributed", None)
    with pytest.raises(DaskUnavailableError, match=r"install pkmstiff\[dask\]"):
        run_study(study, workers=2)


# -- values ---------------------------------------------------------------------------------------
def test_in_process_values_equal_direct_library_calls(study, local):
    assert local.values.shape == (4, len(POINTS), len(INDICES))
    assert local.variants == [(12.0, 3000.0), (12.0, 5000.0), (20.0, 3000.0), (20.0, 5000.0)]
    for v, (leg_d, k_act) in enumerate(local.variants):
        for p, point in enumerate(POINTS):
            if p == UNREACHABLE:
                continue
            assert local.status[v, p] == 0
            ref = dict(zip(INDICES, reference(leg_d, k_act, point)))
            got = dict(zip(INDICES, local.values[v, p]))
            # the study runs stiffness_map on the edited robot, the reference the library on the
            # same file edited by hand: the same arithmetic (identical in practice); rtol 1e-9
            # bounds a different order of the edits' unit conversions (EPS cond ~ 1e-12)
            for name in INDICES:
                # a deflection component may be zero by symmetry: compare it to its vector's norm
                atol = 1e-12 * ref["defl_t" if name[5] == "t" else "defl_r"] \
                    if name.startswith("defl_") else 0.0
                np.testing.assert_allclose(got[name], ref[name], rtol=1e-9, atol=atol,
                                           err_msg=f"variant {v}, point {p}, {name}")


def test_result_arrays_are_those_of_stiffness_map_bit_for_bit(study, local, tmp_path):
    """Every result array of the study (values, status, the summary statistics, the .npz) is what
    maps.stiffness_map gives for each variant's robot at the study's points."""
    from pkmstiff import _backends

    local.save_npz(tmp_path / "r.npz")
    expected = np.full_like(local.values, np.nan)
    assert local.backend in ("numba", "numpy")
    with np.load(tmp_path / "r.npz") as npz, _backends.pinned(local.backend):   # the run's
        for v, variant in enumerate(local.variants):
            m = maps.stiffness_map(study.robot(variant), study.points, rotation=study.rotation,
                                   wrench=study.wrench, matrices=("compliance",),
                                   extra_indices=["k_rot_min"] + INDICES[11:17])
            assert np.array_equal(npz["status"][v], m.status) and npz["status"].dtype == np.int8
            for j, name in enumerate(INDICES):
                expected[v, :, j] = m.indices[name]
                assert npz["values"][v, :, j].tobytes() == m.indices[name].tobytes(), name
                assert npz["units"][j] == m.unit(name)
            for j, c in enumerate(("tx", "ty", "tz", "rx", "ry", "rz")):   # C w, as maps keeps it
                col = local.values[v, :, INDICES.index(f"defl_{c}")]
                assert col.tobytes() == m.vectors["deflection"][:, j].tobytes()
            # the eigenvalue of c_tran_max is the map's (the same bits, above); it is numpy's
            # eigvalsh of C[:3, :3] to the bit on the numpy backend, and the compiled backend's
            # 3x3 eigen-solver's (once the kernels are in use) to a few eps of the block's norm
            ok = m.valid
            C = m.matrices["compliance"][ok]
            np.testing.assert_allclose(
                local.values[v, ok, INDICES.index("c_tran_max")],
                np.linalg.eigvalsh(C[:, :3, :3])[:, -1], rtol=0,
                atol=16 * np.finfo(float).eps * np.abs(C[:, :3, :3]).max())  # solvers' rounding
            stats = m.statistics(INDICES)
            for j, name in enumerate(INDICES):
                assert npz["summary_min"][v, j] == stats[name].min
                assert npz["summary_max"][v, j] == stats[name].max
                # block sums of <= 6 values against one sum: a few roundings (rtol 1e-14 = 45 EPS)
                np.testing.assert_allclose(npz["summary_mean"][v, j], stats[name].mean,
                                           rtol=1e-14)
            assert npz["valid_fraction"][v] == stats["c_tx"].count / len(POINTS)
        assert npz["values"].tobytes() == expected.tobytes() == local.values.tobytes()


def test_result_files_keep_their_keys_and_names(local, tmp_path):
    """The .npz members, CSV columns and JSON keys of docs/sweep.md, spelled out."""
    local.save_npz(tmp_path / "r.npz")
    with np.load(tmp_path / "r.npz") as npz:
        assert npz.files == ["values", "status", "points", "rotation", "indices", "units",
                             "variables", "paths", "variants", "variant_labels", "wrench",
                             "summary_min", "summary_mean", "summary_max", "reachable_fraction",
                             "valid_fraction", "n_evaluated", "n_valid", "n_unreachable",
                             "n_out_of_limits", "n_singular", "study_json", "versions"]
        assert npz["indices"].tolist() == INDICES
        assert npz["units"].tolist()[:11] == ["mm/N"] * 3 + ["rad/(N mm)"] * 3 + [
            "mm/N", "rad/(N mm)", "N/mm", "N mm/rad", "1"]
        assert npz["units"].tolist()[11:] == ["mm"] * 3 + ["rad"] * 3 + ["mm", "rad"]
        assert json.loads(str(npz["study_json"]))["indices"] == INDICES
    local.save_csv(tmp_path / "r.csv")
    with open(tmp_path / "r.csv", newline="") as fh:
        header = next(csv.reader(fh))
    assert header == (["variant", "leg_d", "k_act", "point", "x", "y", "z", "rx", "ry", "rz",
                       "status"] + INDICES)
    doc = local.to_json()
    assert list(doc) == ["study", "source", "robot", "scheduler", "chunk", "elapsed_s", "n_points",
                         "variables", "indices", "units", "variants"]
    assert list(doc["variants"][0]) == ["index", "values", "n_evaluated", "n_valid",
                                        "n_unreachable", "n_singular", "reachable_fraction",
                                        "valid_fraction", "stats"]
    assert list(doc["variants"][0]["stats"]) == INDICES


def test_unreachable_points_are_marked_not_dropped(local):
    with pytest.raises(UnreachablePoseError):
        reference(LEG_D[0], K_ACT[0], POINTS[UNREACHABLE])
    assert np.all(local.status[:, UNREACHABLE] == 2)
    assert np.all(np.isnan(local.values[:, UNREACHABLE]))
    assert np.all(np.isfinite(np.delete(local.values, UNREACHABLE, axis=1)))


def test_design_variables_act_in_the_physical_direction(local):
    c_rx, c_tx = INDICES.index("c_rx"), INDICES.index("c_tx")
    ok = np.arange(len(POINTS)) != UNREACHABLE
    v = local.values[:, ok]
    # thicker legs (variants 2, 3 vs 0, 1): smaller rotational compliance at every point
    assert np.all(v[2:, :, c_rx] < v[:2, :, c_rx])
    # stiffer actuators (variants 1, 3 vs 0, 2): smaller translational compliance at every point
    assert np.all(v[1::2, :, c_tx] < v[0::2, :, c_tx])


def test_summary_statistics_over_valid_points(local):
    s = local.summary()
    ok = local.status == 0
    for v in range(4):
        sel = local.values[v][ok[v]]
        assert np.array_equal(s["min"][v], sel.min(axis=0))
        assert np.array_equal(s["max"][v], sel.max(axis=0))
        # summary() takes this very numpy mean: identical (rtol 1e-15 is ~ 5 ulps)
        np.testing.assert_allclose(s["mean"][v], sel.mean(axis=0), rtol=1e-15)
    assert np.all(np.isfinite(s["mean"]))  # the unreachable point does not poison the statistics
    np.testing.assert_allclose(s["reachable_fraction"], (len(POINTS) - 1) / len(POINTS))
    table = local.summary_table()
    assert "leg_d" in table and "k_tran_cond" in table and "83.3%" in table


def test_string_valued_variable_and_new_optional_key():
    s = study_from_dict(study_dict(
        variables=[{"name": "model", "path": "springs.foot.beam.model",  # absent from the file
                    "values": ["euler-bernoulli", "timoshenko"]}],
        points={"list": POINTS[:2]}, indices=["c_tx", "c_tz"]))
    r = run_study(s)
    assert r.variant_labels().tolist() == [["euler-bernoulli"], ["timoshenko"]]
    assert np.all(np.isnan(r.variant_table()))
    # Timoshenko adds the shear term L/(kGA) to the foot arm's transverse force-force compliance
    # only, so it can only add compliance (>= everywhere), and strictly only where the arm carries a
    # transverse (shear) force. At Q0 a force along x or z is carried by the chain along that axis
    # alone, its leg's force on the line through the tool point, parallel to that chain's foot arm:
    # the arm sees an axial force and a constant bending moment (the 80 mm offset), no shear, so the
    # two models agree there. At the point off the diagonal the legs are inclined, the leg forces
    # have components across the arms, and the shear compliance shows.
    eb, timo = r.values
    # where the models agree (Q0) the two results differ by round-off (measured 4e-16), so the
    # bounds are round-off's: 1e-12 ~ EPS cond(K) (cond ~ 5e3) below, rtol 1e-9 for equality;
    # the shear adds ~ 1e-3 off the diagonal (measured 7e-4 and 1.2e-3), 1000x the 1e-6 threshold
    assert np.all(timo >= eb * (1 - 1e-12))
    np.testing.assert_allclose(timo[0], eb[0], rtol=1e-9)               # Q0: the arms carry no shear
    assert np.all(timo[1] > eb[1] * (1 + 1e-6))                         # off the diagonal: shear


def test_repeated_runs_and_chunks(study, local):
    # on the backend the first run used (the automatic choice may pick the other one later in
    # a process: its bits differ by round-off; user guide, "The automatic choice")
    with pkmstiff.backend(local.backend):
        again = run_study(study)
        other = run_study(study, chunk=len(POINTS))
    assert again.backend == local.backend
    assert again.values.tobytes() == local.values.tobytes()
    assert np.array_equal(other.status, local.status)
    # batch-size independent by design (identical in practice); 1e-9 would allow the IK stopping
    # at another iterate (1e-10 L, ~ 1e-9 relative in the indices) were it not
    np.testing.assert_allclose(other.values, local.values, rtol=1e-9)


def test_interrupted_run_keeps_finished_tasks(study, local, tmp_path, monkeypatch):
    def stop_after_two(done, total):
        if done == 2:
            raise KeyboardInterrupt

    with pytest.raises(SweepInterrupted) as info:
        run_study(study, progress=stop_after_two)
    part = info.value.result
    done = np.zeros_like(local.status, dtype=bool)
    done[0] = True  # the first two tasks: variant 0, points 0-3 and 4-5
    assert np.array_equal(part.status[done], local.status[done])
    assert np.all(part.status[~done] == 1) and np.all(np.isnan(part.values[~done]))
    assert part.values[done].tobytes() == local.values[done].tobytes()
    assert part.summary()["n_evaluated"].tolist() == [len(POINTS), 0, 0, 0]

    import pkmstiff.sweep

    def interrupted(*args, **kwargs):
        raise SweepInterrupted(part)

    monkeypatch.setattr(pkmstiff.sweep, "run_study", interrupted)
    path = write_study(tmp_path)
    assert main(["sweep", str(path), "-o", str(tmp_path / "p.npz")], out=io.StringIO()) == 130
    with np.load(tmp_path / "p.npz") as npz:
        assert np.array_equal(npz["status"], part.status)


# -- Dask -------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("dask.distributed")
    c = distributed.LocalCluster(n_workers=2, processes=True, threads_per_worker=1,
                                 dashboard_address=None)
    yield c
    c.close()


def test_local_cluster_results_identical_bit_for_bit(study, local, cluster):
    from dask.distributed import Client

    r = run_study(study, scheduler=cluster.scheduler_address)
    assert r.scheduler == cluster.scheduler_address
    assert r.values.tobytes() == local.values.tobytes()
    assert np.array_equal(r.values, local.values, equal_nan=True)
    assert np.array_equal(r.status, local.status)
    with Client(cluster) as client:  # both worker processes did part of the work
        built = client.run(lambda: len(__import__("pkmstiff.sweep", fromlist=["_ROBOTS"])._ROBOTS))
    assert len(built) == 2 and all(n > 0 for n in built.values())


def test_workers_option_starts_its_own_cluster(study, local):
    pytest.importorskip("dask.distributed")
    r = run_study(study, workers=2)
    assert r.scheduler.startswith("local-cluster (2 worker")
    assert r.values.tobytes() == local.values.tobytes()
    assert np.array_equal(r.status, local.status)


# -- command line -----------------------------------------------------------------------------------
def write_study(tmp_path, **changes) -> Path:
    path = tmp_path / "study.yaml"
    path.write_text(yaml.safe_dump(study_dict(**changes)))
    return path


def test_cli_end_to_end(tmp_path, local, cluster):
    path = write_study(tmp_path)
    out = io.StringIO()
    assert main(["sweep", str(path), "-o", str(tmp_path / "r.npz"), "--csv",
                 str(tmp_path / "r.csv")], out=out) == 0
    text = out.getvalue()
    assert "4 variant(s)" in text and "c_tran_max" in text and f"wrote {tmp_path / 'r.npz'}" in text
    with np.load(tmp_path / "r.npz") as npz:
        assert npz["values"].tobytes() == local.values.tobytes()
        assert np.array_equal(npz["status"], local.status)
        assert npz["indices"].tolist() == INDICES
        assert npz["variants"].tolist() == [list(v) for v in local.variants]
        assert np.array_equal(npz["points"], np.array(POINTS))
    with open(tmp_path / "r.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 4 * len(POINTS)
    row = rows[len(POINTS) + 2]  # variant 1, point 2
    assert (row["variant"], row["point"], row["status"]) == ("1", "2", "ok")
    assert float(row["c_tran_max"]) == local.values[1, 2, INDICES.index("c_tran_max")]
    assert rows[UNREACHABLE]["status"] == "unreachable" and rows[UNREACHABLE]["c_tx"] == ""

    out = io.StringIO()
    assert main(["sweep", str(path), "--json", "--scheduler", cluster.scheduler_address,
                 "-o", str(tmp_path / "d.npz")], out=out) == 0
    doc = json.loads(out.getvalue())
    assert doc["scheduler"] == cluster.scheduler_address and len(doc["variants"]) == 4
    assert doc["variants"][3]["values"] == {"leg_d": 20.0, "k_act": 5000.0}
    assert doc["variants"][3]["stats"]["c_tx"]["max"] == float(np.max(local.values[3, :UNREACHABLE, 0]))
    with np.load(tmp_path / "d.npz") as npz:
        assert npz["values"].tobytes() == local.values.tobytes()


@pytest.mark.parametrize("change, text", [
    ({"variables": [{"path": "springs.leg.beem.length", "values": [1]}]},
     "parameter path 'springs.leg.beem.length'"),
    ({"points": {"list": [[900, 900, 900]]}}, "no point of any variant is reachable"),
])
def test_cli_errors_are_one_line(tmp_path, capsys, change, text):
    path = write_study(tmp_path, **change)
    assert main(["sweep", str(path)], out=io.StringIO()) == 2
    err = capsys.readouterr().err
    assert err.startswith("pkmstiff: error:") and text in err and err.count("\n") == 1


def test_cli_example_study_runs(tmp_path):
    out = io.StringIO()
    assert main(["sweep", str(EXAMPLE_STUDY), "--chunk", "125"], out=out) == 0
    assert "9 variant(s)" in out.getvalue()


# -- joint limits (issue 14): out-of-limits points have their own status and count ----------------
#: the actuator range given to every 3-PUU chain (mm; the file's YAML anchor shares the element):
#: the carriages are at -168.89 at Q0 and follow the platform along their axis, so (40, 0, 0)
#: puts chain x's at -128.89, above -140 (docs/user-guide.md, "Joint limits")
LIMITS_LINE = "        limits: [-190, -140]\n"
#: Q0 within the limits, (40, 0, 0) out of them, (1000, 0, 0) outside the workspace
LIMIT_POINTS = [[0.0, 0.0, 0.0], [40.0, 0.0, 0.0], [1000.0, 0.0, 0.0]]


def limited_robot_file(tmp_path):
    start = "        initial: -168.89"
    path = tmp_path / "puu_limits.yaml"
    path.write_text(ORTHOGLIDE.read_text().replace(start, LIMITS_LINE + start, 1))
    return path


def limited_study(tmp_path, points=LIMIT_POINTS, **changes):
    return study_from_dict(study_dict(robot=str(limited_robot_file(tmp_path)),
                                      points={"list": points}, **changes),
                           source=str(tmp_path / "s.yaml"))


def test_out_of_limits_points_are_counted_apart(tmp_path):
    robot = robot_from_dict(yaml.safe_load(limited_robot_file(tmp_path).read_text()),
                            str(tmp_path / "puu_limits.yaml"))
    marked = robot.posture(np.array(LIMIT_POINTS), on_unreachable="mark")
    # what the robot file says, independently of the sweep: point 1 out of chain x's limits
    assert marked.out_of_limits.tolist() == [False, True, False]
    assert marked.reachable.tolist() == [True, False, False]
    r = run_study(limited_study(tmp_path))
    assert r.joint_limits
    assert np.all(r.status == [0, 6, 2])                        # every variant
    assert np.all(np.isnan(r.values[:, 1:])) and np.all(np.isfinite(r.values[:, 0]))
    s = r.summary()
    assert s["n_out_of_limits"].tolist() == [1] * 4 and s["n_unreachable"].tolist() == [1] * 4
    assert s["n_valid"].tolist() == [1] * 4
    np.testing.assert_array_equal(s["reachable_fraction"], 1 / 3)  # out of limits: not reachable
    doc = r.to_json()
    assert list(doc["variants"][0])[:6] == ["index", "values", "n_evaluated", "n_valid",
                                            "n_unreachable", "n_out_of_limits"]
    assert [(v["n_unreachable"], v["n_out_of_limits"], v["n_singular"]) for v in doc["variants"]] \
        == [(1, 1, 0)] * 4
    table = r.summary_table()
    head, first = table.splitlines()[0], table.splitlines()[2]
    assert "reachable  out of limits   valid" in head
    assert "33.3%          33.3%   33.3%" in first
    r.save_csv(tmp_path / "r.csv")
    with open(tmp_path / "r.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [row["status"] for row in rows[:3]] == ["ok", "out of limits", "unreachable"]
    assert rows[1]["c_tx"] == ""


def test_a_robot_without_limits_keeps_its_outputs(local):
    assert not local.joint_limits
    assert local.summary()["n_out_of_limits"].tolist() == [0] * 4
    assert "n_out_of_limits" not in local.to_json()["variants"][0]
    assert "out of limits" not in local.summary_table()


def test_nothing_within_the_limits_says_so(tmp_path):
    with pytest.raises(NothingReachableError, match=r"all 8 \(variant, point\) pairs are out of "
                       r"the joint limits .*against the robot's workspace, joint limits") as info:
        run_study(limited_study(tmp_path, points=[[40.0, 0.0, 0.0], [-40.0, 0.0, 0.0]]))
    assert np.all(info.value.result.status == 6)
    with pytest.raises(NothingReachableError, match=r"pairs are unreachable or out of the joint "
                       r"limits \("):
        run_study(limited_study(tmp_path, points=[[40.0, 0.0, 0.0], [1000.0, 0.0, 0.0]]))
