"""``pkmstiff paper``: the paper's Tables 1-3 beside the library's numbers, and the identification of
the Orthoglide examples from the paper's unloaded rows.

What is asserted: the command runs (text and JSON), every number it prints for our model is the
library's (recomputed here directly with ``pkmstiff.load``, ``Robot.stiffness`` and ``Robot.loaded``),
the conclusions are computed from those same numbers, the published values it shows are the paper's
(``paper.PAPER``), and rerunning the identification from the documented neutral start reproduces the
parameters shipped in the example files. How close our numbers are to the paper's is *reported*
(docs/validation.md), never asserted: nothing here hard-codes a result.
"""

from __future__ import annotations

import io
import json
import re

import numpy as np
import pytest
import yaml

import pkmstiff
from pkmstiff import cli, paper
from pkmstiff.paper.mirror import _mirror_transform
from pkmstiff.paper.render import _num
from pkmstiff.paper.tables import _block_values, _principal
from pkmstiff.identify import get_value

from helpers import AXES, EXAMPLES, ref_elementary

FILES = {"3-PUU": EXAMPLES / "orthoglide_3puu.yaml", "3-PRPaR": EXAMPLES / "orthoglide_3prpar.yaml"}
POINTS = np.array(list(paper.POINTS.values()))
BLOCKS = {"k_tran": (slice(0, 3), 1e4), "k_rot": (slice(3, 6), 1e7)}


def run(*argv):
    out = io.StringIO()
    assert cli.main(["paper", *map(str, argv)], out=out) == 0
    return out.getvalue()


@pytest.fixture(scope="module")
def direct():
    """The library's own numbers at the paper's points: unloaded and loaded compliance, wrench."""
    res = {}
    for name, path in FILES.items():
        robot = pkmstiff.load(path)
        posture = robot.posture(POINTS)
        loaded = robot.loaded(posture, displacement=paper.DISPLACEMENT)
        res[name] = {"unloaded": robot.stiffness(posture).compliance,
                     "loaded": loaded.compliance, "wrench": loaded.wrench,
                     "iterations": loaded.iterations}
    return res


@pytest.fixture(scope="module")
def doc():
    return json.loads(run("--json"))


@pytest.fixture(scope="module")
def text():
    return run()


def block(C, b):
    s, scale = BLOCKS[b]
    return C[s, s] * scale


# Tolerances: the paper module calls the same library functions on the same postures as
# ``direct``, so its numbers are identical in practice (measured 0 on every BLAS kernel); rtol 1e-9
# (with atol 1e-12 of the block's largest entry for the zeros) only bounds a different order of
# the means it takes. Printed tables carry 3-4 significant digits: rel 1e-3. The fit's numbers
# follow identify's solver tolerance (1e-10) and the shipped files' 6-digit rounding.


# -- the JSON is the library's ----------------------------------------------------------------------
def test_json_tables_are_the_library_numbers(doc, direct):
    assert set(doc["tables"]) == set(FILES)
    for name in FILES:
        for mode in paper.MODES:
            for i, q in enumerate(paper.POINTS):
                for b in BLOCKS:
                    cell = doc["tables"][name][mode][q][b]
                    M = block(direct[name][mode][i], b)
                    # the library's numbers: identical in practice (module note)
                    np.testing.assert_allclose(cell["ours"]["matrix"], M, rtol=1e-9,
                                               atol=1e-12 * np.abs(M).max())
                    assert cell["ours"]["diagonal"] == pytest.approx(np.mean(np.diag(M)), rel=1e-9)
                    off = M[~np.eye(3, dtype=bool)]
                    assert cell["ours"]["off_diagonal"] == pytest.approx(
                        np.mean(off), rel=1e-9, abs=1e-12 * np.abs(M).max())
                    assert cell["paper"] == list(paper.PAPER[name][mode][q][b])
                np.testing.assert_allclose(doc["coupling"][name][mode][q],
                                           direct[name][mode][i][:3, 3:], rtol=1e-9,
                                           atol=1e-12 * np.abs(direct[name][mode][i][:3, 3:]).max())


def test_json_wrenches_are_the_library_numbers(doc, direct):
    for name in FILES:
        for i, q in enumerate(paper.POINTS):
            W = direct[name]["wrench"][i]
            cell = doc["wrench"][name][q]
            # identical in practice (module note); atol 1e-9 |W| for the moments' zeros
            np.testing.assert_allclose(cell["ours"]["wrench"], W, rtol=1e-9, atol=1e-9 * np.abs(W).max())
            assert cell["ours"]["F"] == pytest.approx(np.mean(W[:3]), rel=1e-9)
            assert cell["ours"]["M"] == pytest.approx(np.mean(W[3:]), rel=1e-9,
                                                      abs=1e-9 * np.abs(W).max())
            assert (cell["paper"]["F"], cell["paper"]["M"]) == paper.PAPER[name]["wrench"][q]
            assert doc["iterations"][name][q] == int(direct[name]["iterations"][i])
    assert doc["displacement"] == list(paper.DISPLACEMENT)


def test_conclusions_are_computed_from_the_same_numbers(doc):
    c = doc["conclusions"]
    t = doc["tables"]
    # quotients of the JSON's own numbers recomputed here: a few ulps (rel 1e-12)
    for q in paper.POINTS:
        ratio = t["3-PUU"]["unloaded"][q]["k_rot"]["ours"]["diagonal"] / \
            t["3-PRPaR"]["unloaded"][q]["k_rot"]["ours"]["diagonal"]
        assert c["rotational_stiffness_ratio"][q] == pytest.approx(ratio, rel=1e-12)
        ratio_paper = paper.PAPER["3-PUU"]["unloaded"][q]["k_rot"][0] / \
            paper.PAPER["3-PRPaR"]["unloaded"][q]["k_rot"][0]
        assert c["rotational_stiffness_ratio_paper"][q] == pytest.approx(ratio_paper, rel=1e-12)
    for name in FILES:
        for kind, keys in (("diagonal", ("diagonal",)), ("any", ("diagonal", "off_diagonal"))):
            changes = {}
            for q in paper.POINTS:
                for b in BLOCKS:
                    u, ld = t[name]["unloaded"][q][b]["ours"], t[name]["loaded"][q][b]["ours"]
                    for key, label in zip(keys, ("diag", "off")):
                        if abs(u[key]) > 1e-9 * abs(u["diagonal"]):
                            changes[(q, b, label)] = ld[key] / u[key] - 1.0
            where = max(changes, key=lambda k: abs(changes[k]))
            got = c["loading_change"][name][kind]
            assert got["change"] == pytest.approx(changes[where], rel=1e-12)
            assert tuple(got["where"]) == where
        assert c["largest_relative_change_by_loading"][name] == c["loading_change"][name]["any"]["change"]


def test_matched_force_diagnostic_is_a_loaded_solve_of_the_library(doc):
    for name, path in FILES.items():
        m = doc["matched_force"][name]
        assert m["point"] == "Q2"
        robot = pkmstiff.load(path)
        res = robot.loaded(robot.posture(paper.POINTS["Q2"]), displacement=m["displacement"])
        W = res.wrench
        # the same solve (identical in practice, module note)
        assert m["F"] == pytest.approx(np.mean(W[:3]), rel=1e-9)
        assert m["M"] == pytest.approx(np.mean(W[3:]), rel=1e-9)
        # the displacement was scaled until our force equals the paper's F (to the bisection's
        # stopping tolerance; measured 4e-5 relative): rel 1e-3 is the paper's 3-4 digits
        assert m["F"] == pytest.approx(paper.PAPER[name]["wrench"]["Q2"][0], rel=1e-3)
        np.testing.assert_allclose(m["displacement"], np.array(paper.DISPLACEMENT) * m["factor"])
        for b in BLOCKS:
            np.testing.assert_allclose(m["blocks"][b]["matrix"], block(res.compliance, b),
                                       rtol=1e-9, atol=1e-12 * np.abs(block(res.compliance, b)).max())


# -- the text report shows the same numbers -----------------------------------------------------------
def num(v):
    return _num(v)


def test_text_report_rows_show_the_library_numbers(text, direct):
    assert "Table 1: 3-PUU" in text and "Table 2: 3-PRPaR" in text and "Table 3" in text
    for name in FILES:
        section = text.split(f": {name}\n", 1)[1]
        for mode in paper.MODES:
            for i, q in enumerate(paper.POINTS):
                for b in BLOCKS:
                    M = block(direct[name][mode][i], b)
                    d, o = np.mean(np.diag(M)), np.mean(M[~np.eye(3, dtype=bool)])
                    pd, po = paper.PAPER_TEXT[name][mode][q][b]
                    row = re.search(rf"^  {mode}\s+{q}\s+{b}\s+(.*)$", section, re.M).group(1).split()
                    assert row[0] == pd and row[1] == num(d), (name, mode, q, b, row)
                    assert row[3] == po and row[4] == num(o), (name, mode, q, b, row)
                    if float(pd):
                        assert row[2].rstrip("~") == f"{100 * (d / float(pd) - 1):+.1f}%"
    table3 = text.split("\nTable 3:", 1)[1]
    for name in FILES:
        for i, q in enumerate(paper.POINTS):
            W = direct[name]["wrench"][i]
            row = re.search(rf"^  {re.escape(name)}\s+{q}\s+(\S+)\s+(\S+)\s+(\S+)\s+(\S+)\s+(\S+)",
                            table3, re.M).groups()
            assert row[0] == paper.PAPER_TEXT[name]["wrench"][q][0]
            # printed to 4 significant digits (or to 1 N for the moment's near-zero values)
            assert float(row[1]) == pytest.approx(np.mean(W[:3]), rel=1e-3)
            assert float(row[4]) == pytest.approx(np.mean(W[3:]), rel=1e-3, abs=1.0)


def test_text_report_change_by_loading(text, doc):
    section = text.split("Change by loading", 1)[1].split("\nTable 3:", 1)[0]
    t = doc["tables"]
    for name in FILES:
        for q in paper.POINTS:
            for b in BLOCKS:
                u, ld = t[name]["unloaded"][q][b]["ours"], t[name]["loaded"][q][b]["ours"]
                row = re.search(rf"^  {re.escape(name)}\s+{q}\s+{b}\s+(\S+)\s+(\S+)\s+(\S+)\s+(\S+)$",
                                section, re.M).groups()
                assert row[1] == f"{100 * (ld['diagonal'] / u['diagonal'] - 1):+.1f}%"
                pu = paper.PAPER[name]["unloaded"][q][b][0]
                pl = paper.PAPER[name]["loaded"][q][b][0]
                assert row[0] == f"{100 * (pl / pu - 1):+.1f}%"


def test_text_report_principal_compliances_and_conclusions(text, doc):
    t = doc["tables"]
    for name in FILES:
        for mode in paper.MODES:
            for q in paper.POINTS:
                ours = t[name][mode][q]["k_tran"]["ours"]
                along, across = _principal(ours["diagonal"], ours["off_diagonal"])
                pa, px = _principal(*paper.PAPER[name][mode][q]["k_tran"])
                row = re.search(rf"^  {re.escape(name)}\s+{mode}\s+{q}\s+(\S+)\s+(\S+)\s+(\S+)\s+(\S+)$",
                                text, re.M).groups()
                # the printed 3 digits of the same numbers, rounded here the same way
                assert [float(v) for v in row] == pytest.approx(
                    [float(f"{v:.3g}") for v in (pa, along, px, across)])
    ratios = doc["conclusions"]["rotational_stiffness_ratio"]
    line = next(x for x in text.splitlines() if x.strip().startswith("1. rotational compliance"))
    for q in paper.POINTS:
        assert f"{q} {ratios[q]:.1f} (paper" in line


def test_report_with_one_robot_and_without_diagnostics():
    out = run("--puu", FILES["3-PUU"], "--prpar", FILES["3-PRPaR"], "--no-diagnostics",
              "--method", "fixed-point")
    assert "Diagnostic" not in out and "Table 3" in out
    cmp = paper.reproduce({"3-PUU": FILES["3-PUU"]}, diagnostics=False)
    report = paper.format_report(cmp)
    assert "Table 1: 3-PUU" in report and "3-PRPaR" not in report.split("Robot files:")[1]
    assert "rotational_stiffness_ratio" not in cmp.conclusions


def test_paper_data():
    """The published numbers and their rounding (data, not results)."""
    assert paper.PAPER["3-PUU"]["unloaded"]["Q0"]["k_tran"] == (2.78, 0.0)
    assert paper.paper_rounding("5.80") == pytest.approx(0.005)
    assert paper.paper_rounding("-35.0") == pytest.approx(0.05)
    assert paper.paper_rounding("1823") == pytest.approx(0.5)
    assert paper.paper_rounding("0") == 0.0
    ms = paper.paper_measurements("3-PRPaR")
    assert [m.name for m in ms] == ["3-PRPaR Q0", "3-PRPaR Q1", "3-PRPaR Q2"]
    C = ms[1].compliance
    assert C[0, 0] == pytest.approx(9.86e-4) and C[0, 1] == pytest.approx(5.80e-4)
    assert C[3, 3] == pytest.approx(2.06e-7) and C[4, 5] == pytest.approx(-0.32e-7)
    assert np.isnan(C[0, 3])                                   # the coupling block is not given
    np.testing.assert_allclose(ms[2].position, paper.POINTS["Q2"])


# -- the identification -------------------------------------------------------------------------------
def test_examples_hold_the_fit_parameters_consistently():
    """The paths of the fit exist in the shipped files and tied values agree (e.g. the foot arm's
    fixed transform and its beam length, the bar diameter = limb diameter / sqrt 2)."""
    datas = {r: yaml.safe_load(p.read_text()) for r, p in FILES.items()}
    for par in paper.FIT_PARAMETERS + paper.OPTIONAL_PARAMETERS:
        values = [get_value(datas[r], path) / f for r, slots in par.paths.items()
                  for path, f in slots]
        # tied values are written to 6 significant digits in the files (and divided by factors
        # such as sqrt 2): they agree to 5e-6 relative (measured 2e-6)
        assert values == pytest.approx([values[0]] * len(values), rel=1e-5), par.name
        assert par.bounds[0] <= values[0] <= par.bounds[1], par.name
        assert par.bounds[0] <= paper.FIT_START[par.name] <= par.bounds[1]


@pytest.fixture(scope="module")
def fit():
    return paper.identify_paper(start="guess")


def test_refit_from_the_neutral_start_reproduces_the_shipped_parameters(fit):
    """The shipped example files are the output of this fit (rounded to 6 digits)."""
    assert set(fit.values) == {p.name for p in paper.FIT_PARAMETERS}
    for p in fit.parameters:
        assert p["start"] == paper.FIT_START[p["name"]]
        # the shipped values are this fit rounded to 6 digits (5e-6), and the fit stops at
        # xtol = 1e-10 times its condition number (14): rel 2e-4 is loose (measured 2.6e-6)
        assert p["value"] == pytest.approx(fit.shipped[p["name"]], rel=2e-4), p["name"]
        lo, hi = p["interval"]
        assert lo < p["value"] < hi
        assert p["identifiable"]
    assert fit.rms < fit.initial_rms
    assert fit.dof == 72 - len(fit.parameters)
    assert np.all(np.diff(fit.singular_values) <= 0)
    assert fit.condition_number == pytest.approx(fit.singular_values[0] / fit.singular_values[-1])


def test_fit_residuals_and_tables_are_the_fitted_models(fit, tmp_path):
    """The fit's tables are the compliance of the fitted robot dicts; written files load and give
    the same numbers; the rms is that of the per-block residuals."""
    paths = fit.write(tmp_path)
    sq, n = 0.0, 0
    for robot, path in paths.items():
        r = pkmstiff.load(path)
        assert path.read_text().startswith(f"# {robot} identified by pkmstiff paper --identify")
        # The fit evaluates its model at postures solved to 1e-12 L (identify); at the default
        # IK tolerance 1e-10 L the compliance moves by up to ~ 13 x the relative residual (3.5e-10
        # measured with a residual of 2.7e-11 L, 1.3e-9 possible), which rtol 1e-9 would not
        # cover. Solved like the fit, the numbers agree exactly (measured 0; the bound is round-off
        # plus 13 x 1e-12).
        tol = 1e-12 * r.length_scale
        C = r.stiffness(r.posture(POINTS, tol=tol)).compliance
        again = pkmstiff.robot_from_dict(fit.data[robot])
        np.testing.assert_allclose(again.stiffness(again.posture(POINTS, tol=tol)).compliance, C,
                                   rtol=1e-9)
        for i, q in enumerate(paper.POINTS):
            for b in BLOCKS:
                (d, o), pub = fit.tables[robot][q][b]
                M = block(C[i], b)
                assert d == pytest.approx(np.mean(np.diag(M)), rel=1e-9)
                assert pub == paper.PAPER[robot]["unloaded"][q][b]
                sq += 6 * fit.residuals[robot][q][b] ** 2
                n += 6
    # the same residuals summed in another order: round-off (rel 1e-6 is loose; measured 2e-16)
    assert np.sqrt(sq / n) == pytest.approx(fit.rms, rel=1e-6)
    text = fit.summary()
    for p in fit.parameters:
        assert p["name"] in text and f"{p['value']:10.6g}" in text
    assert "condition number" in text and "held fixed" in text


def test_joint_fit_is_one_identify_over_both_robots(fit):
    """The fit is pkmstiff.identify's (targets=both robots): its numbers are those of the
    IdentificationResult, the shared values are written into both fitted dicts with the FitParameter factors (the
    3-PRPaR's bars 1/sqrt(2) of the limb), the parallelogram width belongs to the 3-PRPaR only."""
    res = fit.identification
    assert [t.name for t in res.targets] == list(FILES)
    assert fit.values == res.values and fit.rms == res.rms and fit.dof == res.dof
    assert fit.rms_by_robot == {t.name: t.rms for t in res.targets}
    assert fit.nfev == res.evaluations
    for p, est in zip(fit.parameters, res.parameters):
        assert (p["name"], p["value"], p["std_error"]) == (est.name, est.value, est.std_error)
        par = next(q for q in paper.FIT_PARAMETERS if q.name == p["name"])
        assert list(est.robots) == list(par.paths)
        for robot, slots in par.paths.items():
            for path, factor in slots:
                assert get_value(fit.data[robot], path) == pytest.approx(factor * p["value"],
                                                                         rel=1e-12), (robot, path)
    bar = get_value(fit.data["3-PRPaR"], "springs.bar.beam.section.circle.diameter")
    # factor x value, one product: an ulp (rel 1e-12)
    assert bar == pytest.approx(fit.values["leg diameter"] / np.sqrt(2.0), rel=1e-12)
    width = next(e for e in res.parameters if e.name == "parallelogram width")
    assert width.robots == ("3-PRPaR",)
    # the per-block residuals are identify's per-measurement blocks
    for t in res.targets:
        for q, m in zip(paper.POINTS, t.residuals):
            assert fit.residuals[t.name][q]["k_tran"] == m.blocks["translational"]
            np.testing.assert_allclose(fit.tables[t.name][q]["k_rot"][0],
                                       _block_values(m.model, "k_rot")[:2])


def test_cli_identify_json_from_the_files(fit, tmp_path):
    """--identify --start files starts at the shipped values and stays there; --write writes."""
    doc = json.loads(run("--identify", "--start", "files", "--json", "--write", tmp_path))
    values = {p["name"]: p["value"] for p in doc["parameters"]}
    # two fits of the same data from different starts (the 6-digit shipped values, the guess),
    # each stopped at xtol = 1e-10 times the condition (14), the first from values 5e-6 off:
    # rel 1e-4 is loose (measured <= 9e-7, varying with the BLAS kernel)
    assert values == pytest.approx(fit.values, rel=1e-4)
    assert {p["name"]: p["start"] for p in doc["parameters"]} == pytest.approx(fit.shipped)
    assert set(doc["written"]) == set(FILES)
    assert doc["per_robot"] == {"3-PUU": None, "3-PRPaR": None}
    assert [f["name"] for f in doc["fixed"]] == [f[0] for f in paper.FIXED_PARAMETERS]


def test_mirror_image_has_the_same_blocks_and_opposite_moments():
    """The handedness is not determined by the paper's Tables 1-2: the examples reflected through
    y = z have exactly the same unloaded blocks; loaded, the blocks and F agree to the order of the
    load times the spring coordinates' second-order asymmetry (their rotations compose in a fixed
    order, which a reflection reverses) and M changes sign."""
    a = paper.reproduce(FILES, diagnostics=False)
    b = paper.reproduce(FILES, diagnostics=False, mirror=True)
    P = np.eye(3)[[0, 2, 1]]
    for name in FILES:
        for q in paper.POINTS:
            for bl in BLOCKS:
                Ma = a.computed[name]["unloaded"][q][bl][2]
                Mb = b.computed[name]["unloaded"][q][bl][2]
                # unloaded: exactly mirrored up to round-off and each chain's IK stopping point
                # (residual <= 1e-10 L; measured 5e-14 relative): rtol 1e-9; loaded: the
                # second-order asymmetry of the spring coordinates times the load, ~ 1e-3 relative
                # (measured 1.1e-3), bound 5e-3
                np.testing.assert_allclose(Mb, P @ Ma @ P.T, rtol=1e-9, atol=1e-9 * np.abs(Ma).max())
                La = a.computed[name]["loaded"][q][bl][2]
                Lb = b.computed[name]["loaded"][q][bl][2]
                assert np.abs(Lb - P @ La @ P.T).max() < 5e-3 * np.abs(La).max()
            Fa, Ma_, Wa = a.wrenches[name][q]
            Fb, Mb_, Wb = b.wrenches[name][q]
            # the same second-order asymmetry in the wrench (measured 8.5e-4 relative in F)
            assert Fb == pytest.approx(Fa, rel=5e-3)
            assert Mb_ == pytest.approx(-Ma_, rel=5e-3, abs=5e-3 * abs(Fa))
    # a transform written as a 4x4 matrix mirrors like its elementary ops
    ops = [{"tx": 100.0}, {"tz": 5.0}, {"rz": "90deg"}, {"rx": 0.3}]
    T = np.linalg.multi_dot([ref_elementary(AXES.index(k), np.deg2rad(90) if v == "90deg" else v)
                             for op in ops for k, v in op.items()])
    mirrored = _mirror_transform(ops)
    assert mirrored == [{"tx": 100.0}, {"ty": 5.0}, {"ry": -np.pi / 2}, {"rx": -0.3}]
    Tm = np.linalg.multi_dot([ref_elementary(AXES.index(k), v) for op in mirrored
                              for k, v in op.items()])
    S = np.eye(4)[[0, 2, 1, 3]]
    # products of four 4x4 transforms with translations ~ 100: round-off ~ 100 EPS ~ 2e-14
    np.testing.assert_allclose(Tm, S @ T @ S, atol=1e-12)
    np.testing.assert_allclose(_mirror_transform({"matrix": T.tolist()})["matrix"], Tm,
                               atol=1e-12)
