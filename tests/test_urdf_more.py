"""More independent checks of the ``urdf`` and ``dh`` elements (issue 14).

1. Every URDF of example-robot-data that Pinocchio's parser (urdfdom) reads: the longest path of
   movable joints from the root link to a leaf link (an arm, a leg, a finger chain) is read by
   ``pkmstiff.from_urdf`` and, at random joint values within the limits, its tool pose
   (``robot.posture(actuated=q)``, forward kinematics) and unloaded compliance equal Pinocchio's
   frame placement and ``J K^-1 J^T`` (J the frame Jacobian at the tip in LOCAL_WORLD_ALIGNED,
   linear then angular). Paths with a ``<mimic>`` joint must be refused with a RobotFileError
   naming it; the part of the path above it is compared.
2. Property tests (hypothesis): random well-formed URDF trees against Pinocchio's
   ``buildModelFromXML`` of the same text, and malformed URDFs and DH tables, which must give a
   RobotFileError with its place (file, chain, element, key), never another exception, never NaN.

The Pinocchio tests skip when Pinocchio or example-robot-data are missing, unless
``PKMSTIFF_REQUIRE_PIN=1``: then they fail (as tests/test_urdf.py).
"""

from __future__ import annotations

import math
import os
import re
import tempfile
import time

import hypothesis
import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

import pkmstiff
from pkmstiff.robotfile.urdf import parse_urdf

from helpers import HYPOTHESIS, eps_tol
from test_urdf import pin, robots  # noqa: F401 (fixtures)

#: every URDF of example-robot-data 4.x (those of an installed version that lacks one skip)
ERD_URDFS = (
    "a1_description/urdf/a1.urdf", "alex_description/urdf/alex_nub_hands.urdf",
    "alex_description/urdf/alex_psyonic_hands.urdf", "alex_description/urdf/alex_sake_hands.urdf",
    "alexander_description/urdf/alexander_v1.lowerBodyOnly.urdf",
    "allegro_hand_description/urdf/allegro_left_hand.urdf",
    "allegro_hand_description/urdf/allegro_right_hand.urdf",
    "anymal_b_simple_description/robots/anymal-kinova.urdf",
    "anymal_b_simple_description/robots/anymal.urdf",
    "anymal_c_simple_description/urdf/anymal.urdf",
    "asr_twodof_description/urdf/TwoDofs.urdf", "b1_description/urdf/b1-z1.urdf",
    "b1_description/urdf/b1.urdf", "baxter_description/urdf/baxter.urdf",
    "bolt_description/robots/bolt.urdf", "borinot_description/urdf/borinot_flying_arm_2.urdf",
    "centauro_description/urdf/centauro.urdf",
    "double_pendulum_description/urdf/double_pendulum.urdf",
    "double_pendulum_description/urdf/double_pendulum_continuous.urdf",
    "double_pendulum_description/urdf/double_pendulum_simple.urdf",
    "finger_edu_description/robots/finger_edu.urdf", "g1_description/urdf/g1_29dof_rev_1_0.urdf",
    "g1_description/urdf/g1_29dof_with_hand_rev_1_0.urdf", "go1_description/urdf/go1.urdf",
    "go2_description/urdf/go2.urdf", "hextilt_description/urdf/hextilt_flying_arm_5.urdf",
    "human_description/robots/human.urdf", "hyq_description/robots/hyq_no_sensors.urdf",
    "icub_description/robots/icub.urdf", "icub_description/robots/icub_reduced.urdf",
    "iris_description/robots/iris.urdf", "kinova_description/robots/kinova.urdf",
    "laikago_description/urdf/laikago.urdf", "panda_description/urdf/panda_collision.urdf",
    "pr2_description/urdf/pr2.urdf", "quadruped_description/urdf/quadruped.urdf",
    "romeo_description/urdf/romeo.urdf", "romeo_description/urdf/romeo_laas_small.urdf",
    "romeo_description/urdf/romeo_small.urdf",
    "simple_humanoid_description/urdf/simple_humanoid.urdf",
    "simple_humanoid_description/urdf/simple_humanoid_classical.urdf",
    "so_arm_description/urdf/so100.urdf", "so_arm_description/urdf/so101.urdf",
    "solo_description/robots/solo.urdf", "solo_description/robots/solo12.urdf",
    "talos_data/robots/talos_full_v2.urdf", "talos_data/robots/talos_full_v2_box.urdf",
    "talos_data/robots/talos_left_arm.urdf", "talos_data/robots/talos_reduced.urdf",
    "talos_data/robots/talos_reduced_box.urdf", "talos_data/robots/talos_reduced_corrected.urdf",
    "tiago_description/robots/tiago.urdf", "tiago_description/robots/tiago_dual.urdf",
    "tiago_description/robots/tiago_no_hand.urdf", "tiago_pro_description/robots/tiago_pro.urdf",
    "ur_description/urdf/ur10_joint_limited_robot.urdf", "ur_description/urdf/ur3_gripper.urdf",
    "ur_description/urdf/ur3_joint_limited_robot.urdf", "ur_description/urdf/ur3_robot.urdf",
    "ur_description/urdf/ur5_gripper.urdf", "ur_description/urdf/ur5_joint_limited_robot.urdf",
    "ur_description/urdf/ur5_robot.urdf", "xarm_description/urdf/xarm7.urdf",
    "z1_description/urdf/z1.urdf",
)  # ur10_robot.urdf and panda.urdf: tests/test_urdf.py; ur3.urdf has no robot name (urdfdom
#    refuses it)

#: the stiff 6-dof spring (N/m, N m/rad) put at the tip of a path with fewer than six
#: independent joint directions, which pkmstiff would refuse as rigid
TIP_SPRING = np.diag([1e7] * 3 + [1e5] * 3)


# -- the reference: Pinocchio, continuous joints (nq = 2) included ---------------------------------
def pin_q(pin, model, q: dict) -> np.ndarray:
    """Pinocchio's configuration (nq,) with the joints of ``q`` (name: value) set, others at the
    neutral configuration; a continuous joint (unit complex number) gets (cos, sin)."""
    x = pin.neutral(model)
    for name, value in q.items():
        joint = model.joints[model.getJointId(name)]
        if joint.nq == 2:
            x[joint.idx_q:joint.idx_q + 2] = math.cos(value), math.sin(value)
        else:
            x[joint.idx_q] = value
    return x


def pin_pose_jacobian(pin, model, tip: str, q: dict, joints, base: str | None = None) -> tuple:
    """Pinocchio's tip frame (4, 4) in the frame of link ``base`` (default the root link) and
    its frame Jacobian (6, n) at the tip's origin, axes of that frame, linear then angular, over
    ``joints`` (in that order)."""
    data = model.createData()
    x = pin_q(pin, model, q)
    pin.forwardKinematics(model, data, x)
    pin.updateFramePlacements(model, data)
    fid = model.getFrameId(tip, pin.BODY)
    J = pin.computeFrameJacobian(model, data, x, fid, pin.LOCAL_WORLD_ALIGNED)
    J = np.asarray(J).reshape(6, model.nv)  # Pinocchio returns a (6,) vector where nv is 1
    cols = [model.joints[model.getJointId(name)].idx_v for name in joints]
    T, J = data.oMf[fid].homogeneous.copy(), J[:, cols]
    if base is not None:  # from the root's frame to the base link's
        T_base = data.oMf[model.getFrameId(base, pin.BODY)].homogeneous
        T = np.linalg.solve(T_base, T)
        J = np.kron(np.eye(2), T_base[:3, :3].T) @ J
    return T, J


def scaled_error(C, C_ref) -> tuple:
    """max |C - C_ref|_ij / sqrt(C_ref_ii C_ref_jj) and the condition number of C_ref so scaled."""
    d = np.sqrt(np.diag(C_ref))
    S = np.outer(d, d)
    return float((np.abs(C - C_ref) / S).max()), float(np.linalg.cond(C_ref / S))


def longest_path(tree) -> tuple:
    """(root link, leaf link) of the root-to-leaf path with the most movable joints (ties: the
    leaf whose name sorts last), from pkmstiff's own reading of the tree."""
    parents = {j.parent for j in tree.joints.values()}
    root = next(link for link in tree.links if link not in tree.parent_joint)
    best = max((sum(j.type != "fixed" for j in tree.path_joints(root, leaf)), leaf)
               for leaf in tree.links if leaf not in parents and leaf != root)
    return root, best[1]


def compare_with_pinocchio(pin, path, model, base, tip, joints, rng, n=5, target=True):
    """Build the chain base -> tip (a stiff tip spring where J has rank < 6) and compare, at ``n``
    random joint values within pkmstiff's limits, its tool pose and compliance with Pinocchio."""
    names = [j.name for j in joints]
    k = {name: 1.0e4 * (1.0 + i) for i, name in enumerate(names)}  # distinct: misplaced shows
    probe = {name: rng.uniform(-1.0, 1.0) for name in names}
    sv = np.linalg.svd(pin_pose_jacobian(pin, model, tip, probe, names, base)[1], compute_uv=False)
    spring = len(sv) < 6 or sv[5] < 1e-6 * sv[0]  # (nearly) fewer than 6 directions
    element = {"file": str(path), "base": base, "tip": tip, "stiffness": k}
    data = {"format": "pkmstiff/1", "units": {"length": "m", "force": "N"},
            "chains": [{"name": "arm", "elements": [{"urdf": element}]
                        + ([{"spring": "tip"}] if spring else [])}]}
    if spring:
        data["springs"] = {"tip": {"stiffness": TIP_SPRING.tolist()}}
    robot = pkmstiff.robot_from_dict(data, source=str(path))
    chain = robot.chains[0]
    assert [chain.variables[i].label for i in chain.actuated] == names
    lower, upper = chain.joint_limits
    reach = 1.0 + float(np.abs(chain.constants[:, :3, 3]).sum())  # bounds |p| and its round-off
    for j, i in zip(joints, chain.actuated):  # the limits are the file's, as urdfdom reads them
        iq = model.joints[model.getJointId(j.name)].idx_q
        if j.type in ("revolute", "prismatic") and np.isfinite([lower[i], upper[i]]).all():
            assert (lower[i], upper[i]) == (model.lowerPositionLimit[iq],
                                            model.upperPositionLimit[iq])
    for _ in range(n):
        lo = np.where(np.isfinite(lower[chain.actuated]), lower[chain.actuated], -np.pi)
        hi = np.where(np.isfinite(upper[chain.actuated]), upper[chain.actuated], np.pi)
        qv = rng.uniform(lo, hi)
        q = dict(zip(names, qv))
        T_ref, J = pin_pose_jacobian(pin, model, tip, q, names, base)
        posture = robot.posture(actuated=qv)
        R = Rotation.from_rotvec(posture.rotation[0]).as_matrix()
        # each of the chain's ~3n products of 4x4 transforms rounds ~eps of the reach (positions)
        # or of 1 (rotations), on both sides; the rotation vector's round trip adds a few eps
        tol = eps_tol(3 * len(names) + 10)
        np.testing.assert_allclose(R, T_ref[:3, :3], rtol=0, atol=tol)
        np.testing.assert_allclose(posture.position[0], T_ref[:3, 3], rtol=0, atol=tol * reach)
        C_ref = J @ np.diag([1.0 / k[name] for name in names]) @ J.T
        if spring:  # the tip spring, from the tip's axes to the world's: blockdiag(R, R)
            B = np.kron(np.eye(2), T_ref[:3, :3])
            C_ref = C_ref + B @ np.linalg.inv(TIP_SPRING) @ B.T
        C = robot.stiffness(posture).compliance
        err, cond = scaled_error(C, C_ref)
        # pkmstiff solves the bordered system of eq. 9 and inverts back: round-off ~100 eps
        # times the condition number of the diagonally scaled compliance per stage, a stage per
        # ~6 joints of the chain (the Jacobian's columns summed through the chain)
        assert err <= eps_tol(cond * max(1.0, len(names) / 6)), (err, cond)
        assert not target or err <= 1e-10  # the target


@pytest.mark.parametrize("rel", ERD_URDFS, ids=[p.split("/")[-1] for p in ERD_URDFS])
def test_example_robot_data_equals_pinocchio(pin, robots, rel):  # noqa: F811
    path = robots / rel
    if not path.is_file():
        pytest.skip(f"{rel} is not in this version of example-robot-data")
    model = pin.buildModelFromUrdf(str(path))
    tree = parse_urdf(path.read_text(), str(path))
    base, tip = longest_path(tree)
    joints = [j for j in tree.path_joints(base, tip) if j.type != "fixed"]
    rng = np.random.default_rng(sum(map(ord, rel)))  # a seed per file, the same every run
    mimic = [i for i, j in enumerate(joints) if j.mimic is not None]
    if mimic:  # documented: refused, naming the joint; the path above it is compared
        first = joints[mimic[0]]
        with pytest.raises(pkmstiff.RobotFileError,
                           match=f"joint '{re.escape(first.name)}' .* mimics") as e:
            pkmstiff.from_urdf(path, base=base, tip=tip,
                               stiffness={j.name: 1.0 for j in joints})
        assert (e.value.file, e.value.chain, e.value.key) == (str(path), "arm", "urdf.tip")
        tip, joints = first.parent, joints[:mimic[0]]
        if not joints:
            return
    compare_with_pinocchio(pin, path, model, base, tip, joints, rng)


# -- property tests: random well-formed trees against Pinocchio ------------------------------------
#: the suite's settings (50 examples per property, a few seconds; PKMSTIFF_HYPOTHESIS_EXAMPLES=2000
#: for a longer hunt), large examples (texts of 7 joints) allowed
FUZZ = settings(HYPOTHESIS, suppress_health_check=[HealthCheck.too_slow,
                                                   HealthCheck.data_too_large])


def _text(x: float, style: int) -> str:
    """A float written as a URDF author might: shortest repr, exponent, or fixed digits."""
    return (repr(float(x)), f"{x:.6e}", f"{x:.9f}")[style % 3]


@st.composite
def urdf_trees(draw):
    """(URDF text, base link, tip link): a random tree of 1 to 7 joints (fixed, revolute,
    prismatic, continuous; random parents), random origins (rpy in (-pi, pi), some attributes
    left out), random axes (coordinate axes, negative, scaled, skew, or left out: 1 0 0) and
    limits; base an ancestor of tip."""
    n = draw(st.integers(1, 7))
    length, angle = st.floats(-1.0, 1.0), st.floats(-math.pi, math.pi)
    style = draw(st.integers(0, 2))
    parents, lines = [], ['<robot name="fuzz">'] + [f'<link name="l{i}"/>' for i in range(n + 1)]
    for i in range(n):
        parent = draw(st.integers(0, i))
        parents.append(parent)
        kind = draw(st.sampled_from(["fixed", "revolute", "prismatic", "continuous"]))
        parts = [f'<joint name="j{i}" type="{kind}"><parent link="l{parent}"/>'
                 f'<child link="l{i + 1}"/>']
        attrs = []
        if draw(st.booleans()):
            attrs.append('xyz="%s"' % " ".join(_text(x, style) for x in draw(
                st.lists(length, min_size=3, max_size=3))))
        if draw(st.booleans()):
            attrs.append('rpy="%s"' % " ".join(_text(x, style) for x in draw(
                st.lists(angle, min_size=3, max_size=3))))
        if attrs or draw(st.booleans()):
            parts.append(f'<origin {" ".join(attrs)}/>')
        axis = draw(st.one_of(
            st.none(),
            st.tuples(st.sampled_from(range(3)), st.sampled_from([1.0, -1.0, 2.5, -0.3])).map(
                lambda c: [c[1] if k == c[0] else 0.0 for k in range(3)]),
            st.lists(st.floats(-2.0, 2.0), min_size=3, max_size=3).filter(
                lambda v: np.linalg.norm(v) > 0.1)))
        if axis is not None:
            parts.append('<axis xyz="%s"/>' % " ".join(_text(x, style) for x in axis))
        if kind in ("revolute", "prismatic") or (kind == "continuous" and draw(st.booleans())):
            lo = draw(st.floats(-3.0, 0.5))
            hi = lo + draw(st.floats(0.05, 3.0))
            parts.append(f'<limit lower="{_text(lo, style)}" upper="{_text(hi, style)}" '
                         'effort="10" velocity="1"/>')
        lines.append("".join(parts) + "</joint>")
    lines.append("</robot>")
    tip = draw(st.integers(1, n))
    ancestors, link = [tip], tip
    while link != 0:
        link = parents[link - 1]
        ancestors.append(link)
    base = draw(st.sampled_from(ancestors[1:]))
    return "\n".join(lines), f"l{base}", f"l{tip}"


@FUZZ
@given(urdf_trees(), st.integers(0, 2**32 - 1))
def test_random_trees_equal_pinocchio(pin, case, seed):  # noqa: F811
    text, base, tip = case
    model = pin.buildModelFromXML(text)
    tree = parse_urdf(text)
    joints = [j for j in tree.path_joints(base, tip) if j.type != "fixed"]
    hypothesis.assume(joints)  # a path of fixed joints only has no joint variables to give
    with tempfile.TemporaryDirectory() as folder:
        path = os.path.join(folder, "fuzz.urdf")
        with open(path, "w") as f:
            f.write(text)
        # a random chain can be near a singularity: the tolerance follows the condition number,
        # the absolute 1e-10 is for the real arms above
        compare_with_pinocchio(pin, path, model, base, tip, joints, np.random.default_rng(seed),
                               n=2, target=False)


# -- property tests: malformed URDFs ---------------------------------------------------------------
BAD_NUMBERS = ["nan", "NaN", "inf", "-inf", "infinity", "1e999", "-1e400", "abc", "", "1_0",
               "0x10", "1,5", "--1", "1e", "."]


def load_element(tmp: str, text, urdf: dict | None = None, spring: bool = True):
    """Write ``text`` (str or bytes) as ``t.urdf`` in folder ``tmp`` and load a robot file whose
    chain is a ``fixed`` element then the ``urdf`` element (base l0, tip the deepest link, every
    joint of the file with a stiffness) and a stiff tip spring. Returns the robot, or the
    RobotFileError, whose place must be the robot file, chain 'arm', element 1, a urdf key."""
    path = os.path.join(tmp, "t.urdf")
    if text is not None:  # None: the file is there
        with open(path, "wb") as f:
            f.write(text.encode() if isinstance(text, str) else text)
    element = {"file": "t.urdf", "base": "l0", "tip": "l3",
               "stiffness": {f"j{i}": 1.0e3 * (i + 1) for i in range(3)}, **(urdf or {})}
    doc = {"format": "pkmstiff/1", "springs": {"tip": {"stiffness": TIP_SPRING.tolist()}},
           "chains": [{"name": "arm", "elements": [{"fixed": {"tz": 0.1}}, {"urdf": element}]
                       + ([{"spring": "tip"}] if spring else [])}]}
    robot_file = os.path.join(tmp, "robot.yaml")
    with open(robot_file, "w") as f:
        yaml.safe_dump(doc, f)
    try:
        return pkmstiff.load(robot_file)
    except pkmstiff.RobotFileError as exc:
        if not chain_level(exc):
            assert (exc.file, exc.chain, exc.element) == (robot_file, "arm", 1), exc
            assert exc.key is not None and exc.key.startswith("urdf"), exc
            assert str(exc).startswith(f"{robot_file}, chain 'arm', element 1, key '{exc.key}': ")
        return exc


def chain_level(exc) -> bool:
    """The chain's structure check (chains.py) refuses lengths such as 1e300, whose products
    overflow, with the file and the chain but no element (as for a ``fixed: {tx: 1e300}``)."""
    return (exc.chain == "arm" and exc.element is None
            and exc.reason.startswith("cannot check the chain's structure")
            and ("float range" in exc.reason or "float64" in exc.reason))


def assert_finite_results(robot):
    """A robot that loaded gives finite poses and compliances (never NaN), or, for magnitudes
    far apart (a 1e152 length, a joint 1e9 times softer than the tip spring), the analysis's
    documented NumericalError saying so."""
    chain = robot.chains[0]
    if not len(chain.actuated):  # no joint values to give (see test_no_actuated_joints below)
        return
    lower, upper = chain.joint_limits
    q = np.clip(np.zeros(len(chain.actuated)), lower[chain.actuated], upper[chain.actuated])
    posture = robot.posture(actuated=q)
    assert np.isfinite(posture.position).all() and np.isfinite(posture.rotation).all()
    try:
        compliance = robot.stiffness(posture).compliance
    except pkmstiff.NumericalError as exc:
        assert "float64" in str(exc) or "float range" in str(exc), exc
        return
    assert np.isfinite(compliance).all()


VALID = """<robot name="ok">
  <link name="l0"/><link name="l1"/><link name="l2"/><link name="l3"/>
  <joint name="j0" type="revolute"><parent link="l0"/><child link="l1"/>
    <origin xyz="0 0 0.2" rpy="0.1 0.2 0.3"/><axis xyz="0 0 1"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="j1" type="prismatic"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.3 0 0"/><axis xyz="0.6 0 -0.8"/>
    <limit lower="-0.1" upper="0.2" effort="1" velocity="1"/></joint>
  <joint name="j2" type="continuous"><parent link="l2"/><child link="l3"/>
    <origin xyz="0 0.1 0" rpy="0 -1 0"/><axis xyz="0 1 0"/></joint>
</robot>"""

#: (attribute, value) edits of VALID that are errors: the regex of the text to replace and its
#: replacement (the first occurrence after a random offset is taken)
PLACES = [r'xyz="0 0 0.2"', r'rpy="0.1 0.2 0.3"', r'xyz="0.6 0 -0.8"', r'lower="-0.1"',
          r'upper="2"', r'xyz="0 0.1 0"', r'rpy="0 -1 0"', r'xyz="0 1 0"']
STRUCTURAL = [
    ('<link name="l2"/>', '<link name="l2"/><link name="l2"/>'),           # duplicate link
    ('</robot>', '<joint name="j0" type="fixed"><parent link="l3"/><child link="l9"/></joint>'
                 '<link name="l9"/></robot>'),                              # duplicate joint
    ('<parent link="l2"/>', '<parent link="l7"/>'),                         # undefined parent
    ('<child link="l1"/>', '<child link="l5"/>'),                           # undefined child
    ('<parent link="l0"/>', '<parent link="l3"/>'),                         # a cycle l1 .. l3
    ('<parent link="l1"/><child link="l2"/>', '<parent link="l2"/><child link="l2"/>'),  # self
    ('</robot>', '<joint name="jx" type="fixed"><parent link="l0"/><child link="l2"/></joint>'
                 '</robot>'),                                               # two parents
    ('<joint name="j1" type="prismatic">', '<joint type="prismatic">'),     # no joint name
    ('type="continuous"', ''),                                              # no joint type
    ('type="continuous"', 'type="Continuous"'),                             # unknown type
    ('type="continuous"', 'type="floating"'),                               # unsupported
    ('type="prismatic"', 'type="planar"'),                                  # unsupported
    ('<link name="l3"/>', '<link name="l3"/><link/>'),                      # no link name
    ('<parent link="l2"/>', '<parent/>'),                                   # no parent link
    ('<child link="l3"/>', ''),                                             # no child
    ('<axis xyz="0 1 0"/>', '<axis xyz="0 0 0"/>'),                         # zero axis
    ('lower="-2" upper="2"', 'lower="2" upper="-2"'),                       # empty range
    ('<robot name="ok">', '<robt name="ok">'),                              # not XML
    ('<robot name="ok">', '<html>'),                                        # no <robot>
    ('<axis xyz="0 1 0"/>', '<axis xyz="0 1 0"/><mimic joint="j0"/>'),      # mimic on the path
]


@FUZZ
@given(st.sampled_from(PLACES), st.sampled_from(BAD_NUMBERS), st.integers(1, 4),
       st.booleans())
def test_bad_numbers_are_refused_with_the_place(place, bad, count, pad):
    attr = place.split("=")[0]
    values = " ".join([bad] * count) if count != 3 else " ".join(["0", bad, "1"])
    if count == 1 and attr in ("lower", "upper"):
        values = bad
    if count == 3 and attr in ("lower", "upper"):
        values = "1 2 3"  # three numbers where one is expected
    values = f"  {values} " if pad else values
    text = re.sub(place, f'{attr}="{values}"', VALID, count=1)
    with tempfile.TemporaryDirectory() as tmp:
        out = load_element(tmp, text)
    assert isinstance(out, pkmstiff.RobotFileError), (text, out)
    assert out.key == "urdf.file" and "joint 'j" in out.reason


@pytest.mark.parametrize("edit", STRUCTURAL, ids=[f"structural{i}" for i in range(len(STRUCTURAL))])
def test_malformed_trees_are_refused_with_the_place(tmp_path, edit):
    old, new = edit
    assert old in VALID
    out = load_element(str(tmp_path), VALID.replace(old, new, 1))
    assert isinstance(out, pkmstiff.RobotFileError), (edit, out)
    if "mimic" in new:
        assert out.key == "urdf.tip" and "joint 'j2'" in out.reason and "mimics" in out.reason


def test_empty_truncated_binary_and_huge_files(tmp_path):
    for text in ("", "   \n", "\ufeff", VALID[:40], VALID[: len(VALID) // 2], b"\xff\xfe\x00r",
                 b"\x00" * 100, "<robot/>", "<robot name='x'><link name='l0'/></robot>"):
        out = load_element(str(tmp_path), text)
        assert isinstance(out, pkmstiff.RobotFileError), (text, out)
    from pkmstiff.robotfile import MAX_FILE_BYTES

    with open(tmp_path / "t.urdf", "wb") as f:  # past the reader's limit: refused unread
        f.truncate(MAX_FILE_BYTES + 1)  # (sparse: no disk space used)
    out = load_element(str(tmp_path), None)
    assert isinstance(out, pkmstiff.RobotFileError) and "MAX_FILE_BYTES" in out.reason, out
    # a long file within the limit reads in linear time: 20,000 links in a chain of fixed joints
    n = 20000
    text = ('<robot name="long">' + "".join(f'<link name="l{i}"/>' for i in range(n))
            + "".join(f'<joint name="f{i}" type="fixed"><parent link="l{i}"/><child '
                      f'link="l{i + 1}"/></joint>' for i in range(n - 1)) + "</robot>")
    start = time.perf_counter()
    tree = parse_urdf(text)
    assert len(tree.path_joints("l0", f"l{n - 1}")) == n - 1
    assert time.perf_counter() - start < 10.0  # ~0.5 s; quadratic would be minutes


@st.composite
def mutated_trees(draw):
    """(text, base, tip, stiffness): a random tree of ``urdf_trees`` with one random edit: a
    slice deleted, a number token replaced by a bad one or a random float (huge, tiny, negative
    zero), a line duplicated, or a link name of a joint changed."""

    text, base, tip = draw(urdf_trees())
    tree = parse_urdf(text)
    stiffness = {n: 1.0e3 for n, j in tree.joints.items() if j.type != "fixed"}
    kind = draw(st.integers(0, 3))
    if kind == 0:
        i = draw(st.integers(0, len(text)))
        j = draw(st.integers(i, min(len(text), i + 40)))
        text = text[:i] + text[j:]
    elif kind == 1:
        tokens = list(re.finditer(r"-?\d+\.?\d*(?:e[-+]?\d+)?", text))
        m = draw(st.sampled_from(tokens))
        new = draw(st.one_of(st.sampled_from(BAD_NUMBERS),
                             st.floats(allow_nan=False, allow_infinity=False).map(repr),
                             st.sampled_from(["1e300", "-1e300", "1e-320", "-0.0", "0"])))
        text = text[:m.start()] + new + text[m.end():]
    elif kind == 2:
        lines = text.split("\n")
        k = draw(st.integers(0, len(lines) - 1))
        text = "\n".join(lines[:k + 1] + [lines[k]] + lines[k + 1:])
    else:
        links = list(re.finditer(r'link="l(\d+)"', text))
        m = draw(st.sampled_from(links))
        text = text[:m.start()] + f'link="l{draw(st.integers(0, 9))}"' + text[m.end():]
    return text, base, tip, stiffness


@FUZZ
@given(mutated_trees())
def test_mutated_trees_load_or_give_a_robot_file_error(case):
    """Whatever the edit, the reader either builds the robot (and its results are finite) or
    raises a RobotFileError with its place: never another exception, never NaN."""
    text, base, tip, stiffness = case
    with tempfile.TemporaryDirectory() as tmp:
        out = load_element(tmp, text, {"base": base, "tip": tip, "stiffness": stiffness})
    if not isinstance(out, pkmstiff.RobotFileError):
        assert_finite_results(out)


# -- property tests: DH tables ---------------------------------------------------------------------
def dh_document(rows, convention="standard"):
    return {"format": "pkmstiff/1", "springs": {"tip": {"stiffness": TIP_SPRING.tolist()}},
            "chains": [{"name": "arm", "elements": [
                {"fixed": {"tz": 0.1}}, {"dh": {"convention": convention, "rows": rows}},
                {"spring": "tip"}]}]}


def load_dh(value, convention="standard"):
    """The robot of a chain ``fixed``, ``dh`` (rows ``value``), tip spring; or the RobotFileError,
    whose place must be the file, chain 'arm', element 1, a ``dh`` key."""
    try:
        return pkmstiff.robot_from_dict(dh_document(value, convention), source="dh.yaml")
    except pkmstiff.RobotFileError as exc:
        if not chain_level(exc):
            assert (exc.file, exc.chain, exc.element) == ("dh.yaml", "arm", 1), exc
            assert exc.key is not None and exc.key.startswith("dh"), exc
        return exc


ANY_VALUE = st.one_of(
    st.floats(), st.integers(-10**400, 10**400), st.booleans(), st.none(),
    st.sampled_from(["90deg", "1.5rad", "7e4", "abc", "nan", "inf", "1e999", "", "90 degrees",
                     "revolute", "prismatic", "Revolute", "rotary", "true"]),
    st.lists(st.floats(), max_size=3), st.dictionaries(st.sampled_from(["a", "x"]), st.floats(),
                                                       max_size=2))
ROW_KEYS = ["a", "alpha", "d", "theta", "joint", "stiffness", "offset", "limits", "passive",
            "initial", "name", "typo"]


@st.composite
def dh_rows(draw):
    """A DH table of 1 to 7 valid rows, then random keys of random rows given random values (or
    removed), and sometimes a row that is not a mapping."""
    n = draw(st.integers(1, 7))
    rows = []
    for i in range(n):
        row = {"a": draw(st.floats(-1, 1)), "alpha": draw(st.floats(-3.2, 3.2)),
               "d": draw(st.floats(-1, 1)), "stiffness": 1.0e3 * (i + 1)}
        if draw(st.booleans()):
            row["joint"] = "prismatic"
        rows.append(row)
    for _ in range(draw(st.integers(1, 3))):
        row = rows[draw(st.integers(0, n - 1))]
        key = draw(st.sampled_from(ROW_KEYS))
        if draw(st.integers(0, 4)) == 0:
            row.pop(key, None)
        else:
            row[key] = draw(ANY_VALUE)
    if draw(st.integers(0, 5)) == 0:
        rows[draw(st.integers(0, n - 1))] = draw(ANY_VALUE)
    return rows


def _extreme(value, bound=1e6) -> bool:
    """Some number in ``value`` (nested lists and mappings) beyond +-bound."""
    if isinstance(value, dict):
        return any(_extreme(v, bound) for v in value.values())
    if isinstance(value, list):
        return any(_extreme(v, bound) for v in value)
    return isinstance(value, (int, float)) and not isinstance(value, bool) and abs(value) > bound


@FUZZ
@given(dh_rows(), st.sampled_from(["standard", "modified"]))
def test_dh_tables_load_or_give_a_robot_file_error(rows, convention):
    try:
        out = load_dh(rows, convention)
    except pkmstiff.ChainRigidityError:
        # reported: the structure check at the initial values, e.g. a prismatic joint started
        # at 6e8 m, can miss the tip spring's directions (chains.py); only for such values
        assert _extreme(rows), rows
        return
    if not isinstance(out, pkmstiff.RobotFileError):
        assert_finite_results(out)


@pytest.mark.parametrize("value, key, match", [
    ({"a": float("nan"), "stiffness": 1.0}, "dh.rows[0].a", "finite"),
    ({"alpha": float("inf"), "stiffness": 1.0}, "dh.rows[0].alpha", "finite"),
    ({"d": "1e999", "stiffness": 1.0}, "dh.rows[0].d", "range"),
    ({"theta": "pi/2", "stiffness": 1.0}, "dh.rows[0].theta", "angle"),
    ({"stiffness": float("nan")}, "dh.rows[0].stiffness", "finite"),
    ({"stiffness": 0.0}, "dh.rows[0].stiffness", "positive"),
    ({}, "dh.rows[0].stiffness", "needs a stiffness"),
    ({"joint": "rotary", "stiffness": 1.0}, "dh.rows[0].joint", "revolute, prismatic"),
    ({"joint": ["revolute"], "stiffness": 1.0}, "dh.rows[0].joint", "revolute, prismatic"),
    ({"joint": None, "stiffness": 1.0}, "dh.rows[0].joint", "revolute, prismatic"),
    ({"limits": [float("nan"), 1.0], "stiffness": 1.0}, "dh.rows[0].limits", "finite"),
    ({"limits": [2.0, 1.0], "stiffness": 1.0}, "dh.rows[0].limits", "above"),
    ({"limits": 1.0, "stiffness": 1.0}, "dh.rows[0].limits", r"\[lower, upper\]"),
    ({"limits": {"lower": 1}, "stiffness": 1.0}, "dh.rows[0].limits", r"\[lower, upper\]"),
    ({"initial": float("nan"), "stiffness": 1.0}, "dh.rows[0].initial", "finite"),
    ({"passive": "yes"}, "dh.rows[0].passive", "true or false"),
    ({"passive": True, "stiffness": 1.0}, "dh.rows[0].stiffness", "passive"),
    ({"name": 3, "stiffness": 1.0}, "dh.rows[0].name", "string"),
    ({"alhpa": 1.0, "stiffness": 1.0}, "dh.rows[0].alhpa", "alpha"),
    ([0.1, 0.0, 0.2, 0.0], "dh.rows[0]", "mapping"),
    ("a: 1", "dh.rows[0]", "mapping"),
])
def test_dh_errors_name_the_row_and_key(value, key, match):
    out = load_dh([value])
    assert isinstance(out, pkmstiff.RobotFileError), out
    assert out.key == key and re.search(match, out.reason), (out.key, out.reason)


@pytest.mark.parametrize("value, key", [
    (None, "dh"), ([], "dh"), ({"convention": "standard"}, "dh.rows"),
    ({"convention": "standard", "rows": []}, "dh.rows"),
    ({"convention": "standard", "rows": {"a": 1}}, "dh.rows"),
    ({"convention": "craig", "rows": [{"stiffness": 1.0}]}, "dh.convention"),
    ({"convention": ["standard"], "rows": [{"stiffness": 1.0}]}, "dh.convention"),
    ({"rows": [{"stiffness": 1.0}]}, "dh.convention"),
])
def test_dh_element_errors(value, key):
    doc = dh_document([])
    doc["chains"][0]["elements"][1] = {"dh": value}
    with pytest.raises(pkmstiff.RobotFileError) as info:
        pkmstiff.robot_from_dict(doc, source="dh.yaml")
    err = info.value
    assert (err.file, err.chain, err.element) == ("dh.yaml", "arm", 1)
    assert err.key is not None and err.key.startswith(key), err.key


def test_no_actuated_joints(tmp_path):
    """A path of fixed joints (and a spring) has no joint values: posture(actuated=[]) is its one
    posture."""
    text = VALID.replace('type="revolute"', 'type="fixed"').replace(
        'type="prismatic"', 'type="fixed"').replace('type="continuous"', 'type="fixed"')
    robot = load_element(str(tmp_path), text, {"stiffness": {}})
    assert not isinstance(robot, pkmstiff.RobotFileError), robot
    posture = robot.posture(actuated=np.zeros(0))
    assert np.isfinite(robot.stiffness(posture).compliance).all()


@pytest.mark.parametrize("kind", ["floating", "planar", "mimic"])
def test_unsupported_joints_on_the_path_are_named_elsewhere_ignored(tmp_path, kind):
    """A floating, planar or mimic joint on the chain is refused, naming it; the same joint on
    another branch of the tree does not matter (a humanoid's floating root, a gripper's mimic
    finger)."""
    def with_joint(parent: str) -> str:
        body = (f'type="{kind}"' if kind != "mimic" else 'type="revolute"')
        extra = ('<mimic joint="j0"/><limit lower="-1" upper="1" effort="1" velocity="1"/>'
                 if kind == "mimic" else "")
        return VALID.replace("</robot>", f'<link name="x"/><joint name="jx" {body}><parent '
                             f'link="{parent}"/><child link="x"/>{extra}</joint></robot>')

    out = load_element(str(tmp_path), with_joint("l1"))  # off the path l0 -> l3
    assert not isinstance(out, pkmstiff.RobotFileError), out
    assert_finite_results(out)
    stiffness = {"j0": 1e3, "j1": 1e3, "j2": 1e3} | ({"jx": 1e3} if kind == "mimic" else {})
    out = load_element(str(tmp_path), with_joint("l3"), {"tip": "x", "stiffness": stiffness})
    assert isinstance(out, pkmstiff.RobotFileError), out
    assert "joint 'jx'" in out.reason and ("mimics" if kind == "mimic" else kind) in out.reason


def test_default_namespace_and_byte_order_mark(tmp_path):
    """<robot xmlns="..."> (tags then carry the namespace in ElementTree) and a UTF-8 byte-order
    mark read as the plain file does."""
    plain = load_element(str(tmp_path), VALID)
    for text in (VALID.replace('<robot name="ok">', '<robot xmlns="http://www.ros.org" '
                                                    'name="ok">'), "\ufeff" + VALID):
        other = load_element(str(tmp_path), text)
        assert not isinstance(other, pkmstiff.RobotFileError), other
        q = [0.3, 0.05, -1.0]
        a, b = plain.posture(actuated=q), other.posture(actuated=q)
        assert np.array_equal(a.position, b.position) and np.array_equal(a.rotation, b.rotation)
