"""The shipped example robots: the paper's Orthoglide (symmetry and Table 1 value), the 6-UPS
Gough-Stewart platform (Gosselin's formula) and the serial 6R arm (joint + link compliance derived by
hand), each also run through the ``pkmstiff analyze`` command."""

import io
import json
import subprocess
import sys

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

import pkmstiff
from pkmstiff import cli

from helpers import (EXAMPLES, assert_stiffness_close, eps_tol, gosselin_stiffness,
                     rotation_log, ups_geometry)


@pytest.fixture(autouse=True)
def _on_every_backend(every_backend):
    """Every test of this module runs on the numba kernels and on the pure-numpy path."""



ORTHOGLIDE = EXAMPLES / "orthoglide_3puu.yaml"
HEXAPOD = EXAMPLES / "gough_stewart_6ups.yaml"
ARM = EXAMPLES / "serial_arm.yaml"

#: cyclic permutation x -> y -> z -> x that maps the Orthoglide's chains onto each other
P = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


@pytest.fixture(scope="module")
def orthoglide():
    return pkmstiff.load(ORTHOGLIDE)


@pytest.fixture(scope="module")
def hexapod():
    return pkmstiff.load(HEXAPOD)


@pytest.fixture(scope="module")
def arm():
    return pkmstiff.load(ARM)


def run_cli(*argv):
    out = io.StringIO()
    assert cli.main(list(map(str, argv)), out=out) == 0
    return out.getvalue()


# == Orthoglide 3-PUU ===============================================================================
def test_orthoglide_q0_compliance(orthoglide):
    C = orthoglide.stiffness(orthoglide.posture([0.0, 0.0, 0.0])).compliance
    d = np.diag(C)
    # The three chains are exact cyclic copies: their IKs run the same iterations up to round-off
    # and stop at the same iterate, so the diagonal is symmetric to EPS cond(K) ~ 1e-12 (measured
    # 1e-13; rtol 1e-9). The value is 2.7821e-4: 3-digit rounding is 0.3 % from either edge.
    np.testing.assert_allclose(d[:3], d[0], rtol=1e-9)      # cyclic symmetry
    np.testing.assert_allclose(d[3:], d[3], rtol=1e-9)
    assert float(f"{d[0]:.3g}") == 2.78e-4                  # paper, Table 1: 2.78e-4 mm/N


def test_orthoglide_cyclic_symmetry(orthoglide):
    """World rotation P maps chain x onto y, y onto z, z onto x, so the robot is invariant and
    K(P p) = B K(p) B^T, C(P p) = B C(p) B^T with B = diag(P, P)."""
    assert np.allclose(P @ [1, 0, 0], [0, 1, 0]) and np.allclose(P @ [0, 1, 0], [0, 0, 1])
    rng = np.random.default_rng(6)
    p = rng.uniform(-90, 90, (6, 3))
    C = orthoglide.stiffness(orthoglide.posture(p)).compliance
    C_perm = orthoglide.stiffness(orthoglide.posture(p @ P.T)).compliance
    B = np.kron(np.eye(2), P)
    expected = B @ C @ B.T
    # Chain y at P p runs chain x's IK at p with permuted numbers (the same arithmetic up to
    # round-off): they stop at the same iterate, so the results agree to round-off, EPS cond(K)
    # ~ 1e-12 for C (measured 2e-16 normwise, atol 1e-9 |C|; rtol 1e-7 for the entries). Were the
    # stopping iterates to differ, the variables could differ by up to the IK tolerance: 2e-10 L
    # = 1.3e-7 mm (relative 1.3e-9 on q ~ 100 mm) and ~ 4e-10 rad. rtol 1e-9 / atol 1e-9 assume
    # the same iterate (measured 6e-16 / 2.5e-17).
    np.testing.assert_allclose(C_perm, expected, rtol=1e-7, atol=1e-9 * np.abs(expected).max())
    # the posture permutes too: chain y at P p has the coordinates of chain x at p
    post, post_perm = orthoglide.posture(p), orthoglide.posture(p @ P.T)
    np.testing.assert_allclose(post_perm.actuated("y"), post.actuated("x"), rtol=1e-9)
    np.testing.assert_allclose(post_perm.passive("z"), post.passive("y"), atol=1e-9)


# == Gough-Stewart 6-UPS ============================================================================
BASE_RADIUS, PLATFORM_RADIUS, HEIGHT = 500.0, 300.0, 700.0
BASE_DEG = [-15, 15, 105, 135, 225, 255]
PLATFORM_DEG = [-45, 45, 75, 165, 195, 285]


def test_hexapod_geometry_is_the_documented_design(hexapod):
    assert len(hexapod.chains) == 6
    for chain, ab, ap in zip(hexapod.chains, BASE_DEG, PLATFORM_DEG):
        b, a = ups_geometry(chain)
        # the file's coordinates are written to 1e-4 mm and its angles to 1e-4 deg: atol 1e-3 mm
        t = np.radians(ab)
        np.testing.assert_allclose(b, BASE_RADIUS * np.array([np.cos(t), np.sin(t), 0]), atol=1e-3)
        t = np.radians(ap)
        np.testing.assert_allclose(a, PLATFORM_RADIUS * np.array([np.cos(t), np.sin(t), 0]), atol=1e-3)
        kinds = [e.kind for e in chain.elements]
        assert kinds == ["passive", "actuator", "passive", "fixed"]
        assert [len(e.variables) for e in chain.elements[:3]] == [2, 2, 3]  # U, P (+ spring), S
        assert [s.kind for s in chain.springs] == ["actuator"]               # actuator springs only


def test_hexapod_neutral_pose(hexapod):
    """At the neutral pose every leg has the same length sqrt(|a_i - b_i|^2 + H^2), the base frames
    point along the legs (U and S joints at zero) and K is Gosselin's."""
    post = hexapod.posture([0.0, 0.0, HEIGHT])
    b, a = np.array([ups_geometry(c) for c in hexapod.chains]).transpose(1, 0, 2)
    horizontal = np.linalg.norm(a - b, axis=1)
    lengths = np.sqrt(horizontal**2 + HEIGHT**2)
    # leg length within sqrt(1 + |a|^2 / L^2) x the IK tolerance 1e-10 L (see test_posture; the
    # old rtol 1e-10 on 780 mm relied on the IK stopping below its tolerance); the joints are at
    # zero only up to the file's rounding of its frames (1e-4 deg = 1.7e-6 rad, 1e-4 mm): they sit
    # at ~ 5e-7 rad (measured), atol 1e-5
    L = hexapod.length_scale
    atol = np.sqrt(1 + (np.linalg.norm(a, axis=1).max() / L) ** 2) * 1e-10 * L
    for i, chain in enumerate(hexapod.chains):
        np.testing.assert_allclose(post.actuated(chain.name)[0], lengths[i], rtol=0, atol=atol)
        np.testing.assert_allclose(post.passive(chain.name), 0.0, atol=1e-5)
        init = chain.initial[chain.actuated[0]]
        assert abs(init - lengths[i]) < 0.1                  # file's initial: neutral length
    ks = [c.springs[0].stiffness[0, 0] for c in hexapod.chains]
    K, _, _ = gosselin_stiffness(b, a, ks, [0, 0, HEIGHT], np.eye(3))
    # IK-limited as in test_stiffness's Gosselin test: <~ 4e-10 |K| from the IK tolerance,
    # round-off ~ 1e-14 (measured 5e-13): rtol 1e-8
    assert_stiffness_close(hexapod.stiffness(post).stiffness, K, hexapod.length_scale, rtol=1e-8)


# == serial 6R arm ==================================================================================
H, L1, L2, D_TOOL = 400.0, 400.0, 350.0, 100.0
JOINT_K = [3.0e8, 4.0e8, 2.0e8, 4.0e7, 3.0e7, 2.0e7]
E_ALU, G_ALU = 70000.0, 26000.0
TUBES = {"upper_arm": (L1, 120.0, 100.0), "forearm": (L2, 90.0, 74.0)}


def test_arm_file_has_the_documented_parameters():
    data = yaml.safe_load(ARM.read_text())
    (chain,) = data["chains"]
    els = chain["elements"]
    assert [e.get("actuator") for e in els if "actuator" in e] == ["rz", "ry", "ry", "rx", "ry", "rz"]
    assert [float(e["stiffness"]) for e in els if "actuator" in e] == JOINT_K
    assert [e["fixed"] for e in els if "fixed" in e] == [{"tz": H}, {"tx": L1}, {"tx": L2}]
    assert chain["tool"] == {"tx": D_TOOL}
    assert data["materials"]["aluminium"] == {"E": E_ALU, "G": G_ALU}
    for name, (length, outer, inner) in TUBES.items():
        beam = data["springs"][name]["beam"]
        assert beam["length"] == length and beam["section"] == {"tube": {"outer": outer, "inner": inner}}


def _rot(axis, angle):
    return Rotation.from_euler(axis, angle).as_matrix()


def arm_by_hand(q):
    """Joint/link frames of the arm from its joint angles, written out here.

    Returns the tool pose (p, R) and the twist columns: for joint i with world axis u_i through o_i,
    (u_i x (p - o_i), u_i); for a beam spring with frame (R_b, o_b) at the link tip, translation
    columns (R_b e_k, 0) and rotation columns (R_b e_k x (p - o_b), R_b e_k)."""
    ex, ey, ez = np.eye(3)
    R1 = _rot("z", q[0])
    o2 = np.array([0, 0, H])
    R2 = R1 @ _rot("y", q[1])
    o3 = o2 + R2 @ [L1, 0, 0]
    R3 = R2 @ _rot("y", q[2])
    c = o3 + R3 @ [L2, 0, 0]
    R4 = R3 @ _rot("x", q[3])
    R5 = R4 @ _rot("y", q[4])
    R6 = R5 @ _rot("z", q[5])
    p = c + R6 @ [D_TOOL, 0, 0]
    joints = [(ez, np.zeros(3)), (R1 @ ey, o2), (R2 @ ey, o3), (R3 @ ex, c), (R4 @ ey, c), (R5 @ ez, c)]
    J_joint = np.array([np.concatenate([np.cross(u, p - o), u]) for u, o in joints]).T

    def beam_columns(Rb, ob):
        cols = [np.concatenate([Rb[:, k], np.zeros(3)]) for k in range(3)]
        cols += [np.concatenate([np.cross(Rb[:, k], p - ob), Rb[:, k]]) for k in range(3)]
        return np.array(cols).T

    return p, R6, J_joint, {"upper_arm": beam_columns(R2, o3), "forearm": beam_columns(R3, c)}


def tube_compliance(length, outer, inner):
    """Euler-Bernoulli cantilever compliance of a tube, by hand (see test_stiffness)."""
    A = np.pi * (outer**2 - inner**2) / 4
    I = np.pi * (outer**4 - inner**4) / 64
    Lb = length
    C = np.diag([Lb / (E_ALU * A), Lb**3 / (3 * E_ALU * I), Lb**3 / (3 * E_ALU * I),
                 Lb / (G_ALU * 2 * I), Lb / (E_ALU * I), Lb / (E_ALU * I)])
    C[1, 5] = C[5, 1] = Lb**2 / (2 * E_ALU * I)
    C[2, 4] = C[4, 2] = -Lb**2 / (2 * E_ALU * I)
    return C


def arm_compliance_by_hand(q):
    """C = J_theta K_theta^-1 J_theta^T: joint springs and link springs in series."""
    _, _, Jj, Jb = arm_by_hand(q)
    C = Jj @ np.diag(1.0 / np.array(JOINT_K)) @ Jj.T
    for name, (length, outer, inner) in TUBES.items():
        C += Jb[name] @ tube_compliance(length, outer, inner) @ Jb[name].T
    return C


def arm_poses():
    """The documented pose (700, 100, 350), rotation 0, and poses from random joint angles."""
    rng = np.random.default_rng(12)
    poses = [(np.array([700.0, 100.0, 350.0]), np.zeros(3))]
    for _ in range(3):
        q = np.array([0, -0.5, 1.0, 0, -0.5, 0]) + rng.uniform(-0.4, 0.4, 6)
        p, R, _, _ = arm_by_hand(q)
        poses.append((p, rotation_log(R)))
    return poses


@pytest.mark.parametrize("pose", arm_poses(), ids=lambda p: "p=" + ",".join(f"{v:.0f}" for v in p[0]))
def test_arm_stiffness_by_hand(arm, pose):
    p, r = pose
    post = arm.posture(p, r)
    q = post.actuated("arm")
    # the solved joints reach the pose in the hand-written FK: the IK residual |(dp, L dphi)| is
    # <= 1e-10 L (L = 1250 mm: 1.25e-7 mm, so the old atol 1e-7 mm was below it), plus the
    # hand FK's round-off (~ EPS |p| ~ 1e-13 mm)
    L = arm.length_scale
    p_hand, R_hand, _, _ = arm_by_hand(q)
    np.testing.assert_allclose(p_hand, p, atol=1e-10 * L + eps_tol() * L)
    np.testing.assert_allclose(rotation_log(R_hand @ Rotation.from_rotvec(r).as_matrix().T), 0,
                               atol=1e-10 + eps_tol())
    C_ref = arm_compliance_by_hand(q)
    res = arm.stiffness(post)
    assert res.rank == 6
    # the same joint values on both sides, so no IK error: round-off of two compliance sums
    # (cond(K_scaled) ~ 6e2 with joint springs 2e7..4e8 and tube links): ~ 1e-13 (measured 1e-16
    # normwise; rtol 1e-8, atol 1e-10 |C|); K = C^-1 adds a factor cond: rtol 1e-7 (measured 1e-15)
    np.testing.assert_allclose(res.compliance, C_ref, rtol=1e-8, atol=1e-10 * np.abs(C_ref).max())
    assert_stiffness_close(res.stiffness, np.linalg.inv(C_ref), arm.length_scale, rtol=1e-7)


def test_arm_ik_closed_form_position_part(arm):
    """With rotation 0 the wrist centre is c = p - d e_x; q1 = atan2(c_y, c_x) and the elbow angle
    satisfies cos q3 = (r^2 + z^2 - l1^2 - l2^2) / (2 l1 l2), r = |c_xy|, z = c_z - h."""
    p = np.array([700.0, 100.0, 350.0])
    q = arm.posture(p).actuated("arm")
    c = p - [D_TOOL, 0, 0]
    r, z = np.hypot(c[0], c[1]), c[2] - H
    # The IK reaches the pose to |(dp, L dphi)| <= 1e-10 L, so the wrist centre c = p - R d e_x
    # is off by dc <= 1e-10 L (1 + d / L); then |d q1| <= dc / r and |d cos q3| <= |(r, z)| dc /
    # (l1 l2) (first order; x2 margin). With L = 1250 mm: 2.9e-10 and 1.1e-9. (The old abs=1e-10
    # was below the second: it held because this IK stops at 5e-12 L, measured 2.7e-11.)
    dc = 1e-10 * arm.length_scale * (1 + D_TOOL / arm.length_scale)
    assert q[0] == pytest.approx(np.arctan2(c[1], c[0]), abs=2 * dc / r)
    assert np.cos(q[2]) == pytest.approx((r**2 + z**2 - L1**2 - L2**2) / (2 * L1 * L2),
                                         abs=2 * np.hypot(r, z) * dc / (L1 * L2))
    assert q[2] > 0                                # the elbow-up branch of the file's initial values


# == every example through the command line =========================================================
CASES = [(ORTHOGLIDE, (0, 0, 0)), (HEXAPOD, (0, 0, HEIGHT)), (ARM, (700, 100, 350))]


@pytest.mark.parametrize("path,at", CASES, ids=lambda c: getattr(c, "stem", None))
def test_examples_run_through_analyze(path, at):
    text = run_cli("analyze", path, "--at", *at)
    assert "rank 6" in text and "compliance" in text.lower()
    data = json.loads(run_cli("analyze", path, "--at", *at, "--json"))
    robot = pkmstiff.load(path)
    assert data["robot"] == robot.name
    assert data["pose"]["position"] == list(map(float, at)) and data["rank"] == 6
    K, C = np.array(data["stiffness"]), np.array(data["compliance"])
    assert K.shape == C.shape == (6, 6)
    # JSON keeps every digit (repr round-trips); K C - I in physical units: the residual of an
    # inverse, <~ EPS cond(K), cond(K) <= 7e5 in mixed units (N/mm vs N mm/rad): 1.6e-10
    # (measured 2e-13): atol 1e-6 is loose
    np.testing.assert_allclose(K @ C, np.eye(6), atol=1e-6)
    assert [c["name"] for c in data["chains"]] == [c.name for c in robot.chains]
    # a sum of 3-6 chain stiffnesses: round-off ~ 6 EPS |K|; 1e-10 (measured 2e-16)
    assert np.allclose(sum(np.array(c["stiffness"]) for c in data["chains"]), K,
                       rtol=1e-10, atol=1e-10 * np.abs(K).max())
    # the numbers are the independent truth of each example
    if path == ORTHOGLIDE:
        assert float(f"{C[0, 0]:.3g}") == 2.78e-4
    elif path == HEXAPOD:
        b, a = np.array([ups_geometry(c) for c in robot.chains]).transpose(1, 0, 2)
        ks = [c.springs[0].stiffness[0, 0] for c in robot.chains]
        # IK-limited (<~ 4e-10 |K|, see test_hexapod_neutral_pose): rtol 1e-8
        K_ref, _, _ = gosselin_stiffness(b, a, ks, at, np.eye(3))
        assert_stiffness_close(K, K_ref, robot.length_scale, rtol=1e-8)
    else:
        # the JSON's joint values, so no IK error: round-off as in test_arm_stiffness_by_hand
        q = np.array(data["chains"][0]["actuated"])
        C_ref = arm_compliance_by_hand(q)
        np.testing.assert_allclose(C, C_ref, rtol=1e-7, atol=1e-9 * np.abs(C_ref).max())


@pytest.mark.parametrize("path,at", CASES, ids=lambda c: getattr(c, "stem", None))
def test_examples_run_as_a_command(path, at):
    proc = subprocess.run([sys.executable, "-m", "pkmstiff.cli", "analyze", str(path), "--at",
                           *map(str, at), "--json"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["rank"] == 6
