"""Maps on several threads and the inverse kinematics by grid continuation (issue 12, items 4-5).

Truth here is the independent solve (``continuation=False``: every point from the elements'
starting values, today's way) and the one-thread run:

* any number of workers and any chunk size give the same bits (a point's result is a function of
  the point set, not of its chunk or thread: tested on grids whose lines are cut by the chunks);
* continuation agrees with the independent solve within the IK tolerance, on the examples' grids
  (also where the independent solve itself switches assembly mode, where points are unreachable,
  and where a joint angle crosses +-pi), and the branch rule is what keeps it so;
* interrupts, errors in a worker and the streamed writer behave as on one thread.

Tolerances. Both solutions meet the residual tolerance tol = 1e-10 L (pose error, length units),
so their chain variables differ by at most 2 tol / sigma_min(J), J the Jacobian of the pose in
scaled variables (lengths / L, rad): sigma_min >= 0.05 at the regular postures of these grids, so
the bound is 4e-9 in scaled units (measured: <= 1.5e-9). The compliance then moves by
|d log C / dx| * dx <= ~10 * 4e-9 (the springs' geometry terms are O(1) in scaled variables)
= 4e-8 relative to its largest entry (measured: <= 2.1e-9 on the 3-PUU cube).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

import pkmstiff
from pkmstiff import InputError
from pkmstiff.cli import main
from pkmstiff.maps import box_grid, load_map, plane_grid, stiffness_map
from pkmstiff.maps import continuation as C
from pkmstiff.maps import run as maps_run

ROOT = Path(__file__).resolve().parents[1]
PUU = ROOT / "examples" / "orthoglide_3puu.yaml"
HEXAPOD = ROOT / "examples" / "gough_stewart_6ups.yaml"
ARM = ROOT / "examples" / "serial_arm.yaml"
WRENCH = np.array([100.0, -50.0, 200.0, 2000.0, 0.0, -1000.0])

X_TOL = 4e-9      # chain variables, scaled (module docstring)
C_TOL = 4e-8      # compliance, relative to its largest entry per point


@pytest.fixture(autouse=True)
def _backend(every_backend):
    """Every test on each backend, pinned: bit-for-bit comparisons are within one backend (the
    automatic choice may run a process's first maps on numpy and later ones on the kernels)."""


@pytest.fixture(scope="module")
def hexapod():
    return pkmstiff.load(HEXAPOD)


@pytest.fixture(scope="module")
def arm():
    return pkmstiff.load(ARM)


@pytest.fixture
def threads_for_small_maps(monkeypatch):
    """Small maps on several threads too (they run on one below PARALLEL_MIN_POINTS)."""
    monkeypatch.setattr(maps_run, "PARALLEL_MIN_POINTS", 0)


def arrays(m):
    out = {"evaluated": m.evaluated, "reachable": m.reachable, "singular": m.singular,
           "rank": m.rank, "status": m.status}
    for group in ("indices", "vectors", "matrices"):
        for k, a in getattr(m, group).items():
            out[f"{group}/{k}"] = np.asarray(a)
    if m.loaded:
        out["loaded_converged"], out["stable"] = m.loaded_converged, m.stable
    return out


def assert_same_bits(a, b):
    A, B = arrays(a), arrays(b)
    assert A.keys() == B.keys()
    for k in A:
        assert A[k].dtype == B[k].dtype and A[k].shape == B[k].shape, k
        assert A[k].tobytes() == B[k].tobytes(), k


def solve_all(robot, ps, chunk, continuation=True, rotation=None):
    """(posture variables per chain, reachable, methods, layout) of a whole point set by
    solve_chunk; ``rotation`` (N, 3) per point, or none (zero)."""
    P = ps.points
    N = len(P)
    R = np.zeros((N, 3)) if rotation is None else np.array(rotation, dtype=float)
    grid = ps.kind in ("box", "plane")
    n_line = C.line_length(ps.kind, ps.shape, N)
    layout = C.Layout(robot)
    parts = [C.solve_chunk(robot, layout, P, R, slice(s, min(N, s + chunk)), n_line, {},
                           continuation, check=not grid or rotation is not None, grid=grid)
             for s in range(0, N, chunk)]
    variables = [np.concatenate([p.variables[c] for p, _ in parts])
                 for c in range(len(robot.chains))]
    reachable = np.concatenate([p.reachable for p, _ in parts])
    method = np.concatenate([i["method"] for _, i in parts])
    return variables, reachable, method, layout


def assert_near_independent(robot, ps, chunk=1000, rotation=None):
    """Continuation against the independent solve: same reachability, variables within X_TOL
    (angles modulo 2 pi). Returns the methods per point."""
    xc, rc, method, layout = solve_all(robot, ps, chunk, True, rotation)
    xi, ri, _, _ = solve_all(robot, ps, chunk, False, rotation)
    np.testing.assert_array_equal(rc, ri)
    d = layout.distance(layout.gather(xc), layout.gather(xi))[rc]
    assert d.max(initial=0.0) <= X_TOL
    # a point solved independently (anchor, no stencil, fallback) has today's bits
    indep = (method != 1) & rc
    for a, b in zip(xc, xi):
        assert a[indep].tobytes() == b[indep].tobytes()
    return method


# == workers and chunks: the same bits ============================================================
def test_workers_and_chunks_give_identical_bits(puu):
    """A 17^3 cube (over PARALLEL_MIN_POINTS, so threads are used): chunks that cut the lines of
    17 points anywhere, 1 and 2 workers, all equal bit for bit."""
    ps = box_grid(-73.65, 126.35, -73.65, 126.35, -73.65, 126.35, 17)
    assert len(ps) >= maps_run.PARALLEL_MIN_POINTS
    ref = stiffness_map(puu, ps, wrench=WRENCH, workers=1)
    for kw in (dict(workers=2), dict(workers=2, chunk=333), dict(workers=3, chunk=50),
               dict(workers=1, chunk=7)):
        assert_same_bits(stiffness_map(puu, ps, wrench=WRENCH, **kw), ref)


def test_workers_on_a_box_with_unreachable_points(puu, threads_for_small_maps):
    ps = box_grid(-300, 300, -300, 300, -300, 300, (7, 6, 9))
    ref = stiffness_map(puu, ps, wrench=WRENCH, workers=1)
    assert 0 < ref.reachable.sum() < len(ps)
    assert_same_bits(stiffness_map(puu, ps, wrench=WRENCH, workers=2, chunk=5), ref)


def test_independent_solve_is_also_independent_of_workers(puu, threads_for_small_maps):
    ps = plane_grid("z=0", (-300, 300, -300, 300), (9, 11))
    ref = stiffness_map(puu, ps, continuation=False, workers=1, chunk=1000)
    assert_same_bits(stiffness_map(puu, ps, continuation=False, workers=2, chunk=4), ref)


def test_loaded_mode_on_threads(puu, threads_for_small_maps):
    ps = box_grid(-50, 50, -50, 50, -50, 50, (2, 2, 6))
    a = stiffness_map(puu, ps, wrench=WRENCH, loaded=True, workers=1, chunk=6)
    b = stiffness_map(puu, ps, wrench=WRENCH, loaded=True, workers=2, chunk=6)
    assert_same_bits(a, b)


def test_streamed_map_on_threads_equals_the_in_memory_map(puu, tmp_path, threads_for_small_maps):
    ps = box_grid(-300, 300, -300, 300, -300, 300, 5)
    mem = stiffness_map(puu, ps, wrench=WRENCH, workers=1, chunk=1000)
    disk = stiffness_map(puu, ps, wrench=WRENCH, workers=2, chunk=9, out=tmp_path / "m.npz")
    assert_same_bits(disk, mem)
    assert_same_bits(load_map(tmp_path / "m.npz"), mem)


# == continuation against the independent solve ====================================================
def test_continuation_within_the_ik_tolerance_on_the_cube(puu):
    """The 3-PUU's nominal cube (21^3): every non-anchor point continued, none sent back, the
    variables and the compliance within the derived tolerances of the independent solve."""
    ps = box_grid(-73.65, 126.35, -73.65, 126.35, -73.65, 126.35, 21)
    method = assert_near_independent(puu, ps, chunk=700)
    k = np.arange(len(ps)) % 21
    anchor = (k % C.ANCHOR_SPACING == 0) | (k == 20)
    assert np.all(method[~anchor] == 1) and np.all(method[anchor] == 0)
    a = stiffness_map(puu, ps, workers=1)
    b = stiffness_map(puu, ps, workers=1, continuation=False)
    np.testing.assert_array_equal(a.status, b.status)
    Ca, Cb = a.matrices["compliance"], b.matrices["compliance"]
    scale = np.abs(Cb).max(axis=(1, 2))
    assert np.max(np.abs(Ca - Cb).max(axis=(1, 2)) / scale) <= C_TOL


def test_continuation_with_unreachable_points(puu):
    """A box beyond the workspace: the reachable masks agree; points whose stencil has an
    unreachable anchor are solved independently (today's bits)."""
    method = assert_near_independent(puu, box_grid(-300, 300, -300, 300, -300, 300, 25))
    assert (method == 1).any() and (method == 2).any()


def test_branch_switches_of_the_independent_solve_go_to_the_fallback(hexapod):
    """The hexapod's independent solve lands on either of two U-joint configurations (angles
    differing by pi) from point to point; stencils over both get a spread of order 1 and their
    points the independent solve: no point ends on another branch than today's."""
    method = assert_near_independent(hexapod, box_grid(-200, 200, -200, 200, -100, 300, 17))
    assert (method == 1).sum() > 1000 and (method == 2).sum() > 1000


def test_the_branch_rule_is_what_keeps_the_branch(arm, monkeypatch):
    """On the serial arm, some continued points converge to another assembly mode than the
    independent solve; with the rule switched off (any spread, any distance accepted) they are
    kept and differ from the independent solve by far more than the IK tolerance; with it, none."""
    ps = box_grid(-800, 800, -800, 800, -200, 1200, 21)
    xi, ri, _, layout = solve_all(arm, ps, 1000, False)
    monkeypatch.setattr(C, "BRANCH_TOL", np.inf)
    monkeypatch.setattr(C, "BRANCH_FACTOR", np.inf)
    xc, rc, _, _ = solve_all(arm, ps, 1000, True)
    both = rc & ri
    assert layout.distance(layout.gather(xc), layout.gather(xi))[both].max() > 0.5
    monkeypatch.undo()
    assert_near_independent(arm, ps)


def test_continuation_across_the_angle_seam(arm):
    """The arm's tool turned about z through pi (rotation vectors (0, 0, 2.6 ... 3.7), one pose
    per point of a list): its wrist angle J6 passes +-pi, the independent solve's wrapped value
    jumps by 2 pi; the stencils across the seam are lifted, their points continued, the values
    those of the independent solve modulo 2 pi."""
    n = 41
    rotation = np.zeros((n, 3))
    rotation[:, 2] = np.linspace(2.6, 3.7, n)
    ps = pkmstiff.maps.as_point_set(np.tile([600.0, 0.0, 400.0], (n, 1)))
    xi, ri, _, _ = solve_all(arm, ps, 1000, False, rotation=rotation)
    assert ri.all()
    j6 = xi[0][:, arm.chains[0].ik_unknowns[-1]]
    jump = int(np.argmax(np.abs(np.diff(j6))))
    assert abs(j6[jump + 1] - j6[jump]) > 6.0                # wrapped: a 2 pi jump
    method = assert_near_independent(arm, ps, chunk=13, rotation=rotation)
    assert np.all(method[jump - 2:jump + 3][method[jump - 2:jump + 3] != 0] == 1)
    assert (method == 1).sum() >= 25


def test_a_list_on_a_line_is_continued_and_a_cloud_is_not(puu):
    t = np.linspace(0.0, 1.0, 101)[:, None]
    line = pkmstiff.maps.as_point_set(np.array([-60.0, -40.0, -20.0]) + t * [150.0, 120.0, 90.0])
    method = assert_near_independent(puu, line, chunk=30)
    assert (method == 1).sum() > 60
    cloud = pkmstiff.maps.as_point_set(np.random.default_rng(3).uniform(-60, 110, (200, 3)))
    method = assert_near_independent(puu, cloud)
    assert np.all(method == 0)
    a = stiffness_map(puu, cloud, workers=1)
    assert_same_bits(a, stiffness_map(puu, cloud, workers=1, continuation=False))


def test_per_point_rotations_are_checked(hexapod):
    """A grid with per-point rotations: the stencils must predict the rotations too; a rotation
    that jumps at one point of a line leaves that point without a prediction (independent)."""
    ps = box_grid(-100, 100, -100, 100, 0, 200, (2, 2, 21))
    rot = np.zeros((len(ps), 3))
    rot[:, 2] = 0.002 * (np.arange(len(ps)) % 21)     # smooth along each line ...
    rot[10::21, 0] = 0.3                               # ... but for its point k = 10
    plan = C._Plan(ps.points, rot, hexapod.length_scale, slice(0, len(ps)), 21, check=True,
                   grid=True)
    assert 10 in plan.direct and 9 in plan.targets and 11 in plan.targets
    smooth = C._Plan(ps.points, 0 * rot, hexapod.length_scale, slice(0, len(ps)), 21, check=True,
                     grid=True)
    assert len(smooth.direct) == 0


# == argument checks, interrupts, errors ===========================================================
@pytest.mark.parametrize("kw, match", [
    (dict(workers=0), "workers"), (dict(workers=True), "workers"), (dict(workers=1.5), "workers"),
    (dict(continuation="yes"), "continuation"),
])
def test_bad_arguments(puu, kw, match):
    with pytest.raises(InputError, match=match):
        stiffness_map(puu, np.zeros((2, 3)), **kw)


class StopAfter:
    def __init__(self, k):
        self.k, self.calls = k, 0

    def __call__(self, done, total):
        self.calls += 1
        if self.calls == self.k:
            raise KeyboardInterrupt


def test_interrupt_on_threads_keeps_the_chunks_put(puu, tmp_path, threads_for_small_maps):
    ps = box_grid(-300, 300, -300, 300, -300, 300, 5)
    full = stiffness_map(puu, ps, wrench=WRENCH, workers=1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        m = stiffness_map(puu, ps, wrench=WRENCH, workers=2, chunk=20, progress=StopAfter(2),
                          out=tmp_path / "p.npz")
    assert m.interrupted
    np.testing.assert_array_equal(m.evaluated, np.arange(125) < 40)
    done = m.evaluated
    assert np.array_equal(np.asarray(m.indices["c_tx"])[done], full.indices["c_tx"][done],
                          equal_nan=True)
    assert np.isnan(np.asarray(m.indices["c_tx"])[~done]).all()
    assert load_map(tmp_path / "p.npz").evaluated.sum() == 40


def test_interrupt_raised_in_a_worker(puu, monkeypatch, threads_for_small_maps):
    """A KeyboardInterrupt in the worker evaluating the third chunk: the two before it are kept,
    it and every later chunk (finished or not) are marked not evaluated."""
    real = maps_run._evaluate_chunk

    def interrupt_at_x0(*a, **kw):
        if a[1][0, 0] == 0.0:                          # the chunk of points 50-74 (x = 0)
            raise KeyboardInterrupt
        return real(*a, **kw)

    monkeypatch.setattr(maps_run, "_evaluate_chunk", interrupt_at_x0)
    ps = box_grid(-300, 300, -300, 300, -300, 300, 5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        m = stiffness_map(puu, ps, workers=2, chunk=25)
    np.testing.assert_array_equal(m.evaluated, np.arange(125) < 50)


def test_an_error_in_a_worker_propagates_and_removes_the_temporary(puu, tmp_path, monkeypatch,
                                                                   threads_for_small_maps):
    real = maps_run._evaluate_chunk
    calls = []

    def fail_third(*a, **kw):
        calls.append(1)
        if len(calls) == 3:
            raise RuntimeError("boom")
        return real(*a, **kw)

    monkeypatch.setattr(maps_run, "_evaluate_chunk", fail_third)
    with pytest.raises(RuntimeError, match="boom"):
        stiffness_map(puu, box_grid(-300, 300, -300, 300, -300, 300, 5), workers=2, chunk=10,
                      out=tmp_path / "m.npz")
    assert list(tmp_path.iterdir()) == []


def test_small_maps_run_on_one_thread(puu, monkeypatch):
    import threading

    seen = []
    real = maps_run._evaluate_chunk

    def record(*a, **kw):
        seen.append(threading.current_thread())
        return real(*a, **kw)

    monkeypatch.setattr(maps_run, "_evaluate_chunk", record)
    stiffness_map(puu, box_grid(-50, 50, -50, 50, -50, 50, 5), workers=2, chunk=10)
    assert set(seen) == {threading.main_thread()}


def test_resources_count_the_chunks_in_flight(puu):
    one = pkmstiff.maps.map_resources(10**6, robot=puu, chunk=1000)
    four = pkmstiff.maps.map_resources(10**6, robot=puu, chunk=1000, workers=4)
    assert four["work"] == 5 * one["work"]


def test_default_workers_is_the_affinity_mask():
    import os

    assert maps_run.default_workers() == len(os.sched_getaffinity(0))


# == the commands ==================================================================================
def test_cli_map_workers_and_no_continuation(tmp_path, capsys):
    args = ["map", str(PUU), "--box", -50, 50, -50, 50, -50, 50, "--n", 6, "--no-progress"]
    args = [str(a) for a in args]
    assert main(args + ["--workers", "2", "-o", str(tmp_path / "a.npz")]) == 0
    assert main(args + ["--workers", "1", "--no-continuation", "-o", str(tmp_path / "b.npz")]) == 0
    a, b = load_map(tmp_path / "a.npz"), load_map(tmp_path / "b.npz")
    np.testing.assert_array_equal(a.status, b.status)
    np.testing.assert_allclose(a.indices["c_tx"], b.indices["c_tx"], rtol=C_TOL)
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        main(args + ["--workers", "0"])
    assert exc.value.code == 2 and "--workers" in capsys.readouterr().err


def test_sweep_threads_give_the_same_bits(tmp_path):
    from pkmstiff.errors import SweepError
    from pkmstiff.sweep import load_study, run_study

    study = load_study(ROOT / "examples" / "study_leg_diameter.yaml")
    one = run_study(study, n_jobs=1, chunk=20)
    two = run_study(study, n_jobs=2, chunk=20)
    assert one.values.tobytes() == two.values.tobytes()
    assert one.status.tobytes() == two.status.tobytes()
    with pytest.raises(SweepError, match="n_jobs"):
        run_study(study, n_jobs=0)
    with pytest.raises(SweepError, match="n_jobs"):
        run_study(study, n_jobs=2, scheduler="tcp://127.0.0.1:1")
