"""Loaded mode: load Hessians, equilibria (dual and direct problems), loaded stiffness, stability.

Independent references: finite differences of the library's own lower-level functions (J^T W, the
equilibrium wrench as a function of the prescribed displacement), closed-form buckling of rigid bars
on rotational springs, and the hand-derived Chen-Kao form of a planar 2R arm.
"""

from pathlib import Path

import numpy as np
import pytest

import pkmstiff
from pkmstiff.errors import ConvergenceError
from pkmstiff.kinematics import forward, jacobian, load_hessian
from pkmstiff.loaded import InstabilityError, chain_loaded_stiffness
from pkmstiff.model import ChainBuilder
from pkmstiff.robot import Robot
from pkmstiff.transforms import elementary, matrix_from_rotvec, rotvec_from_matrix

from helpers import eps_tol


@pytest.fixture(autouse=True)
def _on_every_backend(every_backend):
    """Every test of this module runs on the numba kernels and on the pure-numpy path."""



EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
Q_POINTS = {"Q0": [0.0, 0.0, 0.0], "Q1": [-73.65] * 3, "Q2": [126.35] * 3}
PAPER_DT = np.array([0.5, 0.5, 0.5, 0.0, 0.0, 0.0])


@pytest.fixture(scope="module")
def orthoglide():
    return pkmstiff.load(EXAMPLES / "orthoglide_3puu.yaml")


def random_spd(rng, scale_t=1e4, scale_r=1e7):
    A = rng.normal(size=(6, 6))
    K = A @ A.T + 6 * np.eye(6)
    d = np.sqrt(np.array([scale_t] * 3 + [scale_r] * 3))
    return K * np.outer(d, d) / 10.0


def random_chain(rng, name="c", n_passive=2):
    """A chain with random geometry, two 6-dof springs, an actuator and a few passive joints."""
    b = ChainBuilder(name)
    b.fixed(elementary(3 + rng.integers(3), rng.uniform(-1, 1)) @ elementary(rng.integers(3), 50.0))
    b.actuator(["tx", "ty", "tz", "rx", "ry", "rz"][rng.integers(6)], stiffness=rng.uniform(1e3, 1e4),
               initial=rng.uniform(-0.3, 0.3))
    b.fixed(elementary(0, rng.uniform(40, 120)) @ elementary(4, rng.uniform(-1, 1)))
    b.spring("s1", random_spd(rng))
    axes = ["rx", "ry", "rz", "tx"]
    b.passive(list(rng.choice(axes, size=n_passive, replace=False)),
              initial=list(rng.uniform(-0.5, 0.5, n_passive)))
    b.fixed(elementary(0, rng.uniform(80, 200)) @ elementary(5, rng.uniform(-1, 1)))
    b.spring("s2", random_spd(rng))
    b.fixed(elementary(1, rng.uniform(-30, 30)))
    return b.build()


def fd_load_hessian(chain, x, W, h=1e-6):
    H = np.zeros((len(x), chain.n_vars, chain.n_vars))
    for b in range(chain.n_vars):
        xp, xm = x.copy(), x.copy()
        xp[:, b] += h
        xm[:, b] -= h
        tp = np.einsum("nia,ni->na", jacobian(chain, xp)[1], W)
        tm = np.einsum("nia,ni->na", jacobian(chain, xm)[1], W)
        H[:, :, b] = (tp - tm) / (2 * h)
    return H


# -- second-order kinematics ----------------------------------------------------------------------
@pytest.mark.parametrize("seed", range(8))
def test_load_hessian_matches_finite_differences(seed):
    rng = np.random.default_rng(seed)
    chain = random_chain(rng, n_passive=1 + seed % 3)
    x = rng.normal(size=(3, chain.n_vars)) * 0.3
    W = rng.normal(size=(3, 6)) * np.array([100, 100, 100, 5e3, 5e3, 5e3])
    H = load_hessian(chain, forward(chain, x), W)
    H_fd = fd_load_hessian(chain, x, W)
    # central difference, h = 1e-6 on variables ~ 0.3 (angles) / lengths: truncation h^2 |d3| / 6
    # ~ 1e-13 |H|, cancellation EPS |J^T W| / h ~ 2e-10 |J^T W| with |J^T W| ~ |H| (lever arms
    # ~ 50-300 against O(1) angles): 1e-6 |H| leaves > 1000x; a wrong term is off by O(|H|)
    assert np.abs(H - H_fd).max() <= 1e-6 * np.abs(H).max()


def test_load_hessian_symmetric_for_pure_force_and_asymmetric_with_moment():
    rng = np.random.default_rng(3)
    chain = random_chain(rng)
    x = rng.normal(size=(2, chain.n_vars)) * 0.3
    W = np.array([[10.0, -20.0, 5.0, 0, 0, 0], [0, 0, 0, 1e3, 0, 0]])
    H = load_hessian(chain, forward(chain, x), W)
    scale = np.abs(H).max(axis=(1, 2))
    asym = np.abs(H - np.swapaxes(H, 1, 2)).max(axis=(1, 2)) / scale
    # pure force: symmetric in exact arithmetic, so round-off (a few EPS of |H|; 1e-12 = 4500 EPS);
    # a moment gives an O(1) relative asymmetry, 1e-3 separates the two by 9 decades
    assert asym[0] < 1e-12
    assert asym[1] > 1e-3


def test_load_hessian_of_actuator_and_parallelogram_style_coupled_variables():
    # one variable driving two ops (q, -q) and the actuator op carrying (q_a + theta_a)
    b = ChainBuilder("pa")
    b.actuator("tx", stiffness=5e3)
    b.coupled([("ry", 1.0), elementary(0, 200.0), ("ry", -1.0)], initial=0.3)
    b.spring("s", random_spd(np.random.default_rng(1)))
    b.passive(["rz", "rx"])
    chain = b.build(tool=elementary(0, 20.0))
    rng = np.random.default_rng(5)
    x = rng.normal(size=(2, chain.n_vars)) * 0.4
    W = rng.normal(size=(2, 6)) * 50
    H = load_hessian(chain, forward(chain, x), W)
    # as for the random chains: FD with h = 1e-6, > 1000x margin
    assert np.abs(H - fd_load_hessian(chain, x, W)).max() <= 1e-6 * np.abs(H).max()


# -- closed-form mechanics ------------------------------------------------------------------------
def bar_robot(n_bars, k, L):
    """Rigid bars of length L in series along x, each preceded by a 6-dof spring soft only about z
    (rotational stiffness k; all other directions 1e9 times stiffer, translations measured as
    k / L^2 so the ratio is unit-consistent)."""
    K = np.diag([1e9 * k / L**2] * 3 + [1e9 * k] * 2 + [k])
    b = ChainBuilder("bar")
    for i in range(n_bars):
        b.spring(f"joint{i}", K).fixed(elementary(0, L))
    return Robot("bars", (b.build(),))


@pytest.mark.parametrize("load_ratio", [0.0, 0.3, 0.8, 0.95])
def test_axially_compressed_bar_lateral_stiffness(load_ratio):
    k, L = 2.0e5, 150.0
    robot = bar_robot(1, k, L)
    posture = robot.posture([L, 0.0, 0.0])
    P = load_ratio * k / L
    result = robot.loaded(posture, wrench=[-P, 0, 0, 0, 0, 0], steps=3)
    lateral = 1.0 / result.compliance[1, 1]
    # The axial springs are 1e9 times stiffer than the rotation about z (the closed form takes
    # them as rigid): the model's lateral stiffness differs by ~ 1e-9 relative; the compliance
    # has cond ~ 1e9 (scaled), its round-off on C[1, 1] ~ EPS * 1e9 ~ 2e-7 at worst (measured
    # 1e-9); the equilibrium solve stops at 1e-10 relative. rel 1e-6 bounds all three.
    assert lateral == pytest.approx((k - P * L) / L**2, rel=1e-6)
    assert bool(result.stable)


def test_axially_compressed_bar_reports_instability_beyond_critical_load():
    k, L = 2.0e5, 150.0
    robot = bar_robot(1, k, L)
    posture = robot.posture([L, 0.0, 0.0])
    with pytest.raises(InstabilityError, match="unstable at load step 3") as info:
        robot.loaded(posture, wrench=[-1.4 * k / L, 0, 0, 0, 0, 0], steps=4)
    err = info.value
    # load factors are k / steps, exact in binary for steps = 4 (approx's 1e-6 is only a bound)
    assert err.step == 3 and err.load_factor == pytest.approx(0.75)  # 0.75 * 1.4 = 1.05 > 1
    assert err.eigenvalue < 0
    # the unstable mode is the lateral one up to the 1e-9 coupling of the stiff directions
    assert abs(err.direction[1]) > 0.99  # lateral direction
    assert [s.load_factor for s in err.curve] == pytest.approx([0.25, 0.5, 0.75])
    marked = robot.loaded(posture, wrench=[-1.4 * k / L, 0, 0, 0, 0, 0], steps=4, on_unstable="mark")
    assert not bool(marked.stable)
    assert [bool(s.stable) for s in marked.curve] == [True, True, False, False]


def test_two_bars_in_series_buckle_at_classical_load():
    k, L = 1.0e5, 100.0
    robot = bar_robot(2, k, L)
    posture = robot.posture([2 * L, 0.0, 0.0])
    critical = (3 - np.sqrt(5)) / 2 * k / L
    # +-0.1 % of the critical load moves the smallest eigenvalue by ~ 1e-3 of its scale, far
    # beyond the ~1e-9 model error (stiff directions 1e9 times stiffer) and round-off
    below = robot.loaded(posture, wrench=[-0.999 * critical, 0, 0, 0, 0, 0], on_unstable="mark")
    above = robot.loaded(posture, wrench=[-1.001 * critical, 0, 0, 0, 0, 0], on_unstable="mark")
    assert bool(below.stable) and not bool(above.stable)
    assert below.min_eigenvalue > 0 > above.min_eigenvalue


def planar_2r(k1, k2, L1, L2, a1, a2):
    soft = lambda k: np.diag([1e9 * k / 100.0**2] * 3 + [1e9 * k] * 2 + [k])  # noqa: E731
    b = ChainBuilder("arm")
    b.fixed(elementary(5, a1)).spring("j1", soft(k1)).fixed(elementary(0, L1))
    b.fixed(elementary(5, a2)).spring("j2", soft(k2)).fixed(elementary(0, L2))
    return Robot("2R", (b.build(),))


def test_planar_2r_loaded_compliance_matches_chen_kao_form():
    k1, k2, L1, L2, a1, a2 = 3.0e6, 1.5e6, 250.0, 180.0, 0.4, 0.9
    robot = planar_2r(k1, k2, L1, L2, a1, a2)
    tip = [L1 * np.cos(a1) + L2 * np.cos(a1 + a2), L1 * np.sin(a1) + L2 * np.sin(a1 + a2), 0.0]
    posture = robot.posture(tip, [0, 0, a1 + a2])
    F = np.array([-1500.0, 800.0])
    result = robot.loaded(posture, wrench=[F[0], F[1], 0, 0, 0, 0], steps=2)
    theta = result.chains[0].springs[0]
    t1, t2 = theta[5], theta[11]  # rz of each 6-dof spring
    q1, q12 = a1 + t1, a1 + a2 + t1 + t2
    s1, c1, s12, c12 = np.sin(q1), np.cos(q1), np.sin(q12), np.cos(q12)
    J = np.array([[-L1 * s1 - L2 * s12, -L2 * s12],
                  [L1 * c1 + L2 * c12, L2 * c12],
                  [1.0, 1.0]])
    K = np.diag([k1, k2])
    # equilibrium by hand: K theta = J^T F (in-plane rows); the solver stops at a static
    # residual of 1e-10 |W| and the other spring directions are 1e9 times stiffer (~ 1e-9 model
    # error): rel 1e-8 leaves 10x over both (measured 3e-12)
    assert J[:2].T @ F == pytest.approx(K @ [t1, t2], rel=1e-8)
    KG = np.array([[(-L1 * c1 - L2 * c12) * F[0] + (-L1 * s1 - L2 * s12) * F[1],
                    -L2 * c12 * F[0] - L2 * s12 * F[1]],
                   [-L2 * c12 * F[0] - L2 * s12 * F[1], -L2 * c12 * F[0] - L2 * s12 * F[1]]])
    C_hand = J @ np.linalg.solve(K - KG, J.T)
    inplane = [0, 1, 5]
    C = result.compliance[np.ix_(inplane, inplane)]
    # as above, plus the condition of the 6x6 compliance (cond ~ 1e9 from the stiff directions,
    # which only perturb the in-plane block by ~ 1e-9 relative): 1e-6 bounds it
    assert np.abs(C - C_hand).max() <= 1e-6 * np.abs(C_hand).max()
    # the load really matters here: the geometric term changes the compliance noticeably (by
    # ~ |F| L / k ~ 1e-1 here, 100x the threshold, which is 1000x the accuracy bound above)
    C0 = J @ np.linalg.solve(K, J.T)
    assert np.abs(C_hand - C0).max() > 1e-3 * np.abs(C0).max()


# -- loaded stiffness = derivative of the equilibrium wrench -------------------------------------
def fd_wrench_derivative(robot, posture, displacement, h, **options):
    """dW/d(dt') by central differences, the further twist composed as (p + dp', exp(phi') R)."""
    d = np.asarray(displacement, dtype=float)
    R = matrix_from_rotvec(d[3:])
    K = np.zeros((6, 6))
    for j in range(6):
        W = []
        for sign in (1.0, -1.0):
            e = np.zeros(6)
            e[j] = sign * h[j]
            moved = np.concatenate([d[:3] + e[:3], rotvec_from_matrix(matrix_from_rotvec(e[3:]) @ R)])
            W.append(robot.loaded(posture, displacement=moved, **options).wrench)
        K[:, j] = (W[0] - W[1]) / (2 * h[j])
    return K


@pytest.mark.parametrize("point", list(Q_POINTS))
def test_loaded_stiffness_is_derivative_of_wrench_orthoglide(orthoglide, point):
    posture = orthoglide.posture(Q_POINTS[point])
    result = orthoglide.loaded(posture, displacement=PAPER_DT)
    K_fd = fd_wrench_derivative(orthoglide, posture, PAPER_DT, h=[1e-4] * 3 + [1e-6] * 3)
    D = np.array([1, 1, 1, 300, 300, 300.0])
    err = np.abs((result.stiffness - K_fd) / np.outer(D, D)).max()
    # central differences with h = 1e-4 mm / 1e-6 rad (1e-4 mm and 3e-4 mm scaled): truncation
    # h^2 |d3W| / 6 ~ 1e-9 relative for the curvature scale of the legs (~ 300 mm); the
    # equilibrium solves stop at 1e-10 |W| (with quadratic convergence usually far below),
    # which the difference divides by 2h: ~ 1e-10 |W| / 2e-4 ~ 5e-7 |K| |dt| ~ 2.5e-7 |K| at
    # worst for |dt| = 0.9 mm; 1e-6 |K| covers it (measured errors ~ 1e-9)
    assert err <= 1e-6 * np.abs(result.stiffness / np.outer(D, D)).max()


@pytest.mark.parametrize("seed", range(4))
def test_loaded_stiffness_is_derivative_of_wrench_random_chains(seed):
    rng = np.random.default_rng(100 + seed)
    chain = random_chain(rng, n_passive=seed % 3)
    robot = Robot("random", (chain,))
    frames = forward(chain, chain.initial)
    posture = robot.posture(frames.position[0], rotvec_from_matrix(frames.rotation)[0])
    # a displacement with rotation, large enough that the loaded stiffness differs from the unloaded
    d = np.concatenate([rng.normal(size=3) * 2.0, rng.normal(size=3) * 0.02])
    result = robot.loaded(posture, displacement=d)
    K_fd = fd_wrench_derivative(robot, posture, d, h=[1e-5] * 3 + [1e-7] * 3)
    D = np.array([1, 1, 1, 100, 100, 100.0])
    scale = np.abs(result.stiffness / np.outer(D, D)).max()
    # FD with h = 1e-5 mm / 1e-7 rad (1e-5 scaled): the solver tolerance (1e-10 |W|) over 2h is
    # up to ~ 5e-6 |W| / |dt| ~ 2.5e-6 |K| for |dt| ~ 2 mm; truncation ~ h^2 / r^2 ~ 1e-14:
    # 1e-5 covers the worst case (measured 4e-9)
    assert np.abs((result.stiffness - K_fd) / np.outer(D, D)).max() <= 1e-5 * scale
    # the load changes K by ~ 1e-2 of its scale for these displacements (measured 1.6e-2): 1e-4
    # is 10x above the FD bound and 100x below the effect
    K0 = robot.stiffness(posture).stiffness
    assert np.abs((result.stiffness - K0) / np.outer(D, D)).max() > 1e-4 * scale


# -- solvers --------------------------------------------------------------------------------------
@pytest.mark.parametrize("point", list(Q_POINTS))
def test_newton_and_fixed_point_reach_the_same_equilibrium(orthoglide, point):
    posture = orthoglide.posture(Q_POINTS[point])
    newton = orthoglide.loaded(posture, displacement=PAPER_DT)
    fixed = orthoglide.loaded(posture, displacement=PAPER_DT, method="fixed-point")
    assert newton.method == "newton" and fixed.method == "fixed-point"
    # two solvers, each stopped at 1e-10 L in pose and 1e-10 |W| in statics: the wrench from a
    # pose error of 1e-10 L = 6.6e-8 mm over the 0.9 mm displacement is ~ 7e-8 |W| at worst;
    # the variables (lengths in mm, angles in rad) move by ~ 6.6e-8 mm / ~ 1e-10 rad: 1e-7 covers
    # both (measured 3e-9)
    assert np.abs(newton.wrench - fixed.wrench).max() <= 1e-7 * np.abs(newton.wrench).max()
    for a, b in zip(newton.chains, fixed.chains):
        assert np.allclose(a.variables, b.variables, rtol=0, atol=1e-7)
    assert int(newton.iterations) <= 5


def test_zero_load_gives_back_unloaded_stiffness(orthoglide):
    posture = orthoglide.posture([[0.0, 0, 0], [-73.65] * 3, [126.35, 50.0, -20.0]])
    unloaded = orthoglide.stiffness(posture).stiffness
    for kwargs in ({"displacement": np.zeros(6)}, {"wrench": np.zeros(6)}):
        loaded = orthoglide.loaded(posture, **kwargs)
        assert np.all(loaded.wrench == 0.0)
        assert np.all(loaded.displacement == 0.0)
        # no load: no solve, the same posture and two formulas for K (eq. 21 with W = 0 and the
        # bordered system): round-off EPS cond(K_scaled), cond ~ 5e3 here: ~ 1e-12 normwise
        # (atol 1e-12 |K|; measured 1e-13), rtol 1e-11 for the large entries
        for i in range(3):
            assert np.allclose(loaded.stiffness[i], unloaded[i], rtol=1e-11,
                               atol=1e-12 * np.abs(unloaded[i]).max())


def test_chain_loaded_stiffness_without_load_equals_bordered_system(orthoglide):
    posture = orthoglide.posture([30.0, -40.0, 10.0])
    unloaded = orthoglide.stiffness(posture)
    for chain, x, cs in zip(orthoglide.chains, posture.variables, unloaded.chains):
        K = chain_loaded_stiffness(chain, x, np.zeros((1, 6)), orthoglide.length_scale)
        # as above: round-off of two formulas, EPS cond ~ 1e-12 (measured 5e-15 |K|)
        assert np.allclose(K, cs.stiffness, rtol=1e-11, atol=1e-12 * np.abs(cs.stiffness).max())


def test_prescribed_wrench_inverts_prescribed_displacement(orthoglide):
    posture = orthoglide.posture([[-73.65] * 3, [126.35] * 3])
    d = np.array([[0.3, -0.2, 0.4, 1e-4, 0.0, -2e-4], PAPER_DT])
    forward_ = orthoglide.loaded(posture, displacement=d)
    back = orthoglide.loaded(posture, wrench=forward_.wrench, steps=3)
    # the direct solve stops at 1e-10 of the load (wrench error, scaled) or once its pose
    # correction is below 1e-10 L = 6.6e-8 mm: displacements agree to ~ 1e-10 L plus the
    # dual solve's own 1e-10 (atol 1e-8 mm, 1e-8 rad: measured 2e-12); the wrench is matched to
    # 1e-10 of its size by construction (rtol 1e-9 with 1e-9 N for zero entries)
    assert np.allclose(back.displacement, d, rtol=0, atol=1e-8)
    assert np.allclose(back.wrench, forward_.wrench, rtol=1e-9, atol=1e-9)
    assert [s.load_factor for s in back.curve] == pytest.approx([1 / 3, 2 / 3, 1.0])
    # the curve's wrenches are the load factor times the applied wrench, each step solved to
    # 1e-10 of its load: 1e-8 leaves 100x
    D = np.array([1, 1, 1, 500.0, 500.0, 500.0])  # compare moments as forces at ~the robot size
    for s in back.curve:
        error = np.abs((s.wrench - s.load_factor * forward_.wrench) / D).max()
        assert error <= 1e-8 * np.abs(forward_.wrench / D).max()


def test_load_steps_do_not_change_the_final_equilibrium(orthoglide):
    posture = orthoglide.posture([126.35] * 3)
    W = [3000.0, -1000.0, 2000.0, 0.0, 5e4, 0.0]
    one = orthoglide.loaded(posture, wrench=W, steps=1)
    five = orthoglide.loaded(posture, wrench=W, steps=5)
    # the same equilibrium solved to 1e-10 of the load (wrench) and of L (pose) along two
    # paths: displacements within ~ 2e-10 L / |dt| ~ 1e-9 relative (|dt| ~ 0.1 L here at most):
    # 1e-8 leaves 10x
    assert np.abs(one.displacement - five.displacement).max() <= 1e-8 * np.abs(one.displacement).max()


def test_nonconvergence_reports_iterations_and_residual(orthoglide):
    posture = orthoglide.posture([126.35] * 3)
    with pytest.raises(ConvergenceError, match=r"did not converge.*residual .* after 1 iterations"):
        orthoglide.loaded(posture, displacement=PAPER_DT, method="fixed-point", max_iter=1)


def test_bad_arguments(orthoglide):
    posture = orthoglide.posture([0.0, 0, 0])
    with pytest.raises(ValueError, match="exactly one of displacement or wrench"):
        orthoglide.loaded(posture)
    with pytest.raises(ValueError, match="method must be one of"):
        orthoglide.loaded(posture, displacement=PAPER_DT, method="bfgs")
    with pytest.raises(ValueError, match=r"shape \(6,\)"):
        orthoglide.loaded(posture, displacement=[1.0, 2.0])
    with pytest.raises(ValueError, match="finite"):
        orthoglide.loaded(posture, wrench=[np.nan, 0, 0, 0, 0, 0])


# -- the paper's experiment (physics, not the paper's numbers) -------------------------------------
@pytest.mark.parametrize("point", list(Q_POINTS))
def test_paper_experiment_wrench_is_integral_of_loaded_stiffness(orthoglide, point):
    """W(dt) = integral of K^F along the straight path s * dt, s in [0, 1] (rotation stays zero,
    so the twist along the path is dt ds). Simpson's rule on 5 points is far more accurate than
    the first-order difference between unloaded and loaded stiffness."""
    posture = orthoglide.posture(Q_POINTS[point])
    s = np.linspace(0, 1, 5)
    Ks = [orthoglide.loaded(posture, displacement=si * PAPER_DT).stiffness for si in s]
    h = s[1] - s[0]
    integral = h / 3 * (Ks[0] + 4 * Ks[1] + 2 * Ks[2] + 4 * Ks[3] + Ks[4]) @ PAPER_DT
    W = orthoglide.loaded(posture, displacement=PAPER_DT).wrench
    # Simpson's rule with h = 1/4 on a smooth W(s): error h^4 / 180 |W''''| ~ 2e-5 |W| if the
    # fourth derivative is of the order of |W| (W varies on the scale of the 0.9 mm path against
    # legs of ~ 300 mm, so less: measured 3.4e-7); 1e-4 is the quadrature bound, not round-off
    assert np.abs(integral - W).max() <= 1e-4 * np.abs(W).max()
    # unloaded linear prediction is only first-order right
    K0 = Ks[0] @ PAPER_DT
    assert np.abs(K0 - W).max() > np.abs(integral - W).max()


@pytest.mark.parametrize("point", list(Q_POINTS))
def test_paper_experiment_respects_cyclic_symmetry(orthoglide, point):
    posture = orthoglide.posture(Q_POINTS[point])
    result = orthoglide.loaded(posture, displacement=PAPER_DT)
    W = result.wrench
    # the three chains are exact cyclic copies and the load is symmetric, so each chain runs the
    # same Newton iterations up to round-off and stops at the same iterate: forces agree to
    # EPS cond ~ 1e-12 relative (rtol 1e-9); the moments are round-off-sized (EPS x forces
    # ~ 1e3 N x 300 mm arms ~ 1e-10 N mm; measured <= 1.5e-9): atol 1e-6 N mm
    assert np.allclose(W[:3], W[0], rtol=1e-9) and np.allclose(W[3:], W[3], rtol=1e-6, atol=1e-6)
    P = np.zeros((6, 6))  # x -> y -> z -> x on translations and rotations
    for i, j in ((1, 0), (2, 1), (0, 2)):
        P[i, j] = P[3 + i, 3 + j] = 1.0
    K = result.stiffness
    # as for the wrench: round-off of symmetric computations, EPS cond(K) ~ 1e-12 (measured
    # ~ 1e-14 |K|); 1e-8 is loose
    assert np.allclose(P @ K @ P.T, K, rtol=1e-8, atol=1e-8 * np.abs(K).max())
    assert bool(result.stable)


def test_serial_direct_problem_newton_and_fixed_point_agree():
    robot = planar_2r(3.0e6, 1.5e6, 250.0, 180.0, 0.4, 0.9)
    tip = robot.chains[0]
    frames = forward(tip, tip.initial)
    posture = robot.posture(frames.position[0], rotvec_from_matrix(frames.rotation)[0])
    W = [-1500.0, 800.0, 0, 0, 0, 0]
    a = robot.loaded(posture, wrench=W, steps=2)
    b = robot.loaded(posture, wrench=W, steps=2, method="fixed-point")
    # two solvers stopped at 1e-10 of the load: the displacement (93 mm, 0.38 rad) moves by
    # 1e-10 |W| times the compliance, ~ 1e-10 x 93 mm ~ 1e-8 mm, plus the 1e9-stiff directions'
    # ~ 1e-9 relative coupling: atol 1e-6 (measured 4e-8)
    assert np.allclose(a.displacement, b.displacement, rtol=0, atol=1e-6)  # 93 mm, 0.38 rad here
    # the wrench of a serial robot is the applied load itself (the tool carries it): round-off
    # of the 1e3 N entries, ~ 1e-13 N (atol 1e-9 N)
    assert np.allclose(a.wrench, W, rtol=0, atol=1e-9)  # a serial robot carries the load exactly
    # and the displacement is consistent with the dual problem: prescribing it gives the wrench
    # back. The joints' other directions are 1e9 times stiffer (the model's "rigid"), so the
    # round-off of the prescribed pose (EPS relative) shows as EPS x 1e9 ~ 2e-7 of the wrench
    # (times a few stages): measured 6.4e-7 with OpenBLAS' Haswell kernels but 3.0e-6 with its
    # Sandybridge/Prescott ones, 0.3 of the old bound 1e-5. eps_tol(1e9) = 2.2e-5 is that round-off
    # with the suite's factor 100.
    back = robot.loaded(posture, displacement=a.displacement)
    D = np.array([1, 1, 1, 430.0, 430.0, 430.0])
    assert np.abs((back.wrench - W) / D).max() <= eps_tol(1e9) * np.abs(np.array(W) / D).max()


def test_batch_composition_does_not_change_a_bit(orthoglide):
    """Each posture's loaded result is computed on its own: the same bits alone or in a batch."""
    rng = np.random.default_rng(1)
    points = rng.uniform(-70, 120, (5, 3))
    posture = orthoglide.posture(points)
    W = [3000.0, -1000.0, 2000.0, 0.0, 5e4, 0.0]
    for kwargs in ({"wrench": W, "steps": 2}, {"displacement": PAPER_DT}):
        batch = orthoglide.loaded(posture, **kwargs)
        for i, p in enumerate(points):
            alone = orthoglide.loaded(orthoglide.posture(p), **kwargs)
            assert np.array_equal(batch.displacement[i], alone.displacement)
            assert np.array_equal(batch.stiffness[i], alone.stiffness)


def test_a_halved_load_step_leaves_the_other_postures_alone(orthoglide, monkeypatch):
    """Load-step halving is per posture: when one posture's increment fails (simulated here), it
    alone takes two half steps; the other postures keep every bit of their results, the nominal
    curve is unchanged in shape, and the halved posture reaches the same equilibrium."""
    from pkmstiff import loaded

    posture = orthoglide.posture([[0.0, 0.0, 0.0], [40.0, -30.0, 60.0]])
    W = [3000.0, -1000.0, 2000.0, 0.0, 5e4, 0.0]
    plain = orthoglide.loaded(posture, wrench=W, steps=2)
    real, calls = loaded._platform_newton, []

    def fail_first_posture_once(robot, solved, p, R, target, *args, **kwargs):
        out = real(robot, solved, p, R, target, *args, **kwargs)
        calls.append(len(p))
        if len(calls) == 1:
            out[3][0] = False
        return out

    monkeypatch.setattr(loaded, "_platform_newton", fail_first_posture_once)
    halved = orthoglide.loaded(posture, wrench=W, steps=2)
    # posture 0 retries alone with half increments (and keeps them): 0.25, 0.5 | 0.75, 1.0
    assert calls == [2, 1, 1, 2, 1]
    assert np.array_equal(halved.displacement[1], plain.displacement[1])
    assert np.array_equal(halved.stiffness[1], plain.stiffness[1])
    assert [s.load_factor for s in halved.curve] == [0.5, 1.0]
    D = np.array([1, 1, 1, 430.0, 430.0, 430.0])
    scale = np.abs(plain.displacement[0] / D).max()
    # the same equilibrium along two load paths, each solved to 1e-10: as for steps=1 vs 5
    assert np.abs((halved.displacement[0] - plain.displacement[0]) / D).max() <= 1e-8 * scale
    alone = orthoglide.loaded(posture.select([1]), wrench=W, steps=2)
    assert np.array_equal(alone.displacement[0], plain.displacement[1])
