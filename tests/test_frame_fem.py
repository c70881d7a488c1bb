"""The frame-FEM reference (tests/frame_fem.py, OpenSees corotational beams) against pkmstiff.

The FEM shares only the robot description and the inverse kinematics with pkmstiff. These tests
check the FEM itself (linear agreement, convergence, the U joints under large rotations, the sign
of the wrench) and then pkmstiff's loaded mode against it. They skip when openseespy cannot be
imported, unless ``PKMSTIFF_REQUIRE_OPENSEES=1`` (``.ci/run`` sets it): then they fail.
"""

import os

import numpy as np
import pytest

import frame_fem as F
import pkmstiff
from pkmstiff.robotfile import read_robot_dict
from helpers import EXAMPLES

if F.ops is None:
    if os.environ.get("PKMSTIFF_REQUIRE_OPENSEES") == "1":
        raise ImportError(f"PKMSTIFF_REQUIRE_OPENSEES=1 but openseespy cannot be imported: "
                          f"{F.IMPORT_ERROR}")
    pytest.skip(f"openseespy cannot be imported ({F.IMPORT_ERROR}); pip install 'openseespy>=3.5' "
                "and Debian's libblas3 liblapack3 libgfortran5", allow_module_level=True)

ops = F.ops

Q0, Q1, Q2 = (0.0, 0.0, 0.0), (-73.65,) * 3, (126.35,) * 3


@pytest.fixture(scope="module")
def puu_dict():
    return read_robot_dict(EXAMPLES / "orthoglide_3puu.yaml")


@pytest.fixture(scope="module")
def puu_robot(puu_dict):
    return pkmstiff.robot_from_dict(puu_dict)


def _relative_max(A, B):
    """Largest entry error of A against B over B's largest entry."""
    return float(np.abs(A - B).max() / np.abs(B).max())


@pytest.mark.parametrize("Q", [Q0, Q1, Q2], ids=["Q0", "Q1", "Q2"])
def test_linear_compliance_equals_pkmstiff(puu_dict, puu_robot, Q):
    """Unloaded: the FEM's linear compliance is pkmstiff's (Euler-Bernoulli elements are exact for
    end loads, so both are the exact linear answer of the same structure)."""
    K = F.linear_stiffness(puu_dict, Q)
    C_pk = puu_robot.stiffness(puu_robot.posture(np.array(Q))).compliance
    C_fem = np.linalg.inv(K)
    # sign: W = K t with K symmetric positive definite (the wrench is the one holding the platform)
    assert np.linalg.eigvalsh((K + K.T) / 2).min() > 0
    assert _relative_max(K, K.T) < 1e-7  # round-off of the stiff axles: measured <= 2e-8
    # the stiff joints' compliance is extrapolated away, leaving (0.1 / rigid_factor)^2 = 1e-8,
    # and round-off ~2e-8 (measured 1.2e-10 at Q0, 1.7e-8 at Q1, 7e-8 at Q2): 1e-6 is 15x that
    assert _relative_max(C_fem[:3, :3], C_pk[:3, :3]) < 1e-6
    assert _relative_max(C_fem, C_pk) < 1e-6  # the same for the full 6x6, rotations included


def test_nonlinear_model_at_rest_is_the_linear_one(puu_dict):
    """The nonlinear model (stiff elements instead of rigid links, corotational) at zero
    displacement: no wrench, and its central-difference stiffness is the linear one."""
    K = F.linear_stiffness(puu_dict, Q2)
    res = F.solve(puu_dict, Q2, np.zeros(6), elements_per_link=2, steps=1)
    # zero displacement: the wrench is the Newton tolerance times a stiffness, 3e-10 mm x 1e4 N/mm
    assert np.abs(res.wrench).max() < 1e-4
    # the stiff elements add 0.12 / RIGID_FACTOR = 1.2e-5 of compliance (measured), the central
    # differences ~1e-7; 1e-4 is 8x the first
    assert _relative_max(np.linalg.inv(res.stiffness), np.linalg.inv(K[:3, :3])) < 1e-4
    assert _relative_max(res.columns, K[:, :3]) < 1e-4  # the moment rows too (same reasons)


def test_platform_reaction_is_the_supports_wrench(puu_dict):
    """Equilibrium of the whole structure in the deformed state: the platform's reaction is
    minus the supports' reactions moved to the displaced tool point."""
    setup, L = F._build(puu_dict, Q1, elements_per_link=4, geometric="Corotational",
                        rigid_links=False, rigid_factor=F.RIGID_FACTOR)
    F._prescribe(setup.platform, np.array([[2.0, 2.0, 2.0, 0, 0, 0]]))
    F._analysis(F.NEWTON_TOL * L)
    ops.analysis("Static")
    F._step()
    W, W_support = F._platform_reaction(setup), F._support_wrench(setup, deformed=True)
    ops.wipe()
    # both are sums of element forces of a converged state: round-off of the stiff elements'
    # forces ~1e-5 N and the Newton tolerance; 1e-7 of the wrench is 1e-4 N here
    assert np.abs(W - W_support).max() < 1e-7 * np.abs(W).max()


@pytest.mark.slow
def test_fem_converges_in_elements(puu_dict):
    """The worst case of the validation table (5 mm at Q2): 16 and 32 elements per link agree.
    The elements converge as 1/n^2 (measured 4x per doubling), so the error of 32 is a third of
    this difference."""
    d = [5.0, 5.0, 5.0, 0, 0, 0]
    a = F.solve(puu_dict, Q2, d, elements_per_link=16)
    b = F.solve(puu_dict, Q2, d, elements_per_link=32)
    # measured 9.0e-5 (force) and 1.6e-4 (compliance); the errors the FEM is used to measure are
    # at least 1e-3 (pkmstiff split in 8, the table), so 32 elements resolve them to 1e-4
    assert np.linalg.norm(a.wrench[:3] - b.wrench[:3]) / np.linalg.norm(b.wrench[:3]) < 2e-4
    assert _relative_max(np.linalg.inv(a.stiffness), np.linalg.inv(b.stiffness)) < 4e-4


def test_load_steps_do_not_change_the_equilibrium(puu_dict):
    """An elastic structure: the equilibrium does not depend on the load path (1 vs 4 steps),
    nor does the step control (an increment that fails is halved)."""
    d = [2.0, 2.0, 2.0, 0, 0, 0]
    a = F.solve(puu_dict, Q1, d, elements_per_link=4, steps=1, stiffness=False)
    b = F.solve(puu_dict, Q1, d, elements_per_link=4, steps=4, stiffness=False)
    # the Newton tolerance (3e-10 mm x 1e4 N/mm) and the stiff elements' round-off (1e-5 N):
    # 1e-8 of a 2000 N wrench is 2e-5 N
    assert np.abs(a.wrench - b.wrench).max() < 1e-8 * np.abs(b.wrench).max()  # derived above


@pytest.mark.slow
def test_pkmstiff_split_links_converge_to_the_fem(puu_dict):
    """pkmstiff with its links split in n lumped segments tends to the FEM: an independent
    discretisation of the same elastica (0.5 mm at Q2)."""
    d = [0.5, 0.5, 0.5, 0, 0, 0]
    fem = F.solve(puu_dict, Q2, d, elements_per_link=32)
    errors = []
    for n in (1, 2, 4):
        robot = pkmstiff.robot_from_dict(F.split_links(puu_dict, n))
        res = robot.loaded(robot.posture(np.array(Q2)), displacement=d)
        errors.append(np.linalg.norm(res.wrench[:3] - fem.wrench[:3])
                      / np.linalg.norm(fem.wrench[:3]))
    # measured 2.4e-2, 6.0e-3, 1.7e-3: lumped springs converge as 1/n^2 (4x), plus a 1/n term of
    # springs at the segments' tips (3.6x at n = 4); the FEM's own error is 1e-5 (32 elements)
    assert 3.0 < errors[0] / errors[1] and 3.0 < errors[1] / errors[2]
    assert errors[2] < 2.5e-3  # 1.7e-3 measured, 50 % margin for other BLAS / OpenSees builds


@pytest.mark.slow
def test_displacement_with_rotation(puu_dict):
    """A displacement with a rotation (applied on the left, world frame): pkmstiff split in 4
    approaches the FEM in force and moment as without rotation (0.5 mm-scale, 3-4 mrad, Q1)."""
    d = [0.5, -0.3, 0.2, 0.003, -0.002, 0.004]
    fem = F.solve(puu_dict, Q1, d, elements_per_link=32, stiffness=False)
    errors = []
    for n in (1, 4):
        robot = pkmstiff.robot_from_dict(F.split_links(puu_dict, n))
        W = robot.loaded(robot.posture(np.array(Q1)), displacement=d).wrench
        errors.append([np.linalg.norm(W[s] - fem.wrench[s]) / np.linalg.norm(fem.wrench[s])
                       for s in (slice(0, 3), slice(3, 6))])
    errors = np.array(errors)
    # measured lumped 5.4e-3 (force), 4.8e-3 (moment); n = 4: 7.3e-4, 6.8e-4 (7x smaller); a
    # wrong rotation convention (right instead of left, or a sign) would leave errors of order 1
    assert np.all(errors[1] < errors[0] / 4)  # 7x measured
    assert np.all(errors[1] < 1.5e-3)  # 2x the measured 7.3e-4


def test_split_links_keeps_the_unloaded_stiffness(puu_dict, puu_robot):
    """Collinear beam segments in series are the whole beam (linear theory): split_links does not
    change pkmstiff's unloaded compliance; the segments add up to the links."""
    split = F.split_links(puu_dict, 3)
    assert split["springs"]["leg_3"]["beam"]["length"] == pytest.approx(310.25 / 3, rel=1e-15)  # one division: eps
    assert len(split["chains"][0]["elements"]) == len(puu_dict["chains"][0]["elements"]) + 2 * 4
    robot = pkmstiff.robot_from_dict(split)
    for Q in (Q0, Q2):
        C = robot.stiffness(robot.posture(np.array(Q))).compliance
        C0 = puu_robot.stiffness(puu_robot.posture(np.array(Q))).compliance
        assert _relative_max(C, C0) < 1e-9  # pkmstiff's IK tolerance 1e-10 and round-off


def _cardan(joints, beta, phi_max, n_steps=12, k_torsion=1e3, rigid=1e8, arm=10.0):
    """A Cardan (U) joint between an input shaft along u1 = (cos b, sin b, 0), turned by phi_1
    (prescribed), and an output shaft along x in bearings, held by a torsional spring k.
    Returns (phi_1, phi_2, input torque about u1) at each step (rad, rad, N mm)."""
    u1 = np.array([np.cos(beta), np.sin(beta), 0.0])
    model = F._Model("Corotational", rigid_links=False, rigid=rigid, joints=joints)
    shaft_in = model.node([0, 0, 0])
    spider = F._revolute(model, shaft_in, np.zeros(3), np.array([0, 0, 1.0]), arm)  # yoke 1: z
    shaft_out = F._revolute(model, spider, np.zeros(3), np.array([0, 1.0, 0]), arm)  # yoke 2: y
    ground = model.node([0, 0, 0])
    ops.fix(ground, 1, 1, 1, 1, 1, 1)
    ops.fix(shaft_out, 1, 1, 1, 0, 1, 1)  # bearings: only the rotation about x is free
    mat = model._next("mat")
    ops.uniaxialMaterial("Elastic", mat, k_torsion)
    ops.element("zeroLength", model._next("ele"), ground, shaft_out, "-mat", mat, "-dir", 4)
    phi1 = phi_max * np.arange(1, n_steps + 1) / n_steps
    schedule = np.zeros((n_steps, 6))
    schedule[:, 3:] = phi1[:, None] * u1
    F._prescribe(shaft_in, schedule)
    F._analysis(1e-12)
    ops.analysis("Static")
    out = []
    for p in phi1:
        F._step()
        out.append((p, ops.nodeDisp(shaft_out, 4), np.dot(ops.nodeReaction(shaft_in)[3:], u1)))
    ops.wipe()
    return np.array(out)


def test_u_joint_axes_turn_with_the_bodies():
    """Cardan joint, shafts at 30 deg, input turned to 60 deg: tan phi_2 = cos b tan phi_1, and
    the input torque is k phi_2 dphi_2/dphi_1 (power balance), dphi_2/dphi_1 =
    cos b / (cos^2 phi_1 + cos^2 b sin^2 phi_1). Hinges with axes fixed in space fail it."""
    beta, k = np.radians(30), 1e3
    out = _cardan("axle", beta, np.radians(60), k_torsion=k)
    phi1, phi2, torque = out.T
    exact2 = np.arctan(np.cos(beta) * np.tan(phi1))
    rate = np.cos(beta) / (np.cos(phi1) ** 2 + np.cos(beta) ** 2 * np.sin(phi1) ** 2)
    # the yokes' stiff elements (1e8 N/mm, 3e9 N mm/rad at the 10 mm arms) deflect under the
    # torques (<= k phi_2 = 1e3 N mm): both errors scale as 1 / rigid (measured 9.1e-5 rad and
    # 1.0e-4 at 1e6 N/mm, 9.1e-7 rad and 1.0e-6 at 1e8): the limit is the exact Cardan joint;
    # 1e-5 is 10x the measured errors
    assert np.abs(phi2 - exact2).max() < 1e-5
    assert np.abs(torque / (k * exact2 * rate) - 1).max() < 1e-5
    wrong = _cardan("fixed-axes", beta, np.radians(60), k_torsion=k)
    assert np.abs(wrong[:, 1] - exact2).max() > 1e-2  # it gives phi_2 = cos b phi_1: 0.076 rad off


@pytest.mark.slow
@pytest.mark.parametrize("d", [0.5, 2.0, 5.0])
def test_auto_links_are_within_half_a_percent_of_the_fem(puu_dict, d):
    """Issue 13's target: the 3-PUU with segments: auto links (examples/orthoglide_3puu_links.yaml,
    the same structure as the lumped file the FEM is built from) against the FEM at Q0, Q1, Q2:
    force and translational loaded compliance within 0.5 %, and stable (the FEM structure is)."""
    robot = pkmstiff.load(EXAMPLES / "orthoglide_3puu_links.yaml")
    delta = [d, d, d, 0, 0, 0]
    for Q in (Q0, Q1, Q2):
        fem = F.solve(puu_dict, Q, delta, elements_per_link=32)
        res = robot.loaded(robot.posture(np.array(Q)), displacement=delta)
        f_err = np.linalg.norm(res.wrench[:3] - fem.wrench[:3]) / np.linalg.norm(fem.wrench[:3])
        c_err = _relative_max(np.linalg.inv(res.stiffness[:3, :3]), np.linalg.inv(fem.stiffness))
        # the 0.5 %; measured at most 0.16 % (force) and 0.32 % (compliance), at 5 mm Q2
        # with 16 segments; the FEM's own error at 32 elements is ~1e-4 (test above)
        assert f_err < 5e-3 and c_err < 5e-3, (d, Q, f_err, c_err)
        assert res.stable and int(res.discretisation.segments) >= 2
