"""Postures from joint values (issue 14, item 4): ``robot.posture(actuated=q)``, forward kinematics
of a serial arm and direct kinematics of parallel robots, against independent truth: the IK of the
same robot (both ways), a five-bar's closed form (two circles' intersection), a Cartesian parallel
robot whose platform is where its carriages put it; the joint-limits check, the convergence error,
and ``pkmstiff analyze --joints``.

Tolerances. Both solvers stop where every chain's closure residual |(dp, L dphi)| is at most
tol = 1e-10 L. Two configurations whose residuals are both within tol differ, in the scaled
unknowns (lengths, angles times L), by at most 2 sqrt(n_chains) tol / sigma_min, sigma_min the
smallest singular value of the scaled closure Jacobian there (:func:`closure_bound`); a closed
form has only its round-off."""

import io
import json

import numpy as np
import pytest

import pkmstiff
from pkmstiff import ConvergenceError, InputError, UnreachablePoseError
from pkmstiff.cli import main
from pkmstiff.direct import _closure
from pkmstiff.kinematics import jacobian
from pkmstiff.model import ChainBuilder
from pkmstiff.transforms import matrix_from_rotvec

from helpers import EXAMPLES, eps_tol, fk_reference

PUU = EXAMPLES / "orthoglide_3puu.yaml"
ARM = EXAMPLES / "serial_arm.yaml"


@pytest.fixture(autouse=True)
def _on_every_backend(every_backend):
    """Every test of this module runs on the numba kernels and on the pure-numpy path."""


@pytest.fixture(scope="module")
def puu():
    return pkmstiff.load(PUU)


@pytest.fixture(scope="module")
def arm():
    return pkmstiff.load(ARM)


def ik_tol(robot):
    return 1e-10 * robot.length_scale          # the default tolerance of IK and DK


def closure_bound(robot, posture):
    """(N,) the largest difference, in scaled unknowns (length units), between ``posture`` and
    any configuration at its joint values whose chains close within the tolerance: two residuals
    of at most sqrt(n_chains) tol each over sigma_min of the closure Jacobian, plus round-off."""
    L = robot.length_scale
    R = matrix_from_rotvec(posture.rotation)
    _, _, A = _closure(robot, list(posture.variables), posture.position, R, L)
    sigma = np.linalg.svd(A, compute_uv=False)[:, -1]
    return 2 * np.sqrt(len(robot.chains)) * ik_tol(robot) / sigma + eps_tol(factor=1e3) * L


def actuated_of(robot, posture):
    return np.concatenate([posture.actuated(c.name) for c in robot.chains], axis=-1)


# -- a serial arm: forward kinematics --------------------------------------------------------------
def test_serial_forward_kinematics_then_inverse_returns_the_joints(arm):
    rng = np.random.default_rng(3)
    chain = arm.chains[0]
    q0 = chain.initial[chain.actuated]
    q = q0 + rng.uniform(-0.4, 0.4, (20, len(q0)))   # near the file's branch: the IK's start
    post = arm.posture(actuated=q)
    assert post.reachable.all() and post.iterations.tolist() == [0]
    np.testing.assert_array_equal(post.actuated("arm"), q)             # as given
    T = fk_reference(chain, post.variables[0])                          # independent FK
    L = arm.length_scale
    np.testing.assert_allclose(post.position, T[:, :3, 3], atol=eps_tol(factor=1e3) * L)
    np.testing.assert_allclose(matrix_from_rotvec(post.rotation), T[:, :3, :3],
                               atol=eps_tol(factor=1e3))               # a product of 12 matrices
    back = arm.posture(post.position, post.rotation)
    # IK stops within tol of the pose: the joints within tol / (L sigma_min) of q, sigma_min of
    # the scaled Jacobian (rows (1, 1, 1, L, L, L), angle columns times L)
    _, J = jacobian(chain, back.variables[0])
    Js = J[:, :, chain.actuated]
    Js[:, 3:] *= L
    sigma = np.linalg.svd(Js / L, compute_uv=False)[:, -1]
    dq = np.angle(np.exp(1j * (back.actuated("arm") - q)))             # modulo 2 pi
    assert np.all(np.abs(dq).max(axis=1) <= ik_tol(arm) / (L * sigma) + eps_tol(factor=1e3))


def test_serial_single_posture_shape(arm):
    chain = arm.chains[0]
    post = arm.posture(actuated=chain.initial[chain.actuated])
    assert post.batch_shape == () and len(post) == 1
    assert arm.stiffness(post).compliance.shape == (6, 6)


# -- the Orthoglide 3-PUU: direct kinematics -------------------------------------------------------
def test_orthoglide_direct_kinematics_returns_the_ik_poses(puu):
    rng = np.random.default_rng(11)
    P = rng.uniform(-100.0, 100.0, (40, 3))
    ik = puu.posture(P)
    q = actuated_of(puu, ik)
    dk = puu.posture(actuated=q)
    assert dk.reachable.all() and np.all(dk.residual <= ik_tol(puu))
    bound = closure_bound(puu, dk)
    assert np.all(np.abs(dk.position - P).max(axis=1) <= bound)
    assert np.all(np.abs(dk.rotation).max(axis=1) * puu.length_scale <= bound)
    for c in puu.chains:
        np.testing.assert_array_equal(dk.actuated(c.name), ik.actuated(c.name))
        dpas = np.abs(dk.passive(c.name) - ik.passive(c.name)).max(axis=1)
        assert np.all(dpas * puu.length_scale <= bound)                # angles, scaled by L
    # an ordinary posture: the stiffness takes it; its compliance moves by the posture's change
    # times its derivative, ~ bound / L relative (1e-9 here): 1e-6 is far above that
    np.testing.assert_allclose(puu.stiffness(dk).compliance, puu.stiffness(ik).compliance,
                               rtol=1e-6, atol=1e-6 * np.abs(puu.stiffness(ik).compliance).max())
    assert puu.loaded(dk.select([0]), wrench=[10.0, 0, 0, 0, 0, 0]).stable.all()


def test_orthoglide_batch_shapes_and_initial(puu):
    ik = puu.posture(np.zeros((2, 3, 3)) + [5.0, -5.0, 10.0])
    q = np.stack([ik.actuated(c.name)[..., 0] for c in puu.chains], axis=-1)
    dk = puu.posture(actuated=q)
    assert dk.batch_shape == (2, 3) and dk.actuated("x").shape == (2, 3, 1)
    started = puu.posture(actuated=q.reshape(-1, 3), initial=ik)
    np.testing.assert_allclose(started.position, dk.position, atol=closure_bound(puu, dk).max())
    assert started.iterations.max() <= dk.iterations.max()  # from the solution: 0 or a step


# -- closed forms ----------------------------------------------------------------------------------
L1, L2, D = 100.0, 150.0, 200.0        # five-bar: crank, distal link, base distance (mm)


def _tx(d):
    T = np.eye(4)
    T[0, 3] = d
    return T


def five_bar(limits=None):
    """A planar five-bar (RR-RR) in the x-y plane: cranks at (0, 0) and (D, 0) about z, distal
    links joined at the tool point by a passive revolute (the second chain's last joint); a
    6-dof spring at each chain's end, so that each chain is elastic in every direction."""
    K = np.eye(6) * 1e4
    a = (ChainBuilder("a").actuator("rz", 1e6).fixed(_tx(L1)).passive("rz", limits=limits)
         .fixed(_tx(L2)).spring("sa", K).build())
    b = (ChainBuilder("b", base=_tx(D)).actuator("rz", 1e6).fixed(_tx(L1)).passive("rz")
         .fixed(_tx(L2)).passive("rz").spring("sb", K).build())
    return pkmstiff.Robot("five-bar", (a, b))


def five_bar_pose(t1, t2):
    """Closed form: the tool point where the circles of radius L2 about the elbows meet (the
    upper assembly), and the first distal link's direction (the platform's rotation about z)."""
    A = np.stack([L1 * np.cos(t1), L1 * np.sin(t1)], axis=-1)
    B = np.stack([D + L1 * np.cos(t2), L1 * np.sin(t2)], axis=-1)
    d = np.linalg.norm(B - A, axis=-1, keepdims=True)
    u = (B - A) / d
    n = np.stack([-u[..., 1], u[..., 0]], axis=-1)
    p = 0.5 * (A + B) + np.sqrt(L2**2 - (d / 2) ** 2) * n
    phi = np.arctan2(p[..., 1] - A[..., 1], p[..., 0] - A[..., 0])
    return p, phi


def test_five_bar_direct_kinematics_equals_the_closed_form():
    robot = five_bar()
    rng = np.random.default_rng(5)
    t = np.stack([rng.uniform(np.deg2rad(50), np.deg2rad(80), 30),
                  rng.uniform(np.deg2rad(100), np.deg2rad(130), 30)], axis=1)
    post = robot.posture(actuated=t)
    p, phi = five_bar_pose(t[:, 0], t[:, 1])
    bound = closure_bound(robot, post)
    assert np.all(np.abs(post.position[:, :2] - p).max(axis=1) <= bound)
    assert np.all(np.abs(post.position[:, 2]) <= bound)
    np.testing.assert_allclose(post.rotation[:, :2], 0.0, atol=bound.max() / robot.length_scale)
    assert np.all(np.abs(post.rotation[:, 2] - phi) * robot.length_scale <= bound)
    np.testing.assert_allclose(post.passive("a")[:, 0], np.angle(np.exp(1j * (phi - t[:, 0]))),
                               atol=bound.max() / robot.length_scale)


def test_cartesian_parallel_robot_direct_kinematics():
    """Three P-PP chains along x, y and z, each with a 6-dof spring: the platform is at the
    carriages' values plus the chains' base offsets, unrotated; the passive joints are the
    other two coordinates."""
    K = np.eye(6) * 1e4
    Rz = np.array([[0, -1, 0, 0], [1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])   # x -> y
    Ry = np.array([[0, 0, 1, 0], [0, 1, 0, 0], [-1, 0, 0, 0], [0, 0, 0, 1.0]])   # x -> -z
    chains = []
    for name, base, tool in (("x", np.eye(4), np.eye(4)), ("y", Rz, Rz.T), ("z", Ry, Ry.T)):
        chains.append(ChainBuilder(name, base=base).actuator("tx", 1e4, initial=3.0)
                      .passive(["ty", "tz"]).spring(f"s{name}", K).build(tool=tool))
    robot = pkmstiff.Robot("cartesian", tuple(chains))
    q = np.random.default_rng(2).uniform(-50, 50, (10, 3))
    post = robot.posture(actuated=q)
    # chain z runs along -z (base Ry maps local x to world -z): its carriage q moves the tool by -q
    exact = q * [1.0, 1.0, -1.0]
    bound = closure_bound(robot, post)
    assert np.all(np.abs(post.position - exact).max(axis=1) <= bound)
    assert np.all(np.abs(post.rotation).max(axis=1) * robot.length_scale <= bound)
    ik = robot.posture(exact)
    np.testing.assert_allclose(actuated_of(robot, ik), q, atol=bound.max())


# -- limits and failures ---------------------------------------------------------------------------
def test_direct_kinematics_honours_the_limits():
    robot = five_bar(limits=(-np.deg2rad(15), np.deg2rad(15)))
    t = np.deg2rad([[60.0, 120.0], [80.0, 100.0]])   # passive a at 10.5deg and -23.4deg
    with pytest.raises(UnreachablePoseError, match=r"chain 'a' needs joint 'passive rz' at "
                       r"-?\d\.\d+ rad \(-?\d+\.?\d* deg\), outside its limits \[-0.261799 rad "
                       r"\(-15 deg\), 0.261799 rad \(15 deg\)\]") as info:
        robot.posture(actuated=t)
    assert info.value.chain == "a" and info.value.joint == "passive rz"
    marked = robot.posture(actuated=t, on_unreachable="mark")
    _, phi = five_bar_pose(t[:, 0], t[:, 1])
    outside = np.abs(np.angle(np.exp(1j * (phi - t[:, 0])))) > np.deg2rad(15)
    np.testing.assert_array_equal(marked.out_of_limits, outside)
    np.testing.assert_array_equal(marked.reachable, ~outside)
    assert outside.any() and not outside.all()


def test_direct_kinematics_that_cannot_close_raises_naming_the_residual():
    robot = five_bar()
    t = np.deg2rad([[180.0, 0.0]])                   # elbows 400 mm apart: the links (2 x 150) miss
    with pytest.raises(ConvergenceError, match=r"direct kinematics did not converge for the "
                       r"actuated joint values \(3.14159, 0\): after \d+ iterations chain "
                       r"'[ab]' is [\d.]+ from closing") as info:
        robot.posture(actuated=t)
    assert not isinstance(info.value, UnreachablePoseError)
    marked = robot.posture(actuated=np.concatenate([t, np.deg2rad([[60.0, 120.0]])]),
                           on_unreachable="mark")
    assert marked.reachable.tolist() == [False, True]
    assert marked.residual[0].max() > 1.0             # far from closing: 100 mm short


@pytest.mark.parametrize("kwargs, match", [
    ({"actuated": [1.0, 2.0]}, r"actuated must have shape \(\.\.\., 3\): one value per actuated "
                               r"joint, chain after chain \('x': 1, 'y': 1, 'z': 1\)"),
    ({"actuated": [1.0, np.nan, 2.0]}, r"actuated row 0 is not finite"),
    ({"actuated": "abc"}, r"actuated must be an array of real numbers"),
    ({"position": [0, 0, 0], "actuated": [1.0, 2.0, 3.0]}, r"not both"),
    ({}, r"needs a platform pose"),
    ({"actuated": [-160, -170, -175], "tol": 1e-30}, r"tol must be at least"),
    ({"actuated": [-160, -170, -175], "bogus": 1}, r"has no option 'bogus'"),
])
def test_bad_arguments(puu, kwargs, match):
    with pytest.raises(InputError, match=match):
        puu.posture(**kwargs)


def test_limited_3puu_rejects_actuator_values_out_of_limits(puu, tmp_path):
    text = PUU.read_text().replace("        initial: -168.89",
                                   "        limits: [-190, -140]\n        initial: -168.89", 1)
    (tmp_path / "r.yaml").write_text(text)
    robot = pkmstiff.load(tmp_path / "r.yaml")
    with pytest.raises(UnreachablePoseError, match=r"chain 'y' needs joint 'actuator tx' at -200, "
                       r"outside its limits \[-190, -140\]"):
        robot.posture(actuated=[-170.0, -200.0, -170.0])
    assert robot.posture(actuated=[-170.0, -180.0, -170.0]).reachable.all()


# -- the command line ------------------------------------------------------------------------------
def analyze_json(*argv):
    out = io.StringIO()
    assert main(["analyze", *map(str, argv), "--json"], out=out) == 0
    return json.loads(out.getvalue())


def test_cli_joints_equals_at(puu):
    ik = puu.posture([10.0, -20.0, 5.0])
    q = actuated_of(puu, ik)
    by_joints = analyze_json(PUU, "--joints", *q)
    by_pose = analyze_json(PUU, "--at", 10, -20, 5)
    np.testing.assert_allclose(by_joints["pose"]["position"], [10.0, -20.0, 5.0],
                               atol=closure_bound(puu, puu.posture(actuated=q)).max())
    C0, C1 = np.array(by_pose["compliance"]), np.array(by_joints["compliance"])
    np.testing.assert_allclose(C1, C0, rtol=1e-6, atol=1e-6 * np.abs(C0).max())  # as above


def test_cli_joints_in_degrees_and_rotation_in_degrees(arm, capsys):
    deg = [10, -40, 70, 5, -20, 15]
    doc = analyze_json(ARM, "--joints", *[f"{v}deg" for v in deg])
    post = arm.posture(actuated=np.deg2rad(deg))
    np.testing.assert_array_equal(doc["pose"]["position"], post.position[0])
    r = np.rad2deg(post.rotation[0])
    again = analyze_json(ARM, "--at", *post.position[0],
                         "--rotation", *[f"{float(v)!r}deg" for v in r])
    np.testing.assert_allclose(again["chains"][0]["actuated"], np.deg2rad(deg),
                               atol=1e-8)   # IK tol 1e-10 L over the arm's sigma_min L (~1e-2)
    code = main(["analyze", str(PUU), "--joints", "-160", "-170", "-175deg"], out=io.StringIO())
    assert code == 2 and "is prismatic; give its value as a length" in capsys.readouterr().err
    code = main(["analyze", str(PUU), "--joints", "-160", "-170"], out=io.StringIO())
    assert code == 2 and "--joints needs 3 values" in capsys.readouterr().err
    code = main(["analyze", str(PUU), "--joints", "-160", "-170", "-170",
                 "--rotation", "0", "0", "0"], out=io.StringIO())
    assert code == 2 and "--rotation goes with --at" in capsys.readouterr().err
