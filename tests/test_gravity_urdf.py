"""Gravity deflection of real arms from their URDFs against Pinocchio (issue 15).

For a serial arm with joint springs K, the equilibrium under its own weight is
``K theta = -tau_g(q0 + theta)`` (Pinocchio's generalized gravity tau_g = dV/dq), so to first order
``theta_1 = -K^-1 tau_g(q0)`` and the tool deflects by ``J theta_1``; to second order
``theta_2 = theta_1 + K^-1 (-dtau_g/dq) theta_1``. Checked: the linear limit with stiff joints to
1e-8 against Pinocchio's tau_g, and at realistic stiffnesses the second-order prediction (its
derivative by finite differences of pkmstiff's own generalized forces) closer to the loaded solve
than the first-order one by the size of the deflection.

Skips without Pinocchio or example-robot-data unless ``PKMSTIFF_REQUIRE_PIN=1``.
"""

from __future__ import annotations

import numpy as np
import pytest

import pkmstiff
from pkmstiff import gravity
from pkmstiff.kinematics import jacobian

from test_masses_file import pin_gravity
from test_urdf import PANDA_JOINTS, UR10_JOINTS, pin, robots  # noqa: F401 (fixtures)

EPS = np.finfo(float).eps
G = np.array([1.3, -2.1, -9.81])   # all three components: a wrong axis or sign shows
ARMS = {
    "ur10": ("ur_description/urdf/ur10_robot.urdf", "base_link", "ee_link", UR10_JOINTS,
             (0.2, -1.0, 1.7, -2.2, -1.5, 0.3)),
    "panda": ("panda_description/urdf/panda.urdf", "panda_link0", "panda_hand_tcp",
              PANDA_JOINTS, (0.1, 0.4, -0.2, -1.9, 0.3, 2.0, 0.5)),
}
#: joint stiffnesses of the realistic case, N m/rad: a machining arm's order of magnitude
K_REAL = 1.0e5


def _setup(robots, pin, arm, stiffness):
    rel, base, tip, joints, q = ARMS[arm]
    path = robots / rel
    if not path.is_file():
        pytest.skip(f"{rel} is not in this version of example-robot-data")
    robot = pkmstiff.from_urdf(path, base=base, tip=tip,
                               stiffness={j: stiffness * (1 + 0.3 * i) for i, j in enumerate(joints)})
    model = pin.buildModelFromUrdf(str(path))
    tau, g_base = pin_gravity(pin, model, dict(zip(joints, q)), joints, base, G)
    posture = robot.posture(actuated=np.array(q))
    return robot, posture, tau, g_base


@pytest.mark.parametrize("arm", sorted(ARMS))
def test_stiff_arm_deflects_by_minus_j_k_inverse_tau_g(pin, robots, arm):  # noqa: F811
    robot, posture, tau, g_base = _setup(robots, pin, arm, 1.0e12)
    chain = robot.chains[0]
    K = chain.spring_stiffness
    theta_1 = -np.linalg.solve(K, tau)                   # ~1e-11 rad: nonlinear terms ~1e-11
    result = robot.loaded(posture, gravity=g_base)
    theta = result.chains[0].variables[0][chain.theta]
    assert np.abs(theta - theta_1).max() <= 1e-8 * np.abs(theta_1).max()
    _, J = jacobian(chain, posture.variables[0])
    deflection = J[0][:, chain.theta] @ theta_1
    # the loaded tool pose minus the unloaded one: round-off ~10 eps of the reach (~1 m) beside a
    # deflection of ~1e-11 m, so the displacement is checked to that absolute accuracy
    np.testing.assert_allclose(result.displacement.ravel(), deflection, rtol=0,
                               atol=1e-8 * np.abs(deflection).max() + 100 * EPS)


@pytest.mark.parametrize("arm", sorted(ARMS))
def test_realistic_arm_deflection_is_second_order_accurate(pin, robots, arm):  # noqa: F811
    robot, posture, tau, g_base = _setup(robots, pin, arm, K_REAL)
    chain = robot.chains[0]
    K = chain.spring_stiffness
    x0 = posture.variables[0]
    load = gravity.dead_loads(robot, g_base)[0]
    theta_1 = -np.linalg.solve(K, tau)
    # d(-tau_g)/d theta by central differences of pkmstiff's generalized forces g = -tau_g (step
    # 1e-6 rad: truncation ~1e-12 relative, round-off eps |g| / h ~ 1e-10 relative)
    h = 1e-6
    dg = np.empty((len(chain.theta), len(chain.theta)))
    for j, v in enumerate(chain.theta):
        e = np.zeros(chain.n_vars)
        e[v] = h
        gp = gravity.generalized_gravity(chain, x0 + e, load, chain.theta, hessian=False)[0][0]
        gm = gravity.generalized_gravity(chain, x0 - e, load, chain.theta, hessian=False)[0][0]
        dg[:, j] = (gp - gm) / (2 * h)
    theta_2 = theta_1 + np.linalg.solve(K, dg @ theta_1)
    result = robot.loaded(posture, gravity=g_base)
    theta = result.chains[0].variables[0][chain.theta]
    size = np.abs(theta_1).max()                         # ~1e-4 rad
    err_1 = np.abs(theta - theta_1).max()
    err_2 = np.abs(theta - theta_2).max()
    # the first-order error is second order in the deflection (~ size^2 times the ratio of the
    # gravity's stiffness to K, O(1)), the second-order one third order: smaller by ~size
    assert err_1 <= 10 * size * size and err_1 >= 1e-3 * size * size
    assert err_2 <= 10 * size * err_1
