"""The lockstep kernel of the batched inverse kinematics (pkmstiff._backends._nb_lockstep_ik:
tiles of postures, vectorised across postures) against the per-posture kernel it replaces for
large batches (pkmstiff._backends._nb_kernels.inverse_kinematics): the same Levenberg-Marquardt
steps in the same order per posture, so the same bits of X, of the residual and of the
iteration count, whatever the tile holds.

No tolerance anywhere: each posture's arithmetic is the per-posture kernel's, operation for
operation (numba compiles both without fastmath, so without reassociation or fused
multiply-adds; the cosines, sines and atan2 are the same scalar libm calls), and it reads no
other posture; so the comparisons are of the bytes (NaN payloads and signed zeros included)."""

from pathlib import Path

import numpy as np
import pytest

import pkmstiff
from pkmstiff import _backends
from pkmstiff import _numerics as nx
from pkmstiff.kinematics import forward
from pkmstiff.posture import _ik_tolerance
from pkmstiff.transforms import matrix_from_rotvec

pytestmark = pytest.mark.skipif(not _backends._numba_available(), reason="numba not installed")
EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
ROBOTS = ["orthoglide_3puu.yaml", "orthoglide_3prpar.yaml", "gough_stewart_6ups.yaml",
          "serial_arm.yaml"]


def kernels():
    from pkmstiff._backends import _nb_kernels, _nb_lockstep_ik

    return _nb_kernels.inverse_kinematics, _nb_lockstep_ik.lockstep_inverse_kinematics


def kernel_args(robot, chain, unknown=None):
    """The chain's kernel arguments up to X, as pkmstiff._backends.numba.inverse_kinematics
    passes them."""
    L = robot.length_scale
    u = chain.ik_unknowns if unknown is None else unknown
    return (*chain.kernel_pack, np.asarray(u, dtype=np.int64), nx.variable_scale(chain, L),
            nx.twist_scale(L))


def solve(kernel, args, x0, TP, TR, tol, max_iter):
    X = np.array(x0, dtype=float, order="C")
    cost, it = np.empty(len(X)), np.zeros(len(X), dtype=np.int64)
    kernel(*args, X, np.ascontiguousarray(TP, dtype=float), np.ascontiguousarray(TR, dtype=float),
           float(tol), int(max_iter), cost, it)
    return X, cost, it


def same_bits(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def assert_same(u, v):
    for a, b in zip(u, v):
        assert same_bits(a, b)
        assert np.array_equal(a, b, equal_nan=True)


def home(chain):
    """The chain's variables at its elements' initial values (springs zero) and its tool pose."""
    x = np.array(chain.initial, dtype=float)
    x[chain.theta] = 0.0
    f = forward(chain, x[None])
    return x, f.position[0], f.rotation[0]


def mixed_batch(robot, chain, n, seed):
    """n starts and targets of six kinds (the first six postures one of each, the others at
    random): 0 the exact start (no step); 1 the start's pose from starts off by 1e-6 to 0.3
    (a few to many steps); 2 reachable targets; 3 targets far out of reach (the damping runs up
    to LM_LAMBDA_MAX, or max_iter); 4 orientations turned up to pi and to within 1e-9..1e-3 of
    pi (the rotation vector's branch near pi); 5 targets that are not finite."""
    rng = np.random.default_rng(seed)
    L = robot.length_scale
    x, p, R = home(chain)
    X0 = np.broadcast_to(x, (n, len(x))).copy()
    TP = np.broadcast_to(p, (n, 3)).copy()
    TR = np.broadcast_to(R, (n, 3, 3)).copy()
    kind = rng.integers(0, 6, n)
    kind[:6] = np.arange(6)
    u = chain.ik_unknowns
    size = 10.0 ** rng.uniform(-6, -0.5, n)              # start offsets over 5.5 decades
    X0[:, u] += (size[:, None] * rng.uniform(-1, 1, (n, len(u)))) * (kind >= 1)[:, None]
    near = kind == 2
    TP[near] += 0.05 * L * rng.uniform(-1, 1, (near.sum(), 3))
    far = kind == 3
    TP[far] += 5.0 * L * rng.uniform(-1, 1, (far.sum(), 3))
    turned = kind == 4
    axis = rng.normal(size=(turned.sum(), 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = np.where(rng.random(turned.sum()) < 0.5, np.pi - 10.0 ** rng.uniform(-9, -3,
                                                                                 turned.sum()),
                     rng.uniform(0.0, np.pi, turned.sum()))
    TR[turned] = matrix_from_rotvec(axis * angle[:, None]) @ R
    odd = np.flatnonzero(kind == 5)
    TP[odd[0::3]] = np.nan
    TP[odd[1::3], 0] = np.inf
    TR[odd[2::3], 0, 0] = np.nan
    return X0, TP, TR


@pytest.mark.parametrize("name", ROBOTS)
def test_lockstep_ik_equals_the_per_posture_kernel_bit_for_bit(name):
    """Every chain of the examples, a mixed batch of 389 postures (not a multiple of the tile:
    three tiles, then lanes refilled as postures stop, then the last ones packed), with the
    default limit and with a small one (many postures stopped by max_iter)."""
    robot = pkmstiff.load(EXAMPLES / name)
    per_posture, lockstep = kernels()
    tol = _ik_tolerance(None, robot.length_scale)
    for c, chain in enumerate(robot.chains[:3]):
        X0, TP, TR = mixed_batch(robot, chain, 389, seed=c)
        args = kernel_args(robot, chain)
        for max_iter in (100, 3):
            a = solve(per_posture, args, X0, TP, TR, tol, max_iter)
            b = solve(lockstep, args, X0, TP, TR, tol, max_iter)
            assert_same(a, b)
        # the batch has what it is meant to have
        a = solve(per_posture, args, X0, TP, TR, tol, 100)
        res, it = np.sqrt(a[1]), a[2]
        assert (it == 0).any() and (res <= tol).sum() > 100
        assert len(np.unique(it[res <= tol])) >= 4              # converged at different steps
        assert np.isnan(res).any()                               # a target not finite
        if name != "gough_stewart_6ups.yaml":   # (its legs, of any length, reach every target)
            assert (it == 100).any()                             # stopped by max_iter
            assert ((it < 100) & (res > tol) & np.isfinite(res)).any()  # by LM_LAMBDA_MAX


@pytest.mark.parametrize("n", [1, 15, 16, 127, 128, 129, 300])
def test_every_batch_size(n):
    robot = pkmstiff.load(EXAMPLES / "orthoglide_3puu.yaml")
    per_posture, lockstep = kernels()
    chain = robot.chains[1]
    X0, TP, TR = mixed_batch(robot, chain, max(n, 6), seed=n)
    args = kernel_args(robot, chain)
    tol = _ik_tolerance(None, robot.length_scale)
    a = solve(per_posture, args, X0[:n], TP[:n], TR[:n], tol, 100)
    b = solve(lockstep, args, X0[:n], TP[:n], TR[:n], tol, 100)
    assert_same(a, b)


@pytest.mark.parametrize("name", ["orthoglide_3puu.yaml", "serial_arm.yaml"])
def test_a_posture_has_the_same_bits_in_any_lane(name):
    """One start and target at 40 places of a mixed batch (in the first tile, in later ones, in
    lanes refilled at different rounds, among the last packed ones) and a permutation of the
    batch: each posture's results are its own, wherever it runs and whoever runs beside it."""
    robot = pkmstiff.load(EXAMPLES / name)
    per_posture, lockstep = kernels()
    chain = robot.chains[0]
    X0, TP, TR = mixed_batch(robot, chain, 500, seed=7)
    args = kernel_args(robot, chain)
    tol = _ik_tolerance(None, robot.length_scale)
    rng = np.random.default_rng(3)
    for probe in (1, 2, 3, 4):       # four kinds of posture (mixed_batch)
        where = np.sort(rng.choice(500, 40, replace=False))
        X1, TP1, TR1 = X0.copy(), TP.copy(), TR.copy()
        X1[where], TP1[where], TR1[where] = X0[probe], TP[probe], TR[probe]
        b = solve(lockstep, args, X1, TP1, TR1, tol, 100)
        alone = solve(per_posture, args, X0[probe:probe + 1], TP[probe:probe + 1],
                      TR[probe:probe + 1], tol, 100)
        for out, one in zip(b, alone):
            assert all(same_bits(out[w:w + 1], one) for w in where)
    perm = rng.permutation(500)
    a = solve(lockstep, args, X0, TP, TR, tol, 100)
    b = solve(lockstep, args, X0[perm], TP[perm], TR[perm], tol, 100)
    assert_same([v[perm] for v in a], b)


def test_a_chain_without_unknowns():
    """No unknowns (n_u = 0): one evaluation per posture, no step, X unchanged; the cost is the
    squared pose error at the start."""
    robot = pkmstiff.load(EXAMPLES / "gough_stewart_6ups.yaml")
    per_posture, lockstep = kernels()
    chain = robot.chains[0]
    X0, TP, TR = mixed_batch(robot, chain, 200, seed=5)
    args = kernel_args(robot, chain, unknown=np.zeros(0, dtype=np.int64))
    tol = _ik_tolerance(None, robot.length_scale)
    a = solve(per_posture, args, X0, TP, TR, tol, 100)
    b = solve(lockstep, args, X0, TP, TR, tol, 100)
    assert_same(a, b)
    assert same_bits(b[0], X0) and not b[2].any() and (b[1] > 0).any()


@pytest.mark.parametrize("name", ["orthoglide_3puu.yaml", "serial_arm.yaml"])
def test_the_public_path_takes_the_lockstep_kernel_and_keeps_its_bits(name, monkeypatch):
    """robot.posture on a large batch (reachable and unreachable points) on the numba backend:
    the lockstep kernel runs (for each chain) and the posture is, bit for bit, the one of the
    per-posture kernel (the lockstep kernel switched off)."""
    from pkmstiff._backends import _nb_lockstep_ik as nbi

    robot = pkmstiff.load(EXAMPLES / name)
    _, p, _ = home(robot.chains[0])
    rng = np.random.default_rng(11)
    points = p + robot.length_scale * np.concatenate(
        [0.05 * rng.uniform(-1, 1, (1500, 3)), 3.0 * rng.uniform(-1, 1, (500, 3))])
    calls = []
    kernel = nbi.lockstep_inverse_kinematics

    def spy(*args):
        calls.append(len(args[9]))
        return kernel(*args)

    with _backends.backend("numba"):
        monkeypatch.setattr(nbi, "lockstep_inverse_kinematics", spy)
        new = robot.posture(points, on_unreachable="mark")
        # every posture of every chain, in one call or in pieces on threads (_util.parallel)
        assert sum(calls) == len(points) * len(robot.chains)
        from pkmstiff._util import parallel

        assert len(calls) == len(robot.chains) * len(parallel.pieces(len(points)))
        monkeypatch.setattr(nbi, "MIN_BATCH", 10 ** 9)
        n_calls = len(calls)
        old = robot.posture(points, on_unreachable="mark")
        assert len(calls) == n_calls
    assert new.reachable.any() and not new.reachable.all()
    assert same_bits(new.reachable, old.reachable)
    assert same_bits(np.asarray(new.iterations), np.asarray(old.iterations))
    assert same_bits(new.residual, old.residual)
    for a, b in zip(new.variables, old.variables):
        assert same_bits(a, b)


def test_not_with_svml(monkeypatch):
    """Where numba vectorizes cosines with SVML (last bits of its own, by lane), the public
    path keeps the per-posture kernel."""
    import numba

    from pkmstiff._backends import _nb_lockstep_ik as nbi

    robot = pkmstiff.load(EXAMPLES / "orthoglide_3puu.yaml")
    _, p, _ = home(robot.chains[0])
    calls = []
    monkeypatch.setattr(nbi, "lockstep_inverse_kinematics", lambda *args: calls.append(1))
    monkeypatch.setattr(numba.config, "USING_SVML", True)
    with _backends.backend("numba"):
        posture = robot.posture(p + np.zeros((200, 3)))
    assert not calls and posture.reachable.all()
