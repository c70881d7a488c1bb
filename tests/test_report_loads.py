"""The report under real loads (``--wrench``, ``--gravity``) and its default characteristic points
from the robot's own workspace: the printed numbers against :meth:`Robot.loaded` called directly,
the deflection against the unloaded compliance in the linear limit, the UR10's points against its
forward kinematics, a planar 3-RPR's dropped axis, and the command line's one-line errors."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import yaml

import pkmstiff
from pkmstiff.cli import main
from pkmstiff.gravity import total_mass
from pkmstiff.report import build_report, choose_points
from pkmstiff.report.workspace import home_pose

from test_report import Page, check_printed

ROOT = Path(__file__).resolve().parents[1]
UR10 = ROOT / "examples" / "ur10_urdf.yaml"
PUU = ROOT / "examples" / "orthoglide_3puu.yaml"
G = [0.0, 0.0, -9.81]
CUT = [-150.0, 80.0, -200.0, 0.0, 0.0, 0.0]      # a machining force (N), as in docs/gravity.md


@pytest.fixture(scope="module", autouse=True)
def _one_backend():
    """Report and library calls on one backend (see tests/test_report.py: the dispatcher may
    move to the compiled kernels between the two, which agree to ~1e-12 only)."""
    from pkmstiff import _backends

    with _backends.backend("numpy"):
        yield


def rpr_robot_dict(R=400.0, r=100.0, beta=40.0, limits=None) -> dict:
    """A planar 3-RPR: base joints at radius R (angles 90, 210, 330 deg), platform joints at
    radius r turned by ``beta`` deg (not similar triangles: legs not concurrent at rotation 0,
    which is singular), prismatic actuators of 1e4 N/mm along the legs, steel legs of 20 mm
    diameter as 6-dof link springs (out-of-plane stiffness), tool at the platform centre."""
    a, b = np.radians([90.0, 210.0, 330.0]), np.radians(beta)
    B = R * np.c_[np.cos(a), np.sin(a)]
    A = r * np.c_[np.cos(a + b), np.sin(a + b)]
    chains, ell = [], None
    for i, name in enumerate("abc"):
        v = A[i] - B[i]
        g, ell = float(np.arctan2(v[1], v[0])), float(np.hypot(*v))
        c, s = np.cos(-g), np.sin(-g)
        cx, cy = -(c * A[i, 0] - s * A[i, 1]), -(s * A[i, 0] + c * A[i, 1])  # -A_i, leg frame
        act = {"actuator": "tx", "stiffness": 1.0e4, "initial": 0.0}
        if limits is not None:
            act["limits"] = list(limits)
        chains.append({"name": name, "base": [{"tx": float(B[i, 0])}, {"ty": float(B[i, 1])},
                                              {"rz": g}],
                       "elements": [{"passive": "rz"}, act, {"link": "leg"}, {"passive": "rz"},
                                    {"fixed": [{"tx": float(cx)}, {"ty": float(cy)}]}],
                       "tool": {"rz": -g}})
    return {"format": "pkmstiff/1", "name": "Planar 3-RPR", "units": {"length": "mm", "force": "N"},
            "materials": {"steel": {"E": 210000.0, "G": 81000.0}},
            "springs": {"leg": {"beam": {"length": ell, "material": "steel",
                                         "section": {"circle": {"diameter": 20.0}}}}},
            "chains": chains}


@pytest.fixture(scope="module")
def rpr_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("rpr") / "rpr.yaml"
    path.write_text(yaml.safe_dump(rpr_robot_dict(), sort_keys=False))
    return path


@pytest.fixture(scope="module")
def ur10():
    return pkmstiff.load(UR10)


@pytest.fixture(scope="module")
def ur10_page(ur10):
    return build_report([ur10], wrench=CUT, gravity=G, maps=False)


def _cells(page, **data):
    """The (text, data-value) cells of the one vector table matching ``data``."""
    (row,) = page.matrix(**data)
    return row


# -- the UR10 under a machining force and its weight ----------------------------------------------
def test_ur10_default_points_come_from_its_workspace(ur10):
    choice = choose_points([ur10])
    assert choice.rule == "workspace"
    home = home_pose(ur10)
    labels = [label for label, _ in choice.points]
    assert labels == [f"Q{i}" for i in range(len(labels))] and len(labels) >= 3
    P = np.array([p for _, p in choice.points])
    # Q0 is the home pose rounded to 0.01 mm: at most 0.005 mm per coordinate from it
    assert np.abs(P[0] - home.position).max() <= 0.005 + 1e-9
    assert np.linalg.norm(P[0]) > 0.3 * ur10.length_scale      # not the base (the paper's Q0)
    # the orientation is the home one (spindle down, about y by 90 deg), to its 1e-6 rad rounding
    np.testing.assert_allclose(choice.rotation, [0.0, np.pi / 2, 0.0], atol=1e-6)
    posture = ur10.posture(P, choice.rotation)               # raises if one is unreachable
    res = ur10.stiffness(posture)
    assert not np.asarray(res.singular).any()
    assert "not a translational robot" in choice.summary
    assert any("the home pose" in n for n in choice.notes)


def test_ur10_deflection_table_equals_the_library(ur10, ur10_page):
    page = Page(ur10_page)
    choice = choose_points([ur10])
    n = 0
    for label, pos in choice.points:
        ld = ur10.loaded(ur10.posture(pos, choice.rotation), wrench=CUT, gravity=G, steps=5)
        for quantity, part in (("d", ld.displacement[:3]), ("phi", ld.displacement[3:])):
            row = _cells(page, robot=0, point=label, quantity=quantity)
            for (text, value), v in zip(row, part):
                # the same library call on the same posture and backend: identical in practice;
                # rel 1e-12 bounds the repr round trip, abs 1e-15 of the block the vanishing ones
                assert float(value) == pytest.approx(v, rel=1e-12, abs=1e-15 * np.abs(part).max())
                check_printed(text, v, 1.0, 4, np.abs(part).max())
                n += 1
        for block, (b, scale) in {"tran": (slice(0, 3), 1e4), "rot": (slice(3, 6), 1e7)}.items():
            cells = page.matrix(robot=0, point=label, mode="loaded", block=block)
            B = ld.compliance[b, b]
            for i in range(3):
                for j in range(3):
                    text, value = cells[i][j]
                    check_printed(text, B[i, j], scale, 3, np.abs(B).max())
                    assert float(value) == pytest.approx(B[i, j], rel=1e-12,
                                                         abs=1e-12 * np.abs(B).max())
        assert ld.stable
    assert n == 6 * len(choice.points)


def test_ur10_page_states_the_load(ur10, ur10_page):
    text = " ".join("".join(Page(ur10_page).text).split())
    assert "external wrench at the tool point F = (-150, 80, -200) N, M = (0, 0, 0) N·mm" in text
    # the gravity vector and the total mass it acts on: 28.7 kg of URDF links + the 8 kg payload
    assert total_mass(ur10) == pytest.approx(36.7, abs=0.05)
    assert f"gravity g = (0, 0, -9.81) N/kg (world frame) on {total_mass(ur10):.6g} kg" in text
    assert "Table 2: deflections under the load" in text
    assert "dropped" not in text                     # every axis gave a point for the UR10


def test_deflection_is_the_compliance_times_the_wrench_in_the_linear_limit(ur10):
    """Independent of the loaded solver: a 1 N force deflects the tool by C W (unloaded
    compliance) up to the loaded correction, of relative order |F| L / k_joint."""
    W = np.array([1.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    page = Page(build_report([ur10], wrench=W, maps=False))
    choice = choose_points([ur10])
    for label, pos in choice.points:
        C = ur10.stiffness(ur10.posture(pos, choice.rotation)).compliance
        lin = C @ W
        d = np.array([float(v) for _, v in _cells(page, robot=0, point=label, quantity="d")])
        # correction ~ |F| L / k_min = 1 N * 2029 mm / 1e7 N mm/rad = 2e-4 relative: 2e-3 bound
        np.testing.assert_allclose(d, lin[:3], rtol=0, atol=2e-3 * np.linalg.norm(lin[:3]))


def test_displacement_under_gravity_shows_the_support_wrench(ur10):
    d = [0.1, 0.0, 0.0, 0.0, 0.0, 0.0]
    pts = [("P", (850.0, 160.0, 50.0))]
    rot = [0.0, np.pi / 2, 0.0]
    page = Page(build_report([ur10], points=pts, rotation=rot, displacement=d, gravity=G,
                             maps=False))
    W = ur10.loaded(ur10.posture(pts[0][1], rot), displacement=d, gravity=G).wrench
    for quantity, part in (("F", W[:3]), ("M", W[3:])):
        for (text, value), v in zip(_cells(page, robot=0, point="P", quantity=quantity), part):
            # identical library calls (see above)
            assert float(value) == pytest.approx(v, rel=1e-12, abs=1e-12 * np.abs(part).max())
    text = " ".join("".join(page.text).split())
    assert "the external wrench besides the weights" in text
    assert "prescribed platform displacement" in text and "gravity g = (0, 0, -9.81)" in text


# -- default points: the Orthoglide keeps the paper's, a planar robot drops z ---------------------
def test_orthoglide_keeps_the_papers_points():
    choice = choose_points([PUU])
    assert choice.rule == "paper" and [label for label, _ in choice.points] == ["Q0", "Q1", "Q2"]
    assert not choice.rotation.any() and "paper's Orthoglide points" in choice.summary


def test_planar_robot_gets_points_and_says_why_z_was_dropped(rpr_file):
    robot = pkmstiff.load(rpr_file)
    choice = choose_points([robot])
    assert choice.rule == "workspace"
    assert [label for label, _ in choice.points] == ["Q0", "Q1", "Q2"]
    P = np.array([p for _, p in choice.points])
    assert np.all(P[:, 2] == 0.0)                              # in the robot's plane
    assert P[1, 0] != 0 and P[2, 1] != 0                       # along x, along y
    assert not np.asarray(robot.stiffness(robot.posture(P)).singular).any()
    (drop,) = choice.dropped
    assert "along z" in drop and "not a motion of the mechanism" in drop
    text = " ".join("".join(Page(build_report([robot], maps=False)).text).split())
    assert "dropped: no point along z" in text


def test_joint_limits_bound_the_search(tmp_path):
    path = tmp_path / "rpr_limits.yaml"
    path.write_text(yaml.safe_dump(rpr_robot_dict(limits=(-30.0, 30.0)), sort_keys=False))
    robot = pkmstiff.load(path)
    choice = choose_points([robot])
    notes = " ".join(choice.notes)
    assert "out of the joint limits" in notes, notes
    P = np.array([p for _, p in choice.points])
    posture = robot.posture(P, on_unreachable="mark")
    assert np.asarray(posture.reachable).all() and not posture.out_of_limits.any()


# -- the command line ------------------------------------------------------------------------------
def test_cli_wrench_and_gravity_end_to_end(tmp_path, capsys, rpr_file):
    out = tmp_path / "r.html"
    rc = main(["report", str(rpr_file), "--wrench", "10", "5", "0", "0", "0", "100",
               "--gravity", "0", "0", "-9.81", "--no-maps", "-o", str(out)])
    cap = capsys.readouterr()
    assert rc == 0
    lines = cap.err.splitlines()
    assert lines and all(line.startswith("pkmstiff: note: ") for line in lines), cap.err
    assert any("from the workspace around the home pose" in line for line in lines)
    assert any("dropped: no point along z" in line for line in lines)
    assert any("has no masses: --gravity has no effect" in line for line in lines)
    page = Page(out.read_text(encoding="utf-8"))
    robot = pkmstiff.load(rpr_file)
    ld = robot.loaded(robot.posture(np.zeros(3)), wrench=[10, 5, 0, 0, 0, 100], gravity=G, steps=5)
    for (_, value), v in zip(_cells(page, robot=0, point="Q0", quantity="d"), ld.displacement[:3]):
        # identical library calls; abs 1e-15 of the deflection for its zero z (planar load)
        assert float(value) == pytest.approx(v, rel=1e-12, abs=1e-15 * np.abs(ld.displacement).max())


@pytest.mark.parametrize("args, message", [
    (["--displacement", "1", "0", "0", "0", "0", "0", "--wrench", "1", "0", "0", "0", "0", "0"],
     r"--displacement and --wrench exclude each other"),
    (["--no-loaded", "--gravity", "0", "0", "-9.81"], r"--no-loaded .* takes no --gravity"),
    (["--no-loaded", "--wrench", "1", "0", "0", "0", "0", "0"], r"takes no --wrench"),
])
def test_cli_bad_load_combinations_one_line(tmp_path, capsys, monkeypatch, args, message):
    monkeypatch.chdir(tmp_path)
    rc = main(["report", str(PUU), "--no-maps"] + args)
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and err.startswith("pkmstiff: error: "), err
    assert re.search(message, err) and "Traceback" not in err, err
    assert not (tmp_path / "report.html").exists()


def test_library_refuses_a_displacement_with_a_wrench():
    with pytest.raises(pkmstiff.errors.InputError, match="not both"):
        build_report([PUU], displacement=[1, 0, 0, 0, 0, 0], wrench=[1, 0, 0, 0, 0, 0])
    with pytest.raises(pkmstiff.errors.InputError, match="gravity must be 3 finite numbers"):
        build_report([PUU], gravity=[0, 0, float("nan")])
