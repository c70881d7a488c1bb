"""The ``urdf`` element and ``pkmstiff.from_urdf`` against independent truth.

Real URDFs nobody here wrote (example-robot-data: the UR10 and the Panda) and synthetic ones with
skew axes, non-trivial rpy and prismatic joints are read by pkmstiff and by Pinocchio's URDF parser
(urdfdom); at random joint values within the limits, pkmstiff's tool pose must equal Pinocchio's
forward kinematics and pkmstiff's unloaded compliance must equal J K^-1 J^T, J Pinocchio's 6 x n
frame Jacobian at the tool point in LOCAL_WORLD_ALIGNED (linear, then angular: pkmstiff's twist
convention). The tests that need Pinocchio or example-robot-data skip when they are missing, unless
``PKMSTIFF_REQUIRE_PIN=1`` (``.ci/run`` sets it): then they fail.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import os
from pathlib import Path

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

import pkmstiff
from pkmstiff.kinematics import forward
from pkmstiff.robotfile.urdf import rpy_matrix

from helpers import EPS, eps_tol

UR10_JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint",
               "wrist_2_joint", "wrist_3_joint")
PANDA_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))


def _missing(what: str, why: str):
    if os.environ.get("PKMSTIFF_REQUIRE_PIN") == "1":
        pytest.fail(f"PKMSTIFF_REQUIRE_PIN=1 but {what} is not available: {why}")
    pytest.skip(f"{what} is not available ({why}); pip install 'pin>=2.7' 'example-robot-data>=4' "
                "(both in pkmstiff[test])")


@pytest.fixture(scope="module")
def pin():
    try:
        return importlib.import_module("pinocchio")
    except ImportError as exc:
        _missing("Pinocchio (pip package pin)", str(exc))


def robots_dir() -> Path | None:
    """example-robot-data's ``robots`` folder: the Python module of older wheels, else the cmeel
    prefix of the 6.x wheels (which ship no Python module); None where it is not installed."""
    try:
        erd = importlib.import_module("example_robot_data")
        path = Path(erd.getModelPath("ur_description/urdf/ur10_robot.urdf")) / "ur_description"
        if path.is_dir():
            return path.parent
    except (ImportError, AttributeError, OSError, ValueError):
        pass
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        return None
    path = Path(dist.locate_file("cmeel.prefix/share/example-robot-data/robots"))
    return path if path.is_dir() else None


@pytest.fixture(scope="module")
def robots():
    path = robots_dir()
    if path is None:
        _missing("example-robot-data", "its robots folder was not found")
    return path


def stiffnesses(joints, k0=2.0e4) -> dict:
    """Distinct joint stiffnesses (N m/rad), spread by a factor 7 so that an entry in the wrong
    place shows."""
    return {j: k0 * (1.0 + i) for i, j in enumerate(joints)}


# -- the reference: Pinocchio ------------------------------------------------------------------------
def pin_reference(pin, model, tip: str, q_arm: dict, k: dict):
    """Pinocchio's tool frame (4, 4) and J K^-1 J^T (6, 6) at joint values ``q_arm`` (other joints
    0), J the frame Jacobian at ``tip``'s origin, world-aligned axes, over the joints of ``k``."""
    data = model.createData()
    q = pin.neutral(model)
    for name, value in q_arm.items():
        q[model.joints[model.getJointId(name)].idx_q] = value
    pin.forwardKinematics(model, data, q)
    pin.updateFramePlacements(model, data)
    fid = model.getFrameId(tip)
    J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)
    cols = [model.joints[model.getJointId(name)].idx_v for name in k]
    Ja = J[:, cols]
    C = Ja @ np.diag([1.0 / k[name] for name in k]) @ Ja.T
    return data.oMf[fid].homogeneous.copy(), C, Ja


def random_joints(model, joints, rng) -> dict:
    lo, hi = model.lowerPositionLimit, model.upperPositionLimit
    out = {}
    for name in joints:
        i = model.joints[model.getJointId(name)].idx_q
        out[name] = rng.uniform(lo[i], hi[i])
    return out


def chain_variables(chain, q: dict) -> np.ndarray:
    """The chain's variable vector (n_vars,) with its actuated joints at ``q`` (by label), springs
    at zero."""
    x = np.array(chain.initial, dtype=float)
    for i in chain.actuated:
        x[i] = q[chain.variables[i].label]
    return x


def scaled_error(C, C_ref) -> tuple:
    """max |C - C_ref|_ij / sqrt(C_ref_ii C_ref_jj) (relative to the diagonal, so independent of
    the units of the twist and wrench components) and the condition number of C_ref so scaled."""
    d = np.sqrt(np.diag(C_ref))
    S = np.outer(d, d)
    return float((np.abs(C - C_ref) / S).max()), float(np.linalg.cond(C_ref / S))


def check_against_pinocchio(pin, robot, model, tip, k, rng, n=6, ik=True):
    """At ``n`` random joint values within the limits: the tool pose by pkmstiff's forward
    kinematics, the joint values its inverse kinematics finds from Pinocchio's pose, and the
    unloaded compliance, each against Pinocchio."""
    chain = robot.chains[0]
    reach = 1.0 + float(np.abs(chain.constants[:, :3, 3]).sum())  # bounds |p| and its round-off
    for _ in range(n):
        q = random_joints(model, k, rng)
        T_ref, C_ref, J = pin_reference(pin, model, tip, q, k)
        T = forward(chain, chain_variables(chain, q)).matrix[0]
        # each of the chain's ~3n products of 4x4 transforms rounds ~eps of the reach (positions)
        # or of 1 (rotations); both sides do this: 100 eps per product covers both
        tol = eps_tol(3 * len(k))
        np.testing.assert_allclose(T[:3, :3], T_ref[:3, :3], rtol=0, atol=tol)
        np.testing.assert_allclose(T[:3, 3], T_ref[:3, 3], rtol=0, atol=tol * reach)
        if not ik:
            continue
        rotvec = Rotation.from_matrix(T_ref[:3, :3]).as_rotvec()
        posture = robot.posture(T_ref[:3, 3], rotvec,
                                initial={chain.name: chain_variables(chain, q)})
        found = posture.actuated(chain.name)
        want = np.array([q[chain.variables[i].label] for i in chain.actuated])
        dq = np.mod(found - want + np.pi, 2 * np.pi) - np.pi  # pkmstiff wraps to (-pi, pi]
        # the start is the solution: the pose residual is round-off (~100 eps reach), a joint
        # error that of the residual over J's smallest singular value (angular rows in length)
        Js = J * np.r_[np.ones(3), reach * np.ones(3)][:, None]
        sv = np.linalg.svd(Js, compute_uv=False)
        assert np.abs(dq).max() <= eps_tol() * reach / sv[min(5, len(sv) - 1)]
        C = robot.stiffness(posture).compliance
        err, cond = scaled_error(C, C_ref)
        # pkmstiff inverts the joint springs' stiffness through the bordered system and back:
        # round-off of ~100 eps times the condition number of the (diagonally scaled) compliance
        assert err <= eps_tol(cond), (err, cond)
        assert err <= 1e-10  # the issue's target (measured: <= 2.3e-12 at cond <= 2.1e5, Panda)


# -- the rpy convention ---------------------------------------------------------------------------
def test_rpy_is_fixed_axes_xyz():
    """URDF's rpy: R = Rz(yaw) Ry(pitch) Rx(roll), i.e. scipy's extrinsic 'xyz'."""
    rng = np.random.default_rng(7)
    for rpy in rng.uniform(-3, 3, (20, 3)):
        ref = Rotation.from_euler("xyz", rpy).as_matrix()
        np.testing.assert_allclose(rpy_matrix(rpy), ref, rtol=0, atol=eps_tol(3))  # 3 products


def test_any_axis_gets_an_orthonormal_frame():
    """A joint about a skew axis sits about local z of a constant rotation R with R e_z = axis:
    R is a rotation to round-off for any axis, those next to -z and +x included."""
    from pkmstiff.robotfile.urdf import _axis_op

    rng = np.random.default_rng(9)
    axes = [np.array(a, dtype=float) for a in ([0, 0, -1], [1e-9, 0, -1], [0, 1e-13, -1],
                                               [-1, 0, 0], [1, 1e-9, 0], [0, -1, 1e-12])]
    axes += list(rng.normal(size=(50, 3)))
    for a in axes:
        a = a / np.linalg.norm(a)
        T, op = _axis_op(a, prismatic=False)
        assert op == "rz"
        R = T[:3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), rtol=0, atol=eps_tol(3))  # 3-term sums
        assert np.linalg.det(R) > 0
        np.testing.assert_allclose(R[:, 2], a, rtol=0, atol=0)
    assert _axis_op(np.array([0.0, 1.0, 0.0]), prismatic=True) == (None, "ty")


# -- real arms ----------------------------------------------------------------------------------------
@pytest.mark.parametrize("arm", ["ur10", "panda"])
def test_real_arm_equals_pinocchio(pin, robots, arm):
    if arm == "ur10":
        path, base, tip, joints = (robots / "ur_description/urdf/ur10_robot.urdf", "base_link",
                                   "ee_link", UR10_JOINTS)
    else:  # the fingers are left out by ending the chain at the hand's tool point
        path, base, tip, joints = (robots / "panda_description/urdf/panda.urdf", "panda_link0",
                                   "panda_hand_tcp", PANDA_JOINTS)
    k = stiffnesses(joints)
    robot = pkmstiff.from_urdf(path, base=base, tip=tip, stiffness=k)
    chain = robot.chains[0]
    assert [chain.variables[i].label for i in chain.actuated] == list(joints)
    assert len(chain.passive) == 0
    model = pin.buildModelFromUrdf(str(path))
    check_against_pinocchio(pin, robot, model, tip, k, np.random.default_rng(2026))


def test_limits_come_from_the_urdf(robots):
    robot = pkmstiff.from_urdf(robots / "panda_description/urdf/panda.urdf", base="panda_link0",
                               tip="panda_hand_tcp", stiffness=stiffnesses(PANDA_JOINTS))
    limits = [e.limits[0] for e in robot.chains[0].elements if e.kind == "actuator"]
    assert limits[3] == (-3.0718, -0.0698) and limits[5] == (-0.0175, 3.7525)


# -- synthetic trees: skew axes, rpy, prismatic and continuous joints, scale ---------------------------
SKEW_URDF = """<?xml version="1.0"?>
<robot name="skew">
  <link name="base"/><link name="l1"/><link name="l2"/><link name="l3"/><link name="l4"/>
  <link name="l5"/><link name="tool"/><link name="other"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0.1 -0.2 0.3" rpy="0.3 -0.5 1.1"/><axis xyz="0.6 0 -0.8"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0 0.4 0" rpy="0 1.5707963267948966 0"/><axis xyz="0 0 -1"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="f" type="fixed"><parent link="l2"/><child link="l3"/>
    <origin xyz="0.35 0 0.05" rpy="-0.7 0.2 0.1"/></joint>
  <joint name="j3" type="prismatic"><parent link="l3"/><child link="l4"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 0.6 0.8"/>
    <limit lower="-0.1" upper="0.2" effort="1" velocity="1"/></joint>
  <joint name="j4" type="revolute"><parent link="l4"/><child link="l5"/>
    <origin xyz="0.2 0.1 0" rpy="2.0 0 -1.0"/><axis xyz="1 1 1"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="j0" type="revolute"><parent link="l5"/><child link="l6"/>
    <origin xyz="0.1 0 0.2" rpy="0.4 0.4 0"/><axis xyz="0.2 -0.9 0.3"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <link name="l6"/>
  <joint name="j5" type="revolute"><parent link="l6"/><child link="tool"/>
    <origin xyz="0.05 0.15 0.1"/><axis xyz="-1 0 0"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
  <joint name="j6" type="revolute"><parent link="l5"/><child link="other"/>
    <origin xyz="0 0 0.3"/><axis xyz="0 1 0"/>
    <limit lower="-2" upper="2" effort="1" velocity="1"/></joint>
</robot>
"""
SKEW_K = {"j1": 3e4, "j2": 2e4, "j3": 5e6, "j4": 1e4, "j0": 1.5e4, "j5": 7e3}


@pytest.fixture()
def skew_file(tmp_path):
    path = tmp_path / "skew.urdf"
    path.write_text(SKEW_URDF)
    return path


def test_skew_axes_equal_pinocchio(pin, skew_file):
    """Skew, negative and unnormalised axes, rpy origins, a fixed joint and a prismatic joint."""
    robot = pkmstiff.from_urdf(skew_file, base="base", tip="tool", stiffness=SKEW_K)
    model = pin.buildModelFromXML(SKEW_URDF)
    check_against_pinocchio(pin, robot, model, "tool", SKEW_K, np.random.default_rng(5))


def test_scale_multiplies_lengths(skew_file):
    """scale: 1000 gives millimetres: positions and prismatic limits x 1000, rotations equal."""
    m = pkmstiff.from_urdf(skew_file, base="base", tip="tool", stiffness=SKEW_K)
    mm = pkmstiff.from_urdf(skew_file, base="base", tip="tool", stiffness=SKEW_K, scale=1000)
    assert mm.units["length"] == "mm" and m.units["length"] == "m"
    q = {"j1": 0.3, "j2": -0.4, "j3": 0.05, "j4": 1.0, "j0": 0.6, "j5": -0.2}
    xm = chain_variables(m.chains[0], q)
    xmm = chain_variables(mm.chains[0], {**q, "j3": 50.0})
    Tm, Tmm = forward(m.chains[0], xm).matrix[0], forward(mm.chains[0], xmm).matrix[0]
    np.testing.assert_allclose(Tmm[:3, :3], Tm[:3, :3], rtol=0, atol=eps_tol(15))
    np.testing.assert_allclose(Tmm[:3, 3], 1000 * Tm[:3, 3], rtol=eps_tol(15), atol=0)
    prismatic = [e for e in mm.chains[0].elements if e.label == "j3"][0]
    assert prismatic.limits[0] == pytest.approx((-100.0, 200.0), rel=EPS * 4)


def test_continuous_joint_has_no_limits_and_passive_joints(skew_file, tmp_path):
    path = tmp_path / "cont.urdf"
    path.write_text(SKEW_URDF.replace('name="j4" type="revolute"', 'name="j4" type="continuous"'))
    robot = pkmstiff.from_urdf(path, base="base", tip="tool",
                               stiffness={k: v for k, v in SKEW_K.items() if k != "j2"},
                               passive=["j2"])
    chain = robot.chains[0]
    j4 = [e for e in chain.elements if e.label == "j4"][0]
    assert j4.limits == ((-np.inf, np.inf),)
    assert [chain.variables[i].label for i in chain.passive] == ["j2 rz"]
    j2 = [e for e in chain.elements if e.kind == "passive"][0]
    assert j2.limits == ((-2.0, 2.0),)


# -- robot files: the element, mixed with others, several chains from one tree ------------------------
def write_robot(tmp_path, chains, name="robot.yaml", springs=None):
    doc = {"format": "pkmstiff/1", "units": {"length": "m", "force": "N"}, "chains": chains}
    if springs:
        doc["springs"] = springs
    path = tmp_path / name
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def test_robot_file_equals_from_urdf_and_mixes_with_elements(skew_file, tmp_path):
    """A relative path, a fixed tool offset and an extra spring after the urdf element."""
    element = {"urdf": {"file": skew_file.name, "base": "base", "tip": "tool",
                        "stiffness": SKEW_K}}
    path = write_robot(tmp_path, [{"name": "arm", "elements": [
        element, {"spring1": "rz", "stiffness": 1e3}, {"fixed": {"tz": 0.1}}]}])
    robot = pkmstiff.load(path)
    twin = pkmstiff.from_urdf(skew_file, base="base", tip="tool", stiffness=SKEW_K)
    q = {"j1": 0.3, "j2": -0.4, "j3": 0.05, "j4": 1.0, "j0": 0.6, "j5": -0.2}
    chain = robot.chains[0]
    assert chain.n_vars == twin.chains[0].n_vars + 1
    T = forward(chain, chain_variables(chain, q)).matrix[0]
    T_twin = forward(twin.chains[0], chain_variables(twin.chains[0], q)).matrix[0]
    offset = np.eye(4)
    offset[2, 3] = 0.1
    np.testing.assert_allclose(T, T_twin @ offset, rtol=0, atol=eps_tol(20))


def test_two_chains_from_one_tree(pin, skew_file, tmp_path):
    """Two chains of one tree (base -> tool and base -> other share j1, j2, the fixed joint, j3,
    j4): each equals Pinocchio's frame of its tip (the second, of five joints, gets a 6-dof
    spring so that it is not rigid)."""
    shared = {"file": skew_file.name, "base": "base", "stiffness": {**SKEW_K, "j6": 9e3}}
    path = write_robot(tmp_path, [
        {"name": "a", "elements": [{"urdf": {**shared, "tip": "tool"}}]},
        {"name": "b", "elements": [{"urdf": {**shared, "tip": "other"}}, {"spring": "s"}]}],
        springs={"s": {"stiffness": np.diag([1e6] * 3 + [1e4] * 3).tolist()}})
    robot = pkmstiff.load(path)
    model = pin.buildModelFromXML(SKEW_URDF)
    q = {"j1": 0.3, "j2": -0.4, "j3": 0.05, "j4": 1.0, "j0": 0.6, "j5": -0.2, "j6": 0.7}
    for chain, tip in zip(robot.chains, ("tool", "other")):
        labels = [chain.variables[i].label for i in chain.actuated]
        assert labels == (["j1", "j2", "j3", "j4", "j0", "j5"] if tip == "tool"
                          else ["j1", "j2", "j3", "j4", "j6"])
        T_ref = pin_reference(pin, model, tip, q, {n: 1.0 for n in labels})[0]
        T = forward(chain, chain_variables(chain, q)).matrix[0]
        np.testing.assert_allclose(T, T_ref, rtol=0, atol=eps_tol(20))


# -- errors ------------------------------------------------------------------------------------------
def bad(tmp_path, urdf: dict, match: str, key: str, text: str | None = SKEW_URDF):
    if text is not None:
        (tmp_path / "t.urdf").write_text(text)
    element = {"file": "t.urdf", "base": "base", "tip": "tool", "stiffness": SKEW_K, **urdf}
    path = write_robot(tmp_path, [{"name": "arm", "elements": [
        {"fixed": {"tz": 0.1}}, {"urdf": element}]}])
    with pytest.raises(pkmstiff.RobotFileError, match=match) as info:
        pkmstiff.load(path)
    err = info.value
    assert (err.file, err.chain, err.element, err.key) == (str(path), "arm", 1, key)
    return err


def test_missing_stiffness_names_the_joint_file_and_chain(tmp_path):
    err = bad(tmp_path, {"stiffness": {k: v for k, v in SKEW_K.items() if k != "j4"}},
              r"joint 'j4' \(revolute\) of 't.urdf' between 'base' and 'tool' has no stiffness: "
              r"give it under stiffness: \{j4: k\}", "urdf.stiffness")
    assert "or list it under passive" in str(err)


def test_unknown_link_and_joint(tmp_path):
    bad(tmp_path, {"tip": "tol"}, r"unknown link 'tol'; defined links: base, l1, .* of 't.urdf'",
        "urdf.tip")
    bad(tmp_path, {"base": 3}, r"unknown link 3", "urdf.base")
    bad(tmp_path, {"stiffness": {**SKEW_K, "j9": 1.0}}, r"unknown movable joint 'j9'",
        "urdf.stiffness.j9")
    bad(tmp_path, {"passive": ["f"]}, r"unknown movable joint 'f'", "urdf.passive")
    bad(tmp_path, {"passive": ["j2"]}, r"joint 'j2' is listed under passive and has a stiffness",
        "urdf.passive")


def test_no_path_between_the_links(tmp_path):
    bad(tmp_path, {"base": "tool", "tip": "base"},
        r"no path from base 'tool' to tip 'base': 'tool' is not an ancestor of 'base'", "urdf.tip")
    bad(tmp_path, {"base": "other", "tip": "tool"}, r"'other' is not an ancestor of 'tool'",
        "urdf.tip")


def test_bad_files(tmp_path):
    bad(tmp_path, {"file": "none.urdf"},
        r"cannot read URDF file 'none.urdf': No such file or directory", "urdf.file")
    bad(tmp_path, {}, r"URDF file 't.urdf': not well-formed XML", "urdf.file", text="<robot><link")
    bad(tmp_path, {}, r"root element is <robot>, got <html>", "urdf.file", text="<html/>")
    bad(tmp_path, {}, r"joint 'j1': origin xyz must be 3 finite numbers separated by spaces, got "
        r"'0.1 -0.2 zero'", "urdf.file", text=SKEW_URDF.replace("0.1 -0.2 0.3", "0.1 -0.2 zero"))
    bad(tmp_path, {}, r"joint 'j3': unknown joint type 'floating'.*write a floating or planar",
        "urdf.file", text=SKEW_URDF.replace('"j3" type="prismatic"', '"j3" type="floating"'))
    bad(tmp_path, {}, r"joint 'j3': unknown joint type 'planar'", "urdf.file",
        text=SKEW_URDF.replace('"j3" type="prismatic"', '"j3" type="planar"'))
    bad(tmp_path, {}, r"joint 'j1': the joint axis is the zero vector", "urdf.file",
        text=SKEW_URDF.replace("0.6 0 -0.8", "0 0 0"))
    bad(tmp_path, {}, r"joint 'j2' names link 'l9', which the file does not define", "urdf.file",
        text=SKEW_URDF.replace('<child link="l2"/>', '<child link="l9"/>'))
    bad(tmp_path, {"scale": -1}, r"must be positive", "urdf.scale")
    bad(tmp_path, {"colour": 1}, r"unknown key 'colour' in urdf element", "urdf.colour")
    bad(tmp_path, {"file": None}, r"file must be the path of a URDF file", "urdf.file")


def test_mimic_joint_on_the_chain_is_refused(tmp_path):
    bad(tmp_path, {}, r"joint 'j5' of 't.urdf' between 'base' and 'tool' mimics joint 'j4'",
        "urdf.tip", text=SKEW_URDF.replace(
            '<origin xyz="0.05 0.15 0.1"/><axis xyz="-1 0 0"/>',
            '<origin xyz="0.05 0.15 0.1"/><axis xyz="-1 0 0"/><mimic joint="j4"/>'))


def test_from_urdf_errors_name_the_urdf_file(skew_file):
    with pytest.raises(pkmstiff.RobotFileError, match="has no stiffness") as info:
        pkmstiff.from_urdf(skew_file, base="base", tip="tool", stiffness={"j1": 1.0})
    assert info.value.file == str(skew_file) and info.value.chain == "arm"


# -- the shipped example -------------------------------------------------------------------------------
def test_shipped_ur10_example_equals_pinocchio(pin):
    """examples/ur10_urdf.yaml at its machining pose: the elbow-up joint angles its description
    gives, and the compliance of Pinocchio's Jacobian of the copied URDF, carried from ee_link to
    the spindle tip (150 mm along ee_link's x), in mm and N."""
    from helpers import EXAMPLES

    robot = pkmstiff.load(EXAMPLES / "ur10_urdf.yaml")
    rotvec = np.array([0.0, np.pi / 2, 0.0])
    posture = robot.posture([850.0, 160.0, 50.0], rotvec)
    q = posture.actuated("arm")
    np.testing.assert_allclose(np.rad2deg(q), [0, -61, 101, -130, -90, 0], atol=2.0)  # "near"
    k = dict(zip(UR10_JOINTS, (1e8, 1e8, 5e7, 1e7, 1e7, 1e7)))  # the file's, N mm/rad
    model = pin.buildModelFromUrdf(str(EXAMPLES / "urdf/ur10_robot.urdf"))
    T_ee, _, J = pin_reference(pin, model, "ee_link", dict(zip(UR10_JOINTS, q)), k)
    J = J * np.r_[1000.0 * np.ones(3), np.ones(3)][:, None]  # m -> mm
    r = T_ee[:3, :3] @ np.array([150.0, 0.0, 0.0])  # ee_link -> spindle tip, world frame, mm
    A = np.eye(6)
    A[:3, 3:] = -np.array([[0, -r[2], r[1]], [r[2], 0, -r[0]], [-r[1], r[0], 0]])  # v += w x r
    Jt = A @ J
    C_ref = Jt @ np.diag([1.0 / v for v in k.values()]) @ Jt.T
    err, cond = scaled_error(robot.stiffness(posture).compliance, C_ref)
    # Pinocchio is evaluated at pkmstiff's joint values, so only round-off separates the two:
    # ~100 eps times the condition number of the diagonally scaled compliance
    assert err <= eps_tol(cond), (err, cond)


def test_parallel_robot_from_one_urdf_tree_equals_the_hand_written_file():
    # issue 14: the 3-PUU's legs as three branches of one URDF tree (examples/orthoglide_3puu_urdf
    # .yaml: urdf elements with the robot file's beam springs between them) is the same robot as
    # examples/orthoglide_3puu.yaml, unloaded and loaded
    EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
    tree = pkmstiff.load(EXAMPLES / "orthoglide_3puu_urdf.yaml")
    hand = pkmstiff.load(EXAMPLES / "orthoglide_3puu.yaml")
    assert [c.name for c in tree.chains] == [c.name for c in hand.chains]
    assert [c.n_vars for c in tree.chains] == [c.n_vars for c in hand.chains]
    for q in ([0.0, 0.0, 0.0], [-73.65] * 3, [126.35] * 3, [40.0, -60.0, 90.0]):
        Pt, Ph = tree.posture(q), hand.posture(q)
        for xt, xh in zip(Pt.variables, Ph.variables):
            # the same joint values: IK of the same geometry, the transforms multiplied in
            # another grouping (rpy origins against elementary rotations): round-off of ~10
            # 4x4 products at ~600 mm, through a Newton solve of condition ~1e2
            assert np.abs(xt - xh).max() <= 1e4 * EPS * 600
        Kt, Kh = tree.stiffness(Pt).stiffness, hand.stiffness(Ph).stiffness
        # that round-off through eq. 9 (scaled condition ~1e4): measured ~1e-13
        assert np.abs(Kt - Kh).max() <= 1e6 * EPS * np.abs(Kh).max()
        lt = tree.loaded(Pt, displacement=[2, 2, 2, 0, 0, 0])
        lh = hand.loaded(Ph, displacement=[2, 2, 2, 0, 0, 0])
        # and through the loaded Newton solve and eq. 21 (measured ~1e-12)
        assert np.abs(lt.wrench - lh.wrench).max() <= 1e7 * EPS * np.abs(lh.wrench).max()
        assert np.abs(lt.stiffness - lh.stiffness).max() <= 1e7 * EPS * np.abs(lh.stiffness).max()
        assert lt.stable == lh.stable
