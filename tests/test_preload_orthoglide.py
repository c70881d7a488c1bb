"""Preloads in the Orthoglide (issue 16, item 5): a pretensioned cable moves the buckling load of
a compressed leg by its tension (statics: the cable carries that much of the load), and the
preloaded states, which turn the platform where its actuators do not hold it, are equilibria
(checked through the library's lower-level Jacobians and forward kinematics) with the cyclic
symmetry of the robot."""

from __future__ import annotations

import copy
import warnings

import numpy as np
import pytest

import pkmstiff
from pkmstiff.errors import ConvergenceError, InstabilityError
from pkmstiff.kinematics import forward, jacobian, pose_error
from pkmstiff.robotfile import read_robot_dict, robot_from_dict

CABLE = "examples/orthoglide_3puu_cable.yaml"
JOINTS = "examples/orthoglide_3puu_preloaded_joints.yaml"
EPS = np.finfo(float).eps


def _robot(data, source=CABLE):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return robot_from_dict(copy.deepcopy(data), source)


def _with_tension(T):
    data = read_robot_dict(CABLE)
    data["chains"][3]["elements"][1]["preload"] = T
    return _robot(data)


def _assert_equilibrium(robot, posture, preloads):
    """Every chain closes at the posture's pose, its passive joints carry nothing, its free springs
    K theta = J_theta^T W, its preloaded actuators their preload, and sum_i W_i = 0.
    ``preloads``: {(chain index, variable index): preload}."""
    L = robot.length_scale
    W = [w[0] for w in posture.internal]
    size = max(np.abs(w).max() for w in W)
    # the fixed point stops at a relative change of 1e-12 of the wrenches and 1e-12 L of the
    # configurations; the statics are solved by SVD to ~1e3 eps of the wrenches (the scaled
    # statics' condition is below 1e3 here): 1e-9 relative bounds both with a margin of 100
    tol = 1e-9 * size                     # 100x the bounds above
    np.testing.assert_allclose(np.sum(W, axis=0), 0.0, atol=tol)
    from pkmstiff.transforms import matrix_from_rotvec

    R = matrix_from_rotvec(posture.rotation)
    for i, chain in enumerate(robot.chains):
        x = posture.variables[i]
        gap = pose_error(forward(chain, x), posture.position, R)[0]
        # the chains close to the IK tolerance (1e-10 L, rotations weighed by L)
        assert np.abs(gap[:3]).max() <= 1e-9 * L and np.abs(gap[3:]).max() <= 1e-9  # 10x IK
        _, J = jacobian(chain, x)
        g = J[0].T @ W[i]                                   # generalized forces (n_vars,)
        np.testing.assert_allclose(g[chain.passive], 0.0, atol=tol * L)
        theta = x[0, chain.theta]
        for block in chain.springs:
            v = chain.theta[np.array(block.theta)]
            if block.kind == "actuator":
                want = preloads.get((i, int(v[0])))
                if want is not None:
                    np.testing.assert_allclose(g[v], want, rtol=1e-9)
                continue
            K = block.stiffness
            np.testing.assert_allclose(K @ theta[np.array(block.theta)], g[v],
                                       atol=tol * L)


def _cable_preload(robot, T):
    chain = robot.chains[3]
    return {(3, int(chain.actuated[0])): T}


def test_the_cable_preloaded_state_is_an_equilibrium_with_the_position_held():
    robot = pkmstiff.load(CABLE)
    asked = np.array([20.0, -10.0, 30.0])
    posture = robot.posture(asked)
    L = robot.length_scale
    # the actuators command the translations: the position is the asked one (to the round-off
    # of the subspaces, ~1e-9 of the twist, ~1e-11 mm), the rotations settle
    np.testing.assert_allclose(posture.position[0], asked, rtol=0, atol=1e-9 * L)  # ~1e-9 twist
    assert np.abs(posture.rotation[0]).max() > 1e-4        # the legs' moments turn it
    _assert_equilibrium(robot, posture, _cable_preload(robot, 2000.0))
    # the cable carries its tension along its line: |F| = T
    np.testing.assert_allclose(np.linalg.norm(posture.internal[3][0][:3]), 2000.0, rtol=1e-9)


def test_passive_joints_preloaded_by_torques_keep_the_cyclic_symmetry():
    """examples/orthoglide_3puu_preloaded_joints.yaml: the foot U joint's second axis of every leg
    carried by a constant torque (an actuator of stiffness 1e6 N mm/rad preloaded by 2e4 N mm: a
    torque motor or a constant-torque spring): the platform turns about (1, 1, 1), the robot's
    axis of cyclic symmetry at Q0, and the legs carry the same wrenches up to the cyclic
    permutation x -> y -> z."""
    robot = pkmstiff.load(JOINTS)
    posture = robot.posture([0.0, 0.0, 0.0])
    r = posture.rotation[0]
    assert np.abs(r).max() > 1e-4
    # the state is computed per chain in floating point: symmetric to ~1e3 eps of the rotation
    np.testing.assert_allclose(r, np.full(3, r.mean()), rtol=0, atol=1e-9 * np.abs(r).max())
    Wx, Wy, Wz = (w[0] for w in posture.internal)
    cyc = [2, 0, 1, 5, 3, 4]                                  # (x, y, z) -> (z, x, y) components
    size = np.abs(Wx).max()
    np.testing.assert_allclose(Wy, Wx[cyc], rtol=0, atol=1e-9 * size)
    np.testing.assert_allclose(Wz, Wy[cyc], rtol=0, atol=1e-9 * size)
    preloads = {(i, int(c.actuated[1])): 2e4 for i, c in enumerate(robot.chains)}
    _assert_equilibrium(robot, posture, preloads)


def test_torque_preloaded_joints_lower_the_buckling_load():
    """The torques pre-bend the legs (an imperfect column): the -x load at which the loaded
    equilibrium stops being stable falls, for either sign of the torque, below the same robot's
    without preload (docs/preload.md: 16,183 -> 15,927 and 15,514 N)."""
    data = read_robot_dict(JOINTS)
    loads = {}
    for M in (0.0, 2e4, -2e4):
        d = copy.deepcopy(data)
        d["chains"][0]["elements"][5]["preload"] = M      # the alias: every chain's joint
        robot = _robot(d, JOINTS)
        loads[M], step = _critical_load(robot, robot.posture([0.0, 0.0, 0.0]), lo=1.4e4,
                                        hi=1.8e4, steps=7)
    # the drops (250 and 670 N) against the bisection's resolution (4,000 / 2^7 = 31 N; the
    # bracket holds the three loads, 15,514-16,183 N, and is checked by _critical_load)
    assert loads[2e4] < loads[0.0] - 4 * step and loads[-2e4] < loads[0.0] - 4 * step


def _critical_load(robot, posture, lo=1.0e4, hi=2.4e4, steps=14):
    """The largest compressive load -F x at which the loaded equilibrium is stable (bisection:
    a load beyond the buckling is reported unstable or stalls at the limit point)."""
    def stable(F):
        try:
            return bool(np.all(robot.loaded(posture, wrench=[-F, 0, 0, 0, 0, 0]).stable))
        except (InstabilityError, ConvergenceError):
            return False

    assert stable(lo) and not stable(hi)
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return 0.5 * (lo + hi), hi - lo


@pytest.mark.parametrize("T", [2000.0, -1000.0])
def test_a_pretensioned_cable_moves_the_buckling_load_by_its_tension(T):
    """At Q0 the cable pulls along leg x's line: a load -F x compresses leg x by F minus the
    cable's tension, so the leg buckles at a load larger by T (smaller for a strut, T < 0)."""
    free = _with_tension(0.0)
    pulled = _with_tension(T)
    F0, d0 = _critical_load(free, free.posture([0.0, 0.0, 0.0]))
    F1, d1 = _critical_load(pulled, pulled.posture([0.0, 0.0, 0.0]))
    kx = free.stiffness(free.posture([0.0, 0.0, 0.0])).stiffness[0, 0]
    kc = pulled.chains[3].springs[0].stiffness[0, 0]
    # leading order: the shift is T; the cable's own stiffness shares the added load and its
    # tension stiffens the platform sideways, corrections of relative order kc / kx (0.3 %):
    # twice that, plus the bisection's resolution
    np.testing.assert_allclose(F1 - F0, T, rtol=0, atol=2 * abs(T) * kc / kx + d0 + d1)


# -- maps of preloaded robots -----------------------------------------------------------------------

def test_a_map_of_a_preloaded_robot_evaluates_the_preloaded_states():
    """The map assembles the preloaded state at each point (its own IK, then the preloads), so its
    stiffness and loaded response are those of robot.posture / robot.stiffness / robot.loaded."""
    from pkmstiff.maps import stiffness_map

    robot = pkmstiff.load(CABLE)
    g = np.array([-20.0, 25.0])
    pts = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    w = [-500.0, 100.0, 0.0, 0.0, 0.0, 0.0]
    m = stiffness_map(robot, pts, wrench=w, loaded=True, workers=1)
    assert m.counts()["ok"] == len(pts)
    for k in (0, 5):
        posture = robot.posture(pts[k])
        K = robot.stiffness(posture).stiffness
        # the same computation at the same postures, the IK started elsewhere (continuation):
        # the IK's 1e-10 L closure moves K by ~1e-10 relative (its sensitivity to the posture)
        np.testing.assert_allclose(m.matrices["stiffness"][k], K, rtol=0,
                                   atol=1e-8 * np.abs(K).max())     # 100x the IK's 1e-10
        d = robot.loaded(posture, wrench=w).displacement
        np.testing.assert_allclose(m.vectors["loaded_displacement"][k], d, rtol=0,
                                   atol=1e-8 * np.abs(d).max())     # 100x the IK's 1e-10
    # without the cable's preload the legs carry nothing and the stiffness differs
    plain = stiffness_map(_with_tension(0.0), pts[:1], workers=1)
    assert not np.allclose(plain.matrices["stiffness"][0], m.matrices["stiffness"][0],
                           rtol=1e-6)


def test_a_map_counts_buckled_preloaded_states_as_singular():
    """A string pretensioned in compression (T < 0) buckles sideways everywhere: the map marks its
    points singular, with no indices, rather than reporting an indefinite stiffness."""
    from pkmstiff import ChainBuilder, Robot
    from pkmstiff.maps import stiffness_map

    def leg(name, x, flip):
        base = np.eye(4)
        base[0, 3] = x
        if flip:
            base[:2, :2] = [[-1.0, 0.0], [0.0, -1.0]]
        return (ChainBuilder(name, base=base).passive(["rz", "ry"])
                .actuator("tx", 1e4, initial=500.0, preload=-100.0)
                .passive(["rx", "ry", "rz"]).build())

    robot = Robot(name="compressed string", chains=(leg("left", -500.0, False),
                                                    leg("right", 500.0, True)))
    m = stiffness_map(robot, [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], workers=1)
    assert m.counts()["singular"] == 2 and m.counts()["ok"] == 0
    assert np.isnan(m.indices["c_tx"]).all()
