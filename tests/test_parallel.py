"""Large batches on every core (issue 12, item 5): the compiled kernels' posture loops cut into
pieces on threads (:mod:`pkmstiff._util.parallel`), the results those of one thread bit for bit.

Exact equality is the contract here, not a tolerance: each kernel computes every posture on its
own, so the rows a thread computes are the same operations on the same numbers as in one call.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest

import pkmstiff
from helpers import EXAMPLES
from pkmstiff._util import parallel
from pkmstiff.errors import InputError
from pkmstiff.maps import stiffness_map

numba = pytest.importorskip("numba")


@pytest.fixture(autouse=True)
def _restore_workers():
    yield
    pkmstiff.set_workers(None)


def _grid(n):
    g = np.linspace(-73.65, 126.35, n)
    return np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)


def test_pieces_cover_the_rows_in_order_and_respect_the_limits():
    pkmstiff.set_workers(3)
    parts = parallel.pieces(100_000)
    assert len(parts) == 3 * parallel.PIECES_PER_WORKER       # shared out as threads finish
    assert parts[0][0] == 0 and parts[-1][1] == 100_000
    assert all(a[1] == b[0] for a, b in zip(parts, parts[1:]))      # contiguous, in order
    assert max(b - a for a, b in parts) - min(b - a for a, b in parts) <= 1
    assert len(parallel.pieces(2 * parallel.MIN_PIECE - 1)) == 1    # no piece under MIN_PIECE
    assert len(parallel.pieces(35, min_piece=10)) == 3          # none under min_piece
    assert len(parallel.pieces(2 * parallel.MIN_PIECE)) == 2
    with parallel.limited(1):
        assert parallel.pieces(10_000) == [(0, 10_000)]
        with pkmstiff.workers(2):                                     # the innermost block
            assert len(parallel.pieces(100_000)) == 2 * parallel.PIECES_PER_WORKER
        assert pkmstiff.get_workers() == 1
    assert pkmstiff.get_workers() == 3
    assert parallel.pieces(0) == [(0, 0)]


def test_run_pieces_uses_other_threads_and_raises_the_first_pieces_error():
    pkmstiff.set_workers(2)
    seen = {}

    barrier = threading.Barrier(2, timeout=30)

    def record_both(a, b):   # the first two pieces wait for each other: two threads at once
        seen[(a, b)] = threading.get_ident()
        if a < 2048:
            barrier.wait()

    parallel.run_pieces(record_both, [(0, 1024), (1024, 2048), (2048, 4096)])
    assert len(seen) == 3 and len(set(seen.values())) == 2          # two threads did the work
    assert threading.get_ident() in seen.values()                   # this one among them

    def fail(a, b):
        raise ValueError(f"piece {a}")

    with pytest.raises(ValueError, match="piece 0"):
        parallel.run_pieces(fail, [(0, 1), (1, 2), (2, 3)])

    # a pool thread never splits its own work (no nesting, no deadlock)
    parts = [(0, 1), (1, 2)]
    barrier2 = threading.Barrier(2, timeout=30)

    def nested_both(a, b):
        barrier2.wait()                   # one piece on a thread of the pool, for sure
        seen[("inner", a, threading.get_ident())] = parallel.pieces(100_000)

    parallel.run_pieces(nested_both, parts)
    inner = {k[2]: v for k, v in seen.items() if k[0] == "inner"}
    assert len(inner) == 2
    assert inner.pop(threading.get_ident()) != [(0, 100_000)]      # this thread may cut
    assert list(inner.values()) == [[(0, 100_000)]]                 # a pool thread may not


def test_the_number_of_workers_is_checked(monkeypatch):
    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(InputError, match="positive int"):
            pkmstiff.set_workers(bad)
    monkeypatch.setenv("PKMSTIFF_WORKERS", "3")
    assert pkmstiff.get_workers() == 3
    for bad in ("zero", "0", "-2"):
        monkeypatch.setenv("PKMSTIFF_WORKERS", bad)
        with pytest.raises(InputError, match="PKMSTIFF_WORKERS"):
            pkmstiff.get_workers()
    monkeypatch.setenv("PKMSTIFF_WORKERS", "")
    assert pkmstiff.get_workers() == parallel.default_workers()


def _solve_everything(robot, grid, grid_loaded, load):
    posture = robot.posture(grid)
    K = robot.stiffness(posture)
    loaded = robot.loaded(robot.posture(grid_loaded), displacement=load)
    return posture, K, loaded


@pytest.mark.parametrize("example", ["orthoglide_3puu.yaml", "orthoglide_3puu_links.yaml",
                                     "orthoglide_3prpar.yaml"])
def test_results_do_not_depend_on_the_number_of_threads(example):
    """IK, unloaded stiffness and the loaded mode (dense Newton; the sweep kernels of the
    segmented links; the 3-PRPaR's posture-dependent parallelogram springs, cut with the
    postures) of batches large enough to be cut, on 1, 2 and 3 threads: the same bits."""
    robot = pkmstiff.load(EXAMPLES / example)
    grid = _grid(11)                                       # 1,331 postures: 2 pieces of >= 512
    grid_loaded = _grid(7)                # 343 postures: kernel pieces >= 64, eigh pieces >= 128
    load = np.array([0.5, 0.5, 0.5, 0.0, 0.0, 0.0])
    runs = {}
    with pkmstiff.backend("numba"):
        for n in (1, 2, 3):
            pkmstiff.set_workers(n)
            runs[n] = _solve_everything(robot, grid, grid_loaded, load)
    base = runs[1]
    for n in (2, 3):
        posture, K, loaded = runs[n]
        for a, b in zip(base[0].variables, posture.variables):
            assert np.array_equal(a, b)
        assert np.array_equal(base[0].residual, posture.residual)
        assert np.array_equal(base[1].stiffness, K.stiffness)
        assert np.array_equal(base[1].compliance, K.compliance)
        assert np.array_equal(base[2].wrench, loaded.wrench)
        assert np.array_equal(base[2].stiffness, loaded.stiffness)
        assert np.array_equal(base[2].stable, loaded.stable)
        assert np.array_equal(base[2].min_eigenvalue, loaded.min_eigenvalue)     # LAPACK's,
        assert np.array_equal(base[2].weakest_direction, loaded.weakest_direction)  # in pieces


def test_a_batch_is_cut_but_a_map_chunk_is_not(monkeypatch):
    """robot.stiffness of a large batch goes to the pool; a map evaluates each chunk on one
    thread (its own workers are the parallelism), so that workers=1 means one thread."""
    robot = pkmstiff.load(EXAMPLES / "orthoglide_3puu.yaml")
    grid = _grid(11)
    calls = []
    real = parallel.run_pieces

    def spy(fn, parts):
        calls.append(len(parts))
        return real(fn, parts)

    monkeypatch.setattr(parallel, "run_pieces", spy)
    pkmstiff.set_workers(2)
    with pkmstiff.backend("numba"):
        robot.stiffness(robot.posture(grid))
        assert max(calls) > 1
        calls.clear()
        robot.loaded(robot.posture(_grid(6)), displacement=[0.5, 0.5, 0.5, 0, 0, 0])
        assert max(calls) > 1                      # the Newton solves and eq. 21, 216 postures
        calls.clear()
        stiffness_map(robot, grid, workers=1, continuation=False)
        assert calls and max(calls) == 1


def test_a_forked_child_gets_a_pool_of_its_own():
    """A process forked after the pool was made inherits the pool object, not its threads: its
    batches must still run (not wait forever on threads that do not exist)."""
    import multiprocessing

    pkmstiff.set_workers(2)
    parallel.run_pieces(lambda a, b: None, parallel.pieces(4096))     # the parent's pool
    ctx = multiprocessing.get_context("fork")
    with ctx.Pool(1) as pool:
        result = pool.apply_async(_child_batch).get(timeout=60)
    assert result == parallel.pieces(4096) and len(result) > 1


def _child_batch():
    pkmstiff.set_workers(2)
    done = []
    parallel.run_pieces(lambda a, b: done.append((a, b)), parallel.pieces(4096))
    return sorted(done)
