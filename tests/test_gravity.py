"""Gravity in the loaded mode (issue 15): the dead loads of the chains' masses and of the payload.

Checked against independent truth: finite differences of the library's own lower-level functions
(the potential energy for the generalized forces, the generalized forces for their Hessian, the
forward kinematics of the mass points for the statics at the equilibrium reached, the loaded
solve's wrench for K^F), a stationary point of the total potential energy found by scipy from its finite differences, the closed form
of an inverted pendulum (stiffness k - m g L, unstable beyond), and the payload applied by hand
as the wrench of its weight at the platform.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import pkmstiff
from pkmstiff import ChainBuilder, Robot, gravity as gr
from pkmstiff.errors import InputError, InstabilityError
from pkmstiff.kinematics import forward, jacobian, op_frames
from pkmstiff.model import PointMass

EPS = np.finfo(float).eps
G = np.array([0.0, 0.0, -9.81])


def T(t=(0, 0, 0), rv=(0, 0, 0)):
    M = np.eye(4)
    M[:3, :3] = Rotation.from_rotvec(rv).as_matrix()
    M[:3, 3] = t
    return M


def arm(payload=None, scale=1.0):
    """A 6R arm (mm, N, kg) with a mass on every link; ``scale`` multiplies its joint
    stiffnesses."""
    b = (ChainBuilder("arm").actuator("rz", 5e6 * scale).fixed(T([0, 0, 300])).mass(8, [0, 0, -100])
         .actuator("ry", 3e6 * scale).fixed(T([500, 0, 0])).mass(6, [-250, 0, 20])
         .actuator("ry", 1e6 * scale).fixed(T([400, 0, 0])).mass(3, [-200, 10, 0])
         .actuator("rx", 4e5 * scale).actuator("ry", 4e5 * scale).fixed(T([0, 0, 50]))
         .mass(1, [0, 3, -10]).actuator("rz", 3e5 * scale).fixed(T([0, 0, 80])))
    return Robot(name="arm", chains=(b.build(),), payload=payload)


Q_ARM = [0.3, -0.4, 0.7, 0.2, 0.5, 0.1]


def orthoglide_with_masses(payload=None, leg_mass=2.5):
    """The example 3-PUU with a mass after each 6-dof spring of each leg (the foot's and the
    leg's body), rebuilt from its chains' recipes."""
    base = pkmstiff.load("examples/orthoglide_3puu.yaml")
    chains = []
    for c in base.chains:
        b0, calls, tool = c.recipe
        b = ChainBuilder(c.name, b0)
        for method, args, kwargs in calls:
            getattr(b, method)(*args, **kwargs)
            if method == "spring":
                b.mass(leg_mass, [-40.0, 3.0, 5.0])
        chains.append(b.build(tool=tool))
    return Robot(name="3puu", chains=tuple(chains), payload=payload)


def left_rotated(d0, e):
    """The displacement whose pose is the small twist e (world frame, rotation on the left)
    applied to the pose of displacement d0: K^F's own coordinates."""
    out = d0 + e
    out[3:] = (Rotation.from_rotvec(e[3:]) * Rotation.from_rotvec(d0[3:])).as_rotvec()
    return out


def fd_stiffness(robot, posture, d0, h, **load):
    K = np.empty((6, 6))
    for j in range(6):
        e = np.zeros(6)
        e[j] = h
        Wp = robot.loaded(posture, displacement=left_rotated(d0, e), **load).wrench.ravel()
        Wm = robot.loaded(posture, displacement=left_rotated(d0, -e), **load).wrench.ravel()
        K[:, j] = (Wp - Wm) / (2 * h)
    return K


# -- the generalized forces and their Hessian -------------------------------------------------------

def test_generalized_gravity_is_minus_the_gradient_of_the_potential_and_h_its_derivative():
    b = (ChainBuilder("c").actuator("rz", 1e5).fixed(T([0, 0, 100], [0.1, 0.2, 0]))
         .mass(2.0, [10, 5, 3]).passive(["ry", "rx"]).fixed(T([300, 0, 0], [0, 0.3, 0.1]))
         .mass(3.0, [-150, 2, 1]).spring("s", np.eye(6) * 1e4).actuator("tx", 1e4)
         .mass(1.5, [1, 2, 3]).coupled([("ry", 1.0), T([80, 0, 0]), ("ry", -1.0)])
         .mass(0.7, [4, 0, 1])
         .passive("rz").fixed(T([50, 10, 0], [0.2, 0, 0])))
    chain = b.build()
    robot = Robot(name="r", chains=(chain,))
    load = gr.dead_loads(robot, [0.3, -0.5, -9.81])[0]
    x = np.random.default_rng(0).normal(size=(4, chain.n_vars)) * 0.3
    g, H = gr.generalized_gravity(chain, x, load)
    h = 1e-6  # central differences: error ~ h^2 * third derivative (lengths ~ 1e3) ~ 1e-9 relative
    g_fd, H_fd = np.empty_like(g), np.empty_like(H)
    for v in range(chain.n_vars):
        e = np.zeros(chain.n_vars)
        e[v] = h
        g_fd[:, v] = -(gr.potential_energy(chain, x + e, load)
                       - gr.potential_energy(chain, x - e, load)) / (2 * h)
        H_fd[:, :, v] = (gr.generalized_gravity(chain, x + e, load)[0]
                         - gr.generalized_gravity(chain, x - e, load)[0]) / (2 * h)
    # FD truncation ~h^2 |V'''| plus round-off eps |V| / h (|V| ~ 1e5 N mm): ~1e-9 of the scale
    assert np.abs(g - g_fd).max() <= 1e-7 * np.abs(g).max()
    assert np.abs(H - H_fd).max() <= 1e-7 * np.abs(H).max()
    assert np.abs(H - np.swapaxes(H, 1, 2)).max() <= 1e3 * EPS * np.abs(H).max()  # sums of ~1e2 terms
    sub = chain.passive
    g_s, H_s = gr.generalized_gravity(chain, x, load, sub)
    np.testing.assert_array_equal(g_s, g[:, sub])
    np.testing.assert_allclose(H_s, H[:, sub][:, :, sub], rtol=0, atol=1e3 * EPS * np.abs(H).max())


def test_mass_points_move_with_their_op_frames():
    """A mass's centre is the frame A_k (op_frames) times its point; one placed after a fixed
    transform sits where that transform leads."""
    chain = (ChainBuilder("c").actuator("rz", 1e5).fixed(T([100, 0, 0], [0, 0, 0.5]))
             .mass(2.0, [10, 20, 30]).actuator("tz", 1e5).build())
    robot = Robot(name="r", chains=(chain,))
    load = gr.dead_loads(robot, G)[0]
    x = np.array([[0.4, 0.01, 3.0, 0.002]])
    c, _ = gr.mass_positions(chain, x, load)
    R, p = op_frames(chain, x)
    T01 = T([100, 0, 0], [0, 0, 0.5])
    expected = p[0, 0] + R[0, 0] @ (T01[:3, :3] @ [10, 20, 30] + T01[:3, 3])
    np.testing.assert_allclose(c[0, 0], expected, rtol=0, atol=100 * EPS * 200)
    assert chain.masses[0].after_op == 0
    assert gr.total_mass(robot) == 2.0


# -- serial arm --------------------------------------------------------------------------------------

@pytest.mark.parametrize("payload", [None, PointMass("payload", 5.0, -1, (10.0, 0.0, 30.0), -1)])
def test_serial_gravity_equilibrium_is_the_minimum_of_the_potential_energy(payload):
    robot = arm(payload)
    posture = robot.posture(actuated=Q_ARM)
    result = robot.loaded(posture, gravity=G)
    chain = robot.chains[0]
    x0, th, K = posture.variables[0][0], chain.theta, chain.spring_stiffness
    load = gr.dead_loads(robot, G)[0]

    def energy(t):
        x = x0.copy()
        x[th] = t
        return 0.5 * t @ K @ t + gr.potential_energy(chain, x[None], load)[0]

    h = 1e-6

    def gradient(t):  # central differences of the energy: no use of the analytic g(x)
        return np.array([(energy(t + h * e) - energy(t - h * e)) / (2 * h)
                         for e in np.eye(len(t))])

    theta = result.chains[0].variables[0][th]
    torques = np.abs(K @ theta).max()       # ~4e4 N mm
    # the FD gradient's error: eps |V| / h (|V| ~ 2e5 N mm) + h^2 |V'''| ~ 1e-4 N mm; pkmstiff's
    # tolerance (1e-10 of the load) is far below: the gradient vanishes to ~1e-4 / 4e4 ~ 3e-9
    assert np.abs(gradient(theta)).max() <= 1e-7 * torques
    # and it is a minimum: the energy rises along every direction (a step of 1e-4 rad, a rise of
    # k 1e-8 / 2 >= 1.5e-3 N mm, far above the energy's round-off ~ 2e5 eps)
    for e in np.eye(len(th)):
        assert energy(theta + 1e-4 * e) > energy(theta) < energy(theta - 1e-4 * e)
    assert result.gravity.tolist() == G.tolist()
    np.testing.assert_array_equal(result.wrench, np.zeros(6))  # gravity alone: no other load


def linear_and_loaded(scale):
    """theta = K^-1 g(q) of the unloaded posture, and the loaded solve's springs and tool
    deflection, for the arm with its joints ``scale`` times stiffer."""
    robot = arm(scale=scale)
    posture = robot.posture(actuated=Q_ARM)
    chain = robot.chains[0]
    x0 = posture.variables[0]
    g, _ = gr.generalized_gravity(chain, x0, gr.dead_loads(robot, G)[0], chain.theta)
    theta_lin = np.linalg.solve(chain.spring_stiffness, g[0])
    _, J = jacobian(chain, x0)
    result = robot.loaded(posture, gravity=G)
    return (theta_lin, J[0][:, chain.theta] @ theta_lin, result.chains[0].variables[0][chain.theta],
            result.displacement.ravel())


def test_serial_gravity_deflection_tends_to_j_k_inverse_g_with_stiff_joints():
    """The linear limit: the springs' deflection -> K^-1 g(q) (Pinocchio's sign: -K^-1 tau_g) and
    the tool's -> J_theta K^-1 g, with an error of second order in the deflection: its relative
    size falls 10x per 10x stiffer joints, and is below 1e-8 with joints 1e7 times stiffer
    (deflections ~1e-9 rad)."""
    errors = []
    for scale in (1e1, 1e2, 1e3):
        lin, _, theta, _ = linear_and_loaded(scale)
        errors.append(np.abs(theta - lin).max() / np.abs(lin).max())
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert np.all((ratios > 7) & (ratios < 14)), ratios     # first order in 1/scale: ~10
    lin, deflection, theta, d = linear_and_loaded(1e7)
    assert np.abs(theta - lin).max() <= 1e-8 * np.abs(lin).max()   # 2nd order in ~1e-9 rad
    # the tool deflection is a difference of positions ~1e3 mm: round-off ~1e3 eps = 2e-13 mm
    # absolute, next to a deflection ~1e-6 mm
    np.testing.assert_allclose(d, deflection, rtol=0,
                               atol=1e-8 * np.abs(deflection).max() + 1e4 * EPS * 1e3)


@pytest.mark.parametrize("payload", [None, PointMass("payload", 5.0, -1, (10.0, 0.0, 30.0), -1)])
def test_serial_loaded_stiffness_under_gravity_is_the_derivative_of_the_wrench(payload):
    robot = arm(payload)
    posture = robot.posture(actuated=Q_ARM)
    result = robot.loaded(posture, gravity=G)
    d0 = result.displacement.ravel()
    K_fd = fd_stiffness(robot, posture, d0, 1e-4, gravity=G)
    K = result.stiffness.reshape(6, 6)
    # central differences: h^2 times the third derivative of the wrench (relative ~ (h/L)^2 with
    # L ~ 1e3 mm: 1e-14) plus the solves' tolerance 1e-10 relative over 2h: ~1e-7 of K
    assert np.abs(K - K_fd).max() <= 1e-6 * np.abs(K).max()
    np.testing.assert_allclose(result.compliance, np.linalg.inv(K), rtol=0,
                               atol=1e-8 * np.abs(result.compliance).max())  # cond(K) 6e5 x eps


def test_wrench_and_gravity_together_and_the_two_problems_agree():
    robot = arm(PointMass("payload", 5.0, -1, (10.0, 0.0, 30.0), -1))
    posture = robot.posture(actuated=Q_ARM)
    w = np.array([100.0, -50.0, 200.0, 1e3, -2e4, 5e3])
    direct = robot.loaded(posture, gravity=G, wrench=w, steps=3)
    dual = robot.loaded(posture, gravity=G, displacement=direct.displacement)
    # the dual problem at the pose the direct one reached gives back its wrench to the solves'
    # tolerance (1e-10 of the load, times the conditioning of K^F ~ 1e2)
    np.testing.assert_allclose(dual.wrench, w, rtol=0, atol=1e-7 * np.abs(w).max())
    assert direct.curve[-1].load_factor == 1.0


# -- closed form: an inverted pendulum ---------------------------------------------------------------

def pendulum(k, m, L, stiff=1e6):
    """A mass m at height L above a rotary joint about y of stiffness k (N mm/rad); the other five
    directions held by very stiff springs at the base; the tool at the mass."""
    b = (ChainBuilder("p").actuator("tx", stiff).actuator("ty", stiff).actuator("tz", stiff)
         .actuator("rx", stiff * L**2).actuator("rz", stiff * L**2).actuator("ry", k)
         .fixed(T([0, 0, L])).mass(m))
    return Robot(name="pendulum", chains=(b.build(),))


@pytest.mark.parametrize("k_over_mgl", [3.0, 1.5])
def test_inverted_pendulum_stiffness_is_k_minus_m_g_l(k_over_mgl):
    m, L = 10.0, 500.0
    mgl = m * 9.81 * L
    robot = pendulum(k_over_mgl * mgl, m, L)
    posture = robot.posture(actuated=[0.0] * 6)
    result = robot.loaded(posture, gravity=G)   # upright: no deflection, the weight along the axis
    C = result.compliance.reshape(6, 6)
    k_eff = (k_over_mgl - 1.0) * mgl
    # closed form: the rotation about y only through the joint, the x translation L times it plus
    # the base's tx spring; the springs' scaled stiffnesses span ~1e7 (1e6 N/mm against
    # k_eff / L^2 ~ 0.1): the compliance to ~1e7 eps ~ 2e-9 relative
    np.testing.assert_allclose(C[4, 4], 1.0 / k_eff, rtol=1e-8)        # ~1e7 eps (above)
    np.testing.assert_allclose(C[0, 0], L**2 / k_eff + 1e-6, rtol=1e-8)
    assert bool(result.stable)


def test_inverted_pendulum_beyond_m_g_l_is_unstable():
    m, L = 10.0, 500.0
    mgl = m * 9.81 * L
    robot = pendulum(0.8 * mgl, m, L)
    posture = robot.posture(actuated=[0.0] * 6)
    marked = robot.loaded(posture, gravity=G, on_unstable="mark")
    assert not bool(marked.stable) and float(marked.min_eigenvalue) < 0.0
    # held at its pose by a support that carries its weight (a prescribed displacement), the
    # support's force cancels the weight at the same point: no geometric stiffness is left
    held = robot.loaded(posture, gravity=G, displacement=np.zeros(6))
    assert bool(held.stable)
    np.testing.assert_allclose(held.wrench.ravel(), [0, 0, m * 9.81, 0, 0, 0], rtol=0,
                               atol=1e-9 * m * 9.81)  # solved to 1e-10 of the weight
    with pytest.raises(InstabilityError):
        robot.loaded(posture, gravity=G)


# -- parallel robot ----------------------------------------------------------------------------------

def test_parallel_equilibrium_under_gravity_satisfies_the_statics_with_fd_point_jacobians():
    """At the equilibrium reached, each chain's statics J^T W + sum_m J_m^T F_m = K theta (springs)
    and = 0 (passive joints) hold with the mass points' Jacobians J_m taken by finite differences
    of the forward kinematics (the point forces applied by hand), and every chain's tool frame is
    at the platform pose reached."""
    robot = orthoglide_with_masses(PointMass("payload", 4.0, -1, (5.0, -3.0, 40.0), -1))
    posture = robot.posture([10.0, -20.0, 30.0])
    g = 10 * G   # weights of ~100 N: a visible deflection
    result = robot.loaded(posture, gravity=g)
    assert bool(result.stable)
    d = result.displacement.ravel()
    assert np.abs(d[:3]).max() > 1e-2
    p_pl = posture.position[0] + d[:3]
    R_pl = Rotation.from_rotvec(d[3:]).as_matrix() @ Rotation.from_rotvec(posture.rotation[0]).as_matrix()
    h = 1e-6  # central differences of positions ~1e3 mm: error ~ h^2 * 1e3 + eps * 1e3 / h ~ 1e-10
    for i, c in enumerate(result.chains):
        chain, x, W = c.chain, c.variables[0], c.wrench[0]
        frames = forward(chain, x[None])
        np.testing.assert_allclose(frames.position[0], p_pl, rtol=0, atol=1e-9 * 1e3)
        np.testing.assert_allclose(frames.rotation[0], R_pl, rtol=0, atol=1e-9)
        masses = [m for m in gr.chain_masses(robot, i) if m.after_op >= 0]

        def points(xv):
            Rk, pk = op_frames(chain, xv[None])
            return np.array([pk[0, m.after_op] + Rk[0, m.after_op] @ np.array(m.point)
                             for m in masses])

        gen = np.zeros(chain.n_vars)
        for v in range(chain.n_vars):
            e = np.zeros(chain.n_vars)
            e[v] = h
            dc = (points(x + e) - points(x - e)) / (2 * h)
            gen[v] = sum(dc[j] @ (m.mass * g) for j, m in enumerate(masses))
        _, J = jacobian(chain, x[None])
        statics = J[0].T @ W + gen
        springs = chain.spring_stiffness @ x[chain.theta]
        scale = np.abs(springs).max()
        np.testing.assert_allclose(statics[chain.theta], springs, rtol=0, atol=1e-6 * scale)
        np.testing.assert_allclose(statics[chain.passive], 0.0, atol=1e-6 * scale)
    # gravity alone: no other load on the platform
    np.testing.assert_allclose(result.wrench.ravel(), 0.0, atol=1e-8 * np.abs(g).max() * 10)


def test_parallel_loaded_stiffness_under_gravity_is_the_derivative_of_the_wrench():
    robot = orthoglide_with_masses(PointMass("payload", 4.0, -1, (5.0, -3.0, 40.0), -1))
    posture = robot.posture([10.0, -20.0, 30.0])
    g = 10 * G
    result = robot.loaded(posture, gravity=g)
    K = result.stiffness.reshape(6, 6)
    K_fd = fd_stiffness(robot, posture, result.displacement.ravel(), 1e-5, gravity=g)
    # central differences (h = 1e-5 mm, wrench ~ K h ~ 1e-1 N): the solves' tolerance (1e-10 of
    # the weights ~ 1e2 N) over 2h is 1e-3 N/mm, ~1e-7 of K's entries (~1e4 N/mm)
    assert np.abs(K - K_fd).max() <= 1e-6 * np.abs(K).max()


def test_a_payload_is_its_weight_applied_by_hand_at_the_platform():
    """At a prescribed displacement, the wrench the platform needs besides a payload's weight is
    the wrench without gravity minus the weight's wrench (F, r x F), r the payload's centre
    relative to the tool point at the displaced pose; the chains' equilibria are the same."""
    com = np.array([5.0, -3.0, 40.0])
    base = pkmstiff.load("examples/orthoglide_3puu.yaml")
    robot = Robot(name="p", chains=base.chains, payload=PointMass("payload", 4.0, -1, tuple(com), -1))
    posture = robot.posture([10.0, -20.0, 30.0])
    d = np.array([0.3, -0.2, 0.5, 0.0, 0.0, 0.0])
    g = 100 * G
    with_g = robot.loaded(posture, displacement=d, gravity=g)
    without = robot.loaded(posture, displacement=d)
    R = Rotation.from_rotvec(d[3:]).as_matrix() @ Rotation.from_rotvec(posture.rotation[0]).as_matrix()
    F = 4.0 * g
    weight = np.concatenate([F, np.cross(R @ com, F)])
    # both solves to 1e-10 of their wrench (~1e4 N): the difference to ~1e-6 N
    np.testing.assert_allclose(with_g.wrench.ravel(), without.wrench.ravel() - weight, rtol=0,
                               atol=1e-9 * np.abs(without.wrench).max())
    for a, b in zip(with_g.chains, without.chains):
        np.testing.assert_allclose(a.variables, b.variables, rtol=0, atol=1e-9)
    # and as a mass of the first chain's last body: the same robot
    chains = list(base.chains)
    b0, calls, tool = chains[0].recipe
    b = ChainBuilder(chains[0].name, b0)
    for method, args, kwargs in calls:
        getattr(b, method)(*args, **kwargs)
    b.fixed(tool).mass(4.0, com)
    chains[0] = b.build()
    massed = Robot(name="m", chains=tuple(chains))
    by_mass = massed.loaded(massed.posture([10.0, -20.0, 30.0]),
                            displacement=d, gravity=g)
    np.testing.assert_allclose(by_mass.wrench, with_g.wrench, rtol=0,
                               atol=1e-9 * np.abs(without.wrench).max())


# -- contracts ---------------------------------------------------------------------------------------

def test_zero_gravity_or_no_masses_is_the_solve_without_gravity():
    robot = pkmstiff.load("examples/orthoglide_3puu.yaml")
    posture = robot.posture([10.0, -20.0, 30.0])
    d = [0.5, 0.5, 0.5, 0, 0, 0]
    plain = robot.loaded(posture, displacement=d)
    for g in (G, [0.0, 0.0, 0.0]):
        r = robot.loaded(posture, displacement=d, gravity=g)
        np.testing.assert_array_equal(r.wrench, plain.wrench)
        np.testing.assert_array_equal(r.stiffness, plain.stiffness)
    heavy = orthoglide_with_masses()
    zero = heavy.loaded(heavy.posture([10.0, -20.0, 30.0]), displacement=d, gravity=[0, 0, 0])
    np.testing.assert_array_equal(zero.wrench, plain.wrench)


@pytest.mark.parametrize("bad", [[0, 0], [0, 0, float("nan")], "down", [[0, 0, -9.81]]])
def test_bad_gravity_is_an_input_error(bad):
    robot = arm()
    with pytest.raises(InputError, match="gravity"):
        robot.loaded(robot.posture(actuated=Q_ARM), gravity=bad)


def test_the_builder_refuses_bad_masses():
    for m, com in [(-1.0, (0, 0, 0)), (0.0, (0, 0, 0)), (float("nan"), (0, 0, 0)),
                   (1.0, (0, 0)), (1.0, (0, float("inf"), 0)), (1.0, "x")]:
        with pytest.raises(InputError, match="chain 'c', element 1"):
            ChainBuilder("c").actuator("rz", 1e5).mass(m, com)


def test_to_dict_carries_the_gravity():
    robot = arm()
    posture = robot.posture(actuated=Q_ARM)
    doc = robot.loaded(posture, gravity=G).to_dict()
    assert doc["gravity"] == G.tolist()
    assert "gravity" not in robot.loaded(posture, wrench=np.ones(6)).to_dict()


def test_a_map_under_gravity_is_the_loaded_solve_at_each_point():
    from pkmstiff.maps import stiffness_map

    robot = orthoglide_with_masses(PointMass("payload", 4.0, -1, (5.0, -3.0, 40.0), -1))
    pts = np.array([[0.0, 0.0, 0.0], [30.0, -20.0, 10.0], [-40.0, 25.0, 35.0]])
    g = 10 * G
    smap = stiffness_map(robot, pts, loaded=True, loaded_options={"gravity": g})
    direct = robot.loaded(robot.posture(pts), gravity=g, steps=5)   # the map's 5 load steps
    np.testing.assert_allclose(smap.vectors["loaded_displacement"], direct.displacement,
                               rtol=0, atol=1e-12 * 1e3)   # the same solves: round-off only
    with pytest.raises(InputError, match="needs a wrench, or gravity"):
        stiffness_map(robot, pts, loaded=True)


def test_map_command_takes_gravity_with_loaded_only(tmp_path, capsys):
    from pkmstiff.cli import main

    status = main(["map", "examples/orthoglide_3puu.yaml", "--n", "2", "--gravity", "0", "0",
                   "-9.81", "--no-progress"])
    assert status == 2 and "add --loaded" in capsys.readouterr().err
