"""The parallelogram element (paper eq. 22) and the 3-PRPaR Orthoglide example.

Independent truths: the two-bar stiffness derived by hand (closed form at q = 0; for any q from
hand-written joint twists and the constraint-space formula K = Z (Z^T C Z)^-1 Z^T, no library
kinematics), invariants (rank, null vector, cyclic symmetry, axis conjugation), central finite
differences of the loaded equilibrium wrenches, and the paper's qualitative claims.
"""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from scipy.linalg import block_diag, null_space
from scipy.spatial.transform import Rotation

import pkmstiff
from pkmstiff import ModelError, RobotFileError
from pkmstiff.links import sections as sec
from pkmstiff.links.beams import euler_bernoulli_compliance, timoshenko_compliance
from pkmstiff.links.parallelogram import parallelogram, parallelogram_motion, parallelogram_stiffness
from pkmstiff.loaded import chain_loaded_stiffness
from pkmstiff.model import ChainBuilder
from pkmstiff.robotfile import robot_from_dict

from helpers import EXAMPLES, angle_between_lines, eps_tol, fk_reference


@pytest.fixture(autouse=True)
def _on_every_backend(every_backend):
    """Every test of this module runs on the numba kernels and on the pure-numpy path."""



E, G = 70000.0, 26000.0
L_BAR, WIDTH = 310.25, 60.0
PRPAR = EXAMPLES / "orthoglide_3prpar.yaml"
PUU = EXAMPLES / "orthoglide_3puu.yaml"
POINTS = {"Q0": (0.0, 0.0, 0.0), "Q1": (-73.65,) * 3, "Q2": (126.35,) * 3}
GENERIC = np.array([[0.0, 0.0, 0.0], [-73.65] * 3, [126.35] * 3, [40.0, -60.0, 90.0]])
LOAD = (0.5, 0.5, 0.5, 0.0, 0.0, 0.0)      # the paper's loaded-mode displacement (Table 3)


def skew(v):
    x, y, z = v
    return np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]], dtype=float)


def rot6(R):
    return block_diag(R, R)


def rel(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.abs(a - b).max() / np.abs(b).max())


def bar_stiffness(d=11.03, model="euler-bernoulli"):
    f = euler_bernoulli_compliance if model == "euler-bernoulli" else timoshenko_compliance
    return np.linalg.inv(f(L_BAR, E, G, sec.circle(d)))


def random_spd(seed):
    M = np.random.default_rng(seed).normal(size=(6, 6))
    K = M @ M.T + 3 * np.eye(6)
    D = np.diag([1e2, 1e2, 1e2, 1e6, 1e6, 1e6]) ** 0.5     # force/length vs moment/rad sizes
    return D @ K @ D


# -- the two-bar stiffness by hand ---------------------------------------------------------------
def hand_two_bar(axis, L, d, Kb, q):
    """Stiffness of the two bars in parallel, at the parallelogram's end point in its base axes.

    Bar i: joint about the axis a at b_i = +-d/2 n_o (n_o = z for ry, y for rz), the bar of length L
    along e = R_a(q) e_x with its 6-dof spring (stiffness Kb in the bar frame R_a(q)) at its far end
    s_i = b_i + L e, a joint about a at s_i, then rigidly to the end point p = L e. With the bar's
    compliance moved to p (C0 = Ad Cw Ad^T) and the joint twists at p u = (a x (p - c), a), the
    chain's stiffness is Z (Z^T C0 Z)^-1 Z^T with Z spanning the wrenches the joints transmit
    (u^T w = 0)."""
    a = np.array([0.0, 1, 0]) if axis == "ry" else np.array([0.0, 0, 1])
    n_o = np.array([0.0, 0, 1]) if axis == "ry" else np.array([0.0, 1, 0])
    R = Rotation.from_rotvec(q * a).as_matrix()
    e = R @ [1.0, 0, 0]
    p = L * e
    K = np.zeros((6, 6))
    for o in (0.5 * d, -0.5 * d):
        b = o * n_o
        s = b + L * e
        Cw = rot6(R) @ np.linalg.inv(Kb) @ rot6(R).T
        Ad = np.eye(6)
        Ad[:3, 3:] = -skew(p - s)
        C0 = Ad @ Cw @ Ad.T
        U = np.array([np.concatenate([np.cross(a, p - c), a]) for c in (b, s)]).T
        Z = null_space(U.T)
        K += Z @ np.linalg.solve(Z.T @ C0 @ Z, Z.T)
    return K


def test_two_bar_stiffness_closed_form_at_q0():
    """At q = 0 (bars along x at z = +-d/2, joints about y), with Euler-Bernoulli bars:

    axial 2 EA/L; rotation about y (bars pulled/pushed) EA d^2 / (2L); along y each bar is a guided
    cantilever: 24 EIz/L^3, coupled with rz: -12 EIz/L^2, 8 EIz/L; about x torsion of both bars plus
    opposite guided bending: 2 GJ/L + 6 EIz d^2 / L^3; along z nothing (the parallelogram motion)."""
    s = sec.circle(11.03)
    Kb = bar_stiffness()
    K = parallelogram_stiffness("ry", L_BAR, WIDTH, Kb, 0.0, free_stiffness=0.0)[0]
    L, d, A, I, J = L_BAR, WIDTH, s.A, s.Iz, s.J
    expected = np.zeros((6, 6))
    expected[0, 0] = 2 * E * A / L
    expected[1, 1] = 24 * E * I / L**3
    expected[1, 5] = expected[5, 1] = -12 * E * I / L**2
    expected[5, 5] = 8 * E * I / L
    expected[3, 3] = 2 * G * J / L + 6 * E * I * d**2 / L**3
    expected[4, 4] = E * A * d**2 / (2 * L)
    # two bars' 6x6 stiffnesses transferred by adjoints (lever d/2 = 30) and summed: round-off
    # EPS cond, cond ~ 1e6 in physical units (axial vs bending) on the small entries: ~ 2e-10 at
    # worst (measured 1e-15 normwise); rtol 1e-9 with atol 1e-10 |K|
    np.testing.assert_allclose(K, expected, rtol=1e-9, atol=1e-10 * np.abs(expected).max())


@pytest.mark.parametrize("axis", ["ry", "rz"])
@pytest.mark.parametrize("q", [0.0, 0.3, -0.7, 1.2])
def test_two_bar_stiffness_against_hand_chains(axis, q):
    for Kb in (bar_stiffness(model="timoshenko"), random_spd(int(10 * abs(q)) + 5)):
        K = parallelogram_stiffness(axis, L_BAR, WIDTH, Kb, q, free_stiffness=0.0)[0]
        expected = hand_two_bar(axis, L_BAR, WIDTH, Kb, q)
        # as above, plus random SPD bars (cond <= ~1e2 in their own scaling): rtol 1e-8 (measured
        # 6e-14 normwise)
        np.testing.assert_allclose(K, expected, rtol=1e-8, atol=1e-9 * np.abs(expected).max())


@pytest.mark.parametrize("q", [0.0, 0.4, -1.0])
def test_rz_parallelogram_is_the_ry_one_turned_about_x(q):
    """R_x(90deg) maps y onto z: R_z(q) = R_x R_y(q) R_x^T and the bars' offset z onto -y. With an
    axisymmetric bar, K_rz = T K_ry T^T, T = blockdiag(R_x, R_x)."""
    Kb = bar_stiffness()
    T = rot6(Rotation.from_rotvec([np.pi / 2, 0, 0]).as_matrix())
    K_ry = parallelogram_stiffness("ry", L_BAR, WIDTH, Kb, q)[0]
    K_rz = parallelogram_stiffness("rz", L_BAR, WIDTH, Kb, q)[0]
    # an orthogonal similarity of the same sums: round-off ~ EPS |K| (measured 2e-14 |K|)
    np.testing.assert_allclose(K_rz, T @ K_ry @ T.T, rtol=1e-9, atol=1e-10 * np.abs(K_ry).max())


@pytest.mark.parametrize("axis", ["ry", "rz"])
def test_two_bar_stiffness_is_singular_exactly_along_the_parallelogram_motion(axis):
    q = np.array([0.0, 0.25, -0.6, 1.1])
    K = parallelogram_stiffness(axis, L_BAR, WIDTH, bar_stiffness(), q, free_stiffness=0.0)
    motion = parallelogram_motion(axis, L_BAR, q)
    a = 4 if axis == "ry" else 5
    for i, qi in enumerate(q):
        # the motion by finite differences of the end point R_a(q) L e_x (no rotation)
        rv = np.zeros(3)
        rv[a - 3] = 1.0
        end = lambda v: Rotation.from_rotvec(v * rv).as_matrix() @ [L_BAR, 0, 0]  # noqa: E731
        t = (end(qi + 1e-6) - end(qi - 1e-6)) / 2e-6
        # central difference, h = 1e-6: truncation h^2 / 6 ~ 2e-13 relative, cancellation EPS / h
        # ~ 2e-10 relative: atol 1e-8 on the unit vector (measured 1.5e-11)
        np.testing.assert_allclose(motion[i], np.concatenate([t / np.linalg.norm(t), np.zeros(3)]),
                                   atol=1e-8)
        # scaled by the length so translations and rotations weigh alike
        D = np.diag(1.0 / np.array([1, 1, 1, L_BAR, L_BAR, L_BAR]))
        sv = np.linalg.svd(D @ K[i] @ D, compute_uv=False)
        # rank 5: sv[4] / sv[0] = 6e-5 here (the soft bending of the bars), the zero one is
        # round-off, ~ EPS (measured <= 8e-17): the thresholds 1e-6 and 1e-12 sit in that gap
        assert sv[4] > 1e-6 * sv[0] and sv[5] < 1e-12 * sv[0]          # rank 5
        # K is built to annihilate the motion: round-off ~ EPS |K| |motion| (measured 1e-17)
        assert np.linalg.norm(K[i] @ motion[i]) < 1e-12 * np.abs(K[i]).max()
        null = null_space(D @ K[i] @ D, rcond=1e-10)[:, 0]
        null = D @ null / np.linalg.norm(D @ null)
        # sin-theta theorem: the computed null vector is within EPS |K| / gap = EPS sv[0] / sv[4]
        # (~ 1.6e4 EPS = 3.6e-12) of the exact one, a few EPS for the unscaling (measured 2.5e-16;
        # the old |cos| - 1 < 1e-9 only asked for an angle below 4.5e-5)
        assert angle_between_lines(null, motion[i]) < eps_tol(sv[0] / sv[4])


def test_free_stiffness_is_added_along_the_motion_only():
    q = np.array([0.0, 0.5])
    K0 = parallelogram_stiffness("ry", L_BAR, WIDTH, bar_stiffness(), q, free_stiffness=0.0)
    n = parallelogram_motion("ry", L_BAR, q)
    for k in (1e-3, 1.0, 1e6):
        Kk = parallelogram_stiffness("ry", L_BAR, WIDTH, bar_stiffness(), q, free_stiffness=k)
        # K0 + k n n^T minus K0: round-off of the sum, ~ EPS max(|K0|, k) (k = 1e6 ~ |K0| / 100):
        # atol 1e-9 |K0| (measured 5e-19 relative)
        np.testing.assert_allclose(Kk - K0, k * np.einsum("ni,nj->nij", n, n),
                                   atol=1e-9 * np.abs(K0).max())
        assert np.all(np.linalg.eigvalsh(Kk) > 0)
    # default: the mean of the translational diagonal of the two-bar stiffness
    Kd = parallelogram_stiffness("ry", L_BAR, WIDTH, bar_stiffness(), q)
    k_default = np.trace(K0[:, :3, :3], axis1=1, axis2=2) / 3
    np.testing.assert_allclose(Kd - K0, k_default[:, None, None] * np.einsum("ni,nj->nij", n, n),
                               atol=1e-9 * np.abs(K0).max())


# -- the element in a chain ----------------------------------------------------------------------
def test_parallelogram_element_kinematics_and_posture_dependent_spring():
    Kb = bar_stiffness()
    chain = (parallelogram(ChainBuilder("c").actuator("tx", 1e3), "ry", L_BAR, WIDTH, Kb, initial=0.2)
             .passive("rz").build())
    (q_index,) = [i for i, v in enumerate(chain.variables) if v.label == "parallelogram ry"]
    assert chain.variables[q_index].role == "passive" and not chain.variables[q_index].prismatic
    block = next(b for b in chain.springs if b.kind == "parallelogram")
    assert block.depends_on == q_index
    # the same function of the same numbers: identical (default rtol 1e-7 only a bound)
    np.testing.assert_allclose(block.stiffness, parallelogram_stiffness("ry", L_BAR, WIDTH, Kb, 0.2)[0])
    # the element R_y(q) Tx(L) R_y(-q) is a pure translation R_y(q) L e_x
    x = np.zeros((3, chain.n_vars))
    x[:, q_index] = [0.0, 0.3, -0.8]
    T = fk_reference(chain, x)
    # R_y(q) R_y(-q): O(1) products, a few ulps (1e-14 = 45 EPS); positions ~ L_BAR = 310: atol
    # 1e-11 = 160 ulps of 310
    for Ti, qi in zip(T, x[:, q_index]):
        np.testing.assert_allclose(Ti[:3, :3], np.eye(3), atol=1e-14)
        np.testing.assert_allclose(Ti[:3, 3], L_BAR * np.array([np.cos(qi), 0, -np.sin(qi)]),
                                   atol=1e-11)
    # the spring follows the variable's value
    K_theta, C_theta = chain.spring_matrices(x)
    th = list(block.theta)
    for i, qi in enumerate(x[:, q_index]):
        np.testing.assert_allclose(K_theta[i][np.ix_(th, th)],
                                   parallelogram_stiffness("ry", L_BAR, WIDTH, Kb, qi)[0])
        # K C = I for an inverse of cond ~ 4e6 (physical units): a backward-stable inverse has
        # the componentwise residual |K C - I| <~ n EPS |K| |C| (measured <= 1.0 EPS |K| |C|, on
        # every kernel); a normwise atol would have to allow EPS cond ~ 1e-9
        K, C = K_theta[i], C_theta[i]
        assert np.all(np.abs(K @ C - np.eye(len(K))) <= eps_tol(np.abs(K) @ np.abs(C)))


@pytest.mark.parametrize("kwargs, match", [
    (dict(axis="rx"), "parallelogram axis must be one of ry, rz, got 'rx'"),
    (dict(width=-60.0), "width must be a positive number"),
    (dict(width=0.0), "width must be a positive number"),
    (dict(length=-1.0), "length must be a positive number"),
    (dict(free_stiffness=0.0), "free_stiffness must be a positive number"),
    (dict(bar_stiffness=np.eye(5)), "bar stiffness must be 6x6"),
    (dict(bar_stiffness=-np.eye(6)), "bar stiffness must be symmetric positive definite"),
])
def test_chain_builder_rejects_bad_parallelograms(kwargs, match):
    args = dict(axis="ry", length=L_BAR, width=WIDTH, bar_stiffness=bar_stiffness())
    args.update(kwargs)
    with pytest.raises(ModelError, match=match) as info:
        parallelogram(ChainBuilder("c").actuator("tx", 1e3), **args)
    assert info.value.chain == "c" and info.value.element == 1


# -- the robot file --------------------------------------------------------------------------------
def prpar_doc():
    return yaml.safe_load(PRPAR.read_text())   # the chains share one element list (a YAML alias)


def para(doc):
    return next(e for e in doc["chains"][0]["elements"] if "parallelogram" in e)


def prpar_robot(free=None):
    doc = prpar_doc()
    if free is not None:
        para(doc)["parallelogram"]["free_stiffness"] = free
    return robot_from_dict(doc, source=str(PRPAR))


def bad(tmp_path, doc, match, key=None):
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    with pytest.raises(RobotFileError, match=match) as info:
        pkmstiff.load(path)
    err = info.value
    assert err.file == str(path) and err.chain == "x" and err.element == 5, err
    if key is not None:
        assert err.key == key, err
    return err


def test_file_parallelogram_matches_chain_builder():
    r = pkmstiff.load(PRPAR)
    block = next(b for b in r.chains[0].springs if b.kind == "parallelogram")
    # the parallelogram's and the bar's parameters, read from the file with plain yaml
    doc = prpar_doc()
    pa = para(doc)["parallelogram"]
    beam = doc["springs"][pa["bar"]]["beam"]
    mat = doc["materials"][beam["material"]]
    axis, length, width = pa["axis"], float(pa["length"]), float(pa["width"])
    bar = np.linalg.inv(euler_bernoulli_compliance(float(beam["length"]), float(mat["E"]),
                                                   float(mat["G"]),
                                                   sec.circle(beam["section"]["circle"]["diameter"])))
    # the same function of the same numbers read from the file: identical in practice; rtol 1e-10
    # bounds a different order of the unit conversions
    np.testing.assert_allclose(block.stiffness, parallelogram_stiffness(axis, length, width, bar, 0.0)[0],
                               rtol=1e-10, atol=1e-12 * np.abs(block.stiffness).max())
    para(doc).update(initial="10deg", name="pa")
    para(doc)["parallelogram"]["free_stiffness"] = 5.0
    r = robot_from_dict(doc)
    block = next(b for b in r.chains[0].springs if b.kind == "parallelogram")
    assert block.name == "pa"
    np.testing.assert_allclose(block.stiffness, parallelogram_stiffness(
        axis, length, width, bar, np.deg2rad(10.0), free_stiffness=5.0)[0], rtol=1e-10,
        atol=1e-12 * np.abs(block.stiffness).max())
    assert r.chains[0].initial[block.depends_on] == pytest.approx(np.deg2rad(10.0))


@pytest.mark.parametrize("change, match, key", [
    (lambda p: p.update(axis="rx"), "parallelogram axis must be one of ry, rz, got 'rx'",
     "parallelogram.axis"),
    (lambda p: p.update(bar="rod"), "unknown spring 'rod'; defined springs: foot, bar",
     "parallelogram.bar"),
    (lambda p: p.update(width=-60), "must be positive, got -60.0", "parallelogram.width"),
    (lambda p: p.update(width=0), "must be positive, got 0.0", "parallelogram.width"),
    (lambda p: p.update(length="long"), "expected a number", "parallelogram.length"),
    (lambda p: p.update(free_stiffness=-1), "must be positive", "parallelogram.free_stiffness"),
    (lambda p: p.update(widht=60), r"unknown key 'widht' \(did you mean 'width'\?\)",
     "parallelogram.widht"),
    (lambda p: p.pop("axis"), "needs axis, length, width and bar; missing axis", "parallelogram"),
    (lambda p: p.pop("length"), "missing length", "parallelogram"),
    (lambda p: p.pop("width"), "missing width", "parallelogram"),
    (lambda p: p.pop("bar"), "missing bar", "parallelogram"),
], ids=["axis", "bar", "negative-width", "zero-width", "length-text", "free-negative", "typo",
        "no-axis", "no-length", "no-width", "no-bar"])
def test_bad_parallelogram_in_file(tmp_path, change, match, key):
    doc = prpar_doc()
    change(para(doc)["parallelogram"])
    bad(tmp_path, doc, match, key)


def test_bad_parallelogram_value_and_initial(tmp_path):
    doc = prpar_doc()
    para(doc)["parallelogram"] = "ry"
    bad(tmp_path, doc, "parallelogram must be a mapping", "parallelogram")
    doc = prpar_doc()
    para(doc)["initial"] = "ten degrees"
    bad(tmp_path, doc, "cannot read angle", "initial")
    doc = prpar_doc()
    para(doc)["stiffness"] = 3
    bad(tmp_path, doc, "unknown key 'stiffness' in parallelogram element")


# -- the free stiffness does not matter --------------------------------------------------------------
@pytest.fixture(scope="module")
def free_variants():
    """The 3-PRPaR example with its default free stiffness and with 1e-3, 1 and 1e6 N/mm."""
    robots = {k: prpar_robot(k) for k in (None, 1e-3, 1.0, 1e6)}
    return robots, {k: r.posture(GENERIC) for k, r in robots.items()}


def test_free_stiffness_does_not_change_the_chain_stiffness_unloaded(free_variants):
    robots, postures = free_variants
    ref = robots[None].stiffness(postures[None])
    ref_chains = [c.stiffness for c in ref.chains]
    # The free stiffness k acts along a passive joint's motion, which the bordered solve removes
    # exactly, but not its round-off: the spring compliance along the motion, 1 / k, against the
    # bars' ~ 1 / k_bar (k_bar ~ 2e4 N/mm, the default free stiffness) leaves EPS k_bar / k in
    # the result (measured 3e-11 at k = 1e-3, 7e-14 at k = 1, on every BLAS kernel), on top of
    # the robot's own EPS cond(K_scaled) (cond ~ 5e3). The old uniform 1e-9 held at k = 1e-3 only
    # thanks to a constant of 0.01 in front.
    block = next(b for b in robots[None].chains[0].springs if b.kind == "parallelogram")
    k_bar = np.trace(block.stiffness[:3, :3]) / 3
    Lsc = robots[None].length_scale
    D = np.diag([1, 1, 1, 1 / Lsc, 1 / Lsc, 1 / Lsc])
    cond = max(np.linalg.cond(D @ K @ D) for K in ref.stiffness)
    for k in (1e-3, 1.0, 1e6):
        tol = eps_tol(cond + k_bar / k, factor=1)    # 4.4e-9, 5e-12, 1e-12
        res = robots[k].stiffness(postures[k])
        for c, c_ref in zip(res.chains, ref_chains):
            for i in range(len(GENERIC)):
                assert rel(c.stiffness[i], c_ref[i]) < tol, (k, c.name, i)
        for i in range(len(GENERIC)):
            assert rel(res.stiffness[i], ref.stiffness[i]) < tol, (k, i)
            # each block of the compliance to its own size (rotations are 1e4 times smaller); the
            # inverse multiplies the relative error by up to cond(K) on the small blocks, but the
            # error lies along the stiff directions: measured as K's
            for blk in (np.s_[:3, :3], np.s_[3:, 3:], np.s_[:3, 3:]):
                assert rel(res.compliance[i][blk], ref.compliance[i][blk]) < 10 * tol, (k, i, blk)


@pytest.mark.xfail(strict=True, reason=(
    "in the loaded mode the parallelogram spring is frozen at the unloaded q0 while the joint moves "
    "to the loaded q: the frozen stiffness's null direction n(q0) no longer matches the joint's "
    "motion n(q), so the free stiffness shows (about 0.8 % in K^F, up to 4 % in the wrench for 1e-3 "
    "vs the default at 0.5 mm); see test_free_stiffness_under_load_vanishes_with_the_displacement"))
def test_free_stiffness_does_not_change_the_loaded_stiffness(free_variants):
    robots, postures = free_variants
    ref = robots[None].loaded(postures[None], displacement=LOAD)
    for k in (1e-3, 1.0, 1e6):
        res = robots[k].loaded(postures[k], displacement=LOAD)
        # what would hold if the spring followed q (xfail: it differs by ~ 1e-2, see the reason)
        assert rel(res.stiffness, ref.stiffness) < 1e-9
        assert rel(res.wrench, ref.wrench) < 1e-9


def test_free_stiffness_under_load_vanishes_with_the_displacement(free_variants):
    """What does hold under load: the free stiffness's effect is of the order of the change of q
    (linear in the displacement) for a small free stiffness, and only of second order when the
    free stiffness is at least the default (the bars' mean translational stiffness)."""
    robots, postures = free_variants
    diffs = {1e-3: [], 1e6: []}
    for s in (0.5, 0.25, 0.125):              # the paper's displacement, halved, halved again
        d = (s, s, s, 0.0, 0.0, 0.0)
        ref = robots[None].loaded(postures[None], displacement=d)
        for k in diffs:
            res = robots[k].loaded(postures[k], displacement=d)
            diffs[k].append(max(rel(res.stiffness[i], ref.stiffness[i]) for i in range(len(GENERIC))))
    small, large = np.array(diffs[1e-3]), np.array(diffs[1e6])
    # the scaling laws, not thresholds tuned to one example: halving the displacement halves the
    # effect of a small free stiffness (first order) and quarters that of a large one (second order)
    # - rtol 0.05 is the next-order term's share at these displacements (measured 2e-3 and 7e-3),
    # not round-off
    np.testing.assert_allclose(small[:-1] / small[1:], 2.0, rtol=0.05)      # first order
    np.testing.assert_allclose(large[:-1] / large[1:], 4.0, rtol=0.05)      # second order
    # so the small free stiffness's effect is not negligible (7.5e-2 at 0.5 mm, measured), the
    # large one's is much smaller (< 1e-2 of it; measured <= 7e-4 of it)
    assert small[0] > 1e-3 and np.all(large < 1e-2 * small)


# -- the loaded mode -------------------------------------------------------------------------------
def test_loaded_stiffness_matches_fd_of_the_equilibrium_wrench():
    """K^F of the 3-PRPaR example at the paper's load against central differences of the total
    wrench of robot.loaded, the posture (so the frozen parallelogram springs) fixed; a further twist
    (dp', phi') moves the platform to (p + dp', exp(phi') R)."""
    r = pkmstiff.load(PRPAR)
    p = r.posture(GENERIC[[0, 3]])
    d0 = np.array([0.5, 0.5, 0.5, 0.02, -0.01, 0.015])
    K = r.loaded(p, displacement=d0).stiffness
    Lsc = r.length_scale
    R0 = Rotation.from_rotvec(d0[3:])

    def central(h0):
        FD = np.zeros_like(K)
        for j in range(6):
            h = h0 if j < 3 else h0 / Lsc
            W = []
            for sign in (1.0, -1.0):
                step = np.zeros(6)
                step[j] = sign * h
                d = d0.copy()
                d[:3] += step[:3]
                d[3:] = (Rotation.from_rotvec(step[3:]) * R0).as_rotvec()
                W.append(r.loaded(p, displacement=d).wrench)
            FD[:, :, j] = (W[0] - W[1]) / (2 * h)
        return FD

    # a central difference errs by c2 h^2 + O(h^4); at h = 1e-3 mm (1e-3 / L rad) the h^2 term
    # is a few 1e-6 of K here, so Richardson extrapolation (4 FD(h) - FD(2h)) / 3 removes it and
    # leaves O(h^4) ~ (c2 h^2)^2-sized terms plus round-off / equilibrium-solver noise amplified by
    # ~1/h (~1e-10 relative): both orders of magnitude below the 1e-7 tolerance
    FD = (4 * central(1e-3) - central(2e-3)) / 3
    Dm = np.diag([1, 1, 1, 1 / Lsc, 1 / Lsc, 1 / Lsc])       # compare in scaled units
    for i in range(len(K)):
        assert rel(Dm @ FD[i] @ Dm, Dm @ K[i] @ Dm) < 1e-7, i
    # the loaded stiffness is not symmetric under the moments of this load (asymmetry ~ 3e-2 |K|
    # measured, round-off would be ~ 1e-16)
    assert np.abs(K - np.swapaxes(K, 1, 2)).max() > 1e-4 * np.abs(K).max()


def test_loaded_mode_freezes_the_parallelogram_at_the_unloaded_posture():
    r = pkmstiff.load(PRPAR)
    p = r.posture(GENERIC)
    res = r.loaded(p, displacement=LOAD)
    Lsc = r.length_scale
    moved = False
    for chain, x0, ce in zip(r.chains, p.variables, res.chains):
        frozen = chain.spring_matrices(x0)[0]
        # the same function of the same arrays: identical (1e-12 bounds a different summation)
        np.testing.assert_allclose(
            chain_loaded_stiffness(chain, ce.variables, ce.wrench, Lsc, frozen), ce.stiffness,
            rtol=1e-12, atol=1e-12 * np.abs(ce.stiffness).max())
        block = next(b for b in chain.springs if b.kind == "parallelogram")
        dq = ce.variables[:, block.depends_on] - x0[:, block.depends_on]
        moved |= bool(np.abs(dq).max() > 1e-4)
        current = chain.spring_matrices(ce.variables)[0]
        # re-evaluating the spring at the loaded q changes K by ~ 4e-5 (dq ~ 1e-4), 4000x the
        # threshold and 1e7x round-off
        assert rel(chain_loaded_stiffness(chain, ce.variables, ce.wrench, Lsc, current),
                   ce.stiffness) > 1e-8
    assert moved     # the load moved the parallelogram, so freezing matters
    # with no displacement the loaded stiffness is the unloaded one
    zero = r.loaded(p, displacement=np.zeros(6))
    # two formulas at the same posture, no solve: EPS cond(K_scaled) ~ 1e-12 (measured 5e-15)
    np.testing.assert_allclose(zero.stiffness, r.stiffness(p).stiffness, rtol=1e-9,
                               atol=1e-9 * np.abs(zero.stiffness).max())


# -- the 3-PRPaR example against the 3-PUU one -------------------------------------------------------
def test_examples_share_actuators_feet_and_leg_length():
    a, b = yaml.safe_load(PUU.read_text()), yaml.safe_load(PRPAR.read_text())
    assert a["springs"]["foot"] == b["springs"]["foot"]
    assert a["materials"] == b["materials"]
    ea, eb = a["chains"][0]["elements"], b["chains"][0]["elements"]
    assert ea[0] == eb[0]                                        # actuator, stiffness, initial
    assert ea[1:4] == eb[1:4]                                    # foot transform and spring
    assert ea[-1] == eb[-1]                                      # platform offset
    leg = a["springs"]["leg"]["beam"]
    pa = para(b)["parallelogram"]
    bar = b["springs"][pa["bar"]]["beam"]
    assert ea[5] == {"fixed": {"tx": leg["length"]}}
    assert pa["length"] == leg["length"] == bar["length"]
    # the 3-PUU limb stands for the two bars: twice a bar's area (11.03 ~ 15.6 / sqrt 2)
    area = lambda beam: beam["section"]["circle"]["diameter"] ** 2   # noqa: E731
    # diameters given to 4 digits in the files: 2 x 11.03^2 = 243.3 vs 15.6^2 = 243.4 (4e-4)
    assert 2 * area(bar) == pytest.approx(area(leg), rel=5e-4)
    for ca, cb in zip(a["chains"], b["chains"]):
        for key in ("name", "base", "tool"):
            assert ca.get(key) == cb.get(key)


@pytest.fixture(scope="module")
def both():
    ra, rb = pkmstiff.load(PUU), pkmstiff.load(PRPAR)
    pts = np.array(list(POINTS.values()))
    return ra.stiffness(ra.posture(pts)), rb.stiffness(rb.posture(pts))


def test_parallelogram_leg_is_much_stiffer_in_rotation(both):
    puu, prpar = both
    ratios = []
    for i in range(len(POINTS)):
        Ca, Cb = puu.compliance[i][3:, 3:], prpar.compliance[i][3:, 3:]
        ratios.append(np.diag(Ca) / np.diag(Cb))
        # stiffer in every rotation direction: the largest rotational compliance is smaller
        assert np.linalg.eigvalsh(Cb)[-1] * 3 < np.linalg.eigvalsh(Ca)[-1]
    ratios = np.array(ratios)
    # the paper reports about 10 times (Tables 1, 2); same direction and order of magnitude here
    assert np.all((3 < ratios[0]) & (ratios[0] < 300)), ratios[0]
    assert np.all(ratios > 3), ratios


def test_prpar_translational_compliance_at_Q0_equals_puu(both):
    """Same actuators, feet and leg length, and the two bars' axial stiffness equals the limb's: the
    axial chain dominates k_tran at Q0, so both agree to 3 digits (the paper's Tables 1 and 2 both
    give 2.78e-4 mm/N); the 3-PRPaR is slightly stiffer because its chains also constrain the
    platform's rotation, which the foot's bending would couple into the translation."""
    puu, prpar = both
    Ca, Cb = puu.compliance[0][:3, :3], prpar.compliance[0][:3, :3]
    # "to 3 digits" is the mechanics claim (the rotational coupling differs; measured 3e-7); the
    # off-diagonal terms vanish by the cyclic symmetry of Q0 up to round-off (measured 1.5e-16)
    np.testing.assert_allclose(np.diag(Cb), np.diag(Ca), rtol=1e-3)
    assert np.all(np.diag(Cb) <= np.diag(Ca))
    np.testing.assert_allclose(Cb - np.diag(np.diag(Cb)), 0.0, atol=1e-9 * Cb[0, 0])


def test_prpar_cyclic_symmetry(both):
    """x -> y -> z -> x maps the chains onto each other, so on the line x = y = z, C = T C T^T with
    T = blockdiag(P, P), P the cyclic permutation; at Q0 the diagonals are equal."""
    P = np.array([[0.0, 0, 1], [1, 0, 0], [0, 1, 0]])    # e_x -> e_y -> e_z -> e_x
    T = rot6(P)
    for res in both:
        for i in range(len(POINTS)):
            C = res.compliance[i]
            # the chains are exact cyclic copies and the points lie on x = y = z: each chain's IK
            # runs the same iterations up to round-off and stops at the same iterate, so the
            # symmetry holds to EPS cond(K) ~ 1e-12 (measured 4e-14); 1e-9
            np.testing.assert_allclose(T @ C @ T.T, C, rtol=1e-9, atol=1e-9 * np.abs(C).max())
            d = np.diag(C)
            np.testing.assert_allclose(d[:3], d[0], rtol=1e-9)
            np.testing.assert_allclose(d[3:], d[3], rtol=1e-9)


def test_prpar_is_overconstrained(both):
    """Each P-R-Pa-R chain has three passive joints (two R and the parallelogram's q), so its
    stiffness has rank 6 - 3 = 3 (the 3-PUU's U-U legs: 6 - 4 = 2); the sum has full rank."""
    puu, prpar = both
    Lsc = pkmstiff.load(PRPAR).length_scale
    D = np.diag([1, 1, 1, 1 / Lsc, 1 / Lsc, 1 / Lsc])
    for res, rank in ((prpar, 3), (puu, 2)):
        for c in res.chains:
            for Ki in c.stiffness:
                sv = np.linalg.svd(D @ Ki @ D, compute_uv=False)
                # zero singular values are round-off (measured <= 1.3e-16 relative), nonzero ones
                # >= 3e-4 relative here: the 1e-9 threshold sits in that gap
                assert np.sum(sv > 1e-9 * sv[0]) == rank, (c.name, sv)
        assert np.all(res.rank == 6) and not np.any(res.singular)
        assert np.all(np.linalg.eigvalsh(res.stiffness) > 0)
