"""The loaded-mode kernels' shortcuts (:mod:`pkmstiff._backends._nb_loaded`) against their general
forms: the load Hessian read off the op-space matrix where each free variable drives one op
(``free_ops``) and the sparse K x of the Newton residual (``nonzero_rows``) perform the same
floating-point operations in the same order as the general code, so the results must be equal
bit for bit (no tolerance: any difference is a change of the arithmetic)."""

import inspect
from pathlib import Path

import numpy as np
import pytest

import pkmstiff
from pkmstiff import _backends
from pkmstiff import _numerics as nx
from pkmstiff.transforms import matrix_from_rotvec

pytestmark = pytest.mark.skipif(not _backends._numba_available(), reason="numba not installed")

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
# the equilibrium's own tolerance (solve_loaded's default): an input of the kernels, not a bound
TOL = inspect.signature(pkmstiff.loaded.solve_loaded).parameters["tol"].default


def _kernels():
    from pkmstiff._backends import _nb_loaded

    return _nb_loaded


@pytest.mark.parametrize("name", ["orthoglide_3puu.yaml", "gough_stewart_6ups.yaml"])
def test_free_op_hessian_and_sparse_springs_equal_the_general_forms(name):
    nbl = _kernels()
    robot = pkmstiff.load(EXAMPLES / name)
    rng = np.random.default_rng(7)
    with pkmstiff.backend("numba"):
        posture = robot.posture(rng.uniform(-15.0, 15.0, (12, 3)))
    dt = np.array([0.4, -0.3, 0.2, 2e-3, -1e-3, 3e-3])   # a moment-carrying load: H not symmetric
    p = posture.position + dt[:3]
    R = matrix_from_rotvec(np.broadcast_to(dt[3:], (len(p), 3))) @ matrix_from_rotvec(
        posture.rotation)
    for chain, x0 in zip(robot.chains, posture.variables):
        free, fpos, tpos, qpos = nx.free_layout(chain)
        fop = nbl.free_ops(chain)
        assert len(fop) == len(free)   # these chains take the shortcut
        sc = nx.Scaled(chain, robot.length_scale)
        KfT = np.ascontiguousarray(np.swapaxes(sc.K_free, 1, 2))
        dense = (np.arange(len(free) + 1, dtype=np.int64) * len(free),
                 np.tile(np.arange(len(free), dtype=np.int64), len(free)))
        general = np.empty(0, dtype=np.int64)
        out = []
        for ops, pattern in ((fop, nbl.nonzero_rows(KfT)), (general, dense)):
            x, W = np.array(x0, order="C"), np.zeros((len(x0), 6))
            N = len(x)
            it, res = np.empty(N, dtype=np.int64), np.empty(N)
            conv, sing = np.empty(N, dtype=bool), np.empty(N, dtype=bool)
            nbl.newton_equilibrium(*chain.kernel_pack, free, fpos, ops, sc.col, sc.D, KfT,
                                   *pattern, np.ascontiguousarray(sc.K_free_s), sc.k_ref, x, W,
                                   np.ascontiguousarray(p), np.ascontiguousarray(R), TOL, 50, 0,
                                   it, res, conv, sing)
            K, st, fail = np.empty((N, 6, 6)), np.empty(N), np.empty(N, dtype=bool)
            nbl.loaded_stiffness(*chain.kernel_pack, free, fpos, ops, tpos, qpos, sc.col, sc.D,
                                 np.ascontiguousarray(sc.K_free_s), x, W, True, K, st, fail)
            assert conv.all() and not sing.any() and not fail.any()
            out.append((x, W, it, res, K, st))
        for a, b in zip(*out):
            assert np.array_equal(a, b)
