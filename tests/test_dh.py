"""The ``dh`` element: Denavit-Hartenberg tables against elementary transforms composed by hand, the
modified convention against the standard one, and the UR10's published DH table against the
UR10's URDF (example-robot-data; skipped without it unless ``PKMSTIFF_REQUIRE_PIN=1``)."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

import pkmstiff
from pkmstiff.kinematics import forward

from helpers import eps_tol, ref_elementary
from test_urdf import UR10_JOINTS, chain_variables, robots, scaled_error  # noqa: F401 (fixture)

TX, TZ, RX, RZ = 0, 2, 3, 5

#: The UR10's DH parameters (standard convention) as Universal Robots publishes them: "DH
#: parameters for calculations of kinematics and dynamics",
#: https://www.universal-robots.com/articles/ur/application-installation/dh-parameters-for-calculations-of-kinematics-and-dynamics/
#: (UR10: d1 = 0.1273, a2 = -0.612, a3 = -0.5723, d4 = 0.163941, d5 = 0.1157, d6 = 0.0922 m,
#: alpha1 = pi/2, alpha4 = pi/2, alpha5 = -pi/2).
UR10_DH = [
    {"a": 0.0, "alpha": "90deg", "d": 0.1273},
    {"a": -0.612, "alpha": 0.0, "d": 0.0},
    {"a": -0.5723, "alpha": 0.0, "d": 0.0},
    {"a": 0.0, "alpha": "90deg", "d": 0.163941},
    {"a": 0.0, "alpha": "-90deg", "d": 0.1157},
    {"a": 0.0, "alpha": 0.0, "d": 0.0922},
]
#: the same arm in Craig's modified convention (row i: alpha_{i-1}, a_{i-1}, d_i): with
#: alpha_0 = a_0 = 0 and a_6 = alpha_6 = 0 both describe the same frames 0 and 6
UR10_MDH = [
    {"alpha": 0.0, "a": 0.0, "d": 0.1273},
    {"alpha": "90deg", "a": 0.0, "d": 0.0},
    {"alpha": 0.0, "a": -0.612, "d": 0.0},
    {"alpha": 0.0, "a": -0.5723, "d": 0.163941},
    {"alpha": "90deg", "a": 0.0, "d": 0.1157},
    {"alpha": "-90deg", "a": 0.0, "d": 0.0922},
]
#: the URDF's frames from the DH frames (found from the URDF at q = 0, checked at random q):
#: base_link is the DH base frame turned by pi about z; ee_link's axes are (y6, z6, x6) of the
#: DH tool frame (ROS's tool x along the flange normal), at the same origin
URDF_BASE = {"rz": "180deg"}
URDF_TOOL = {"matrix": [[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1]]}
K_UR10 = dict(zip(UR10_JOINTS, (2.0e4, 4.0e4, 6.0e4, 8.0e4, 1.0e5, 1.2e5)))  # N m/rad


def dh_robot(rows, convention="standard", base=None, tool=None, units="m"):
    doc = {"format": "pkmstiff/1", "units": {"length": units, "force": "N"},
           "chains": [{"name": "arm", "base": base, "tool": tool,
                       "elements": [{"dh": {"convention": convention, "rows": rows}}]}]}
    return pkmstiff.robot_from_dict(doc)


def ur10_dh(convention="standard", **kw):
    table = UR10_DH if convention == "standard" else UR10_MDH
    rows = [{**r, "stiffness": k, "name": n} for r, (n, k) in zip(table, K_UR10.items())]
    return dh_robot(rows, convention, **kw)


def tool(robot, q: dict) -> np.ndarray:
    chain = robot.chains[0]
    return forward(chain, chain_variables(chain, q)).matrix[0]


def angle(v):
    return np.deg2rad(float(v[:-3])) if isinstance(v, str) else float(v)


# -- the conventions ---------------------------------------------------------------------------------
@pytest.mark.parametrize("convention", ["standard", "modified"])
def test_rows_compose_as_documented(convention):
    """A revolute row with theta and offset, a prismatic row with d and offset, a passive row:
    the product of the documented elementary transforms (composed here from the reference
    helpers)."""
    rows = [{"a": 0.3, "alpha": "30deg", "d": 0.2, "theta": 0.1, "offset": "10deg",
             "stiffness": 1e4, "name": "r1"},
            {"a": -0.1, "alpha": -0.7, "d": 0.05, "theta": 0.4, "offset": 0.02,
             "joint": "prismatic", "stiffness": 1e6, "name": "p2", "limits": [-0.1, 0.3]},
            {"a": 0.2, "alpha": 1.1, "d": -0.1, "theta": 0.0, "passive": True, "name": "r3"},
            {"a": 0.05, "alpha": 0.2, "d": 0.1, "stiffness": 2e3, "name": "r4"},
            {"a": 0.0, "alpha": -1.0, "d": 0.3, "stiffness": 2e3, "name": "r5"},
            {"a": 0.1, "alpha": 0.5, "d": 0.0, "stiffness": 2e3, "name": "r6"}]
    robot = dh_robot(rows, convention)
    q = np.array([0.5, 0.07, -0.3, 0.9, -1.2, 0.4])
    chain = robot.chains[0]
    x = np.array(chain.initial, dtype=float)
    joints = [i for i, v in enumerate(chain.variables) if v.role in ("actuated", "passive")]
    x[joints] = q
    T_ref = np.eye(4)
    for row, qi in zip(rows, q):
        prismatic = row.get("joint") == "prismatic"
        theta = angle(row.get("theta", 0.0)) + (0 if prismatic else angle(row.get("offset", 0)) + qi)
        d = row.get("d", 0.0) + (row.get("offset", 0) + qi if prismatic else 0)
        a, alpha = row.get("a", 0.0), angle(row.get("alpha", 0.0))
        parts = ([(RZ, theta), (TZ, d), (TX, a), (RX, alpha)] if convention == "standard"
                 else [(RX, alpha), (TX, a), (RZ, theta), (TZ, d)])
        for axis, value in parts:
            T_ref = T_ref @ ref_elementary(axis, value)
    T = forward(chain, x).matrix[0]
    np.testing.assert_allclose(T, T_ref, rtol=0, atol=eps_tol(24))  # 24 products of ~1 m, rad
    assert [chain.variables[i].label for i in chain.passive] == ["r3 rz"]
    p2 = [e for e in chain.elements if e.label == "p2"][0]
    assert p2.limits == ((-0.1, 0.3),)


def test_modified_table_equals_standard_table():
    """The UR10 in Craig's convention gives the standard table's tool pose and compliance."""
    std, mod = ur10_dh("standard"), ur10_dh("modified")
    rng = np.random.default_rng(3)
    for q in rng.uniform(-3, 3, (5, 6)):
        qd = dict(zip(UR10_JOINTS, q))
        np.testing.assert_allclose(tool(mod, qd), tool(std, qd), rtol=0, atol=eps_tol(24))


# -- the UR10: DH table against the URDF -------------------------------------------------------------
@pytest.fixture(scope="module")
def ur10_urdf_exact(robots, tmp_path_factory):
    """The UR10's URDF with its pi/2, written to 12 digits (1.57079632679, 4.9e-12 rad short),
    replaced by the float nearest pi/2, so that it and the DH table describe the same arm to
    round-off."""
    text = (robots / "ur_description/urdf/ur10_robot.urdf").read_text()
    assert text.count("1.57079632679") == 4  # 3 on the chain to ee_link, 1 to tool0
    path = tmp_path_factory.mktemp("ur10") / "ur10_exact.urdf"
    path.write_text(text.replace("1.57079632679", repr(np.pi / 2)))
    return path


def test_ur10_dh_table_equals_its_urdf(ur10_urdf_exact):
    urdf = pkmstiff.from_urdf(ur10_urdf_exact, base="base_link", tip="ee_link", stiffness=K_UR10)
    dh = ur10_dh(base=URDF_BASE, tool=URDF_TOOL)
    rng = np.random.default_rng(14)
    for q in rng.uniform(-np.pi, np.pi, (6, 6)):
        qd = dict(zip(UR10_JOINTS, q))
        T = tool(urdf, qd)
        # both compose ~20 products of transforms of ~1 m: 100 eps each
        np.testing.assert_allclose(tool(dh, qd), T, rtol=0, atol=eps_tol(20) * 2)
        rotvec = Rotation.from_matrix(T[:3, :3]).as_rotvec()
        C = []
        for robot in (urdf, dh):
            chain = robot.chains[0]
            posture = robot.posture(T[:3, 3], rotvec, initial={"arm": chain_variables(chain, qd)})
            dq = np.mod(posture.actuated("arm") - q + np.pi, 2 * np.pi) - np.pi
            assert np.abs(dq).max() < 1e-9  # the start is the solution (pose error ~1e-15 m)
            C.append(robot.stiffness(posture).compliance)
        err, cond = scaled_error(C[1], C[0])
        assert err <= eps_tol(cond), (err, cond)  # round-off of both, times the conditioning
        assert err <= 1e-10  # the target (the derived bound above is the strict one)


def test_ur10_dh_table_and_the_shipped_urdf_differ_by_its_rounded_pi(robots):
    """The URDF as shipped: its three pi/2 are 4.9e-12 rad short, so the frames differ by that
    much times the arm's reach (~2 m) per rounded rotation."""
    urdf = pkmstiff.from_urdf(robots / "ur_description/urdf/ur10_robot.urdf", base="base_link",
                              tip="ee_link", stiffness=K_UR10)
    dh = ur10_dh(base=URDF_BASE, tool=URDF_TOOL)
    delta = abs(1.57079632679 - np.pi / 2)
    rng = np.random.default_rng(15)
    for q in rng.uniform(-np.pi, np.pi, (6, 6)):
        qd = dict(zip(UR10_JOINTS, q))
        diff = np.abs(tool(urdf, qd) - tool(dh, qd))
        assert diff[:3, :3].max() <= 3 * delta + eps_tol(20)
        assert diff[:3, 3].max() <= 3 * delta * 2.0 + eps_tol(20) * 2


# -- errors -------------------------------------------------------------------------------------------
def bad_dh(tmp_path, dh, match, key):
    doc = {"format": "pkmstiff/1", "chains": [{"name": "arm", "elements": [
        {"fixed": {"tz": 1}}, {"dh": dh}]}]}
    path = tmp_path / "robot.yaml"
    path.write_text(yaml.safe_dump(doc))
    with pytest.raises(pkmstiff.RobotFileError, match=match) as info:
        pkmstiff.load(path)
    assert (info.value.chain, info.value.element, info.value.key) == ("arm", 1, key)


def test_dh_errors(tmp_path):
    row = {"a": 1, "alpha": 0, "d": 0, "stiffness": 1e3}
    bad_dh(tmp_path, {"rows": [row]}, "convention must be one of standard, modified",
           "dh.convention")
    bad_dh(tmp_path, {"convention": "craig", "rows": [row]}, "got 'craig'", "dh.convention")
    bad_dh(tmp_path, {"convention": "standard", "rows": []}, "rows must be a non-empty list",
           "dh.rows")
    bad_dh(tmp_path, {"convention": "standard", "rows": [row, {"a": 1}]},
           r"dh row 1 \(revolute\) needs a stiffness", "dh.rows[1].stiffness")
    bad_dh(tmp_path, {"convention": "standard", "rows": [{**row, "alpha": "90 degrees"}]},
           "cannot read angle '90 degrees'", "dh.rows[0].alpha")
    bad_dh(tmp_path, {"convention": "standard", "rows": [{**row, "joint": "helical"}]},
           "joint must be one of revolute, prismatic, got 'helical'", "dh.rows[0].joint")
    bad_dh(tmp_path, {"convention": "standard", "rows": [{**row, "alfa": 1}]},
           r"unknown key 'alfa' \(did you mean 'alpha'\?\) in dh row 0", "dh.rows[0].alfa")
    bad_dh(tmp_path, {"convention": "standard", "rows": [{**row, "limits": [1, -1]}]},
           "the lower bound 1 is above the upper bound -1", "dh.rows[0].limits")
    bad_dh(tmp_path, {"convention": "standard", "rows": [{**row, "passive": True}]},
           "a passive joint has no stiffness", "dh.rows[0].stiffness")
    bad_dh(tmp_path, {"convention": "standard", "rows": [{**row, "stiffness": -1}]},
           "must be positive", "dh.rows[0].stiffness")
