"""Stiffness identification (pkmstiff.identify, the ``identify`` and ``fit-actuator`` commands).

Truth is independent of the code under test:

* the 1-dof regression against least squares worked out by hand on a three-point data set, and its
  standard errors against a Monte Carlo experiment;
* the 6x6 compliance fit against a known SPD matrix and a Monte Carlo experiment;
* identification against known parameters: the synthetic "measurements" are made by editing the
  robot dict directly (plain dict access, not the module's path code) and running the library's
  forward model (robot_from_dict, posture, stiffness, loaded), plus seeded noise whose size is known,
  so the fitted values, their standard errors and intervals can be checked against the truth;
* non-identifiability from a structural product (E and a scale factor of the same beam spring).
"""

from __future__ import annotations

import copy
import io
import json
import math
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import yaml

import pkmstiff
from pkmstiff.cli import main
from pkmstiff.errors import ConvergenceError, ModelError, PkmstiffError
from pkmstiff.identify import (
    ComplianceMeasurement,
    MeasurementError,
    MissingDependencyError,
    Target,
    compliance_measurement,
    fit_actuator_stiffness,
    fit_compliance_matrix,
    get_value,
    identify,
    load_measurement,
    load_measurements,
    parse_path,
    plot_residuals,
    set_value,
)

ROOT = Path(__file__).resolve().parents[1]
PUU = ROOT / "examples" / "orthoglide_3puu.yaml"
PRPAR = ROOT / "examples" / "orthoglide_3prpar.yaml"

# Tolerances in this module, by kind (see tests/helpers.py, "tolerances"):
#  * hand least squares on 3 points (closed forms): a few roundings, rel 1e-12 (4500 EPS); the
#    intervals multiply by a t quantile given to 16 digits, rtol 1e-10;
#  * fits of noise-free synthetic data: scipy's least_squares stops at xtol = ftol = gtol = 1e-10
#    (identify.XTOL...), so the parameters come back within ~ 1e-10 times the fit's condition
#    number of the truth: rel 1e-6 allows a condition up to 1e4 (measured errors <= 7e-10, on
#    every BLAS kernel); the refitted compliances agree to the same relative order, rtol 1e-6;
#  * Monte-Carlo checks (fixed seeds): bounds from sampling theory, stated with each (the sd of a
#    sample sd is 1 / sqrt(2 (n - 1)), a binomial proportion's is sqrt(p (1 - p) / n)); a BLAS
#    kernel changes the fits only at round-off level, far inside those bounds.

#: a serial gantry (three actuated prismatic axes) carrying a steel beam spring 200 mm long and an
#: offset of 30 mm to the tool point: fast to evaluate; steel has nu, so G follows E
GANTRY_YAML = textwrap.dedent("""\
    format: pkmstiff/1
    name: gantry with a beam
    materials:
      steel: {E: 210000, nu: 0.3}
    springs:
      leg:
        beam: {length: 200.0, material: steel, section: {circle: {diameter: 25.0}}}
      unused:
        stiffness: [[1, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 0], [0, 0, 1, 0, 0, 0],
                    [0, 0, 0, 1, 0, 0], [0, 0, 0, 0, 1, 0], [0, 0, 0, 0, 0, 1]]
    chains:
      - name: gantry
        elements:
          - {actuator: tx, stiffness: 3000.0}
          - {actuator: ty, stiffness: 4000.0}
          - {actuator: tz, stiffness: 5000.0}
          - fixed: {tx: 200.0}
          - spring: leg
          - fixed: {ty: 30.0}
    """)
GANTRY_POSES = np.array([[200.0, 30.0, 0.0], [215.0, 50.0, -20.0]])
ACT = "chains[0].elements[0].stiffness"
BLOCK_SLICES = {"translational": (slice(0, 3), slice(0, 3)), "rotational": (slice(3, 6), slice(3, 6)),
                "coupling": (slice(0, 3), slice(3, 6))}


def gantry():
    return yaml.safe_load(GANTRY_YAML)


def read(path):
    return yaml.safe_load(Path(path).read_text())


def compliances(data, positions):
    """The library's forward model: compliance (N, 6, 6) of the robot dict at the positions."""
    robot = pkmstiff.robot_from_dict(copy.deepcopy(data))
    return robot.stiffness(robot.posture(np.asarray(positions, dtype=float))).compliance


def noisy(C, rng, rel, blocks):
    """C plus symmetric Gaussian noise on the chosen blocks: standard deviation ``rel`` times the
    block's largest |entry| (translational, rotational) or sqrt of the two (coupling), the scale
    the docs give for relative residuals; each independent (upper triangle) entry drawn once."""
    C = C.copy()
    big = {b: np.abs(C[BLOCK_SLICES[b]]).max() for b in ("translational", "rotational")}
    for b in blocks:
        r, c = BLOCK_SLICES[b]
        s = math.sqrt(big["translational"] * big["rotational"]) if b == "coupling" else big[b]
        E = rng.normal(scale=rel * s, size=(3, 3))
        if b != "coupling":
            E = np.triu(E) + np.triu(E, 1).T
        C[r, c] += E
        if b == "coupling":
            C[c, r] = C[r, c].T
    return C


# =================================================================================================
# 1-dof actuator regression
# =================================================================================================
T_975_1DOF = 12.706204736174704  # Student t, 97.5% quantile, 1 degree of freedom (tables)
T_975_2DOF = 4.302652729749464   # ... 2 degrees of freedom


def test_actuator_fit_matches_hand_least_squares_with_offset():
    # x = 1, 2, 3; y = 2, 4, 7: mean x 2, mean y 13/3, Sxx 2, Sxy 5 -> slope 5/2, offset -2/3,
    # residuals (1/6, -1/3, 1/6), SSR 1/6, s^2 = SSR/(n-2) = 1/6, se(slope) = sqrt(s^2/Sxx) = 1/sqrt(12),
    # se(offset) = sqrt(s^2 (1/n + mean^2/Sxx)) = sqrt(1/6 * (1/3 + 2)) = sqrt(7/18), SST 38/3,
    # R^2 = 1 - (1/6)/(38/3) = 75/76; k = 2/5, se(k) = se(c)/c^2 = (1/sqrt 12)/(25/4)
    fit = fit_actuator_stiffness([1.0, 2.0, 3.0], [2.0, 4.0, 7.0])
    assert fit.compliance == pytest.approx(2.5, rel=1e-12)
    assert fit.offset == pytest.approx(-2.0 / 3.0, rel=1e-12)
    assert fit.stiffness == pytest.approx(0.4, rel=1e-12)
    np.testing.assert_allclose(fit.residuals, [1 / 6, -1 / 3, 1 / 6], atol=1e-12)
    assert fit.dof == 1
    assert fit.residual_std == pytest.approx(math.sqrt(1 / 6), rel=1e-12)
    assert fit.compliance_std_error == pytest.approx(1 / math.sqrt(12), rel=1e-12)
    assert fit.offset_std_error == pytest.approx(math.sqrt(7 / 18), rel=1e-12)
    assert fit.stiffness_std_error == pytest.approx((1 / math.sqrt(12)) / 6.25, rel=1e-12)
    assert fit.r_squared == pytest.approx(75 / 76, rel=1e-12)
    half = T_975_1DOF / math.sqrt(12)
    np.testing.assert_allclose(fit.compliance_interval, (2.5 - half, 2.5 + half), rtol=1e-10)
    # with one degree of freedom the compliance interval reaches below zero (half > 2.5), so the
    # data bound the stiffness only from below
    assert 2.5 - half < 0
    assert fit.stiffness_interval[0] == pytest.approx(1 / (2.5 + half), rel=1e-10)
    assert fit.stiffness_interval[1] == math.inf


def test_actuator_fit_through_the_origin_by_hand():
    # y = c x: c = Sum xy / Sum x^2 = 31/14; residuals (-3, -6, 5)/14; SSR 5/14, s^2 = SSR/2 = 5/28,
    # se(c) = sqrt(s^2 / 14) = sqrt(5/392); uncentred R^2 = 1 - SSR / Sum y^2 = 1 - (5/14)/69
    fit = fit_actuator_stiffness([1.0, 2.0, 3.0], [2.0, 4.0, 7.0], intercept=False)
    assert fit.compliance == pytest.approx(31 / 14, rel=1e-12)
    assert fit.offset == 0.0 and math.isnan(fit.offset_std_error)
    np.testing.assert_allclose(fit.residuals, np.array([-3, -6, 5]) / 14, atol=1e-12)
    assert fit.dof == 2
    assert fit.compliance_std_error == pytest.approx(math.sqrt(5 / 392), rel=1e-12)
    assert fit.r_squared == pytest.approx(1 - (5 / 14) / 69, rel=1e-12)
    half = T_975_2DOF * math.sqrt(5 / 392)
    np.testing.assert_allclose(fit.compliance_interval, (31 / 14 - half, 31 / 14 + half), rtol=1e-10)


def test_actuator_fit_standard_errors_against_monte_carlo():
    # a ball-screw axis of 4000 N/mm, loads 0..500 N, gauge noise 1 um and an offset of 2 um
    rng = np.random.default_rng(7)
    k_true, sigma = 4000.0, 1e-3
    loads = np.linspace(0.0, 500.0, 11)
    fits = [fit_actuator_stiffness(loads, loads / k_true + 2e-3 + rng.normal(scale=sigma, size=11))
            for _ in range(3000)]
    c = np.array([f.compliance for f in fits])
    k = np.array([f.stiffness for f in fits])
    # the reported standard errors agree with the spread of the estimates: the sd of a sample sd
    # over 3000 fits is 1 / sqrt(2 x 2999) = 1.3 %, rel 0.05 is ~ 4 of them (measured 3.3 %)
    assert np.mean([f.compliance_std_error for f in fits]) == pytest.approx(c.std(ddof=1), rel=0.05)
    assert np.mean([f.stiffness_std_error for f in fits]) == pytest.approx(k.std(ddof=1), rel=0.05)
    # and with theory: se(c) = sigma / sqrt(Sxx)
    Sxx = ((loads - loads.mean()) ** 2).sum()
    assert c.std(ddof=1) == pytest.approx(sigma / math.sqrt(Sxx), rel=0.05)
    # the 95% intervals cover the truth about 95% of the time (binomial sd 0.4%)
    cover_c = np.mean([f.compliance_interval[0] <= 1 / k_true <= f.compliance_interval[1]
                       for f in fits])
    cover_k = np.mean([f.stiffness_interval[0] <= k_true <= f.stiffness_interval[1] for f in fits])
    assert 0.935 <= cover_c <= 0.965
    assert cover_k == cover_c  # the stiffness interval is the compliance interval mapped by 1/c


def test_actuator_fit_bad_data():
    with pytest.raises(MeasurementError, match="same length"):
        fit_actuator_stiffness([1, 2, 3], [1, 2])
    with pytest.raises(MeasurementError, match="at least 3"):
        fit_actuator_stiffness([1, 2], [1, 2])
    with pytest.raises(MeasurementError, match="not all be equal"):
        fit_actuator_stiffness([5, 5, 5], [1, 2, 3])
    with pytest.raises(MeasurementError, match="finite"):
        fit_actuator_stiffness([1, 2, np.nan], [1, 2, 3])


def test_stiffness_interval_is_unbounded_when_the_slope_is_not_significant():
    fit = fit_actuator_stiffness([0.0, 1.0, 2.0, 3.0], [0.0, 1.0, -1.0, 0.5])
    assert fit.compliance_interval[0] < 0 < fit.compliance_interval[1]
    assert fit.stiffness_interval[1] == math.inf


# =================================================================================================
# 6x6 compliance from (wrench, twist) pairs
# =================================================================================================
def _spd_compliance(rng):
    Q, _ = np.linalg.qr(rng.normal(size=(6, 6)))
    S = (Q * np.exp(rng.uniform(0, 1.5, 6))) @ Q.T
    d = np.array([1e-3, 1e-3, 1e-3, 1e-6, 1e-6, 1e-6]) ** 0.5  # mm/N and rad/(N mm) magnitudes
    return 0.5 * (S + S.T) * np.outer(d, d)


def test_compliance_matrix_fit_recovers_truth_and_standard_errors_against_monte_carlo():
    rng = np.random.default_rng(3)
    C = _spd_compliance(rng)
    N = 30
    W = np.hstack([rng.uniform(-200, 200, (N, 3)), rng.uniform(-2e4, 2e4, (N, 3))])
    clean = W @ C.T
    noise = 0.01 * np.abs(clean).mean(axis=0)  # per component
    fits = [fit_compliance_matrix(W, clean + rng.normal(size=clean.shape) * noise)
            for _ in range(400)]
    est = np.array([f.compliance for f in fits])
    se = np.mean([f.std_error for f in fits], axis=0)
    # the mean of 400 fits within 4 of its standard errors (se / sqrt(400)) of the truth; the sd
    # of a 400-sample sd is 3.5 %, so rtol 0.2 is ~ 6 of them per entry (36 entries); the coverage
    # of 36 x 400 intervals (correlated within a fit): binomial sd ~ 0.2 %, the band +-2 %
    np.testing.assert_allclose(est.mean(axis=0), C, atol=4 * (se / math.sqrt(400)).max()
                               + 1e-16)
    np.testing.assert_allclose(se, est.std(axis=0, ddof=1), rtol=0.2)
    # per entry, the intervals cover the truth about 95% of the time
    cover = np.mean([(f.interval[0] <= C) & (C <= f.interval[1]) for f in fits])
    assert 0.93 <= cover <= 0.97
    one = fits[0]
    assert one.positive_definite and one.asymmetry_z < 5
    assert one.dof == N - 6
    # K C - I for an inverse of cond ~ 1e3 x 4.5 (the scaled magnitudes 1e-3 / 1e-6 and exp(1.5)):
    # ~ EPS cond ~ 1e-12 (measured 2e-15): atol 1e-9
    np.testing.assert_allclose(one.stiffness @ (0.5 * (one.compliance + one.compliance.T)),
                               np.eye(6), atol=1e-9)
    # the symmetric fit is symmetric and its stiffness standard errors follow the spread of K
    sym = [fit_compliance_matrix(W, clean + rng.normal(size=clean.shape) * noise, symmetric=True)
           for _ in range(300)]
    np.testing.assert_array_equal(sym[0].compliance, sym[0].compliance.T)
    K = np.array([f.stiffness for f in sym])
    K_se = np.mean([f.stiffness_std_error for f in sym], axis=0)
    # 300 fits: the sd of a sample sd is 4.1 %, and the first-order error propagation to K adds
    # a bias of the order of the noise (1 %) squared times cond: rtol 0.25 (measured <= 0.11)
    np.testing.assert_allclose(K_se, K.std(axis=0, ddof=1), rtol=0.25)
    C_se_sym = np.mean([f.std_error for f in sym], axis=0)
    np.testing.assert_allclose(C_se_sym, np.array([f.compliance for f in sym]).std(axis=0, ddof=1),
                               rtol=0.25)


def test_compliance_matrix_fit_flags_asymmetric_and_indefinite_data():
    rng = np.random.default_rng(4)
    W = rng.normal(size=(20, 6)) * 100
    C = np.diag([1.0, 2, 3, 4, 5, 6]) * 1e-3
    A = C.copy()
    A[0, 1] = 1e-3  # not symmetric
    fit = fit_compliance_matrix(W, W @ A.T + rng.normal(scale=1e-5, size=(20, 6)))
    assert fit.asymmetry > 0.3 and fit.asymmetry_z > 10
    neg = fit_compliance_matrix(W, -(W @ C.T))
    assert not neg.positive_definite and neg.stiffness is None
    with pytest.raises(MeasurementError, match="at least 6"):
        fit_compliance_matrix(W[:5], W[:5])
    W2 = W.copy()
    W2[:, 5] = 0.0
    with pytest.raises(MeasurementError, match="span all six"):
        fit_compliance_matrix(W2, W2)


# =================================================================================================
# paths
# =================================================================================================
def test_parse_path():
    assert parse_path("springs.leg.scale") == ("springs", "leg", "scale")
    assert parse_path("chains[0].elements[10].stiffness") == ("chains", 0, "elements", 10,
                                                              "stiffness")
    assert parse_path("springs.foot.stiffness[3][3]") == ("springs", "foot", "stiffness", 3, 3)
    assert parse_path('springs["odd.name"].scale') == ("springs", "odd.name", "scale")


@pytest.mark.parametrize("path, message", [
    ("springs..leg", "malformed"),
    ("springs.leg.", "malformed"),
    ("chains[x]", "malformed"),
    ("chains[0", "not closed"),
    ("", "non-empty"),
    ("springs.nope.scale", "no key .nope. in springs"),
    ("springs.lge.scale", "did you mean 'leg'"),
    ("chains[9].elements[0].stiffness", "out of range"),
    ("chains.elements", "is a list"),
    ("springs.leg.beam", "not a number"),
    ("springs.leg.beam.length[0]", "has no index"),
    ("springs.leg[0]", "not a list"),
])
def test_bad_paths_raise_model_errors_naming_the_path(path, message):
    with pytest.raises(ModelError, match=message) as info:
        identify(gantry(), [path], [compliance_measurement(GANTRY_POSES[0], np.eye(6))])
    assert isinstance(info.value, PkmstiffError)
    if path:
        assert info.value.key == path


def test_get_and_set_values_follow_aliases_and_mirror_symmetric_entries():
    data = read(PUU)
    # the truth by plain dict access on the file (not the module's path code)
    assert get_value(data, ACT) == data["chains"][0]["elements"][0]["stiffness"]
    assert get_value(data, "springs.foot.beam.section.rectangle.width") == \
        data["springs"]["foot"]["beam"]["section"]["rectangle"]["width"]
    assert get_value(data, "springs.leg.scale") == 1.0  # absent scale
    set_value(data, ACT, 5000.0)
    assert [c["elements"][0]["stiffness"] for c in data["chains"]] == [5000.0] * 3
    g = gantry()
    set_value(g, "springs.unused.stiffness[1][4]", 0.25)
    M = np.array(g["springs"]["unused"]["stiffness"])
    assert M[1, 4] == M[4, 1] == 0.25


def test_aliased_values_are_one_parameter():
    m = compliance_measurement([0, 0, 0], translational=np.eye(3) * 3e-4)
    with pytest.raises(ModelError, match="same value"):
        identify(PUU, [ACT, "chains[1].elements[0].stiffness"], [m])
    with pytest.raises(ModelError, match="positive"):
        identify(gantry(), ["springs.unused.stiffness[0][1]"], [m])


# =================================================================================================
# identification
# =================================================================================================
def test_identify_orthoglide_from_noise_free_blocks_recovers_the_truth():
    truth = read(PUU)
    # the starting values are the file's, read by plain dict access before the truth is edited
    initial = [truth["chains"][0]["elements"][0]["stiffness"], 1.0,
               truth["springs"]["foot"]["beam"]["section"]["rectangle"]["width"]]
    assert "scale" not in truth["springs"]["leg"]  # absent scale: 1
    truth["chains"][0]["elements"][0]["stiffness"] = 5200.0   # shared by the three chains (alias)
    truth["springs"]["leg"]["scale"] = 0.8
    truth["springs"]["foot"]["beam"]["section"]["rectangle"]["width"] = 25.0
    P = np.array([[0, 0, 0], [-73.65] * 3, [126.35] * 3, [50, -40, 20]])
    C = compliances(truth, P)
    ms = [compliance_measurement(p, translational=c[:3, :3], rotational=c[3:, 3:], name=f"Q{i}")
          for i, (p, c) in enumerate(zip(P, C))]
    res = identify(PUU, [ACT, "springs.leg.scale", "springs.foot.beam.section.rectangle.width"], ms)
    np.testing.assert_allclose([p.value for p in res.parameters], [5200.0, 0.8, 25.0], rtol=1e-6)
    np.testing.assert_allclose([p.initial for p in res.parameters], initial)
    assert res.rms < 1e-8 and res.initial_rms > 0.05
    assert all(res.identifiable)
    # the fitted robot: every chain got the actuator stiffness, its compliance is the truth's
    assert [c.springs[0].stiffness[0, 0] for c in res.robot.chains] == pytest.approx([5200.0] * 3,
                                                                                        rel=1e-6)
    fitted = res.robot.stiffness(res.robot.posture(P)).compliance
    np.testing.assert_allclose(fitted, C, rtol=1e-6, atol=1e-6 * np.abs(C).max())


def test_identify_orthoglide_with_noise_recovers_parameters_within_their_intervals():
    rng = np.random.default_rng(2024)
    truth_values = {ACT: 5200.0, "springs.leg.scale": 0.8,
                    "springs.foot.beam.section.rectangle.width": 25.0}
    truth = read(PUU)
    truth["chains"][0]["elements"][0]["stiffness"] = 5200.0
    truth["springs"]["leg"]["scale"] = 0.8
    truth["springs"]["foot"]["beam"]["section"]["rectangle"]["width"] = 25.0
    P = np.array([[0, 0, 0], [-73.65] * 3, [126.35] * 3, [50, -40, 20], [-30, 60, -50], [80, 0, -60]])
    rel = 0.01
    ms = []
    for i, (p, c) in enumerate(zip(P, compliances(truth, P))):
        m = noisy(c, rng, rel, ["translational", "rotational"])
        ms.append(compliance_measurement(p, translational=m[:3, :3], rotational=m[3:, 3:],
                                         name=f"P{i}"))
    res = identify(PUU, list(truth_values), ms)
    assert res.dof == 6 * 12 - 3
    # the residual standard deviation estimates the noise level that was put in (69 dof: the sd
    # of s / sigma is 1 / sqrt(138) = 8.5 %, and the symmetric noise on 12 of 18 entries per
    # measurement biases it: rel 0.2)
    assert res.s == pytest.approx(rel, rel=0.2)
    for est, true in zip(res.parameters, truth_values.values()):
        lo, hi = est.interval
        assert lo <= true <= hi, est
        assert abs(est.value - true) < 3 * est.std_error
        assert abs(est.value - true) < abs(est.initial - true)
    assert res.parameters[1].relative_std_error < 0.02  # the leg dominates: well determined
    assert res.correlation.shape == (3, 3)
    np.testing.assert_allclose(np.diag(res.correlation), 1.0)
    assert [r.name for r in res.residuals] == [f"P{i}" for i in range(6)]
    assert all(set(r.blocks) == {"translational", "rotational"} for r in res.residuals)


def test_identify_section_diameter_of_the_parallelogram_example():
    truth = read(PRPAR)
    truth["springs"]["bar"]["beam"]["section"]["circle"]["diameter"] = 13.0
    truth["chains"][0]["elements"][0]["stiffness"] = 3500.0
    P = np.array([[0, 0, 0], [-73.65] * 3, [126.35] * 3])
    ms = [compliance_measurement(p, c, blocks=["translational", "rotational"])
          for p, c in zip(P, compliances(truth, P))]
    res = identify(PRPAR, [ACT, "springs.bar.beam.section.circle.diameter"], ms)
    # noise-free fit: within xtol (1e-10) x the fit's condition of the truth (module note)
    assert res.values == pytest.approx({ACT: 3500.0,
                                        "springs.bar.beam.section.circle.diameter": 13.0}, rel=1e-6)


def test_identify_standard_errors_and_coverage_against_monte_carlo():
    """Repeat a small identification with fresh noise: the spread of the estimates matches the
    reported standard errors and the 95% intervals cover the truth about 95% of the time."""
    rng = np.random.default_rng(11)
    truth = {ACT: 3000.0, "springs.leg.beam.section.circle.diameter": 25.0}
    C = compliances(gantry(), GANTRY_POSES)  # the file's values are the truth
    est, se, covered = [], [], 0
    reps = 20
    for _ in range(reps):
        ms = [compliance_measurement(p, noisy(c, rng, 0.02, list(BLOCK_SLICES)))
              for p, c in zip(GANTRY_POSES, C)]
        res = identify(gantry(), list(truth), ms, initial=[2500.0, 22.0])
        est.append([p.value for p in res.parameters])
        se.append([p.std_error for p in res.parameters])
        covered += sum(p.interval[0] <= t <= p.interval[1]
                       for p, t in zip(res.parameters, truth.values()))
    est, se = np.array(est), np.array(se)
    ratio = se.mean(axis=0) / est.std(axis=0, ddof=1)
    # about 2-3 sd of a 20-sample sd on either side (the band is a sampling bound, not round-off)
    assert np.all((0.65 < ratio) & (ratio < 1.5)), ratio  # sd of a 20-sample sd is ~16%
    assert covered >= 2 * reps - 5  # expected 38 of 40
    assert np.all(np.abs(est.mean(axis=0) - list(truth.values())) < 4 * se.mean(axis=0)
                  / math.sqrt(reps))


def test_product_parameters_are_flagged_not_identifiable():
    # the beam's stiffness is proportional to E (G = E / 2(1 + nu)) and to the scale: only the
    # product is determined; the actuator stays identifiable; the unused spring has no effect
    C = compliances(gantry(), GANTRY_POSES)
    ms = [compliance_measurement(p, c) for p, c in zip(GANTRY_POSES, C)]
    names = [ACT, "springs.leg.scale", "materials.steel.E", "springs.unused.scale"]
    res = identify(gantry(), names, ms, initial=[2000.0, 1.5, 2e5, 1.0])
    assert [p.identifiable for p in res.parameters] == [True, False, False, False]
    assert res.parameters[0].value == pytest.approx(3000.0, rel=1e-6)
    # the product is the truth's 1 * 210000
    assert res.values["springs.leg.scale"] * res.values["materials.steel.E"] == pytest.approx(
        210000.0, rel=1e-6)
    # exactly dependent parameters: the smallest singular value is round-off (and the unused
    # spring's column is zero), so the condition number is >= ~ 1e10; 1e6 is the threshold the
    # report uses. The null direction is exact up to the fit's stopping tolerance (1e-10) over
    # the gap to the next singular value: atol 1e-3 is loose (measured 2e-12)
    assert res.condition_number > 1e6
    # a null direction along log scale - log E
    d = next(v for v in res.null_directions if abs(v[1]) > 0.5)
    np.testing.assert_allclose(np.abs(d), [0, 2 ** -0.5, 2 ** -0.5, 0], atol=1e-3)
    assert d[1] * d[2] < 0
    assert math.isinf(res.parameters[1].std_error)
    assert any("no effect" in w for w in res.warnings)
    assert any("not identifiable" in w for w in res.warnings)
    assert "NOT IDENTIFIABLE" in res.summary()


def test_tied_paths_share_one_value():
    # a two-chain robot without aliases: two separate actuator stiffnesses tied to one value
    data = gantry()
    ms = [compliance_measurement(p, c) for p, c in zip(GANTRY_POSES, compliances(data, GANTRY_POSES))]
    tie = "chains[0].elements[1].stiffness,chains[0].elements[2].stiffness"
    res = identify(data, [ACT, tie], ms, initial={tie: 1000.0})
    # truth 4000 and 5000 cannot both be met: the tied value lies between them
    assert 4000.0 < res.values[tie] < 5000.0
    els = res.data["chains"][0]["elements"]
    assert els[1]["stiffness"] == els[2]["stiffness"] == res.values[tie]


def test_off_diagonal_matrix_entry_in_linear_mode_stays_symmetric():
    from pkmstiff.identify import Parameter

    K = np.diag([2e5, 5e3, 5e3, 5e7, 8e7, 8e7])
    data = gantry()
    data["springs"]["leg"] = {"stiffness": K.tolist()}
    truth = copy.deepcopy(data)
    truth["springs"]["leg"]["stiffness"][1][5] = truth["springs"]["leg"]["stiffness"][5][1] = 2e5
    ms = [compliance_measurement(p, c) for p, c in zip(GANTRY_POSES, compliances(truth, GANTRY_POSES))]
    path = "springs.leg.stiffness[1][5]"
    with pytest.raises(ModelError, match="log=False"):
        identify(data, [path], ms)  # starts at 0: not a log-parameter
    res = identify(data, [Parameter((path,), log=False)], ms)
    # noise-free fit: within xtol (1e-10) x the fit's condition of the truth (module note)
    assert res.values[path] == pytest.approx(2e5, rel=1e-6)
    M = res.data["springs"]["leg"]["stiffness"]
    assert M[1][5] == M[5][1] == res.values[path]


def test_loaded_displacements_identify_with_the_loaded_model():
    truth = gantry()
    truth["springs"]["leg"]["beam"]["section"]["circle"]["diameter"] = 11.0
    robot = pkmstiff.robot_from_dict(truth)
    W = np.array([[0.0, 0.0, -1500.0, 0.0, 0.0, 0.0], [800.0, -600.0, 0.0, 0.0, 0.0, 5e4]])
    posture = robot.posture(GANTRY_POSES)
    D = robot.loaded(posture, wrench=W).displacement
    D_lin = np.einsum("nij,nj->ni", robot.stiffness(posture).compliance, W)
    # the load's geometric effect is ~ 4 % of the displacement (measured), 4x the threshold and
    # far above the solver tolerance (1e-10)
    assert np.abs(D - D_lin).max() > 0.01 * np.abs(D).max()  # a clearly nonlinear load
    path = "springs.leg.beam.section.circle.diameter"
    loaded = [load_measurement(p, w, d, loaded=True) for p, w, d in zip(GANTRY_POSES, W, D)]
    res = identify(gantry(), [path], loaded)
    assert res.values[path] == pytest.approx(11.0, rel=1e-6)
    linear = [load_measurement(p, w, d) for p, w, d in zip(GANTRY_POSES, W, D_lin)]
    assert identify(gantry(), [path], linear).values[path] == pytest.approx(11.0, rel=1e-6)


def test_write_round_trip_keeps_the_fit_and_the_aliases(tmp_path):
    original = PUU.read_text()
    k_file = yaml.safe_load(original)["chains"][0]["elements"][0]["stiffness"]
    assert k_file != 6000.0  # so that the fit has something to change
    truth = read(PUU)
    truth["chains"][0]["elements"][0]["stiffness"] = 6000.0
    P = np.array([[0, 0, 0], [30, -20, 10]])
    ms = [compliance_measurement(p, translational=c[:3, :3]) for p, c in zip(P, compliances(truth, P))]
    res = identify(PUU, [ACT], ms)
    out = res.write(tmp_path / "fitted.yaml")
    text = out.read_text()
    assert text.startswith("# fitted by pkmstiff identify")
    again = pkmstiff.load(out)
    # noise-free fit, then written and read back (repr keeps every digit): rel 1e-6 as the fit;
    # the compliances to the same relative order (atol 1e-12 mm/N far below their 1e-4..1e-8)
    assert [c.springs[0].stiffness[0, 0] for c in again.chains] == pytest.approx([6000.0] * 3,
                                                                                  rel=1e-6)
    data = read(out)
    assert data["chains"][1]["elements"] is data["chains"][0]["elements"]  # still one alias
    np.testing.assert_allclose(compliances(data, P), compliances(truth, P), rtol=1e-6, atol=1e-12)
    # the input is untouched
    assert PUU.read_text() == original
    assert read(PUU)["chains"][0]["elements"][0]["stiffness"] == k_file


def test_bounds_and_convergence_errors():
    C = compliances(gantry(), GANTRY_POSES)
    ms = [compliance_measurement(p, c) for p, c in zip(GANTRY_POSES, C)]
    res = identify(gantry(), [ACT], ms, initial=[1000.0], bounds=[(500.0, 2000.0)])
    # held at the bound (the truth 3000 lies beyond it): the bound itself, to approx's 1e-6
    assert res.parameters[0].value == pytest.approx(2000.0) and res.parameters[0].at_bound
    with pytest.raises(ModelError, match="outside its bounds"):
        identify(gantry(), [ACT], ms, bounds={ACT: (1.0, 10.0)})
    with pytest.raises(ConvergenceError, match="did not converge"):
        identify(gantry(), [ACT, "springs.leg.scale"], ms, initial=[10.0, 50.0], max_nfev=2)
    # the model fails where the optimizer goes (a tube whose inner diameter passes the outer)
    tube = gantry()
    tube["springs"]["leg"]["beam"]["section"] = {"tube": {"outer": 12.0, "inner": 8.0}}
    tube_truth = copy.deepcopy(tube)
    tube_truth["springs"]["leg"]["beam"]["section"]["tube"]["inner"] = 11.9
    mt = [compliance_measurement(p, c) for p, c in zip(GANTRY_POSES,
                                                      compliances(tube_truth, GANTRY_POSES) * 3)]
    with pytest.raises(ConvergenceError, match="model fails"):
        identify(tube, ["springs.leg.beam.section.tube.inner"], mt)


def test_measurement_validation():
    with pytest.raises(MeasurementError, match="all zeros"):
        compliance_measurement([0, 0, 0], np.zeros((6, 6)), blocks=["rotational"])
    m = compliance_measurement([0, 0, 0], np.zeros((6, 6)), blocks=["rotational"], sigma=1e-7)
    assert isinstance(m, ComplianceMeasurement) and m.mask[3:, 3:].all() and not m.mask[:3].any()
    with pytest.raises(MeasurementError, match="3x3"):
        compliance_measurement([0, 0, 0], translational=np.eye(2))
    with pytest.raises(MeasurementError, match="unknown block"):
        compliance_measurement([0, 0, 0], np.eye(6), blocks=["shear"])
    with pytest.raises(MeasurementError, match="components"):
        load_measurement([0, 0, 0], np.ones(6), np.ones(6), components=["tx", "qq"])


def test_measurements_file_format(tmp_path):
    f = tmp_path / "m.yaml"
    f.write_text(textwrap.dedent("""\
        format: pkmstiff-measurements/1
        measurements:
          - name: Q0
            at: [200, 30, 0]
            compliance:
              translational: [[1e-3, 0, 0], [0, 1e-3, 0], [0, 0, 1e-3]]
              rotational: [[1e-6, 0, 0], [0, 1e-6, 0], [0, 0, 1e-6]]
          - at: [200, 30, 0]
            wrench: [0, 0, -100, 0, 0, 0]
            displacement: [0, 0, -0.1, 0, 0, 0]
            components: [tx, ty, tz]
        """))
    a, b = load_measurements(f)
    assert a.name == "Q0" and a.compliance[0, 0] == 1e-3 and a.compliance[3, 3] == 1e-6
    assert not a.mask[:3, 3:].any()
    assert b.kind == "load" and list(b.mask) == [True] * 3 + [False] * 3
    f.write_text("- {at: [0, 0, 0], complience: [[1]]}\n")
    with pytest.raises(MeasurementError, match="compliance"):
        load_measurements(f)
    f.write_text("- {at: [0, 0, 0], wrench: [1, 0, 0, 0, 0, 0], displacement: [1, 0, 0, 0, 0, 0], "
                 "loadd: true}\n")
    with pytest.raises(MeasurementError, match="did you mean 'loaded'") as info:
        load_measurements(f)
    assert info.value.key == "measurements[0].loadd"
    with pytest.raises(MeasurementError, match="cannot read"):
        load_measurements(tmp_path / "missing.yaml")


# =================================================================================================
# plots
# =================================================================================================
def test_plot_residuals_writes_a_png(tmp_path):
    pytest.importorskip("matplotlib")
    fit = fit_actuator_stiffness([0.0, 100, 200, 300], [0.0, 0.026, 0.049, 0.076])
    out = plot_residuals(fit, tmp_path / "r.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plot_without_matplotlib_is_a_clear_error(tmp_path, monkeypatch):
    for name in [n for n in sys.modules if n == "matplotlib" or n.startswith("matplotlib.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib -> ImportError
    fit = fit_actuator_stiffness([0.0, 1, 2], [0.0, 1, 2.1])
    with pytest.raises(MissingDependencyError, match=r"pkmstiff\[plot\]"):
        plot_residuals(fit, tmp_path / "r.png")
    assert not (tmp_path / "r.png").exists()


# =================================================================================================
# command line
# =================================================================================================
def run(argv):
    out = io.StringIO()
    return main(argv, out=out), out.getvalue()


def test_cli_identify_end_to_end(tmp_path, capsys):
    robot = tmp_path / "gantry.yaml"
    robot.write_text(GANTRY_YAML)
    truth = gantry()
    truth["chains"][0]["elements"][0]["stiffness"] = 2500.0
    truth["springs"]["leg"]["scale"] = 0.7
    C = compliances(truth, GANTRY_POSES)
    items = [{"name": f"pose {i}", "at": p.tolist(),
              "compliance": {"translational": c[:3, :3].tolist(), "rotational": c[3:, 3:].tolist()}}
             for i, (p, c) in enumerate(zip(GANTRY_POSES, C))]
    meas = tmp_path / "meas.yaml"
    meas.write_text(yaml.safe_dump({"format": "pkmstiff-measurements/1", "measurements": items}))
    fitted = tmp_path / "fitted.yaml"
    code, text = run(["identify", str(robot), str(meas), "--param", ACT, "-p", "springs.leg.scale",
                      "--json", "-o", str(fitted)])
    assert code == 0
    doc = json.loads(text)
    assert [p["name"] for p in doc["parameters"]] == [ACT, "springs.leg.scale"]
    # noise-free fit through the CLI (module note); the refitted file's compliance likewise
    assert [p["value"] for p in doc["parameters"]] == pytest.approx([2500.0, 0.7], rel=1e-6)
    assert doc["output"] == str(fitted) and len(doc["residuals"]) == 2
    again = pkmstiff.load(fitted)
    np.testing.assert_allclose(again.stiffness(again.posture(GANTRY_POSES)).compliance, C,
                               rtol=1e-6, atol=1e-12)
    # text report, with a bound and a start value
    code, text = run(["identify", str(robot), str(meas), "-p", ACT, "--bound", ACT, "100", "none",
                      "--initial", ACT, "1000"])
    assert code == 0 and "fitted" in text and "residuals per measurement" in text
    # a bad path: one line on stderr naming it, exit status 2
    code, _ = run(["identify", str(robot), str(meas), "-p", "springs.lge.scale"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "springs.lge.scale" in err and "'leg'" in err
    code, _ = run(["identify", str(robot), str(meas), "-p", ACT, "--bound", "nope", "1", "2"])
    assert code == 2 and "not a parameter" in capsys.readouterr().err
    # a failed fit: exit status 3
    code, _ = run(["identify", str(robot), str(meas), "-p", ACT, "-p", "springs.leg.scale",
                   "--initial", ACT, "10", "--max-evaluations", "2"])
    assert code == 3 and "did not converge" in capsys.readouterr().err


def test_cli_fit_actuator(tmp_path, capsys):
    data = tmp_path / "load.csv"
    data.write_text("# static load test\nLoad,Deflection,temperature\n1,2,20\n2,4,20\n3,7,21\n")
    code, text = run(["fit-actuator", str(data), "--json"])
    assert code == 0
    doc = json.loads(text)
    # the hand least squares of test_actuator_fit_matches_hand_least_squares_with_offset
    assert doc["stiffness"] == pytest.approx(0.4, rel=1e-12)  # the hand fit above
    assert doc["stiffness_std_error"] == pytest.approx((1 / math.sqrt(12)) / 6.25, rel=1e-12)
    assert doc["r_squared"] == pytest.approx(75 / 76, rel=1e-12)
    bare = tmp_path / "bare.csv"
    bare.write_text("1;2\n2;4\n3;7\n")
    code, text = run(["fit-actuator", str(bare), "--no-intercept"])
    assert code == 0 and "without offset" in text and f"{14 / 31:.6g}" in text
    bad = tmp_path / "bad.csv"
    bad.write_text("load,deflection\n1,2\n2,x\n")
    code, _ = run(["fit-actuator", str(bad)])
    err = capsys.readouterr().err
    assert code == 2 and "row 3" in err and err.count("\n") == 1
    code, _ = run(["fit-actuator", str(tmp_path / "missing.csv")])
    assert code == 2 and "cannot read" in capsys.readouterr().err
    if pytest.importorskip("matplotlib"):
        code, text = run(["fit-actuator", str(data), "--plot", str(tmp_path / "p.png")])
        assert code == 0 and (tmp_path / "p.png").exists()


# =================================================================================================
# several robots in one fit (identify(targets=...))
# =================================================================================================
DIAMETER = "springs.leg.beam.section.circle.diameter"
ACT_Y = "chains[0].elements[1].stiffness"
POSES_B = np.array([[150.0, 50.0, 0.0], [170.0, 20.0, 30.0], [140.0, 70.0, -25.0]])


def gantry_b():
    """A second gantry: a shorter beam, another tool offset (plain dict edits of the first)."""
    data = gantry()
    data["name"] = "short gantry"
    data["chains"][0]["elements"][3]["fixed"]["tx"] = 150.0
    data["springs"]["leg"]["beam"]["length"] = 150.0
    data["chains"][0]["elements"][5]["fixed"]["ty"] = 50.0
    return data


def two_truths(diameter=22.0, k_a=2500.0, k_b=4500.0):
    """The truth of both gantries: the leg diameter in both, A's x actuator, B's y actuator."""
    a, b = gantry(), gantry_b()
    a["springs"]["leg"]["beam"]["section"]["circle"]["diameter"] = diameter
    b["springs"]["leg"]["beam"]["section"]["circle"]["diameter"] = diameter
    a["chains"][0]["elements"][0]["stiffness"] = k_a
    b["chains"][0]["elements"][1]["stiffness"] = k_b
    return a, b


def full(data, poses, rng=None, rel=0.0):
    """Compliance measurements (all three blocks) of the library's forward model, optionally
    with seeded noise of relative size ``rel``."""
    out = []
    for i, (p, c) in enumerate(zip(poses, compliances(data, poses))):
        if rng is not None:
            c = noisy(c, rng, rel, list(BLOCK_SLICES))
        out.append(compliance_measurement(p, c, name=f"P{i}"))
    return out


def test_two_robots_sharing_a_parameter_recover_the_truth():
    from pkmstiff.identify import Parameter

    a, b = two_truths()
    targets = {"A": (gantry(), full(a, GANTRY_POSES)), "B": (gantry_b(), full(b, POSES_B))}
    params = [DIAMETER, Parameter((ACT,), robots=("A",)), "B:" + ACT_Y]
    res = identify(targets=targets, parameters=params)
    # noise-free fit (module note); its relative rms residual is then of the order of the
    # stopping tolerance (bound 1e-8), the start's is O(0.1) (> 0.05)
    assert res.values == pytest.approx({DIAMETER: 22.0, ACT: 2500.0, "B:" + ACT_Y: 4500.0},
                                       rel=1e-6)
    assert res.rms < 1e-8 and res.initial_rms > 0.05
    assert res.dof == 2 * 21 + 3 * 21 - 3 and all(res.identifiable)
    assert [p.initial for p in res.parameters] == [25.0, 3000.0, 4000.0]  # the files' values
    assert [p.robots for p in res.parameters] == [("A", "B"), ("A",), ("B",)]
    assert res.parameters[0].paths == ("A:" + DIAMETER, "B:" + DIAMETER)
    assert res.robot is None and res.data is None
    # each robot's fit: its own data, measurements and rows of the residual vector
    A, B = res.target("A"), res.target("B")
    assert [r.target for r in res.residuals] == ["A"] * 2 + ["B"] * 3
    assert [r.index for r in B.residuals] == [0, 1, 2]
    assert (A.rows.start, A.rows.stop, B.rows.stop) == (0, 42, 105)
    assert [p.name for p in A.parameters] == [DIAMETER, ACT]
    for t, truth, poses in ((A, a, GANTRY_POSES), (B, b, POSES_B)):
        C = compliances(truth, poses)
        np.testing.assert_allclose(t.robot.stiffness(t.robot.posture(poses)).compliance, C,
                                   rtol=1e-6, atol=1e-6 * np.abs(C).max())
        assert t.data["springs"]["leg"]["beam"]["section"]["circle"]["diameter"] == \
            pytest.approx(22.0, rel=1e-6)
    # the private parameters changed their own robot only (the other keeps its file's value)
    assert B.data["chains"][0]["elements"][0]["stiffness"] == 3000.0
    assert A.data["chains"][0]["elements"][1]["stiffness"] == 4000.0
    assert "A, B" in res.summary() and "applies to A only" in res.summary()
    doc = json.loads(json.dumps(res.to_dict()))
    assert [t["name"] for t in doc["targets"]] == ["A", "B"]
    assert doc["parameters"][1]["robots"] == ["A"]


def test_a_shared_parameter_takes_one_value_in_both_robots():
    """Robot A's data say diameter 22, robot B's say 24: shared, the fit settles between them and
    both fitted files hold that one value; each robot alone gives its own truth."""
    a, _ = two_truths(diameter=22.0)
    _, b = two_truths(diameter=24.0)
    targets = [Target(gantry(), full(a, GANTRY_POSES), "A"),
               Target(gantry_b(), full(b, POSES_B), "B")]
    res = identify(targets=targets, parameters=[DIAMETER, "A:" + ACT, "B:" + ACT_Y])
    d = res.values[DIAMETER]
    # the compromise lies well inside (22, 24); the 1e-3 margins are 1e7 times the fit's
    # stopping tolerance
    assert 22.0 + 1e-3 < d < 24.0 - 1e-3
    for t in res.targets:
        assert t.data["springs"]["leg"]["beam"]["section"]["circle"]["diameter"] == d
    assert res.target("A").rms > 1e-4 and res.target("B").rms > 1e-4
    alone = identify(gantry_b(), [DIAMETER, ACT_Y], full(b, POSES_B))
    assert alone.values[DIAMETER] == pytest.approx(24.0, rel=1e-6)


def test_two_robots_with_noise_intervals_cover_the_truth():
    """Fresh 1 % noise on both robots' compliances, repeated: the residual std estimates the noise,
    the reported standard errors match the spread of the estimates and the 95 % intervals cover
    the truth about 95 % of the time (36 intervals: 34 expected, fewer than 30 has probability
    0.2 %)."""
    rng = np.random.default_rng(7)
    a, b = two_truths()
    rel = 0.01
    poses_a = np.array([[200.0, 30.0, 0.0], [215.0, 50.0, -20.0], [180.0, 10.0, 40.0],
                        [230.0, 40.0, 15.0]])
    truth = {DIAMETER: 22.0, "A:" + ACT: 2500.0, "B:" + ACT_Y: 4500.0}
    est, se, covered, reps = [], [], 0, 12
    for rep in range(reps):
        targets = {"A": (gantry(), full(a, poses_a, rng, rel)),
                   "B": (gantry_b(), full(b, POSES_B, rng, rel))}
        res = identify(targets=targets, parameters=list(truth))
        assert res.dof == 7 * 21 - 3
        # 144 dof: sd of s / sigma ~ 6 %, plus the bias of noise on the symmetric entries: 0.3
        assert res.s == pytest.approx(rel, rel=0.3)
        est.append([p.value for p in res.parameters])
        se.append([p.std_error for p in res.parameters])
        covered += sum(p.interval[0] <= t <= p.interval[1]
                       for p, t in zip(res.parameters, truth.values()))
        if rep == 0:
            # the shared diameter is determined by both robots: better than by either alone
            alone = identify(gantry_b(), [DIAMETER, ACT_Y], targets["B"][1])
            assert res.parameters[0].std_error < alone.parameters[0].std_error
    assert covered >= 30, covered
    est, se = np.array(est), np.array(se)
    ratio = se.mean(axis=0) / est.std(axis=0, ddof=1)
    assert np.all((0.6 < ratio) & (ratio < 1.6)), ratio  # sd of a 12-sample sd is ~21 %
    assert np.all(np.abs(est.mean(axis=0) - list(truth.values())) < 4 * se.mean(axis=0)
                  / math.sqrt(reps))


def test_per_robot_paths_with_factors(tmp_path):
    """One value, written as factor * value: B's beam has half A's diameter; a tool offset that
    is +v in A and -v in B (factor -1, the parameter itself stays positive)."""
    from pkmstiff.identify import Parameter

    a, b = gantry(), gantry_b()
    a["springs"]["leg"]["beam"]["section"]["circle"]["diameter"] = 24.0
    b["springs"]["leg"]["beam"]["section"]["circle"]["diameter"] = 12.0
    a["chains"][0]["elements"][5]["fixed"]["ty"] = 40.0
    b["chains"][0]["elements"][5]["fixed"]["ty"] = -40.0
    start_b = gantry_b()
    start_b["chains"][0]["elements"][5]["fixed"]["ty"] = -30.0
    offset = "chains[0].elements[5].fixed.ty"
    params = [Parameter({"A": (DIAMETER,), "B": ((DIAMETER, 0.5),)}, name="diameter"),
              {"name": "offset", "paths": {"A": offset, "B": [[offset, -1]]}}]
    res = identify(targets={"A": (gantry(), full(a, GANTRY_POSES)),
                            "B": (start_b, full(b, POSES_B))}, parameters=params)
    # noise-free fit (module note), also for the values written into B's file
    assert res.values == pytest.approx({"diameter": 24.0, "offset": 40.0}, rel=1e-6)
    assert res.parameters[0].factors == (1.0, 0.5)
    assert res.parameters[1].factors == (1.0, -1.0)
    B = res.target("B")
    assert B.data["springs"]["leg"]["beam"]["section"]["circle"]["diameter"] == \
        pytest.approx(12.0, rel=1e-6)
    assert B.data["chains"][0]["elements"][5]["fixed"]["ty"] == pytest.approx(-40.0, rel=1e-6)
    # a fit of several robots writes each robot's file
    with pytest.raises(ModelError, match="result.target"):
        res.write(tmp_path / "both.yaml")
    path = B.write(tmp_path / "b.yaml")
    assert path.read_text().startswith("# fitted by pkmstiff identify")
    again = pkmstiff.load(path)
    np.testing.assert_allclose(again.stiffness(again.posture(POSES_B)).compliance,
                               compliances(b, POSES_B), rtol=1e-6, atol=1e-12)


def test_one_target_is_the_single_robot_fit():
    C = compliances(gantry(), GANTRY_POSES)
    ms = [compliance_measurement(p, c) for p, c in zip(GANTRY_POSES, C)]
    one = identify(gantry(), [ACT, DIAMETER], ms, initial=[2000.0, 20.0])
    also = identify(targets=[(gantry(), ms)], parameters=[ACT, DIAMETER], initial=[2000.0, 20.0])
    # the same fit through another entry point: identical (rel 1e-12 only bounds it)
    assert also.values == pytest.approx(one.values, rel=1e-12)
    assert also.robot is not None and also.data == one.data
    assert also.to_dict() == one.to_dict()
    assert len(one.targets) == 1 and one.targets[0].rms == pytest.approx(one.rms)


def test_several_robots_errors():
    from pkmstiff.identify import Parameter

    a, b = two_truths()
    ma, mb = full(a, GANTRY_POSES), full(b, POSES_B)
    matrix = gantry_b()
    matrix["springs"]["leg"] = {"stiffness": np.diag([2e5, 5e3, 5e3, 5e7, 8e7, 8e7]).tolist()}
    # a shared path that one robot lacks: names the robot and the path
    with pytest.raises(ModelError, match=r"robot 'B'.*no key 'beam'") as info:
        identify(targets={"A": (gantry(), ma), "B": (matrix, mb)}, parameters=[DIAMETER])
    assert info.value.key == DIAMETER
    targets = {"A": (gantry(), ma), "B": (gantry_b(), mb)}
    with pytest.raises(ModelError, match="not a robot of this fit.*did you mean 'B'"):
        identify(targets=targets, parameters=[Parameter((ACT,), robots=("b",))])
    with pytest.raises(ModelError, match="'C' is not a robot"):
        identify(targets=targets, parameters=["C:" + ACT])
    with pytest.raises(ModelError, match="every path names its robot"):
        identify(targets=targets, parameters=[f"A:{ACT},{ACT_Y}"])
    with pytest.raises(ModelError, match="give no robots as well"):
        identify(targets=targets, parameters=[Parameter({"A": (ACT,)}, robots=("A",))])
    with pytest.raises(ModelError, match="factor"):
        identify(targets=targets, parameters=[Parameter({"B": ((ACT, 0),)})])
    # mismatched measurement shapes, a malformed target, a target without measurements
    bad = [{"at": [150, 50, 0], "compliance": np.eye(5).tolist()}]
    with pytest.raises(MeasurementError, match=r"robot 'B'.*expected shape 6x6, got shape 5x5"):
        identify(targets={"A": (gantry(), ma), "B": (gantry_b(), bad)}, parameters=[ACT])
    with pytest.raises(ModelError, match=r"targets\[1\].*pair.*tuple of 3 items"):
        identify(targets=[(gantry(), ma), (gantry_b(), mb, "B")], parameters=[ACT])
    with pytest.raises(MeasurementError, match="robot 'B'.*list of measurements"):
        identify(targets={"A": (gantry(), ma), "B": (gantry_b(), 3)}, parameters=[ACT])
    with pytest.raises(ModelError, match="both named 'A'"):
        identify(targets=[Target(gantry(), ma, "A"), Target(gantry_b(), mb, "A")],
                 parameters=[ACT])
    with pytest.raises(ModelError, match="not both"):
        identify(gantry(), [ACT], ma, targets=targets)
    with pytest.raises(ModelError, match="empty"):
        identify(targets=[], parameters=[ACT])
    # two parameters on one value of one robot; a model failure names the robot
    with pytest.raises(ModelError, match=r"robot 'A'.*same value"):
        identify(targets=targets, parameters=[ACT, "A:" + ACT])
    far = [compliance_measurement([150, 50, 0], c) for c in compliances(b, POSES_B)[:1]]
    broken = gantry_b()
    broken["chains"][0]["elements"][0]["stiffness"] = -1.0
    with pytest.raises(PkmstiffError, match="robot 'B'"):
        identify(targets={"A": (gantry(), ma), "B": (broken, far)}, parameters=["A:" + ACT])


def test_default_robot_names():
    a, b = two_truths()
    ma, mb = full(a, GANTRY_POSES), full(b, POSES_B)
    res = identify(targets=[(gantry(), ma), (gantry_b(), mb)], parameters=[DIAMETER])
    assert [t.name for t in res.targets] == ["gantry with a beam", "short gantry"]
    twice = identify(targets=[(gantry(), ma), (gantry(), ma)], parameters=[DIAMETER])
    assert [t.name for t in twice.targets] == ["gantry with a beam #0", "gantry with a beam #1"]
    assert identify(targets=[(PUU, [compliance_measurement([0, 0, 0], translational=np.eye(3)
                                                           * 3e-4)])],
                    parameters=[ACT]).targets[0].name == "orthoglide_3puu"


def test_cli_identify_several_robots(tmp_path, capsys):
    a, b = two_truths()
    files = {}
    for name, data, truth, poses in (("A", gantry(), a, GANTRY_POSES),
                                     ("B", gantry_b(), b, POSES_B)):
        robot = tmp_path / f"{name}.yaml"
        robot.write_text(yaml.safe_dump(data))
        items = [{"name": f"{name} {i}", "at": p.tolist(), "compliance": c.tolist()}
                 for i, (p, c) in enumerate(zip(poses, compliances(truth, poses)))]
        meas = tmp_path / f"{name}_meas.yaml"
        meas.write_text(yaml.safe_dump({"measurements": items}))
        files[name] = (str(robot), str(meas))
    out = tmp_path / "fitted"
    argv = ["identify", "--target", "A", *files["A"], "--target", "B", *files["B"],
            "-p", DIAMETER, "-p", "A:" + ACT, "-p", "B:" + ACT_Y]
    code, text = run(argv + ["--bound", "B:" + ACT_Y, "100", "none", "--json", "-o", str(out)])
    assert code == 0
    doc = json.loads(text)
    # noise-free fit (module note), also for the written files' compliances below
    assert [p["value"] for p in doc["parameters"]] == pytest.approx([22.0, 2500.0, 4500.0],
                                                                    rel=1e-6)
    assert [r["name"] for r in doc["robots"]] == ["A", "B"]
    assert doc["robots"][1]["file"] == files["B"][0]
    for name, truth, poses in (("A", a, GANTRY_POSES), ("B", b, POSES_B)):
        again = pkmstiff.load(doc["robots"][0 if name == "A" else 1]["output"])
        assert Path(doc["robots"][0 if name == "A" else 1]["output"]) == out / f"{name}.yaml"
        C = compliances(truth, poses)
        np.testing.assert_allclose(again.stiffness(again.posture(poses)).compliance, C,
                                   rtol=1e-6, atol=1e-12)
    code, text = run(argv)
    assert code == 0 and "2 robots (A, B)" in text and "applies to B only" in text
    # errors: one line on stderr, exit status 2
    code, _ = run(["identify", *files["A"], "--target", "B", *files["B"], "-p", ACT])
    assert code == 2 and "not both" in capsys.readouterr().err
    code, _ = run(["identify", "--target", "A", *files["A"], "--target", "A", *files["B"],
                   "-p", ACT])
    assert code == 2 and "both named 'A'" in capsys.readouterr().err
    code, _ = run(["identify", "-p", ACT])
    assert code == 2 and "ROBOT MEASUREMENTS" in capsys.readouterr().err
    code, _ = run(["identify", "--target", "A", *files["A"], "--target", "B", *files["B"],
                   "-p", "Q:" + ACT])
    err = capsys.readouterr().err
    assert code == 2 and "'Q' is not a robot" in err and err.count("\n") == 1
