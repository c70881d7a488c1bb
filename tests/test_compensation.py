"""Compliance error compensation (issue 15): the compensated inputs, checked by running the loaded
solve again at them (a separate call: the targets must be reached within the tolerance), along the
200-point machining paths of the UR10 and Orthoglide examples; the per-row flags; the command."""

from __future__ import annotations

import io
import sys

import numpy as np
import pytest

import pkmstiff
from pkmstiff.cli import main
from pkmstiff.compensation import STATUS
from pkmstiff.errors import InputError
from pkmstiff.maps.points import load_trajectory
from pkmstiff.transforms import matrix_from_rotvec, rotvec_from_matrix

from test_gravity import G, pendulum

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"


def reached_error(robot, result, wrench, gravity):
    """The pose error (N, 6) of the loaded equilibria at the compensated postures, by a loaded
    solve of its own: (p* - p, log(R* R^T))."""
    loaded = robot.loaded(result.posture, wrench=wrench, gravity=gravity)
    d = loaded.displacement.reshape(-1, 6)
    p = result.posture.position + d[:, :3]
    R = matrix_from_rotvec(d[:, 3:]) @ matrix_from_rotvec(result.posture.rotation)
    Rt = matrix_from_rotvec(result.target_rotation)
    return np.concatenate([result.target_position - p,
                           rotvec_from_matrix(Rt @ np.swapaxes(R, 1, 2))], axis=1)


def weighted(t, L):
    return np.linalg.norm(t * np.array([1, 1, 1, L, L, L]), axis=1)


@pytest.fixture(scope="module")
def ur10_path():
    robot = pkmstiff.load(EXAMPLES / "ur10_urdf.yaml")
    points, wrench = load_trajectory(EXAMPLES / "ur10_path.csv")
    result = robot.compensate(points.points, points.rotation, wrench=wrench, gravity=G)
    return robot, points, wrench, result


def test_ur10_path_compensated_within_the_tolerance(ur10_path):
    robot, points, wrench, result = ur10_path
    assert len(result.status) == 200 and np.all(result.status == 0)
    assert result.stable.all()
    L = result.length_scale
    before = weighted(result.deflection, L)
    assert before.min() > 1.0        # mm: a deflection worth compensating (the check means something)
    after = weighted(reached_error(robot, result, wrench, G), L)
    # six commandable directions: the whole pose within tol of the deflection (1e-3), with the
    # loaded solves' own tolerance (1e-10 relative) far below
    assert np.all(after <= result.tol * before)
    # the residual the result reports is the one a separate solve finds (same solves: ~1e-9 mm)
    np.testing.assert_allclose(weighted(result.residual, L), after, rtol=0, atol=1e-6)
    assert result.iterations.max() <= 4


def test_ur10_inputs_are_the_postures_joint_values(ur10_path):
    robot, points, wrench, result = ur10_path
    chain = robot.chains[0]
    np.testing.assert_array_equal(result.actuated, result.posture.variables[0][:, chain.actuated])
    nominal = robot.posture(points.points, points.rotation)
    np.testing.assert_allclose(result.nominal_actuated, nominal.variables[0][:, chain.actuated],
                               rtol=0, atol=1e-9)       # the same IK: to its tolerance (1e-10 L)
    # compensation moves the inputs by about the joint deflection: tau / k ~ 1e-3 rad here
    moved = np.abs(result.actuated - result.nominal_actuated).max(axis=1)
    assert np.all(moved > 1e-5) and np.all(moved < 0.1)


def test_orthoglide_path_translations_compensated_rotations_kept():
    robot = pkmstiff.load(EXAMPLES / "orthoglide_3puu.yaml")
    points, _ = load_trajectory(EXAMPLES / "orthoglide_path.csv")
    w = np.array([200.0, -150.0, -300.0, 0.0, 0.0, 0.0])
    result = robot.compensate(points.points, wrench=w)
    assert len(result.status) == 200 and np.all(result.status == 0)
    # a translational robot commands the three translations only
    for P in result.commandable[:3]:
        # an orthogonal projector from an SVD of scaled Jacobians (cond <~ 1e3): ~1e3 eps = 2e-13
        np.testing.assert_allclose(P, np.diag([1, 1, 1, 0, 0, 0]), atol=1e-9)  # 1e3 eps x 5e3
    error = reached_error(robot, result, w, None)
    before = np.linalg.norm(result.deflection[:, :3], axis=1)
    assert before.min() > 0.05
    assert np.all(np.linalg.norm(error[:, :3], axis=1) <= result.tol * before)
    # the rotations of its deflection stay (what no input can change), within ~1e-3 of themselves
    np.testing.assert_allclose(-error[:, 3:], result.deflection[:, 3:], rtol=0,
                               atol=1e-2 * np.abs(result.deflection[:, 3:]).max())


def test_unreachable_unstable_and_unconverged_targets_are_flagged_not_dropped():
    robot = pkmstiff.load(EXAMPLES / "orthoglide_3puu.yaml")
    targets = np.array([[0.0, 0.0, 0.0], [5000.0, 0.0, 0.0], [10.0, 20.0, -5.0]])
    w = [100.0, 0.0, -200.0, 0, 0, 0]
    result = robot.compensate(targets, wrench=w)
    assert result.status.tolist() == [0, 1, 0]
    assert np.isfinite(result.actuated).all()                 # never NaN, even where flagged
    assert "unreachable" in result.message(1)
    # one step cannot reach 1e-12 of the deflection (each step gains ~the deflection / L = 1e-4)
    tight = robot.compensate(targets[[0, 2]], wrench=w, tol=1e-12, max_iter=1)  # unreachable
    assert tight.status.tolist() == [3, 3] and STATUS[3] == "not converged"
    # an inverted pendulum stiffer than nothing but softer than m g L: upright it is unstable
    m, L = 10.0, 500.0
    p = pendulum(0.8 * m * 9.81 * L, m, L)
    flagged = p.compensate([[0.0, 0.0, L]], gravity=G)
    assert flagged.status.tolist() == [2] and not flagged.stable[0]


def test_results_do_not_depend_on_the_chunks():
    """Chunked (as with a progress bar) or not, each target is compensated by its own iteration,
    with its own row of a per-row wrench."""
    robot = pkmstiff.load(EXAMPLES / "ur10_urdf.yaml")
    points, wrench = load_trajectory(EXAMPLES / "ur10_path.csv")
    rows = slice(0, 70)
    calls = []
    chunked = robot.compensate(points.points[rows], points.rotation[rows], wrench=wrench[rows],
                               gravity=G, progress=lambda d, n: calls.append(d))
    whole = robot.compensate(points.points[rows], points.rotation[rows], wrench=wrench[rows],
                             gravity=G)
    assert calls == [32, 64, 70]
    np.testing.assert_array_equal(chunked.status, whole.status)
    # the same solves of the same postures (batched LAPACK per matrix): to round-off; angles of
    # ~3 rad to ~100 eps (7e-14 rad), deflections of ~10 mm from solves of condition <~1e4:
    # ~1e4 eps x 10 mm = 2e-11 mm (50x margin)
    np.testing.assert_allclose(chunked.actuated, whole.actuated, rtol=0, atol=1e-12)  # 100 eps
    np.testing.assert_allclose(chunked.deflection, whole.deflection, rtol=0, atol=1e-9)  # cond
    # and row 40 alone is row 40 of the path
    one = robot.compensate(points.points[40], points.rotation[40], wrench=wrench[40], gravity=G)
    np.testing.assert_allclose(one.deflection[0], whole.deflection[40], rtol=0, atol=1e-9)  # ditto


@pytest.mark.parametrize("kwargs, match", [
    ({}, "needs a load"),
    ({"wrench": [1, 2, 3]}, "wrench"),
    ({"gravity": G, "tol": 1.5}, "below 1"),
    ({"gravity": G, "loaded_options": {"gravity": G}}, "loaded_options"),
])
def test_bad_arguments_are_input_errors(kwargs, match):
    robot = pkmstiff.load(EXAMPLES / "ur10_urdf.yaml")
    with pytest.raises(InputError, match=match):
        robot.compensate([850.0, 160.0, 50.0], [0, np.pi / 2, 0], **kwargs)


# -- the command --------------------------------------------------------------------------------------

def run(*args):
    out, err = io.StringIO(), io.StringIO()
    old = sys.stderr
    sys.stderr = err
    try:
        status = main(list(args), out=out)
    finally:
        sys.stderr = old
    return status, out.getvalue(), err.getvalue()


def test_compensate_command_writes_every_row(tmp_path):
    out_csv = tmp_path / "comp.csv"
    status, out, err = run("compensate", str(EXAMPLES / "orthoglide_3puu.yaml"), "--trajectory",
                           str(EXAMPLES / "orthoglide_path.csv"), "--wrench", "200", "-150",
                           "-300", "0", "0", "0", "-o", str(out_csv))
    assert status == 0, err
    assert "200 compensated" in out and "compensate [" in err
    lines = out_csv.read_text().splitlines()
    header = lines[0].split(",")
    assert len(lines) == 201 and header[-1] == "status" and "q[x:actuator tx]" in "".join(header)
    rows = [line.split(",") for line in lines[1:]]
    assert all(r[-1] == "compensated" for r in rows)
    table = np.array([[float(v) for v in r[1:-2]] for r in rows])
    points, _ = load_trajectory(EXAMPLES / "orthoglide_path.csv")
    np.testing.assert_array_equal(table[:, :3], points.points)


@pytest.mark.parametrize("extra, match", [
    ([], "needs a load"),
    (["--wrench", "1", "0", "0", "0", "0", "0"], "wrench columns"),
])
def test_compensate_command_refuses_with_one_line(tmp_path, extra, match):
    trajectory = EXAMPLES / ("ur10_path.csv" if "--wrench" in extra else "orthoglide_path.csv")
    robot = EXAMPLES / ("ur10_urdf.yaml" if "--wrench" in extra else "orthoglide_3puu.yaml")
    status, out, err = run("compensate", str(robot), "--trajectory", str(trajectory), *extra,
                           "-o", str(tmp_path / "c.csv"))
    assert status == 2 and match in err and "Traceback" not in err
    assert err.strip().count("\n") == 0


def test_trajectory_wrench_columns(tmp_path):
    good = tmp_path / "p.csv"
    good.write_text("x,y,z,fx,fy,fz,mx,my,mz\n1,2,3,10,0,0,0,0,5\n4,5,6,0,20,0,0,0,0\n")
    points, wrench = load_trajectory(good)
    np.testing.assert_array_equal(wrench, [[10, 0, 0, 0, 0, 5], [0, 20, 0, 0, 0, 0]])
    assert load_trajectory(EXAMPLES / "orthoglide_path.csv")[1] is None
    partial = tmp_path / "q.csv"
    partial.write_text("x,y,z,fx,fy\n1,2,3,4,5\n")
    with pytest.raises(InputError, match="all six"):
        load_trajectory(partial)
    bad = tmp_path / "r.csv"
    bad.write_text("x,y,z,fx,fy,fz,mx,my,mz\n1,2,3,nan,0,0,0,0,0\n")
    with pytest.raises(InputError, match="row 0"):
        load_trajectory(bad)


def test_plot_compensation_draws_before_after_and_the_flags(tmp_path):
    pytest.importorskip("matplotlib")
    from pkmstiff import plots

    robot = pkmstiff.load(EXAMPLES / "orthoglide_3puu.yaml")
    targets = np.array([[0.0, 0.0, 0.0], [5000.0, 0.0, 0.0], [10.0, 20.0, -5.0], [30, 0, 0]])
    result = robot.compensate(targets, wrench=[100.0, 0.0, -200.0, 0, 0, 0])
    fig = plots.plot_compensation(result, path=tmp_path / "c.png")
    assert (tmp_path / "c.png").stat().st_size > 0
    top, bottom = fig.axes[:2]
    lines = {line.get_gid(): line for line in top.get_lines()}
    before, after = lines["before"].get_ydata(), lines["after"].get_xdata()
    np.testing.assert_allclose(before[[0, 2, 3]],
                               np.linalg.norm(result.deflection[[0, 2, 3], :3], axis=1))
    assert list(after) == [0, 2, 3]                       # the unreachable row has no "after"
    assert list(lines["status 1"].get_xdata()) == [1]     # it is marked instead
    assert "3 of 4 rows compensated" in top.get_title()
    assert {line.get_gid() for line in bottom.get_lines()} >= {"before", "after"}
