"""`pkmstiff analyze --displacement / --wrench`: the loaded mode from the command line."""

import io
import json
from pathlib import Path

import numpy as np
import pytest

import pkmstiff
from pkmstiff.cli import main

EXAMPLE = str(Path(__file__).resolve().parents[1] / "examples" / "orthoglide_3puu.yaml")
POINTS = {"Q0": [0.0, 0.0, 0.0], "Q1": [-73.65] * 3, "Q2": [126.35] * 3}
DT = ["0.5", "0.5", "0.5", "0", "0", "0"]


def run(*argv):
    out = io.StringIO()
    status = main(list(argv), out=out)
    return status, out.getvalue()


@pytest.mark.parametrize("point", list(POINTS))
def test_paper_experiment_json(point):
    at = [str(v) for v in POINTS[point]]
    status, text = run("analyze", EXAMPLE, "--at", *at, "--displacement", *DT, "--json")
    assert status == 0
    doc = json.loads(text)
    ld = doc["loaded"]
    assert set(ld) >= {"displacement", "wrench", "stiffness", "compliance", "stable", "method",
                       "chains"}
    assert ld["method"] == "newton" and ld["stable"] is True
    # the prescribed displacement is echoed (exactly; abs 1e-12 bounds a round trip of 0.5)
    assert ld["displacement"] == pytest.approx([0.5, 0.5, 0.5, 0, 0, 0], abs=1e-12)
    W = np.array(ld["wrench"])
    chain_sum = np.sum([c["wrench"] for c in ld["chains"]], axis=0)
    # a sum of three wrenches ~ 1e3 N: round-off ~ 1e-13, rtol 1e-12 / atol 1e-9 N
    assert np.allclose(W, chain_sum, rtol=1e-12, atol=1e-9)
    K, C = np.array(ld["stiffness"]), np.array(ld["compliance"])
    # the residual of an inverse: EPS cond(K), cond ~ 1e2 physical here (measured 2e-14)
    assert np.allclose(K @ C, np.eye(6), atol=1e-8)
    # cyclic symmetry x -> y -> z: equal force components, equal diagonal compliance blocks. The
    # chains are cyclic copies, so their solves take the same iterations up to round-off: the
    # components agree to EPS cond ~ 1e-12 (measured 1.5e-12 in W, 3e-17 in C; rtol 1e-9 / 1e-8)
    assert np.allclose(W[:3], W[0], rtol=1e-9)
    assert np.allclose(np.diag(C)[:3], C[0, 0], rtol=1e-8)
    assert np.allclose(np.diag(C)[3:], C[3, 3], rtol=1e-8)
    for c in ld["chains"]:
        assert set(c) == {"name", "wrench", "passive", "springs", "iterations"}
        assert len(c["passive"]) == 4 and len(c["springs"]) == 13 and c["iterations"] >= 1
    # the same numbers as the library
    robot = pkmstiff.load(EXAMPLE)
    ref = robot.loaded(robot.posture(POINTS[point]), displacement=[0.5, 0.5, 0.5, 0, 0, 0])
    # the same calls (JSON round-trips floats exactly): identical, the bounds are round-off's
    assert np.allclose(W, ref.wrench, rtol=1e-12, atol=1e-9)
    # loading changes the compliance (the paper's second conclusion): at least one element by > 1%
    # (measured 7.5 %: a physics bound, 1e8 times the solver tolerance)
    C0 = np.array(doc["compliance"])
    diag_change = np.abs(np.diag(C) / np.diag(C0) - 1)
    assert diag_change.max() > 0.01


@pytest.mark.parametrize("point", list(POINTS))
def test_paper_experiment_text(point):
    at = [str(v) for v in POINTS[point]]
    status, text = run("analyze", EXAMPLE, "--at", *at, "--displacement", *DT)
    assert status == 0
    assert "Loaded mode (newton" in text and "relative change" in text
    assert "k_tran x 1e4 [mm/N]" in text and "k_rot x 1e7 [rad/(N mm)]" in text
    assert "wrench        F = (" in text


def test_fixed_point_and_wrench_options():
    status, text = run("analyze", EXAMPLE, "--at", "0", "0", "0", "--displacement", *DT,
                       "--method", "fixed-point", "--json")
    assert status == 0 and json.loads(text)["loaded"]["method"] == "fixed-point"
    status, text = run("analyze", EXAMPLE, "--at", "0", "0", "0", "--wrench", "1000", "0", "0", "0",
                       "0", "0", "--steps", "4", "--json")
    ld = json.loads(text)["loaded"]
    assert status == 0 and len(ld["curve"]) == 4
    # the equilibrium is solved to 1e-10 of the load with moments scaled by the length scale L
    # (force units); checked at 1e-9: forces to 1e-9 |F| (N), moments to 1e-9 |F| L (N mm)
    F, L = 1000.0, pkmstiff.load(EXAMPLE).length_scale
    assert ld["wrench"][:3] == pytest.approx([F, 0, 0], abs=1e-9 * F)
    assert ld["wrench"][3:] == pytest.approx([0, 0, 0], abs=1e-9 * F * L)
    # a small force: the displacement is close to the unloaded compliance times the force; the
    # geometric stiffness at 1000 N changes it by < 1 % (measured 0.5 %): rtol 2e-2
    C0 = np.array(json.loads(text)["compliance"])
    assert np.allclose(ld["displacement"], C0[:, 0] * 1000, rtol=2e-2, atol=1e-3)


def test_displacement_and_wrench_are_exclusive(capsys):
    with pytest.raises(SystemExit) as info:
        main(["analyze", EXAMPLE, "--at", "0", "0", "0", "--displacement", *DT, "--wrench", *DT])
    assert info.value.code == 2
    assert "not allowed with argument" in capsys.readouterr().err


def test_nonconvergence_is_a_one_line_error(capsys):
    status = main(["analyze", EXAMPLE, "--at", "0", "0", "0", "--wrench", "1e12", "0", "0", "0",
                   "0", "0", "--steps", "1"], out=io.StringIO())
    err = capsys.readouterr().err
    assert status == 3
    assert err.startswith("pkmstiff: error:") and err.count("\n") == 1 and "Traceback" not in err


def test_negative_numbers_with_exponents_are_numbers_not_options():
    """`--wrench -1e3 ...` reads -1e3 as a value (argparse alone would take it for an option),
    and gives the same result as the plain spelling."""
    args = ["analyze", EXAMPLE, "--at", "-1e1", "0", "0", "--json", "--wrench"]
    status, text = run(*args, "-1e3", "0", "-2E2", "0", "0", "-5.e3")
    status_plain, text_plain = run(*args, "-1000", "0", "-200", "0", "0", "-5000")
    assert status == status_plain == 0
    assert json.loads(text) == json.loads(text_plain)
    assert json.loads(text)["pose"]["position"] == [-10.0, 0.0, 0.0]
