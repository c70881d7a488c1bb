"""Numerical limits of the core on extreme but finite inputs (issue 10, sections 2 and 3).

Variations of the shipped Orthoglide examples with one number pushed far (a leg 1e12 times longer,
an actuator of 1e-308, a section area of 1e-308, every spring scaled by 1e100, ...) end either in a
correct finite result, checked against an independent truth, or in our error (NumericalError,
ConvergenceError) naming what lost accuracy and where (chain, posture index); never in NaN, an
indefinite "stiffness" or a builtin exception, on both compute backends and through the CLI.

Independent truths used:
* homogeneity: K is homogeneous of degree 1 in the spring stiffnesses (springs in series and in
  parallel), so scaling every spring by s scales K by s and C by 1/s; scaling every length by lam
  (offsets, beam lengths, section dimensions, actuator stiffness in force/length) gives
  K(lam) = lam D K D with D = diag(1, 1, 1, lam, lam, lam) (translational stiffness ~ E A / l,
  rotational ~ E I / l, coupling in between);
* an exact reference: the bordered system of eq. (9) solved in rational arithmetic
  (fractions.Fraction) from the same float64 Jacobian and spring compliance, so that only the
  library's own round-off separates the two.
"""

from __future__ import annotations

import copy
import io
import json
from fractions import Fraction

import numpy as np
import pytest
import yaml

from helpers import EPS, EXAMPLES, eps_tol, scaled_stiffness, twist_scale
from pkmstiff.cli import main
from pkmstiff.errors import ConvergenceError, NumericalError, PkmstiffError
from pkmstiff.kinematics import jacobian
from pkmstiff.links import beams, sections
from pkmstiff.model import ChainBuilder
from pkmstiff.robotfile import read_robot_dict, robot_from_dict
from pkmstiff.stiffness import ACCURACY_TOL, chain_stiffness

POINTS = [[0.0, 0.0, 0.0], [10.0, -20.0, 30.0], [-40.0, 25.0, 60.0]]
WRENCH = [10.0, -5.0, 3.0, 100.0, 0.0, -50.0]


@pytest.fixture(autouse=True)
def _on_every_backend(every_backend):
    """Every test of this module on both compute backends (numba kernels and numpy)."""
    yield every_backend


# -- model variations ---------------------------------------------------------------------------
def example(name="orthoglide_3puu"):
    """The parsed example file (its three chains share one element list through a YAML alias)."""
    return read_robot_dict(EXAMPLES / f"{name}.yaml")


def elements(data):
    return data["chains"][0]["elements"]  # the list all three chains share


def scale_springs(data, s):
    """Every spring stiffness times s: the material moduli (beams, bars) and the actuators."""
    data = copy.deepcopy(data)
    data["materials"]["aluminium"]["E"] *= s
    data["materials"]["aluminium"]["G"] *= s
    elements(data)[0]["stiffness"] *= s
    return data


def scale_lengths(data, lam):
    """Every length of the 3-PUU file times lam: offsets, beam lengths and sections, the IK start,
    and the actuator stiffness (force/length), so that the whole model is lam times larger."""
    data = copy.deepcopy(data)

    def ops(value):
        return value if isinstance(value, list) else [value]

    for el in elements(data):
        if "actuator" in el:
            el["stiffness"] *= lam
            el["initial"] *= lam
        for op in ops(el.get("fixed", [])):
            for k in op:
                if k.startswith("t"):
                    op[k] *= lam
    for chain in data["chains"]:
        for op in ops(chain["base"]):
            for k in op:
                if k.startswith("t"):
                    op[k] *= lam
    for spring in data["springs"].values():
        spring["beam"]["length"] *= lam
        for dims in spring["beam"]["section"].values():
            for k in dims:
                dims[k] *= lam
    return data


def edited(edit, name="orthoglide_3puu"):
    data = example(name)
    edit(data)
    return data


def leg_length_1e12(d):   # the issue's `length: 3.1025e+14`: the leg beam 1e12 times longer
    d["springs"]["leg"]["beam"]["length"] *= 1e12


def platform_offset_1e12(d):   # the "platform offset scaled by 1e12"
    elements(d)[8]["fixed"]["tx"] *= 1e12


def foot_area_1e308(d):   # the "foot section A: 1e-308"
    d["springs"]["foot"]["beam"]["section"] = {"custom": {"A": 1e-308, "Iy": 1e4, "Iz": 1e4,
                                                         "J": 1e4}}


def actuators_1e200(d):   # springs 1e204 apart: beyond any resolution, but every number finite
    elements(d)[0]["stiffness"] = 1e-200


def actuator_1e308(d):    # the actuator `stiffness: 1e-308`: its compliance overflows
    elements(d)[0]["stiffness"] = 1e-308


LOST = {"leg length x 1e12": leg_length_1e12, "platform offset x 1e12": platform_offset_1e12,
        "foot section A 1e-308": foot_area_1e308, "actuators 1e-200": actuators_1e200}


def stiffness_at(data, points=POINTS):
    robot = robot_from_dict(data, source="test.yaml")
    posture = robot.posture(points)
    return robot, posture, robot.stiffness(posture)


def condition(K, L):
    ev = np.linalg.eigvalsh(scaled_stiffness(K, L))
    return ev[..., -1] / ev[..., 0]


# -- exact reference --------------------------------------------------------------------------------
def _solve_exact(A, B):
    """Gauss-Jordan elimination in rational arithmetic: X with A X = B (lists of Fractions)."""
    n = len(A)
    M = [list(A[i]) + list(B[i]) for i in range(n)]
    for c in range(n):
        p = next(i for i in range(c, n) if M[i][c] != 0)
        M[c], M[p] = M[p], M[c]
        inv = 1 / M[c][c]
        M[c] = [v * inv for v in M[c]]
        for i in range(n):
            if i != c and M[i][c] != 0:
                f = M[i][c]
                M[i] = [a - f * b for a, b in zip(M[i], M[c])]
    return [row[n:] for row in M]


def exact_stiffness(robot, posture, i):
    """K (6, 6) at flat posture i: eq. (9) per chain, [[S, J_q], [J_q^T, 0]]^-1's 6x6 block with
    S = J_theta C_theta J_theta^T, in exact rational arithmetic on the float64 data (the
    library's Jacobian and spring compliance), summed over the chains."""
    L = robot.length_scale
    D = twist_scale(L)
    total = np.zeros((6, 6))
    for chain, x in zip(robot.chains, posture.variables):
        _, J = jacobian(chain, x[i:i + 1])
        C = chain.spring_matrices(x[i:i + 1])[1][0]
        th, qp = list(chain.theta), list(chain.passive)
        F = [[Fraction(float(J[0, r, v])) for v in range(chain.n_vars)] for r in range(6)]
        Jt = [[F[r][v] for v in th] for r in range(6)]
        Cf = [[Fraction(float(C[a, b])) for b in range(len(th))] for a in range(len(th))]
        JC = [[sum(Jt[r][a] * Cf[a][b] for a in range(len(th)) if Cf[a][b]) for b in range(len(th))]
              for r in range(6)]
        n = len(qp)
        A = [[Fraction(0)] * (6 + n) for _ in range(6 + n)]
        for r in range(6):
            for c in range(6):
                A[r][c] = sum(JC[r][b] * Jt[c][b] for b in range(len(th)))
            for k, v in enumerate(qp):
                A[r][6 + k] = A[6 + k][r] = F[r][v]
        X = _solve_exact(A, [[Fraction(int(r == c)) for c in range(6)] for r in range(6 + n)])
        total += np.array([[float(X[r][c]) for c in range(6)] for r in range(6)])
    return total


# == valid results under extreme scalings ===========================================================
@pytest.mark.parametrize("name", ["orthoglide_3puu", "orthoglide_3prpar"])
@pytest.mark.parametrize("s", [2.0 ** -600, 1e-100, 1e-30, 1e-12, 1e12, 1e30, 1e100])
def test_spring_scaling_is_homogeneous(name, s):
    _, _, ref = stiffness_at(example(name))
    robot, _, res = stiffness_at(scale_springs(example(name), s))
    L = robot.length_scale
    cond = condition(ref.stiffness, L).max()
    # scaling rounds E, G and the actuator stiffness (<= EPS each) and every compliance computed
    # from them (a few EPS): K, monotone and homogeneous in the springs, moves by <= ~10 EPS in the
    # Loewner order; each of the two computations adds its round-off, ~ EPS cond(K) per stage
    # (eps_tol: factor 100 for the stages); cond <= 4e3 here
    tol = eps_tol(cond)
    np.testing.assert_allclose(scaled_stiffness(res.stiffness / s, L),
                               scaled_stiffness(ref.stiffness, L), rtol=0,
                               atol=tol * np.abs(scaled_stiffness(ref.stiffness, L)).max())
    Cs = ref.compliance * twist_scale(L)[:, None] * twist_scale(L)
    np.testing.assert_allclose(res.compliance * s * twist_scale(L)[:, None] * twist_scale(L), Cs,
                               rtol=0, atol=tol * np.abs(Cs).max())
    assert not res.singular.any()


@pytest.mark.parametrize("lam", [1e-3, 1e3, 1e12, 1e30])
def test_length_scaling_power_law(lam):
    points = np.array(POINTS)
    robot0, post0, ref = stiffness_at(example())
    robot, post, res = stiffness_at(scale_lengths(example(), lam), points * lam)
    d = np.array([1.0, 1.0, 1.0, lam, lam, lam])
    expected = lam * d[:, None] * ref.stiffness * d
    L = robot.length_scale
    # round-off as above (eps_tol of cond <= 4e3), plus the IK: each posture is solved to its own
    # residual (posture.residual, ~1e-12 L), a pose error delta = residual / L that moves the
    # leg directions, and so K, by ~ delta relative (factor 10 for the lever arms)
    delta = max(post.residual.max() / L, post0.residual.max() / robot0.length_scale)
    tol = eps_tol(condition(ref.stiffness, robot0.length_scale).max()) + 10 * delta
    Ks = scaled_stiffness(expected, L)
    np.testing.assert_allclose(scaled_stiffness(res.stiffness, L), Ks, rtol=0,
                               atol=tol * np.abs(Ks).max())


@pytest.mark.parametrize("factor", [1.0, 1e-13, 1e-14])
def test_soft_actuators_against_exact_reference(factor):
    """Actuators 1e13-1e14 times softer: the fast path refuses them (condition ~1e10), the robust
    path returns them; both must agree with the exact rational solution of eq. (9)."""
    data = example()
    elements(data)[0]["stiffness"] *= factor
    robot, post, res = stiffness_at(data, POINTS[:2])
    L = robot.length_scale
    for i in range(len(post)):
        K_ref = exact_stiffness(robot, post, i)
        cond = condition(K_ref, L)
        # the library's accuracy claim: the fast path's results are accurate to ~ EPS cond (the
        # numpy path's unrolled Cholesky measured 2e-14 at cond 4e3); the robust path's a-priori
        # bound (ChainStiffness.error) where it was taken; the larger of the two bounds it
        errors = [c.error[i] for c in res.chains if c.error is not None]
        tol = max(eps_tol(cond), 6 * sum(errors) if errors else 0.0)
        assert tol <= ACCURACY_TOL
        Ks = scaled_stiffness(K_ref, L)
        np.testing.assert_allclose(scaled_stiffness(res.stiffness[i], L), Ks, rtol=0,
                                   atol=tol * np.abs(Ks).max())
        assert res.rank[i] == 6


# == refused: numbers float64 cannot resolve ========================================================
@pytest.mark.parametrize("case", list(LOST))
def test_lost_accuracy_is_a_numerical_error(case):
    """Springs or lengths 1e12 and more apart: before, an indefinite "stiffness" (-4.4e17 against
    2.7e16 for the platform offset), one 1e-3 off in its leading digits (the leg), or NaN."""
    robot = robot_from_dict(edited(LOST[case]), source="test.yaml")
    posture = robot.posture(POINTS[:1])
    with pytest.raises(NumericalError, match=r"chain '[xyz]' at posture index 0: .*(lost its "
                                             r"accuracy|indefinite)") as info:
        robot.stiffness(posture)
    assert info.value.chain in ("x", "y", "z") and list(info.value.indices) == [0]
    assert "scaled stiffnesses" in str(info.value)   # what is extreme: the springs' range
    # the loaded mode starts from the same chains: the same error, not a "solved" equilibrium
    for load in (dict(wrench=WRENCH), dict(displacement=[0.1, 0, 0, 0, 0.001, 0])):
        with pytest.raises(NumericalError, match="loaded mode: the unloaded stiffness"):
            robot.loaded(posture, **load)


def test_overflowing_spring_compliance_names_the_spring():
    robot = robot_from_dict(edited(actuator_1e308), source="test.yaml")
    posture = robot.posture(POINTS)
    with pytest.raises(NumericalError, match=r"chain 'x' at posture index 0 \(and 2 more\): the "
                                             r"compliance .* of spring 'actuator tx' overflows"):
        robot.stiffness(posture)


def test_overflowing_geometry_is_our_error():
    """An offset of 1e308: the tool position and the Jacobian overflow (before: "SVD did not
    converge" from LAPACK). The reader refuses a length beyond sqrt(float max) itself, naming
    its key (tests/test_issue14_leftovers.py); the library's own chains get the Jacobian's
    overflow error."""
    data = example()
    data["chains"][0]["base"]["tz"] = 1e308
    with pytest.raises(PkmstiffError, match="too large a length") as info:
        robot_from_dict(data, source="test.yaml")
    assert (info.value.chain, info.value.key) == ("x", "base.tz")
    # the library's own chains: two offsets of 1e308 in a row make the tool point inf
    far = np.eye(4)
    far[0, 3] = 1e308
    chain = (ChainBuilder("far").actuator("tx", 1e3).fixed(far).spring("s", np.eye(6))
             .passive(["ry", "rz"]).fixed(far).build())
    x = np.zeros((1, chain.n_vars))
    with pytest.raises(NumericalError, match="chain 'far' at posture index 0: the Jacobian "
                                             "overflows"):
        chain_stiffness(chain, x, 1.0, check=False)


# == loaded mode ======================================================================================
@pytest.mark.parametrize("s", [1e-100, 1e-30, 1e30, 1e100])
def test_loaded_is_homogeneous_in_spring_scale(s):
    """Springs times s under the load times s: the same deflection, K^F times s (before: load
    stepping stalled for s <= 1e-30 on the numpy path, whose statics tolerance had an absolute
    floor and whose KKT solve lost springs of 1e-100 against the unit Jacobian)."""
    robot0 = robot_from_dict(example())
    ref = robot0.loaded(robot0.posture(POINTS[:2]), wrench=np.array(WRENCH), steps=2)
    robot = robot_from_dict(scale_springs(example(), s))
    res = robot.loaded(robot.posture(POINTS[:2]), wrench=np.array(WRENCH) * s, steps=2)
    # each equilibrium is solved to tol = 1e-10 relative (wrench and pose), which moves the
    # deflection by ~1e-10 of itself times cond(K) (<= 4e3): 1e-9 relative to the largest entry
    # leaves a factor ~2 for two solves; K^F the same
    d = np.abs(ref.displacement).max()
    np.testing.assert_allclose(res.displacement, ref.displacement, rtol=0, atol=2e-6 * d)
    Ks = scaled_stiffness(ref.stiffness, robot.length_scale)
    np.testing.assert_allclose(scaled_stiffness(res.stiffness / s, robot.length_scale), Ks,
                               rtol=0, atol=2e-6 * np.abs(Ks).max())


def test_small_load_on_a_very_stiff_structure_is_not_a_zero_result():
    """Springs 1e9 times stiffer under 10 N: deflections of ~1e-12 mm, below the resolution of the
    poses (IK residual ~1e-9 mm). Before, the load stepping "converged" at its start and returned
    a wrench and displacement of 0 for the 10 N load; now it says it cannot resolve the load."""
    robot = robot_from_dict(scale_springs(example(), 1e9))
    with pytest.raises(ConvergenceError, match=r"wrench reached is \(0, 0, 0, 0, 0, 0\) for a load "
                                               r"of \(10, -5, 3, 100, 0, -50\)"):
        robot.loaded(robot.posture(POINTS[:1]), wrench=WRENCH, steps=1)


# == the command line ===============================================================================
def run_cli(path, extra, capsys):
    out = io.StringIO()
    status = main(["analyze", str(path), "--at", "0", "0", "0", *extra], out=out)
    return status, out.getvalue(), capsys.readouterr().err


@pytest.mark.parametrize("case", ["leg length x 1e12", "platform offset x 1e12",
                                  "foot section A 1e-308", "actuator 1e-308"])
@pytest.mark.parametrize("extra", [[], ["--json"], ["--json", "--wrench", *map(str, WRENCH)]])
def test_cli_refuses_with_exit_3(case, extra, tmp_path, capsys):
    edit = LOST.get(case, actuator_1e308)
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(edited(edit)))
    status, out, err = run_cli(path, extra, capsys)
    assert status == 3 and "Traceback" not in err and out == ""
    if case == "leg length x 1e12":  # the beam no longer fits its 310 mm translation: warned,
        lines = err.splitlines(keepends=True)  # once per chain (they share the elements)
        assert all(w.startswith("pkmstiff: warning: ") and "spring 'leg' is a beam" in w
                   for w in lines[:3])
        err = "".join(lines[3:])
    assert err.startswith("pkmstiff: error: ") and err.count("\n") == 1
    assert "chain '" in err and "posture index 0" in err


def test_cli_json_of_an_extreme_but_valid_model(tmp_path, capsys):
    """Every spring times 1e100: a valid result, JSON with finite numbers (before, models giving
    NaN made --json crash: "Out of range float values are not JSON compliant")."""
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(scale_springs(example(), 1e100)))
    status, out, err = run_cli(path, ["--json"], capsys)
    assert status == 0 and err == ""
    doc = json.loads(out)
    K, C = np.array(doc["stiffness"]), np.array(doc["compliance"])
    assert np.isfinite(K).all() and np.isfinite(C).all() and doc["rank"] == 6
    L = robot_from_dict(example()).length_scale
    # C K = I to round-off of a cond ~3e3 inversion, in scaled coordinates
    Cs, Ks = C * twist_scale(L)[:, None] * twist_scale(L), scaled_stiffness(K, L)
    np.testing.assert_allclose(Cs @ Ks, np.eye(6), rtol=0, atol=eps_tol(condition(K, L)))


# == links: values out of float64's range ===========================================================
def test_sections_out_of_range_are_value_errors():
    """Second moments are 4th powers: d = 1e100 overflows, 1e-100 underflows (before: Python's
    OverflowError (34, 'Numerical result out of range') and ZeroDivisionError)."""
    with pytest.raises(ValueError, match="circle d=1e\\+100: its Iy overflows the float range"):
        sections.circle(1e100)
    with pytest.raises(ValueError, match="underflows to 0"):
        sections.rectangle(1e-100, 3e-100)
    with pytest.raises(ValueError, match="overflows"):
        sections.tube(1e100, 5e99)
    # the torsion constant is homogeneous of degree 4 (a b^3 times a function of b / a): the ratio
    # form scales like that down to sides of 1e-80 (a 2^-80 scale keeps every product normal, so
    # only the last-bit rounding of the cube differs: 4 EPS)
    a, b = 14.0294, 46.973
    J = sections.rectangle_torsion_constant(a, b)
    for k in (-80, 80):
        Jk = sections.rectangle_torsion_constant(a * 2.0**k, b * 2.0**k)
        assert Jk == pytest.approx(J * 2.0 ** (4 * k), rel=4 * EPS)


def test_beam_compliance_out_of_range_is_a_value_error():
    section = sections.circle(15.911)
    with pytest.raises(ValueError, match="compliance is not finite \\(L = 1e\\+200"):
        beams.beam_compliance(1e200, 70000.0, 26000.0, section)   # L^3 overflows
    with pytest.raises(ValueError, match="compliance is not finite .*, E = 4.94066e-324"):
        beams.beam_compliance(310.25, 5e-324, 26000.0, section)


# == a small deterministic fuzz of the example files ================================================
MUTATIONS = [
    ("orthoglide_3puu", ["materials", "aluminium", "G"], 1e-300),
    ("orthoglide_3puu", ["springs", "foot", "beam", "length"], 1e30),
    ("orthoglide_3puu", ["springs", "foot", "beam", "section", "rectangle", "width"], 1e-30),
    ("orthoglide_3puu", ["springs", "leg", "beam", "section", "circle", "diameter"], 1e-30),
    ("orthoglide_3puu", ["chains", 0, "elements", 5, "fixed", "tx"], 1e30),
    ("orthoglide_3puu", ["chains", 0, "elements", 1, "fixed", 1, "tx"], 1e300),
    ("orthoglide_3puu", ["chains", 0, "elements", 0, "stiffness"], 5e-324),
    ("orthoglide_3prpar", ["springs", "bar", "beam", "length"], 1e12),
    ("orthoglide_3prpar", ["chains", 0, "elements", 5, "parallelogram", "width"], 1e-12),
    ("orthoglide_3prpar", ["chains", 0, "elements", 5, "parallelogram", "length"], 1e30),
    ("orthoglide_3prpar", ["materials", "aluminium", "E"], 1e-30),
]


@pytest.mark.parametrize("name, path, factor", MUTATIONS)
def test_mutated_examples_give_our_error_or_a_valid_result(name, path, factor):
    """Cases the fuzzer of issue 10 found (indefinite K, NaN, LinAlgError, OverflowError): each
    now ends in our error or in a finite, symmetric, positive semidefinite stiffness."""
    data = example(name)
    node = data
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = float(node[path[-1]]) * factor if factor > 1e-300 else factor
    try:
        robot, _, res = stiffness_at(data)
    except PkmstiffError:
        return
    L = robot.length_scale
    Ks = scaled_stiffness(res.stiffness, L)
    assert np.isfinite(Ks).all()
    assert np.array_equal(Ks, np.swapaxes(Ks, -1, -2))   # symmetrised exactly
    ev = np.linalg.eigvalsh(Ks)
    # positive semidefinite up to round-off of the eigensolver (~ 6 EPS lambda_max) and the
    # library's own bound (ROUNDOFF_TOL = 60 EPS); 1e3 EPS leaves a margin
    assert (ev[:, 0] >= -1e3 * EPS * ev[:, -1]).all()
    regular = ~res.singular
    if regular.any():
        assert np.isfinite(res.compliance_masked().data[regular]).all()
