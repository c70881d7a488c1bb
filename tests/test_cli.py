"""The ``pkmstiff`` command: text report, the JSON contract of ``analyze --json``, error handling.

Most tests call :func:`pkmstiff.cli.main` in-process; one runs the installed ``pkmstiff`` script. Two
tiny robots have stiffness known by hand: a serial "Cartesian wrist" (actuators tx ty tz rz ry rx, tool
at the wrist centre) and a "hinge" (one 6-dof spring followed by a free rz joint: rank 5).
"""

from __future__ import annotations

import io
import json
import math
import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import pkmstiff
from pkmstiff.cli import main

from helpers import orthoglide_x_geometry

ROOT = Path(__file__).resolve().parents[1]
ORTHOGLIDE = ROOT / "examples" / "orthoglide_3puu.yaml"

K_ARM = (1000.0, 2000.0, 3000.0, 4e6, 5e6, 6e6)  # actuators tx ty tz rz ry rx
ARM_YAML = textwrap.dedent("""\
    format: pkmstiff/1
    name: cartesian wrist
    chains:
      - name: arm
        elements:
          - {actuator: tx, stiffness: 1000}
          - {actuator: ty, stiffness: 2000}
          - {actuator: tz, stiffness: 3000}
          - {actuator: rz, stiffness: 4e6}
          - {actuator: ry, stiffness: 5e6}
          - {actuator: rx, stiffness: 6e6}
    """)

K_HINGE = (1000.0, 2000.0, 3000.0, 4e5, 5e5, 6e5)
HINGE_YAML = textwrap.dedent("""\
    format: pkmstiff/1
    name: hinge
    springs:
      s:
        stiffness:
          - [1000, 0, 0, 0, 0, 0]
          - [0, 2000, 0, 0, 0, 0]
          - [0, 0, 3000, 0, 0, 0]
          - [0, 0, 0, 4e5, 0, 0]
          - [0, 0, 0, 0, 5e5, 0]
          - [0, 0, 0, 0, 0, 6e5]
    chains:
      - name: only
        elements:
          - fixed: {tx: 100}
          - spring: s
          - passive: rz
    """)


def run(argv, capsys):
    """main(argv) in-process; returns (exit status, stdout text, stderr text)."""
    out = io.StringIO()
    status = main([str(a) for a in argv], out=out)
    captured = capsys.readouterr()
    assert captured.out == ""  # everything goes to `out`
    return status, out.getvalue(), captured.err


def analyze_json(argv, capsys):
    status, out, err = run(["analyze", *argv, "--json"], capsys)
    assert status == 0 and err == ""
    return json.loads(out)


@pytest.fixture
def arm(tmp_path):
    path = tmp_path / "arm.yaml"
    path.write_text(ARM_YAML)
    return path


@pytest.fixture
def hinge(tmp_path):
    path = tmp_path / "hinge.yaml"
    path.write_text(HINGE_YAML)
    return path


def numbers(line):
    return [float(v) for v in line.split()]


# -- text report --------------------------------------------------------------------------------
def test_text_report_orthoglide(capsys):
    status, out, err = run(["analyze", ORTHOGLIDE, "--at", 0, 0, 0], capsys)
    assert status == 0 and err == ""
    lines = out.splitlines()
    assert lines[0] == "Orthoglide 3-PUU"
    assert lines[1] == "pose: position (0, 0, 0) mm, rotation (0, 0, 0) rad"
    for name in "xyz":
        assert any(line.startswith(f"  chain {name}: actuated [") for line in lines)
    i = next(k for k, line in enumerate(lines) if line.startswith("Cartesian stiffness K"))
    assert "rows Fx Fy Fz Mx My Mz; columns tx ty tz rx ry rz" in lines[i]
    assert "N/mm" in lines[i + 1] and "N mm/rad" in lines[i + 1]
    K_text = np.array([numbers(line) for line in lines[i + 2:i + 8]])
    assert lines[i + 8] == "  rank 6"
    j = lines.index("Cartesian compliance C = K^-1")
    C_text = np.array([numbers(line) for line in lines[j + 1:j + 7]])
    t = next(k for k, line in enumerate(lines) if "k_tran x 1e4 [mm/N]" in line)
    assert "k_rot x 1e7 [rad/(N mm)]" in lines[t]
    table = np.array([numbers(line) for line in lines[t + 1:t + 4]])
    assert table.shape == (3, 6)

    # the paper's Table 1 value at Q0 (issue: 2.78e-4 mm/N on the translational diagonal); the
    # model's 2.7821 printed to 4 digits: atol 0.005 is the paper's rounding
    np.testing.assert_allclose(np.diag(table[:, :3]), [2.78] * 3, atol=0.005)
    # cyclic symmetry x -> y -> z: equal diagonals, no coupling. The diagonals agree to ~ 1e-13
    # (the chains' IKs are cyclic copies), so they print alike; the couplings are round-off,
    # 3e-16 of the block's largest entry on every kernel measured, printed as 0 below 1e-12
    assert len(set(np.diag(table[:, 3:]))) == 1
    for block in (table[:, :3], table[:, 3:]):
        assert np.count_nonzero(block - np.diag(np.diag(block))) == 0

    # the printed numbers are the library's, to the printed digits
    robot = pkmstiff.load(ORTHOGLIDE)
    result = robot.stiffness(robot.posture([0.0, 0.0, 0.0]))
    # printed with 4 significant digits: rounding <= 5e-4 relative (the tables: 3-4 digits, 5e-3)
    np.testing.assert_allclose(K_text, result.stiffness, rtol=5e-4, atol=1e-9 * abs(K_text).max())
    np.testing.assert_allclose(C_text, result.compliance, rtol=5e-4, atol=1e-9 * abs(C_text).max())
    np.testing.assert_allclose(table[:, :3], result.compliance[:3, :3] * 1e4, rtol=5e-3, atol=1e-9)
    np.testing.assert_allclose(table[:, 3:], result.compliance[3:, 3:] * 1e7, rtol=5e-3, atol=1e-9)


def test_text_report_singular(hinge, capsys):
    status, out, err = run(["analyze", hinge, "--at", 100, 0, 0], capsys)
    assert status == 0 and err == ""
    assert "  rank 5" in out.splitlines()
    assert "The stiffness matrix is singular (manipulator singularity): no compliance." in out
    assert out.rstrip().endswith("Unconstrained twist directions:\n  rz")
    assert "Cartesian compliance" not in out and "k_tran" not in out


# -- JSON contract ------------------------------------------------------------------------------
CONTRACT_KEYS = {"robot", "pose", "stiffness", "compliance", "rank", "chains"}
EXTENSION_KEYS = {"units", "unconstrained"}


def is_matrix(value, n=6, m=6):
    return (isinstance(value, list) and len(value) == n
            and all(isinstance(r, list) and len(r) == m for r in value)
            and all(isinstance(v, float) for r in value for v in r))


def check_contract(data):
    assert set(data) == CONTRACT_KEYS | EXTENSION_KEYS
    assert isinstance(data["robot"], str)
    assert set(data["pose"]) == {"position", "rotation"}
    assert is_matrix([data["pose"]["position"], data["pose"]["rotation"]], 2, 3)
    assert is_matrix(data["stiffness"])
    assert data["compliance"] is None or is_matrix(data["compliance"])
    assert type(data["rank"]) is int and 0 <= data["rank"] <= 6
    assert (data["compliance"] is None) == (data["rank"] < 6)
    assert isinstance(data["units"], dict) and set(data["units"]) == {"length", "force"}
    assert isinstance(data["unconstrained"], list)
    assert len(data["unconstrained"]) == 6 - data["rank"]
    assert all(is_matrix([d], 1, 6) for d in data["unconstrained"])
    assert isinstance(data["chains"], list) and data["chains"]
    for chain in data["chains"]:
        assert set(chain) == {"name", "actuated", "passive", "stiffness"}
        assert isinstance(chain["name"], str)
        for key in ("actuated", "passive"):
            assert isinstance(chain[key], list)
            assert all(isinstance(v, float) for v in chain[key])
        assert is_matrix(chain["stiffness"])


def test_json_orthoglide_equals_python_api(capsys):
    data = analyze_json([ORTHOGLIDE, "--at", 5, -10, 20], capsys)
    check_contract(data)
    robot = pkmstiff.load(ORTHOGLIDE)
    posture = robot.posture([5.0, -10.0, 20.0], rotation=None)
    result = robot.stiffness(posture)
    assert data["robot"] == robot.name == "Orthoglide 3-PUU"
    assert data["units"] == {"length": "mm", "force": "N"}
    assert data["pose"] == {"position": [5.0, -10.0, 20.0], "rotation": [0.0, 0.0, 0.0]}
    # JSON floats round-trip exactly and the CLI calls the same functions: identical (rtol 1e-12
    # only bounds it); the chains' sum: six additions, round-off ~ EPS |K| ~ 1e-11 N/mm (atol 1e-9)
    np.testing.assert_allclose(data["stiffness"], result.stiffness, rtol=1e-12, atol=0)
    np.testing.assert_allclose(data["compliance"], result.compliance, rtol=1e-12, atol=0)
    assert data["rank"] == 6 and data["unconstrained"] == []
    assert [c["name"] for c in data["chains"]] == ["x", "y", "z"]
    for chain, cs in zip(data["chains"], result.chains):
        assert len(chain["actuated"]) == 1 and len(chain["passive"]) == 4
        np.testing.assert_allclose(chain["actuated"], posture.actuated(chain["name"]), rtol=1e-12)
        np.testing.assert_allclose(chain["passive"], posture.passive(chain["name"]), rtol=1e-12)
        np.testing.assert_allclose(chain["stiffness"], cs.stiffness[0], rtol=1e-12, atol=0)
    # the manipulator stiffness is the sum of the chains'
    np.testing.assert_allclose(sum(np.array(c["stiffness"]) for c in data["chains"]),
                               data["stiffness"], rtol=1e-12, atol=1e-9)


def test_json_at_q0_orthoglide(capsys):
    data = analyze_json([ORTHOGLIDE, "--at", 0, 0, 0], capsys)
    C = np.array(data["compliance"])
    # 2.7821e-4 against the paper's 3 digits: abs 5e-7 is the rounding (measured 2.1e-7)
    assert np.diag(C)[:3] == pytest.approx([2.78e-4] * 3, abs=5e-7)
    # at Q0 the legs lie along the axes (passive joints 0) and each carriage sits where the foot
    # arm, leg and platform offset close the loop: the x chain reaches x = q - foot + leg + platform
    # (the foot's rigid offset cancels the base's), so q0 = foot - leg - platform, from the file
    g = orthoglide_x_geometry(ORTHOGLIDE)
    assert g["offset"] == g["base_tz"]
    q0 = g["foot"] - g["leg"] - g["platform"]
    assert g["initial"] == pytest.approx(q0, abs=0.01)  # the file's IK start is that value rounded
    # the file's lengths have 4-6 digits, so q0 is exact for them; the IK stops within 1e-10 L =
    # 6.6e-8 mm of the pose (abs 1e-6 mm; measured 9e-10); the passive joints sit at 0 by the
    # symmetry of Q0 up to round-off (measured exactly 0): abs 1e-9 rad
    for chain in data["chains"]:
        assert chain["actuated"] == pytest.approx([q0], abs=1e-6)
        assert chain["passive"] == pytest.approx([0.0] * 4, abs=1e-9)


@pytest.mark.parametrize("angle", [0.0, 0.5, -1.2])
def test_rotation_is_honoured(arm, capsys, angle):
    # wrist centre at the tool point, rotation R = Rz(a): twists of the actuators at the tool are
    # tx, ty, tz, rz about e_z, ry about Rz e_y, rx about Rz e_x, so C = sum_i u_i u_i^T / k_i
    p = (10.0, -20.0, 30.0)
    data = analyze_json([arm, "--at", *p, "--rotation", 0, 0, angle], capsys)
    check_contract(data)
    assert data["pose"] == {"position": list(p), "rotation": [0.0, 0.0, angle]}
    c, s = math.cos(angle), math.sin(angle)
    twists = np.zeros((6, 6))
    twists[:3, :3] = np.eye(3)
    twists[3, 3:] = [0, 0, 1]      # rz
    twists[4, 3:] = [-s, c, 0]     # ry about Rz e_y
    twists[5, 3:] = [c, s, 0]      # rx about Rz e_x
    C = sum(np.outer(u, u) / k for u, k in zip(twists, K_ARM))
    # the IK stops within 1e-10 L of the pose, L = 1 for this chain without lengths: abs 1e-9
    # (measured 4e-14 in the joint values); C and K C - I: round-off
    # times cond(C) (6e3 in physical units: k from 1e3 to 6e6), measured 1e-16, bounds 1e-9, 1e-8
    np.testing.assert_allclose(data["compliance"], C, rtol=1e-9, atol=1e-9 * C.max())
    np.testing.assert_allclose(np.array(data["stiffness"]) @ C, np.eye(6), atol=1e-8)
    assert data["chains"][0]["actuated"] == pytest.approx([*p, angle, 0.0, 0.0], abs=1e-9)
    assert data["chains"][0]["passive"] == []


def test_singular_manipulator_json(hinge, capsys):
    data = analyze_json([hinge, "--at", 100, 0, 0, "--rotation", 0, 0, 0.3], capsys)
    check_contract(data)
    assert data["rank"] == 5
    assert data["compliance"] is None
    # the spring sits at the joint axis and the tool point: K = diag(k1..k5, 0), rz free (exact
    # geometry, so round-off only: measured 3e-16 relative; rtol/atol 1e-9); the free direction
    # is exact up to round-off, the passive angle up to the IK tolerance 1e-10 L / L (L = 100):
    # abs 1e-8 (measured 1e-11)
    np.testing.assert_allclose(data["stiffness"], np.diag(K_HINGE[:5] + (0.0,)), rtol=1e-9,
                               atol=1e-9)
    assert len(data["unconstrained"]) == 1
    np.testing.assert_allclose(np.abs(data["unconstrained"][0]), [0, 0, 0, 0, 0, 1], atol=1e-9)
    assert data["chains"][0]["passive"] == pytest.approx([0.3], abs=1e-8)
    assert data["chains"][0]["actuated"] == []


def test_json_is_strict(capsys):
    status, out, _ = run(["analyze", ORTHOGLIDE, "--at", 0, 0, 0, "--json"], capsys)
    assert status == 0
    json.loads(out, parse_constant=lambda name: pytest.fail(f"non-JSON constant {name}"))
    assert out.endswith("}\n")


# -- errors -------------------------------------------------------------------------------------
def check_error_line(status, out, err, *fragments, code=2):
    assert status == code
    assert out == ""
    assert "Traceback" not in err
    assert err.count("\n") == 1 and err.endswith("\n"), err
    assert err.startswith("pkmstiff: error: "), err
    for f in fragments:
        assert f in err, err


def test_error_missing_file(tmp_path, capsys):
    path = tmp_path / "missing.yaml"
    status, out, err = run(["analyze", path, "--at", 0, 0, 0], capsys)
    check_error_line(status, out, err, str(path), "cannot read robot file: No such file")


def test_error_bad_file(tmp_path, capsys):
    path = tmp_path / "bad.yaml"
    path.write_text(ARM_YAML.replace("{actuator: ry,", "{actuator: yaw,"))
    status, out, err = run(["analyze", path, "--at", 0, 0, 0, "--json"], capsys)
    check_error_line(status, out, err, str(path), "chain 'arm', element 4, key 'actuator'",
                     "unknown axis 'yaw'")


def test_error_invalid_yaml(tmp_path, capsys):
    path = tmp_path / "bad.yaml"
    path.write_text("format: pkmstiff/1\nchains: [\n")
    status, out, err = run(["analyze", path, "--at", 0, 0, 0], capsys)
    check_error_line(status, out, err, str(path), "invalid YAML at line")


def test_error_rigid_chain(tmp_path, capsys):
    path = tmp_path / "rigid.yaml"
    text = "".join(line for line in ARM_YAML.splitlines(True) if "actuator: rx" not in line)
    assert text != ARM_YAML
    path.write_text(text)
    status, out, err = run(["analyze", path, "--at", 0, 0, 0], capsys)
    check_error_line(status, out, err, "chain 'arm'", "span only 5 of 6", "rigid along: rx")


def test_error_unreachable_pose(capsys):
    status, out, err = run(["analyze", ORTHOGLIDE, "--at", 1000, 0, 0], capsys)
    check_error_line(status, out, err, "cannot reach the pose position (1000, 0, 0)",
                     "IK residual", code=3)
    # the Orthoglide is a translational manipulator: it cannot turn its platform
    status, out, err = run(["analyze", ORTHOGLIDE, "--at", 0, 0, 0, "--rotation", 0.1, 0, 0],
                           capsys)
    check_error_line(status, out, err, "cannot reach the pose", "rotation (0.1, 0, 0)", code=3)


@pytest.mark.parametrize("argv, message", [
    (["analyze", "x.yaml"], "one of the arguments --at --joints is required"),  # issue 14
    (["analyze", "x.yaml", "--at", "0", "0"], "argument --at: expected 3 arguments"),
    (["analyze", "x.yaml", "--at", "nan", "0", "0"], "argument --at: must be a finite number"),
    (["analyze", "x.yaml", "--at", "0", "0", "0", "--rotation", "0", "inf", "0"],
     "argument --rotation: must be a finite number"),
    (["analyze", "x.yaml", "--at", "0", "zero", "0"], "argument --at: not a number: 'zero'"),
    ([], "the following arguments are required: COMMAND"),
])
def test_usage_errors(argv, message, capsys):
    with pytest.raises(SystemExit) as info:
        main(argv, out=io.StringIO())
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_negative_coordinates_are_numbers(arm, capsys):
    data = analyze_json([arm, "--at", -1, -2.5, -3e1, "--rotation", -0.1, 0, 0], capsys)
    assert data["pose"] == {"position": [-1.0, -2.5, -30.0], "rotation": [-0.1, 0.0, 0.0]}


def test_version(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.strip() == f"pkmstiff {pkmstiff.__version__}"


# -- the installed script -----------------------------------------------------------------------
def _script():
    near = Path(sys.executable).parent / "pkmstiff"
    found = str(near) if near.exists() else shutil.which("pkmstiff")
    if not found:
        pytest.skip("the pkmstiff script is not installed (pip install -e .)")
    return found


def test_installed_script(tmp_path):
    script = _script()
    done = subprocess.run([script, "analyze", str(ORTHOGLIDE), "--at", "0", "0", "0", "--json"],
                          capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    data = json.loads(done.stdout)
    check_contract(data)
    # the paper's 3 digits, as in test_json_at_q0_orthoglide
    assert np.diag(data["compliance"])[:3] == pytest.approx([2.78e-4] * 3, abs=5e-7)

    text = subprocess.run([script, "analyze", str(ORTHOGLIDE), "--at", "0", "0", "0"],
                          capture_output=True, text=True, timeout=120)
    assert text.returncode == 0 and "k_tran x 1e4 [mm/N]" in text.stdout

    missing = tmp_path / "missing.yaml"
    done = subprocess.run([script, "analyze", str(missing), "--at", "0", "0", "0"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and done.stdout == ""
    assert re.fullmatch(r"pkmstiff: error: .*missing\.yaml: cannot read robot file: .*\n",
                        done.stderr)
