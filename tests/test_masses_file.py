"""Masses on the model (issue 15, part 1): the ``mass`` element, ``payload`` and ``units.mass`` of
``pkmstiff/1`` files, and the links' ``<inertial>`` masses of the ``urdf`` element and
``pkmstiff.from_urdf``, against independent truth.

1. URDF masses against Pinocchio: for real arms (UR10, UR5, the Panda with its hand and fingers as
   side branches or beyond the tip) and the longest movable path of every URDF of
   example-robot-data, at random joint values within the limits, the generalized force of the
   weights on the joint coordinates, ``-gravity.generalized_gravity(chain, x, load)[0]``, equals
   Pinocchio's ``computeGeneralizedGravity`` (model built from the same URDF, gravity the same
   vector, expressed in the base link's frame for pkmstiff), in metres (N m) and in millimetres
   (N mm: 1000 times).
2. File level: a ``mass`` element is the mass ChainBuilder.mass builds; a payload counts in
   ``gravity.total_mass``; chained ``urdf`` elements of one tree carry each link once; every bad
   value gives a RobotFileError naming the file, chain, element and key, and ``pkmstiff analyze``
   on such a file exits non-zero with a one-line message.

The Pinocchio tests skip when Pinocchio or example-robot-data are missing, unless
``PKMSTIFF_REQUIRE_PIN=1``: then they fail (as tests/test_urdf.py).
"""

from __future__ import annotations

import io
import math
import textwrap

import numpy as np
import pytest
import yaml

import pkmstiff
from pkmstiff import RobotFileError, gravity, robotdict
from pkmstiff.cli import main
from pkmstiff.model import ChainBuilder, PointMass
from pkmstiff.robotfile.urdf import parse_urdf

from helpers import eps_tol
from test_urdf import PANDA_JOINTS, UR10_JOINTS, pin, robots  # noqa: F401 (fixtures)
from test_urdf_more import ERD_URDFS, TIP_SPRING, longest_path, pin_q

#: a gravity vector with all three components (N/kg), so that a wrong axis or sign shows
G = np.array([1.3, -2.1, -9.81])


# -- the reference: Pinocchio's generalized gravity -------------------------------------------------
def pin_gravity(pin, model, q: dict, joints, base: str, g_world) -> tuple:
    """Pinocchio's generalized gravity torque (n,) on ``joints`` (name order) at joint values ``q``
    (others neutral: 0) under ``g_world`` (the root link's frame), and that vector in link
    ``base``'s frame (pkmstiff's world frame is its base link's)."""
    model.gravity.linear = np.asarray(g_world, dtype=float)
    data = model.createData()
    x = pin_q(pin, model, q)
    tau = np.asarray(pin.computeGeneralizedGravity(model, data, x)).reshape(model.nv)
    pin.forwardKinematics(model, data, x)
    pin.updateFramePlacements(model, data)
    R = data.oMf[model.getFrameId(base, pin.BODY)].rotation
    cols = [model.joints[model.getJointId(name)].idx_v for name in joints]
    return tau[cols], R.T @ np.asarray(g_world, dtype=float)


def pkm_gravity(robot, qv, g) -> np.ndarray:
    """pkmstiff's gravity torque on the chain's actuated joints at joint values ``qv``: minus the
    generalized force of the weights (Pinocchio's tau_g = dV/dq = -g)."""
    chain = robot.chains[0]
    x = robot.posture(actuated=qv).variables[0]
    load = gravity.dead_loads(robot, g)[0]
    return -gravity.generalized_gravity(chain, x, load, hessian=False)[0][0, chain.actuated]


def torque_scale(robot, g) -> float:
    """A bound of every gravity torque and of its round-off's scale: total mass times |g| times the
    chain's reach (its constant translations and centres of mass summed, plus 1)."""
    chain = robot.chains[0]
    reach = 1.0 + float(np.abs(chain.constants[:, :3, 3]).sum()) \
        + sum(float(np.abs(m.point).sum()) for m in chain.masses)
    return gravity.total_mass(robot) * float(np.linalg.norm(g)) * reach


def check_gravity(pin, robot, model, joints, base, rng, n=5, unit=1.0, target=True) -> float:
    """At ``n`` random joint values (within the limits; +-pi where there are none) pkmstiff's
    gravity torques equal Pinocchio's times ``unit`` (1000 for a robot in mm: N mm); returns the
    largest difference relative to the largest reference torque."""
    chain = robot.chains[0]
    assert [chain.variables[i].label for i in chain.actuated] == list(joints)
    assert unit == 1.0 or not chain.op_prismatic.any()  # a prismatic q would need 1/unit
    lower, upper = chain.joint_limits
    lo = np.where(np.isfinite(lower[chain.actuated]), lower[chain.actuated], -np.pi)
    hi = np.where(np.isfinite(upper[chain.actuated]), upper[chain.actuated], np.pi)
    worst = 0.0
    for _ in range(n):
        qv = rng.uniform(lo, hi)
        q = dict(zip(joints, qv))  # angles: the same in m and mm (no prismatic joint in mm)
        tau_ref, g_base = pin_gravity(pin, model, q, joints, base, G)
        tau = pkm_gravity(robot, qv, g_base)
        scale = torque_scale(robot, g_base)
        # each torque sums ~M masses' lever arms (~3 products of 4x4 transforms per joint up to
        # the mass) times their weights, on both sides: ~100 eps per product of the torque scale
        assert np.abs(tau - unit * tau_ref).max() <= eps_tol(3 * len(joints) + 10) * scale, \
            (tau, unit * tau_ref)
        if np.abs(tau_ref).max() > 0:
            worst = max(worst, float(np.abs(tau - unit * tau_ref).max()
                                     / (unit * np.abs(tau_ref).max())))
    if target:
        assert worst <= 1e-10  # the issue's target (relative to the largest torque)
    return worst


# -- real arms ----------------------------------------------------------------------------------------
ARMS = {  # name: (URDF, base, tip, joints)
    "ur10": ("ur_description/urdf/ur10_robot.urdf", "base_link", "ee_link", UR10_JOINTS),
    "ur5": ("ur_description/urdf/ur5_robot.urdf", "base_link", "ee_link", UR10_JOINTS),
    # the hand and its fingers hang off panda_hand, a link of the path: side branches
    "panda_tcp": ("panda_description/urdf/panda.urdf", "panda_link0", "panda_hand_tcp",
                  PANDA_JOINTS),
    # the hand and the fingers below the tip link
    "panda_link7": ("panda_description/urdf/panda.urdf", "panda_link0", "panda_link7",
                    PANDA_JOINTS),
    "ur5_gripper": ("ur_description/urdf/ur5_gripper.urdf", "base_link", "ee_link", UR10_JOINTS),
}


@pytest.mark.parametrize("unit", [1.0, 1000.0], ids=["m", "mm"])
@pytest.mark.parametrize("arm", sorted(ARMS))
def test_real_arm_gravity_equals_pinocchio(pin, robots, arm, unit):  # noqa: F811
    rel, base, tip, joints = ARMS[arm]
    path = robots / rel
    if not path.is_file():
        pytest.skip(f"{rel} is not in this version of example-robot-data")
    model = pin.buildModelFromUrdf(str(path))
    k = {j: 1.0e4 * (1 + i) for i, j in enumerate(joints)}
    robot = pkmstiff.from_urdf(path, base=base, tip=tip, stiffness=k, scale=unit)
    # the base is fixed to the root: every link on a movable joint of Pinocchio's model (bodies
    # 1..) is below it and carried, what is fixed to the root (Pinocchio's body 0) is not
    tree = parse_urdf(path.read_text(), str(path))
    link = base
    while link in tree.parent_joint:
        assert tree.parent_joint[link].type == "fixed"
        link = tree.parent_joint[link].parent
    ref_total = sum(model.inertias[i].mass for i in range(1, model.njoints))
    # sums of ~10 masses of 4-7 digits in two orders: a few eps
    assert gravity.total_mass(robot) == pytest.approx(ref_total, rel=eps_tol(1))
    check_gravity(pin, robot, model, joints, base, np.random.default_rng(len(arm) + int(unit)),
                  unit=unit)
    off = pkmstiff.from_urdf(path, base=base, tip=tip, stiffness=k, scale=unit, masses=False)
    assert off.chains[0].masses == () and gravity.total_mass(off) == 0.0
    assert [e.kind for e in off.chains[0].elements] == [
        e.kind for e in robot.chains[0].elements if e.kind != "mass"]


@pytest.mark.parametrize("rel", ERD_URDFS, ids=[p.split("/")[-1] for p in ERD_URDFS])
def test_example_robot_data_gravity_equals_pinocchio(pin, robots, rel):  # noqa: F811
    """The longest movable path from the root of every example-robot-data URDF: the torques of
    all the tree's masses below each joint (the path's, side branches', beyond the tip's)."""
    path = robots / rel
    if not path.is_file():
        pytest.skip(f"{rel} is not in this version of example-robot-data")
    model = pin.buildModelFromUrdf(str(path))
    tree = parse_urdf(path.read_text(), str(path))
    base, tip = longest_path(tree)
    joints = [j for j in tree.path_joints(base, tip) if j.type != "fixed"]
    mimic = [i for i, j in enumerate(joints) if j.mimic is not None]
    if mimic:  # refused on a path (tests/test_urdf_more.py): the path above it
        tip, joints = joints[mimic[0]].parent, joints[:mimic[0]]
        if not joints:
            return
    names = [j.name for j in joints]
    data = {"format": "pkmstiff/1", "units": {"length": "m", "force": "N", "mass": "kg"},
            "springs": {"tip": {"stiffness": TIP_SPRING.tolist()}},
            "chains": [{"name": "arm", "elements": [
                {"urdf": {"file": str(path), "base": base, "tip": tip,
                          "stiffness": {n: 1.0e4 * (1 + i) for i, n in enumerate(names)}}},
                {"spring": "tip"}]}]}  # a stiff tip spring: paths of fewer than 6 directions
    robot = pkmstiff.robot_from_dict(data, source=str(path))
    if not robot.chains[0].masses:
        return
    # a random chain may have joints far from the masses (a small torque next to large ones): the
    # round-off bound is the total, not 1e-10 of each torque
    check_gravity(pin, robot, model, names, base, np.random.default_rng(sum(map(ord, rel))),
                  n=3, target=False)


# -- the robot file: mass, payload, units --------------------------------------------------------
BASE = textwrap.dedent("""\
    format: pkmstiff/1
    name: masses
    units: {length: mm, force: N, mass: kg}
    chains:
      - name: arm
        elements:
          - actuator: rz
            stiffness: 1.0e+7
          - fixed: [{tx: 400}, {rx: 90deg}]
          - mass: {m: 12.5, com: [-200, 0, 30]}
            name: upper arm
          - actuator: rz
            stiffness: 5.0e+6
          - fixed: {tx: 300}
          - mass: {m: 3.5, com: ['-1.5e2', 0, 0]}
          - spring: wrist
          - mass: {m: 0.5}
        tool: {tx: 50}
    springs:
      wrist: {stiffness: [[1.0e+5, 0, 0, 0, 0, 0], [0, 1.0e+5, 0, 0, 0, 0], [0, 0, 1.0e+5, 0, 0, 0],
                          [0, 0, 0, 1.0e+9, 0, 0], [0, 0, 0, 0, 1.0e+9, 0], [0, 0, 0, 0, 0, 1.0e+9]]}
    payload: {m: 8.0, com: [20, 0, 10]}
    """)


def base_doc() -> dict:
    return yaml.safe_load(BASE)


def write(tmp_path, doc, name="robot.yaml"):
    path = tmp_path / name
    path.write_text(doc if isinstance(doc, str) else yaml.safe_dump(doc, sort_keys=False))
    return path


def test_mass_element_equals_chain_builder(tmp_path):
    robot = pkmstiff.load(write(tmp_path, BASE))
    wrist = robot.chains[0].springs[-1].stiffness
    b = ChainBuilder("arm")
    b.actuator("rz", 1.0e7).fixed([[1, 0, 0, 400], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])
    b.mass(12.5, (-200, 0, 30), name="upper arm").actuator("rz", 5.0e6)
    b.fixed([[1, 0, 0, 300], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]).mass(3.5, (-150, 0, 0))
    b.spring("wrist", wrist).mass(0.5)
    ref = b.build(tool=np.array([[1, 0, 0, 50], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]]))
    got = robot.chains[0].masses
    assert [(m.label, m.mass, m.after_op, m.element) for m in got] == \
        [(m.label, m.mass, m.after_op, m.element) for m in ref.masses]
    assert [m.label for m in got] == ["upper arm", "mass 2", "mass 3"]
    for a, b_ in zip(got, ref.masses):
        # rx(90deg) from the file's angle: cos(pi/2) ~ 6e-17, times 30 mm
        np.testing.assert_allclose(a.point, b_.point, rtol=0, atol=eps_tol(30.0))
    # the point in the frame of the last op: the upper arm's mass in the first joint's frame
    np.testing.assert_allclose(got[0].point, [200, -30, 0], rtol=0, atol=eps_tol(400.0))  # 1 product
    assert robot.units == {"length": "mm", "force": "N", "mass": "kg"}
    assert robot.payload == PointMass("payload", 8.0, -1, (20.0, 0.0, 10.0), -1)
    assert gravity.total_mass(robot) == 12.5 + 3.5 + 0.5 + 8.0
    assert [e.kind for e in robot.chains[0].elements].count("mass") == 3
    # no op, no variable: the chain without the masses has the same size
    doc = base_doc()
    doc["chains"][0]["elements"] = [e for e in doc["chains"][0]["elements"] if "mass" not in e]
    del doc["payload"], doc["units"]["mass"]
    bare = pkmstiff.load(write(tmp_path, doc, "bare.yaml"))
    assert (bare.chains[0].n_ops, bare.chains[0].n_vars) == (robot.chains[0].n_ops,
                                                           robot.chains[0].n_vars)
    assert bare.units == {"length": "mm", "force": "N"} and bare.payload is None


def test_payload_weight_is_at_the_tool(tmp_path):
    """A payload alone: its gravity torque on the first joint is m g times the horizontal lever
    of its centre of mass, by hand."""
    doc = yaml.safe_load(textwrap.dedent("""\
        format: pkmstiff/1
        units: {length: m, force: N}
        chains:
          - name: arm
            elements:
              - actuator: ry
                stiffness: 1.0e+5
              - fixed: {tx: 0.8}
              - spring: s
        springs:
          s: {stiffness: [[1.0e+6, 0, 0, 0, 0, 0], [0, 1.0e+6, 0, 0, 0, 0], [0, 0, 1.0e+6, 0, 0, 0],
                          [0, 0, 0, 1.0e+6, 0, 0], [0, 0, 0, 0, 1.0e+6, 0], [0, 0, 0, 0, 0, 1.0e+6]]}
        payload: {m: 5.0, com: [0.2, 0, 0]}
        """))
    robot = pkmstiff.load(write(tmp_path, doc))
    assert gravity.total_mass(robot) == 5.0
    q = 0.3
    tau = pkm_gravity(robot, np.array([q]), [0.0, 0.0, -9.81])
    # the weight F = (0, 0, -m g) at p = l (cos q, 0, -sin q), l = 1.0 m, about +y: its moment
    # (p x F)_y = p_z F_x - p_x F_z = m g l cos q; Pinocchio's sign: tau = dV/dq = -moment
    ref = -5.0 * 9.81 * 1.0 * math.cos(q)
    # one rotation, a cross product and a sum of two terms: a few eps
    np.testing.assert_allclose(tau, [ref], rtol=eps_tol(10), atol=0)


# -- validation -----------------------------------------------------------------------------------
ELEMENT = 2  # the "upper arm" mass of BASE


def _mass(doc, value, element=ELEMENT):
    doc["chains"][0]["elements"][element]["mass"] = value
    return doc


BAD = [  # (change of BASE, message part, element, key)
    (lambda d: _mass(d, {"m": -1.0, "com": [0, 0, 0]}), "a mass must be positive", ELEMENT,
     "mass.m"),
    (lambda d: _mass(d, {"m": 0, "com": [0, 0, 0]}), "a mass must be positive", ELEMENT, "mass.m"),
    (lambda d: _mass(d, {"m": "heavy"}), "expected a number", ELEMENT, "mass.m"),
    (lambda d: _mass(d, {"m": float("nan")}), "finite", ELEMENT, "mass.m"),
    (lambda d: _mass(d, {"com": [0, 0, 0]}), "needs m", ELEMENT, "mass.m"),
    (lambda d: _mass(d, {"m": 1.0, "com": [0, float("nan"), 0]}), "finite", ELEMENT,
     "mass.com[1]"),
    (lambda d: _mass(d, {"m": 1.0, "com": [0, 0, float("inf")]}), "finite", ELEMENT,
     "mass.com[2]"),
    (lambda d: _mass(d, {"m": 1.0, "com": [0, "x", 0]}), "expected a number", ELEMENT,
     "mass.com[1]"),
    (lambda d: _mass(d, {"m": 1.0, "com": [0, 0]}), "com must be the centre of mass", ELEMENT,
     "mass.com"),
    (lambda d: _mass(d, {"m": 1.0, "com": 5}), "com must be the centre of mass", ELEMENT,
     "mass.com"),
    (lambda d: _mass(d, {"m": 1.0, "cog": [0, 0, 0]}), "unknown key 'cog' .*did you mean 'com'",
     ELEMENT, "mass.cog"),
    (lambda d: _mass(d, 12.5), "mass must be a mapping", ELEMENT, "mass"),
    (lambda d: _mass(d, {"m": 1.0, "name": "inner"}), "give the mass's name once", ELEMENT,
     "name"),
    (lambda d: {**d, "payload": {"m": -2.0}}, "a mass must be positive", None, "payload.m"),
    (lambda d: {**d, "payload": {"m": 2.0, "com": [0, 0, float("nan")]}}, "finite", None,
     "payload.com[2]"),
    (lambda d: {**d, "payload": {"m": 2.0, "at": [0, 0, 0]}}, "unknown key 'at'", None,
     "payload.at"),
    (lambda d: {**d, "units": {"length": "mm", "mass": 3}}, "units are names", None, "units"),
]


@pytest.mark.parametrize("i", range(len(BAD)))
def test_bad_masses_name_their_place(tmp_path, capsys, i):
    change, match, element, key = BAD[i]
    path = write(tmp_path, change(base_doc()))
    with pytest.raises(RobotFileError, match=match) as info:
        pkmstiff.load(path)
    err, text = info.value, str(info.value)
    assert text.startswith(str(path)) and err.file == str(path) and "\n" not in text, text
    assert err.key == key and f"key {key!r}" in text, text
    if element is not None:
        assert err.chain == "arm" and "chain 'arm'" in text, text
        assert err.element == element and f"element {element}" in text, text
    out = io.StringIO()
    code = main(["analyze", str(path), "--at", "500", "0", "0"], out=out)
    err_text = capsys.readouterr().err
    assert code != 0 and "Traceback" not in err_text, err_text
    assert err_text.startswith("pkmstiff: error: ") and err_text.count("\n") == 1, err_text
    assert f"key {key!r}" in err_text


def test_size_check_counts_no_op_for_a_mass():
    from pkmstiff.robotfile.chains import _chain_size

    assert _chain_size([{"mass": {"m": 1.0}}] * 10**4) == (0, 0, 0)
    assert _chain_size([{"actuator": "rz"}, {"mass": {"m": 1.0}}]) == (1, 2, 1)


def test_parameter_paths_reach_a_mass(tmp_path):
    """``chains[0].elements[2].mass.m`` and ``payload.com[0]`` as sweeps and identification
    address them (the generic grammar of pkmstiff.robotdict)."""
    data = pkmstiff.robotfile.read_robot_dict(write(tmp_path, BASE))
    assert robotdict.lookup(data, "chains[0].elements[2].mass.m") == 12.5
    robotdict.assign(data, "chains[0].elements[2].mass.m", 20.0)
    robotdict.assign(data, "payload.com[0]", 40.0)
    robot = pkmstiff.robot_from_dict(data)
    assert robot.chains[0].masses[0].mass == 20.0 and robot.payload.point == (40.0, 0.0, 10.0)


# -- URDF elements: side branches, chained elements, bad inertials -----------------------------------
TREE = textwrap.dedent("""\
    <robot name="tree">
      <link name="ground"><inertial><mass value="100"/></inertial></link>
      <link name="side_of_ground"><inertial><mass value="7"/></inertial></link>
      <link name="a"><inertial><origin xyz="0.1 0 0.02" rpy="0.3 0 0"/><mass value="2"/></inertial></link>
      <link name="b"><inertial><origin xyz="0 0.2 0"/><mass value="1.5"/></inertial></link>
      <link name="sensor"><inertial><origin xyz="0 0 0.05"/><mass value="0.25"/></inertial></link>
      <link name="c"><inertial><mass value="0"/></inertial></link>
      <link name="d"><inertial><origin xyz="0.05 0 0"/><mass value="0.75"/></inertial></link>
      <link name="finger"><inertial><origin xyz="0.01 0 0"/><mass value="0.1"/></inertial></link>
      <link name="e"/>
      <joint name="g" type="fixed"><parent link="ground"/><child link="side_of_ground"/>
        <origin xyz="1 0 0"/></joint>
      <joint name="j1" type="revolute"><parent link="ground"/><child link="a"/>
        <origin xyz="0 0 0.3"/><axis xyz="0 0 1"/><limit lower="-3" upper="3"/></joint>
      <joint name="j2" type="revolute"><parent link="a"/><child link="b"/>
        <origin xyz="0.4 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
        <limit lower="-3" upper="3"/></joint>
      <joint name="s" type="fixed"><parent link="a"/><child link="sensor"/>
        <origin xyz="0 0.1 0" rpy="0 0 0.5"/></joint>
      <joint name="j3" type="revolute"><parent link="b"/><child link="c"/>
        <origin xyz="0.3 0 0"/><axis xyz="0 1 0"/><limit lower="-3" upper="3"/></joint>
      <joint name="j4" type="revolute"><parent link="c"/><child link="d"/>
        <origin xyz="0.2 0 0"/><axis xyz="0 0 1"/><limit lower="-3" upper="3"/></joint>
      <joint name="f" type="prismatic"><parent link="d"/><child link="finger"/>
        <origin xyz="0.1 0 0"/><axis xyz="0 1 0"/><limit lower="0" upper="0.04"/></joint>
      <joint name="j5" type="revolute"><parent link="d"/><child link="e"/>
        <origin xyz="0.1 0 0"/><axis xyz="1 0 0"/><limit lower="-3" upper="3"/></joint>
    </robot>
    """)
TREE_K = {"j1": 1e4, "j2": 2e4, "j3": 3e4, "j4": 4e4, "j5": 5e4}


def _world_masses(robot, q):
    """{label: (mass, world centre of mass)} of the chain's masses at joint values q."""
    chain = robot.chains[0]
    x = robot.posture(actuated=q).variables[0]
    load = gravity.dead_loads(robot, [0, 0, -1.0])[0]
    c, _ = gravity.mass_positions(chain, x, load)
    moving = [m for m in chain.masses if m.after_op >= 0]
    return {m.label: (m.mass, c[0, i]) for i, m in enumerate(moving)}


def tree_robot(tmp_path, *elements, scale=1.0, name="robot.yaml"):
    """A robot file of one chain: the ``urdf`` elements ``(base, tip)`` or mappings of
    tree.urdf, then a stiff tip spring (the tree's five joints span five directions)."""
    units = {"length": "m" if scale == 1 else "mm", "force": "N"}
    items = [{"urdf": {"file": "tree.urdf", "base": e[0], "tip": e[1], "stiffness": TREE_K,
                       "scale": scale}} if isinstance(e, tuple) else {"urdf": e} for e in elements]
    doc = {"format": "pkmstiff/1", "units": units,
           "springs": {"tip": {"stiffness": TIP_SPRING.tolist()}},
           "chains": [{"name": "arm", "elements": items + [{"spring": "tip"}]}]}
    return pkmstiff.load(write(tmp_path, doc, name)), doc


def test_urdf_side_branches_and_beyond_the_tip(tmp_path):
    (tmp_path / "tree.urdf").write_text(TREE)
    whole, _ = tree_robot(tmp_path, ("ground", "e"))
    # the ground and what is fixed to it load nothing; c has zero mass, e no <inertial>
    assert [m.label for m in whole.chains[0].masses] == ["a", "sensor", "b", "d", "finger"]
    assert gravity.total_mass(whole) == 2 + 0.25 + 1.5 + 0.75 + 0.1
    # chained elements (ground -> b, b -> d, d -> e; the last naming the file differently) and
    # one ending early (ground -> d: the finger and e below the tip) carry the same masses at the
    # same places
    chained, doc = tree_robot(tmp_path, ("ground", "b"), ("b", "d"),
                              {"file": "./tree.urdf", "base": "d", "tip": "e",
                               "stiffness": TREE_K, "scale": 1000}, scale=1000, name="c.yaml")
    short, _ = tree_robot(tmp_path, ("ground", "d"), name="s.yaml")
    for robot in (chained, short):  # each once (a dict of labels would hide a second)
        assert sorted(m.label for m in robot.chains[0].masses) == sorted(
            m.label for m in whole.chains[0].masses)
    rng = np.random.default_rng(3)
    for _ in range(3):
        q = rng.uniform(-2, 2, 5)
        ref = _world_masses(whole, q)
        for robot, unit, qq in ((chained, 1000.0, q), (short, 1.0, q[:4])):
            got = _world_masses(robot, qq)
            assert sorted(got) == sorted(ref)
            for label, (m, c) in got.items():
                assert m == ref[label][0]
                if label == "finger" and robot is short:
                    continue  # below the tip at joint value 0 of j5: it moves with d in both
                # ~15 products of 4x4 transforms of lengths below 2 m (2000 mm)
                np.testing.assert_allclose(c, unit * ref[label][1], rtol=0,
                                           atol=eps_tol(15) * 2 * unit)
    # the centres of mass by hand at q = 0: a at (0, 0, 0.3) + (0.1, 0, 0.02); the sensor at a's
    # origin + (0, 0.1, 0) + Rz(0.5) (0, 0, 0.05); the finger 0.01 beyond its origin, 0.1 beyond
    # d's (0.4 + 0.3 + 0.2 along x)
    ref = _world_masses(whole, np.zeros(5))
    np.testing.assert_allclose(ref["a"][1], [0.1, 0, 0.32], rtol=0, atol=eps_tol(10))  # ~10 products
    np.testing.assert_allclose(ref["sensor"][1], [0, 0.1, 0.35], rtol=0, atol=eps_tol(10))
    np.testing.assert_allclose(ref["finger"][1], [1.01, 0, 0.3], rtol=0, atol=eps_tol(10))
    # masses: false in the first element: the other two carry theirs
    doc["chains"][0]["elements"][0]["urdf"]["masses"] = False
    part = pkmstiff.load(write(tmp_path, doc, "p.yaml"))
    assert [m.label for m in part.chains[0].masses] == ["d", "finger"]


@pytest.mark.parametrize("inertial, match", [
    ('<inertial><mass value="-1"/></inertial>', "mass value must not be negative"),
    ('<inertial><mass value="nan"/></inertial>', "mass value must be 1 finite number"),
    ('<inertial><origin xyz="0 0"/><mass value="1"/></inertial>', "origin xyz must be 3 finite"),
    ('<inertial><origin xyz="0 inf 0"/><mass value="1"/></inertial>', "origin xyz must be 3"),
    ("<inertial></inertial>", "needs <mass"),
])
def test_bad_urdf_inertials_name_the_link(tmp_path, inertial, match):
    (tmp_path / "tree.urdf").write_text(TREE)
    _, doc = tree_robot(tmp_path, ("ground", "e"))  # valid
    (tmp_path / "tree.urdf").write_text(TREE.replace('<link name="e"/>',
                                                     f'<link name="e">{inertial}</link>'))
    doc["chains"][0]["elements"].insert(0, {"fixed": {"tz": 1}})
    path = write(tmp_path, doc)
    with pytest.raises(RobotFileError, match=f"link 'e': <inertial> {match}") as info:
        pkmstiff.load(path)
    err = info.value
    assert (err.file, err.chain, err.element, err.key) == (str(path), "arm", 1, "urdf.file")
    # read for its kinematics alone, the file serves
    doc["chains"][0]["elements"][1]["urdf"]["masses"] = False
    assert pkmstiff.load(write(tmp_path, doc)).chains[0].masses == ()
    doc["chains"][0]["elements"][1]["urdf"]["masses"] = "yes"
    with pytest.raises(RobotFileError, match="masses must be true") as info:
        pkmstiff.load(write(tmp_path, doc))
    assert info.value.key == "urdf.masses"
