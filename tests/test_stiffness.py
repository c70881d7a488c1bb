"""Unloaded chain and manipulator stiffness (stiffness.py) against independent mechanics.

Truths used: Euler-Bernoulli hand formulas and their discrete (segmented-beam) limit; the defining
properties of the bordered system (K J_q = 0, K S F = F for constraint wrenches F, symmetry); the
Schur-complement form where S is invertible; Gosselin's K = J^T K_a J for actuator-only 6-UPS
platforms with J built here from leg vectors; energy-consistent frame changes; and rank / null
spaces derived by hand for singular robots.
"""

import copy
import re

import numpy as np
import pytest
import yaml
from hypothesis import assume, given
from hypothesis import strategies as st
from scipy.linalg import null_space

import pkmstiff
from pkmstiff import ChainRigidityError, SingularStiffnessError, robot_from_dict
from pkmstiff.kinematics import jacobian
from pkmstiff.links.beams import euler_bernoulli_compliance
from pkmstiff.links.sections import custom, tube
from pkmstiff.model import ChainBuilder
from pkmstiff.robot import Robot
from pkmstiff.stiffness import chain_stiffness, describe_twist, manipulator_stiffness
from pkmstiff.transforms import adjoint, elementary, inverse, matrix_from_rotvec, rotvec_from_matrix

from helpers import (EPS, EXAMPLES, HYPOTHESIS, angle_between_lines, assert_stiffness_close,
                     compliance_of_springs, eps_tol, gosselin_stiffness, numerical_rank,
                     random_rigid, random_rotation, random_spring_stiffness, rigid,
                     scaled_stiffness, spanning_chains, twist_scale, ups_geometry, with_frames)


@pytest.fixture(autouse=True)
def _on_every_backend(every_backend):
    """Every test of this module runs on the numba kernels and on the pure-numpy path."""



HEXAPOD = EXAMPLES / "gough_stewart_6ups.yaml"
ORTHOGLIDE = EXAMPLES / "orthoglide_3puu.yaml"


@pytest.fixture(scope="module")
def hexapod():
    return pkmstiff.load(HEXAPOD)


@pytest.fixture(scope="module")
def orthoglide():
    return pkmstiff.load(ORTHOGLIDE)


# == the beam model =================================================================================
E, G = 70000.0, 26000.0
SECTION = custom(A=250.0, Iy=9000.0, Iz=4000.0, J=11000.0)
LENGTH = 300.0


def hand_beam_compliance(L, E, G, A, Iy, Iz, J):
    """Cantilever tip compliance written out by hand: axial L/EA, torsion L/GJ, bending in x-y
    (force Fy, moment Mz: deflection L^3/3EIz, slope L/EIz, coupling L^2/2EIz; the tip turns about
    +z under +Fy) and in x-z (force Fz turns the tip about -y: coupling -L^2/2EIy)."""
    C = np.diag([L / (E * A), L**3 / (3 * E * Iz), L**3 / (3 * E * Iy),
                 L / (G * J), L / (E * Iy), L / (E * Iz)])
    C[1, 5] = C[5, 1] = L**2 / (2 * E * Iz)
    C[2, 4] = C[4, 2] = -L**2 / (2 * E * Iy)
    return C


def test_beam_compliance_hand_formulas():
    C = euler_bernoulli_compliance(LENGTH, E, G, SECTION)
    # the same few products and quotients per entry: a few ulps (1e-14 = 45 EPS)
    np.testing.assert_allclose(C, hand_beam_compliance(LENGTH, E, G, 250.0, 9000.0, 4000.0, 11000.0),
                               rtol=1e-14, atol=0)
    # signs from the physics: +Fy bends the tip towards +y and turns it about +z; +Fz turns it
    # about -y; a moment +Mz moves the tip towards +y; +My moves it towards -z
    assert (C @ [0, 1, 0, 0, 0, 0])[5] > 0
    assert (C @ [0, 0, 1, 0, 0, 0])[4] < 0
    assert (C @ [0, 0, 0, 0, 0, 1])[1] > 0
    assert (C @ [0, 0, 0, 0, 1, 0])[2] < 0


def test_beam_compliance_is_limit_of_segmented_chain():
    """Cut the beam into M slices, each a 6-dof spring at its midpoint x_m with compliance
    diag(h/EA, ~0, ~0, h/GJ, h/EIy, h/EIz) (h = L/M), and compute the tip compliance of that chain
    with the library. A rotation dphi at x_m moves the tip by dphi x (L - x_m) e_x, so the sums are
    exactly: sum (L - x_m)^2 h = L^3/3 - L^3/(12 M^2), sum (L - x_m) h = L^2/2, sum h = L."""
    L, M = LENGTH, 24
    h = L / M
    A, Iy, Iz, J = SECTION.A, SECTION.Iy, SECTION.Iz, SECTION.J
    shear = 1e-13 * h / (E * A)   # practically rigid in shear (Euler-Bernoulli)
    K_slice = np.diag(1.0 / np.array([h / (E * A), shear, shear, h / (G * J), h / (E * Iy),
                                      h / (E * Iz)]))
    b = ChainBuilder("segmented").fixed(elementary(0, h / 2))
    for m in range(M):
        b.spring(f"slice{m}", K_slice).fixed(elementary(0, h if m < M - 1 else h / 2))
    chain = b.build()
    K = chain_stiffness(chain, np.zeros((1, chain.n_vars)), L).stiffness[0]
    C_chain = np.linalg.inv(K)
    expected = euler_bernoulli_compliance(L, E, G, SECTION)
    expected[1, 1] -= L**3 / (12 * M**2) / (E * Iz)
    expected[2, 2] -= L**3 / (12 * M**2) / (E * Iy)
    # exact sums, so only round-off and the shear compliance remain; the latter is 1e-13 of the
    # slices' axial one (changes C by ~ 1e-13 |C|); the tip compliance (cond ~ 1e3 scaled) is
    # the inverse of a bordered solve over 24 slices: round-off ~ 24 * 1e3 EPS ~ 5e-12
    # (measured 3e-16 relative); 1e-9 leaves 200x
    np.testing.assert_allclose(C_chain, expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max())


# == cantilever chains ==============================================================================
def beam_stiffness():
    return np.linalg.inv(euler_bernoulli_compliance(LENGTH, E, G, SECTION))


def test_cantilever_chain_reproduces_beam_tip_compliance():
    K_beam = beam_stiffness()
    chain = ChainBuilder("beam").fixed(elementary(0, LENGTH)).spring("b", K_beam).build()
    K = chain_stiffness(chain, np.zeros((1, 6)), LENGTH).stiffness[0]
    # scaled beam stiffness: cond ~ 1e3 (EA L^2 vs EI): round-off ~ 100 cond EPS = 2e-11
    assert_stiffness_close(K, K_beam, LENGTH, rtol=1e-10)
    # the same as a one-chain robot, through the manipulator pipeline and its compliance; the
    # compliance entries range over 1e-12 L^2-scale (translations) to 1e-9 relative: rtol
    # 1e-9 ~ 1e4 cond EPS with cond ~ 1e3, atol 1e-12 L^2 below every entry's size
    robot = Robot("cantilever", (chain,))
    res = robot.stiffness(robot.posture([LENGTH, 0.0, 0.0]))
    np.testing.assert_allclose(res.compliance, euler_bernoulli_compliance(LENGTH, E, G, SECTION),
                               rtol=1e-9, atol=1e-12 * LENGTH**2)


def test_cantilever_from_robot_file_beam_spring():
    data = {"format": "pkmstiff/1", "name": "cantilever",
            "materials": {"alu": {"E": E, "G": G}},
            "springs": {"b": {"beam": {"length": LENGTH, "material": "alu",
                                       "section": {"tube": {"outer": 30.0, "inner": 20.0}}}}},
            "chains": [{"name": "c", "elements": [{"fixed": {"tx": LENGTH}}, {"spring": "b"}]}]}
    robot = robot_from_dict(data)
    res = robot.stiffness(robot.posture([LENGTH, 0.0, 0.0]))
    D, d = 30.0, 20.0
    # tolerances as for the hand-made cantilever above (cond ~ 1e3; tube(...).A: the same
    # formula, default rtol 1e-7 is a loose bound)
    A, I = np.pi * (D**2 - d**2) / 4, np.pi * (D**4 - d**4) / 64
    np.testing.assert_allclose(res.compliance, hand_beam_compliance(LENGTH, E, G, A, I, I, 2 * I),
                               rtol=1e-9, atol=1e-12 * LENGTH**2)
    np.testing.assert_allclose(tube(D, d).A, A)


def test_rotated_cantilever_rotates_its_compliance():
    """Beam along the world direction R e_x: C_world = B C_local B^T with B = diag(R, R) (twists and
    wrenches at the same point, only their coordinates rotate)."""
    R = random_rotation(np.random.default_rng(5))
    chain = (ChainBuilder("beam", base=rigid(R)).fixed(elementary(0, LENGTH))
             .spring("b", beam_stiffness()).build())
    K = chain_stiffness(chain, np.zeros((1, 6)), LENGTH).stiffness[0]
    B = np.kron(np.eye(2), R)
    # as the unrotated cantilever (cond ~ 1e3, ~ 2e-11); the rotation is orthogonal (cond 1)
    assert_stiffness_close(K, B @ beam_stiffness() @ B.T, LENGTH, rtol=1e-10)


def test_spring_at_root_seen_from_the_tip():
    """Spring at the root, rigid arm of length L to the tool point: a root twist (v, w) moves the tip
    with (v + w x L e_x, w), so C_tip = A C_root A^T with A t = (v + w x d, w)."""
    rng = np.random.default_rng(8)
    K_root = random_spring_stiffness(rng, k=1e3, length=100.0)
    d = np.array([LENGTH, 20.0, -10.0])
    chain = ChainBuilder("root").spring("s", K_root).fixed(rigid(p=d)).build()
    K = chain_stiffness(chain, np.zeros((1, 6)), LENGTH).stiffness[0]
    A = np.zeros((6, 6))
    for k in range(6):
        t = np.eye(6)[k]
        A[:, k] = np.concatenate([t[:3] + np.cross(t[3:], d), t[3:]])
    C_tip = A @ np.linalg.inv(K_root) @ A.T
    # K_root has cond <= 10 (scaled), the arm |d| = 300 mm against length scale 300 makes A's
    # cond ~ 10, K's ~ 1e3: inverse and product round-off <~ 1e3 * 100 EPS = 2e-11; 1e-8 rtol
    # with atol 1e-12 |C| for the small off-diagonal entries (round-off of those ~ 1e-14 |C|)
    np.testing.assert_allclose(np.linalg.inv(K), C_tip, rtol=1e-8, atol=1e-12 * np.abs(C_tip).max())


# == general chains: defining properties of the bordered system ====================================
def chain_matrices(chain, x):
    """J_theta, J_q, S = J_theta K_theta^-1 J_theta^T (compliance assembled here)."""
    _, J = jacobian(chain, x)
    Jt, Jq = J[0][:, chain.theta], J[0][:, chain.passive]
    S = Jt @ compliance_of_springs(chain) @ Jt.T
    return Jt, Jq, S


def generic_rank(M):
    """Numerical rank with a clear gap (rejects near-degenerate random draws): round-off puts
    zero singular values at ~ EPS cond ~ 1e-15 relative, so a draw with one in (1e-12, 1e-5) is
    near-degenerate and skipped, and the rank counts those above 1e-8 (in the gap)."""
    if M.shape[1] == 0:
        return 0
    sv = np.linalg.svd(M, compute_uv=False)
    rel = sv / sv[0]
    assume(not np.any((rel > 1e-12) & (rel < 1e-5)))
    return int(np.sum(rel > 1e-8))


@HYPOTHESIS
@given(spanning_chains())
def test_chain_stiffness_properties(data):
    chain, x, n = data
    L = max(1.0, chain.length_scale())
    cs = chain_stiffness(chain, x[None], L)
    K = cs.stiffness[0]
    Jt, Jq, S = chain_matrices(chain, x)
    r = generic_rank(Jq)
    # Random draws: springs of cond <= 10, generic geometry. Measured over 300 draws: zero scaled
    # eigenvalues <= 4e-15 |K|, nonzero ones >= 7e-3 |K|, |K J_q| <= 7e-15 |K| (1 + |J_q|),
    # |K S V - V| <= 4e-15 (1 + |K| |S|), the 10 L result within 4e-14: round-off EPS cond with
    # cond of the bordered systems < ~1e2. The bounds below are loose on purpose (draws are
    # random; they hold for cond up to ~1e6), yet far below the O(1) error of a wrong formula.
    # symmetric (symmetrised, exactly in practice), positive semi-definite, rank 6 - rank(J_q)
    np.testing.assert_allclose(K, K.T, rtol=0, atol=1e-12 * np.abs(K).max())
    ev = np.linalg.eigvalsh(scaled_stiffness(K, L))
    assert ev[0] > -1e-9 * ev[-1]
    assert numerical_rank(K, L) == 6 - r      # threshold 1e-8, in the gap (4e-15, 7e-3)
    assert cs.passive_rank[0] == r
    # passive motions need no force: K J_q = 0
    if n:
        assert np.abs(K @ Jq).max() <= 1e-8 * np.abs(K).max() * (1 + np.abs(Jq).max())
    # a constraint wrench F (J_q^T F = 0) deflects the springs by S F, and K maps that back to F
    V = null_space(Jq.T) if n else np.eye(6)
    np.testing.assert_allclose(K @ S @ V, V, atol=1e-7 * (1 + np.abs(K).max() * np.abs(S).max()))
    # the length scale only scales the numerics, not the result
    K10 = chain_stiffness(chain, x[None], 10 * L).stiffness[0]
    assert_stiffness_close(K10, K, L, rtol=1e-7)


@HYPOTHESIS
@given(spanning_chains())
def test_passive_elimination_matches_schur_complement(data):
    """With S invertible and J_q of full column rank:
    K = S^-1 - S^-1 J_q (J_q^T S^-1 J_q)^-1 J_q^T S^-1."""
    chain, x, n = data
    Jt, Jq, S = chain_matrices(chain, x)
    assume(generic_rank(Jq) == n)
    assume(np.linalg.cond(S) < 1e8)
    Si = np.linalg.inv(S)
    cond = np.linalg.cond(S)
    if n:
        M = Jq.T @ Si @ Jq
        cond *= np.linalg.cond(M)
        K_ref = Si - Si @ Jq @ np.linalg.inv(M) @ Jq.T @ Si
    else:
        K_ref = Si
    L = max(1.0, chain.length_scale())
    K = chain_stiffness(chain, x[None], L).stiffness[0]
    # The reference subtracts two terms of size |S^-1| (K is often far smaller, and exactly 0 when
    # six passive joints span all twists), so its own error is absolute, ~ EPS cond(S) cond(M)
    # |S^-1|: measured <= 0.8 x that over 3800 draws. A tolerance relative to |K_ref| (the old
    # rtol 1e-6) fails on such draws: K = 0 against a reference of 3e-8 round-off (hypothesis
    # seed 24, 4000 examples). Bound: eps_tol of that condition, relative to |S^-1|.
    A, B = scaled_stiffness(K, L), scaled_stiffness(K_ref, L)
    np.testing.assert_allclose(A, B, rtol=0,
                               atol=eps_tol(cond) * np.abs(scaled_stiffness(Si, L)).max())


@pytest.mark.parametrize("seed", range(4))
def test_chain_with_1dof_springs_only(seed):
    """A U-P-S-like chain: one actuator spring and five passive joints (S = k^-1 j j^T is singular,
    the Schur form is undefined). The chain transmits only the force along its leg:
    K = k n n^T with n the actuator's world axis (passive joints meet at the leg's ends)."""
    rng = np.random.default_rng(seed)
    k = float(rng.uniform(1e3, 1e4))
    chain = (ChainBuilder("ups", base=random_rigid(rng, 100.0)).passive(["rz", "ry"])
             .actuator("tx", stiffness=k).passive(["rx", "ry", "rz"]).build(
                 tool=random_rigid(rng, 100.0)))
    x = rng.uniform(-1, 1, chain.n_vars)
    x[chain.actuated] = rng.uniform(300, 600)
    x[chain.theta] = 0.0
    frames, J = jacobian(chain, x)
    n_leg = frames.op_axis[0, 2]               # ops: rz, ry, tx (actuator), rx, ry, rz
    r = frames.op_origin[0, 3] - frames.position[0]  # S centre relative to the tool point
    j = np.concatenate([n_leg, np.cross(r, n_leg)])
    K = chain_stiffness(chain, x[None], 500.0).stiffness[0]
    # rank-one K from a bordered solve with cond ~ |x|^2 / L^2 * cond(J_q) ~ 1e2 here: round-off
    # ~ 100 cond EPS ~ 2e-12 (measured 1e-15); 1e-8 is a loose bound
    assert_stiffness_close(K, k * np.outer(j, j), 500.0, rtol=1e-8)


# == chain-singular postures ========================================================================
@pytest.mark.parametrize("seed", range(4))
def test_collinear_passive_axes(seed):
    """Two passive rz joints on one line (tz offset between them): rank J_q < n. The stiffness is
    finite and equals that of the chain with one joint removed (Rz(a) Tz(d) Rz(b) = Rz(a+b) Tz(d))."""
    rng = np.random.default_rng(seed)
    T0, T1, T2 = (random_rigid(rng) for _ in range(3))
    Ks = random_spring_stiffness(rng)
    d = elementary(2, float(rng.uniform(0.2, 1.0)))
    K1 = float(rng.uniform(1, 5))

    def chain(double):
        b = ChainBuilder("c", base=T0).spring("s", Ks).fixed(T1).passive("rz")
        if double:
            b.fixed(d).passive("rz")
        else:
            b.fixed(d)
        return b.fixed(T2).passive("ry").spring1("tx", K1).build(tool=T0)

    q1, q2, q3 = rng.uniform(-1, 1, 3)
    full, reduced = chain(True), chain(False)
    x_full = np.zeros(full.n_vars)
    x_full[full.passive] = [q1, q2, q3]
    x_red = np.zeros(reduced.n_vars)
    x_red[reduced.passive] = [q1 + q2, q3]
    L = full.length_scale()
    cs = chain_stiffness(full, x_full[None], L)
    assert cs.passive_rank[0] == 2
    assert np.all(np.isfinite(cs.stiffness))
    K_red = chain_stiffness(reduced, x_red[None], L).stiffness[0]
    # the rank-deficient J_q's dropped singular value is round-off (~1e-16, below RANK_TOL =
    # 1e-9); the remaining problem has cond ~ 10-100: round-off ~ 2e-12, 1e-8 is loose
    assert_stiffness_close(cs.stiffness[0], K_red, L, rtol=1e-8)


def test_gimbal_lock_of_a_spherical_joint():
    """S joint [rz, ry, rz] at ry = 0: the two rz axes coincide (rank 2 of 3). Equivalent chain: a
    U joint [rz, ry] at (q1, 0) followed by the constant rotation Rz(q3)."""
    rng = np.random.default_rng(21)
    T0, T1, T2 = (random_rigid(rng) for _ in range(3))
    Ks = random_spring_stiffness(rng)
    q1, q3 = 0.4, -1.1
    sph = (ChainBuilder("s", base=T0).spring("s", Ks).fixed(T1).passive(["rz", "ry", "rz"])
           .fixed(T2).build())
    uni = (ChainBuilder("u", base=T0).spring("s", Ks).fixed(T1).passive(["rz", "ry"])
           .fixed(elementary(5, q3)).fixed(T2).build())
    xs = np.zeros(sph.n_vars)
    xs[sph.passive] = [q1, 0.0, q3]
    xu = np.zeros(uni.n_vars)
    xu[uni.passive] = [q1, 0.0]
    L = sph.length_scale()
    cs = chain_stiffness(sph, xs[None], L)
    assert cs.passive_rank[0] == 2
    # as for the collinear axes: round-off ~ 1e-12, 1e-8 loose; the rank threshold (1e-8 of the
    # largest scaled eigenvalue) sits between round-off zeros and O(1e-2) nonzero ones
    assert_stiffness_close(cs.stiffness[0], chain_stiffness(uni, xu[None], L).stiffness[0], L,
                           rtol=1e-8)
    # away from the lock the S joint frees all three rotations: rank 3 stiffness
    xs[sph.passive[1]] = 0.5
    assert numerical_rank(chain_stiffness(sph, xs[None], L).stiffness[0], L) == 3


# == frame changes ==================================================================================
def expected_after_frame_change(K_A, p_A, R_A, G_, D):
    """Same robot, world frame changed by G (new base = G @ old base) and tool frame moved by D
    (new tool = old tool @ D). The new tool point is p_B = G (p_A + R_A d_D).

    Twists at a point with world-parallel axes: the twist t_A (at p_A, old world coordinates) and
    t_B (at p_B, new coordinates) of the same platform motion are related by t_B = Ad(T_rel) t_A with
    T_rel = Tr(p_B)^-1 G Tr(p_A) (frame at p_A -> old world -> new world -> frame at p_B). The power
    w . t is invariant, so with t_A = Ad(T_rel)^-1 t_B =: Ad(T_rel^-1) t_B,
    K_B = Ad(T_rel^-1)^T K_A Ad(T_rel^-1)."""
    p_B = (G_ @ np.append(p_A + R_A @ D[:3, 3], 1.0))[:3]
    T_rel = rigid(p=-p_B) @ G_ @ rigid(p=p_A)
    A = adjoint(inverse(T_rel))
    return A.T @ K_A @ A, p_B


@HYPOTHESIS
@given(spanning_chains(), st.integers(0, 2**32 - 1))
def test_chain_stiffness_frame_change(data, seed):
    chain, x, _ = data
    rng = np.random.default_rng(seed)
    G_, D = random_rigid(rng, 1.0), random_rigid(rng, 1.0)
    moved = with_frames(Robot("r", (chain,)), base=G_, tool=D).chains[0]
    L = max(1.0, chain.length_scale())
    frames, _ = jacobian(chain, x)
    K_A = chain_stiffness(chain, x[None], L).stiffness[0]
    K_B = chain_stiffness(moved, x[None], L).stiffness[0]
    K_exp, p_B = expected_after_frame_change(K_A, frames.position[0], frames.rotation[0], G_, D)
    # positions: products of O(1)-O(10) transforms, round-off ~ 1e-14; stiffness: the adjoints
    # of offsets |p| < ~10 L-scaled have cond ~ 1e2, times the chains' cond (see above): 1e-7 is
    # the same loose bound as for the length-scale change
    np.testing.assert_allclose(jacobian(moved, x)[0].position[0], p_B, atol=1e-12)
    assert_stiffness_close(K_B, K_exp, L, rtol=1e-7)


def test_tool_offset_by_cross_products():
    """Pure tool offset w (world): the old tool point moves with v_old = v_new + w_ang x (p_old -
    p_new) = v_new + d x w_ang (d = p_new - p_old), so t_old = A t_new and K_new = A^T K_old A."""
    rng = np.random.default_rng(2)
    b = ChainBuilder("c", base=random_rigid(rng)).spring("s", random_spring_stiffness(rng))
    chain = b.fixed(random_rigid(rng)).passive(["rz", "ry"]).build(tool=random_rigid(rng))
    x = np.zeros(chain.n_vars)
    x[chain.passive] = [0.3, -0.2]
    off = rng.normal(size=3)
    moved = with_frames(Robot("r", (chain,)), tool=rigid(p=off)).chains[0]
    f_old, _ = jacobian(chain, x)
    f_new, _ = jacobian(moved, x)
    d = f_new.position[0] - f_old.position[0]
    # O(1) positions, a few products: round-off ~ 1e-15; K: cond ~ 10-100, round-off ~ 1e-12
    np.testing.assert_allclose(d, f_old.rotation[0] @ off, atol=1e-12)
    A = np.zeros((6, 6))
    for k in range(6):
        t = np.eye(6)[k]
        A[:, k] = np.concatenate([t[:3] + np.cross(d, t[3:]), t[3:]])
    L = chain.length_scale()
    K_old = chain_stiffness(chain, x[None], L).stiffness[0]
    K_new = chain_stiffness(moved, x[None], L).stiffness[0]
    assert_stiffness_close(K_new, A.T @ K_old @ A, L, rtol=1e-8)


@pytest.mark.parametrize("which", ["orthoglide", "hexapod"])
@pytest.mark.parametrize("seed", range(2))
def test_manipulator_stiffness_frame_change(which, seed, orthoglide, hexapod):
    robot = {"orthoglide": orthoglide, "hexapod": hexapod}[which]
    rng = np.random.default_rng(seed)
    if which == "orthoglide":
        p_A, r_A = rng.uniform(-60, 60, 3), np.zeros(3)
    else:
        p_A, r_A = np.array([0, 0, 700.0]) + rng.uniform(-40, 40, 3), rng.uniform(-0.1, 0.1, 3)
    R_A = matrix_from_rotvec(r_A)
    G_ = random_rigid(rng, 200.0)
    D = rigid(random_rotation(rng), rng.uniform(-50, 50, 3))
    moved = with_frames(robot, base=G_, tool=D)
    post_A = robot.posture(p_A, r_A)
    res_A = robot.stiffness(post_A)
    K_exp, p_B = expected_after_frame_change(res_A.stiffness, p_A, R_A, G_, D)
    R_B = G_[:3, :3] @ R_A @ D[:3, :3]
    post_B = moved.posture(p_B, rotvec_from_matrix(R_B),
                           initial={c.name: x[0] for c, x in zip(robot.chains, post_A.variables)})
    for chain, xa, xb in zip(robot.chains, post_A.variables, post_B.variables):
        d = xa - xb  # the same joint values solve the moved robot (angles modulo 2 pi)
        d[:, ~chain.var_prismatic] = np.mod(d[:, ~chain.var_prismatic] + np.pi, 2 * np.pi) - np.pi
        # both IKs stop within 1e-10 L of their pose: joint values agree to ~ 2e-10 L (lengths,
        # L ~ 700-800 mm: 1.6e-7 mm) or 2e-10 L / leg ~ 1e-9 rad; atol 1e-7 covers both (the
        # starting values are the solution, so in practice they agree to round-off)
        np.testing.assert_allclose(d, 0.0, atol=1e-7)
    res_B = moved.stiffness(post_B)
    # IK-limited: a relative pose error 1e-10 changes K by ~ 1e-10 times its sensitivity (~ L /
    # leg ~ 1-3), round-off ~ 1e-13 (cond ~ 1e2 adjoints); 1e-7 loose
    assert_stiffness_close(res_B.stiffness, K_exp, robot.length_scale, rtol=1e-7)


# == Gough-Stewart: Gosselin's formula ==============================================================
def hexapod_with_stiffness(ks):
    data = yaml.safe_load(HEXAPOD.read_text())
    data = copy.deepcopy(data)
    for chain, k in zip(data["chains"], ks):
        for el in chain["elements"]:
            if "actuator" in el:
                el["stiffness"] = float(k)
    return robot_from_dict(data, source="6ups-variant")


@pytest.mark.parametrize("seed", range(4))
def test_6ups_matches_gosselin(seed, hexapod):
    rng = np.random.default_rng(seed)
    ks = rng.uniform(0.5e5, 3e5, 6) if seed else np.full(6, 1.5e5)
    robot = hexapod_with_stiffness(ks) if seed else hexapod
    n = 5
    p = np.array([0, 0, 700.0]) + rng.uniform(-60, 60, (n, 3))
    r = rng.uniform(-0.15, 0.15, (n, 3))
    if seed == 0:
        p[0], r[0] = [0, 0, 700.0], 0.0
    res = robot.stiffness(robot.posture(p, r))
    b, a = np.array([ups_geometry(c) for c in robot.chains]).transpose(1, 0, 2)
    for i in range(n):
        K, J, _ = gosselin_stiffness(b, a, ks, p[i], matrix_from_rotvec(r[i]))
        # IK-limited: the legs are solved to a residual <= 1e-10 L, which moves the unit leg
        # wrenches by <~ 2e-10 and K (a sum of k_i j_i j_i^T) by <~ 4e-10 of |K|; round-off is
        # ~ 1e-14 (measured 3e-12 in all): rtol 1e-8 leaves > 20x over the IK bound.
        assert_stiffness_close(res.stiffness[i], K, robot.length_scale, rtol=1e-8)
        # C = K^-1: the same relative error times cond(K_scaled) ~ 60 here, <~ 2.4e-8 |C| (the
        # old atol 1e-9 |C| held only because the IK stops far below its tolerance); rtol 1e-6
        # for the large entries
        C = np.linalg.inv(K)
        np.testing.assert_allclose(res.compliance[i], C, rtol=1e-6, atol=1e-7 * np.abs(C).max())
    assert np.all(res.rank == 6)
    # each chain contributes k_i j_i j_i^T and the manipulator stiffness is their sum: a sum of
    # six terms, round-off ~ 6 EPS |K| (measured 2e-16), 1e-12 = 4500 EPS
    np.testing.assert_allclose(sum(c.stiffness for c in res.chains), res.stiffness,
                               rtol=1e-12, atol=1e-12 * np.abs(res.stiffness).max())


# == manipulator singularities ======================================================================
def test_five_legs_leave_one_twist_free(hexapod):
    """Five U-P-S legs: rank 5, the free twist is the null vector of the 5x6 Gosselin matrix."""
    robot = Robot("5ups", hexapod.chains[:5])
    p, r = np.array([10.0, -20.0, 680.0]), np.array([0.05, -0.02, 0.1])
    post = robot.posture(p, r)
    res = robot.stiffness(post)
    assert res.rank == 5 and res.singular
    b, a = np.array([ups_geometry(c) for c in robot.chains]).transpose(1, 0, 2)
    _, J5, _ = gosselin_stiffness(b, a, np.ones(5), p, matrix_from_rotvec(r))
    # compare in scaled coordinates (twists (v, L w)), where the bounds below hold: unit wrench
    # rows N (5, 6) and their null vector
    scale = twist_scale(robot.length_scale)
    N = J5 / scale
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    sv = np.linalg.svd(N, compute_uv=False)
    cond = sv[0] / sv[-1]                              # 5.9 here
    free = null_space(N)[:, 0]
    dirs = res.unconstrained[0]
    assert dirs.shape == (1, 6)
    free_lib = dirs[0] * scale
    # sin-theta theorem (Davis-Kahan / Wedin): a perturbation dM of a matrix turns the null vector
    # by at most |dM| / gap, the gap being the distance to the next singular value. Two sources:
    # - round-off: the library takes the null vector of G = sum of the chains' constraint
    #   projectors = N^T N, whose gap is sigma_5(N)^2, so |dG| ~ EPS |G| gives EPS cond(N)^2 (x100
    #   for the chain SVDs, the sum of five projectors and eigh: eps_tol);
    # - IK: each leg is solved only to its residual (tolerance 1e-10 L; 3e-13 L measured here), a
    #   pose error delta = residual / L in scaled coordinates, which turns each unit row by <~ 2
    #   delta (leg length ~ L), the five rows together by <~ sqrt(5) 2 delta ~ 5 delta.
    # (The old check, arccos of the cosine < 1e-8, tested whether the cosine rounded to 1.0: the
    # angle, 1.5e-13 on every kernel, is far below arccos's resolution sqrt(2 EPS) = 2.1e-8.)
    delta = post.residual.max() / robot.length_scale
    tol = eps_tol(cond**2) + 5 * cond * delta         # 1.0e-11 here
    assert angle_between_lines(free_lib, free) < tol
    # K has that twist in its null space (same posture, so only round-off): |K_s d_s| / |K_s| is
    # the error of d_s, EPS cond(N)^2 as above
    Ks = scaled_stiffness(res.stiffness, robot.length_scale)
    assert (np.abs(Ks @ (free_lib / np.linalg.norm(free_lib))).max()
            <= eps_tol(cond**2) * np.abs(Ks).max())
    with pytest.raises(SingularStiffnessError, match="rank 5") as exc:
        res.compliance
    assert list(exc.value.rank) == [5]
    assert describe_twist(free / scale) in str(exc.value)   # the free twist in physical units
    masked = res.compliance_masked()
    assert masked.mask.all()


def test_planar_hexapod_batch_with_a_singular_posture(hexapod):
    """Platform in the base plane: all leg wrenches (n_i, r_i x n_i) have n_i in the plane and a
    moment along z, so they span only (fx, fy, mz): rank 3, free twists tz, rx, ry."""
    res = hexapod.stiffness(hexapod.posture([[0, 0, 700.0], [0, 0, 0.0]]))
    np.testing.assert_array_equal(res.rank, [6, 3])
    np.testing.assert_array_equal(res.singular, [False, True])
    assert 0 not in res.unconstrained
    dirs = res.unconstrained[1]
    assert dirs.shape == (3, 6)
    # every direction lies in span{tz, rx, ry} and together they span it. The planar posture is
    # exactly symmetric (z = 0), so the other components are round-off (~ EPS cond, and cut to 0
    # below 1e-12 by the echelon form): 1e-9 is loose. The three unit directions are close to
    # the axes (an echelon basis), so their singular values are ~1: tol 1e-3 separates 3 from 2.
    np.testing.assert_allclose(dirs[:, [0, 1, 5]], 0.0, atol=1e-9)
    assert np.linalg.matrix_rank(dirs[:, [2, 3, 4]], tol=1e-3) == 3
    assert sorted(describe_twist(d) for d in dirs) == ["rx", "ry", "tz"]
    with pytest.raises(SingularStiffnessError, match="flat index 1"):
        res.compliance
    masked = res.compliance_masked()
    assert masked.mask[1].all() and not masked.mask[0].any()
    regular = hexapod.stiffness(hexapod.posture([0, 0, 700.0]))
    # batch-size independent: the same arithmetic for that posture (equal in practice); 1e-12 =
    # 4500 EPS of |C| bounds a different summation order
    np.testing.assert_allclose(masked[0].data, regular.compliance, rtol=1e-12,
                               atol=1e-12 * np.abs(regular.compliance).max())


def test_unreachable_postures_are_refused(orthoglide):
    post = orthoglide.posture([[0, 0, 0], [2000.0, 0, 0]], on_unreachable="mark")
    with pytest.raises(SingularStiffnessError, match="unreachable"):
        orthoglide.stiffness(post)


# == chains that do not span all twists =============================================================
WEAK = {"name": "weak", "elements": [{"actuator": "tx", "stiffness": 1000.0},
                                     {"spring1": "ty", "stiffness": 500.0},
                                     {"passive": ["rx", "ry", "rz"]}]}
GOOD = {"name": "good", "elements": [{"fixed": {"tz": 100.0}},
                                     {"spring": "s"}, {"fixed": {"tz": -100.0}}]}


def test_rigidity_error_at_load_time():
    data = {"format": "pkmstiff/1", "name": "weak robot",
            "springs": {"s": {"stiffness": np.diag([1e3, 1e3, 1e3, 1e7, 1e7, 1e7]).tolist()}},
            "chains": [GOOD, WEAK]}
    with pytest.raises(ChainRigidityError) as exc:
        robot_from_dict(data, source="weak.yaml")
    msg = str(exc.value)
    assert "chain 'weak'" in msg and "weak.yaml" in msg
    assert re.search(r"rigid along: tz\b", msg)
    assert "5 of 6" in msg
    assert exc.value.chain == "weak"
    # the chain's scaled Jacobian at its initial posture has entries 0 and 1 (condition ~1), so its
    # SVD finds the missing axis to round-off (exactly, in practice)
    assert angle_between_lines(exc.value.missing[0], [0, 0, 1, 0, 0, 0]) < eps_tol()


def test_rigidity_error_at_stiffness_time():
    chain = (ChainBuilder("weak").actuator("tx", 1000.0).spring1("ty", 500.0)
             .passive(["rx", "ry", "rz"]).build())
    with pytest.raises(ChainRigidityError, match="chain 'weak'.*rigid along: tz"):
        chain_stiffness(chain, np.zeros((1, chain.n_vars)), 1.0)
    robot = Robot("weak robot", (chain,))
    post = robot.posture([0.5, 0.0, 0.0], [0.1, 0.2, 0.3])
    with pytest.raises(ChainRigidityError, match="chain 'weak'"):
        robot.stiffness(post)
    with pytest.raises(ChainRigidityError):
        manipulator_stiffness(robot, post)


def test_rigidity_error_missing_rotation_off_the_tool_point():
    """Springs tx ty tz rx ry at the origin, tool point at (1, 0, 0): rotations about x and y through
    the origin are (0, e_x) and (-e_z, e_y) at the tool, so with all translations the chain spans
    tx ty tz rx ry and misses rz."""
    b = ChainBuilder("norz")
    for ax in ("tx", "ty", "tz", "rx", "ry"):
        b.spring1(ax, 10.0)
    chain = b.build(tool=elementary(0, 1.0))
    with pytest.raises(ChainRigidityError, match="chain 'norz'.*rigid along: rz") as exc:
        chain_stiffness(chain, np.zeros((1, 5)), 1.0)
    _, J = jacobian(chain, np.zeros(5))
    missing = exc.value.missing
    assert missing.shape == (1, 6)
    # entries 0, +-1 at the zero posture: the appended direction is exact, numpy's default rank
    # tolerance (EPS max(shape) sigma_1) is then far below the smallest singular value (~0.5)
    assert np.linalg.matrix_rank(np.column_stack([J[0], missing[0]])) == 6


def test_rigidity_error_names_every_missing_axis():
    """A single 1-dof spring along x spans tx only: the five other axes are reported, each as a pure
    axis (the null-space basis is not an arbitrary mixture)."""
    chain = ChainBuilder("one").fixed(elementary(0, 2.0)).spring1("tx", 3.0).build()
    with pytest.raises(ChainRigidityError, match="1 of 6") as exc:
        chain_stiffness(chain, np.zeros((1, 1)), 1.0)
    assert "rigid along: ty; tz; rx; ry; rz" in str(exc.value)
    # an axis-aligned chain (entries 0 and 1): its SVD basis and the echelon form are exact up to
    # round-off (cut to 0 below 1e-12)
    np.testing.assert_allclose(np.abs(exc.value.missing), np.eye(6)[1:], atol=1e-12)
