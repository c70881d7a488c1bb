"""The loaded mode's shortcuts for speed against the paths they stand for, bit for bit (no
tolerance: each shortcut performs the same floating-point operations as the path it replaces, or
skips work whose results are not used, so any difference is a change of the arithmetic):

* the loaded-stiffness kernel without the internal stability (``internal=False``: the platform
  Newton's tangent of the direct problem): the same K and the same hand-over flags as with it;
* the kernels' per-chain arguments kept in the chain's kernel cache (``chain_layout``,
  ``spring_arrays``): equal to freshly built ones, rebuilt for other springs;
* the finiteness check of the chain results in one test where all is finite: the same errors
  otherwise;
* the loaded solves without re-checking their options per chain: the public solver still checks;
* a posture's result does not depend on the other postures of the batch or its position in it.
"""

from pathlib import Path

import numpy as np
import pytest

import pkmstiff
from pkmstiff import _backends
from pkmstiff import _numerics as nx
from pkmstiff.errors import InputError, NumericalError
from pkmstiff.loaded import ChainEquilibrium, _finite_totals, _scaled, chain_equilibrium

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
needs_numba = pytest.mark.skipif(not _backends._numba_available(), reason="numba not installed")
DT = np.array([0.4, -0.3, 0.2, 2e-3, -1e-3, 3e-3])   # with a moment: H not symmetric


def _equilibrium(name, n=9, seed=3):
    """A robot and its loaded result (numba) at n random postures displaced by DT."""
    robot = pkmstiff.load(EXAMPLES / name)
    rng = np.random.default_rng(seed)
    with pkmstiff.backend("numba"):
        posture = robot.posture(rng.uniform(-15.0, 15.0, (n, 3)))
        return robot, posture, robot.loaded(posture, displacement=DT)


@needs_numba
@pytest.mark.parametrize("name", ["orthoglide_3puu.yaml", "orthoglide_3prpar.yaml",
                                  "gough_stewart_6ups.yaml"])
def test_loaded_stiffness_without_internal_stability_is_the_same_stiffness(name):
    from pkmstiff._backends import _nb_loaded as nbl

    robot, posture, result = _equilibrium(name)
    nbm = _backends._module("numba")
    for c, x0 in zip(result.chains, posture.variables):
        chain, x, W = c.chain, c.variables, c.wrench
        # posture-dependent springs: the unloaded posture's, as the loaded mode takes them
        Kt = chain.spring_matrices(x0)[0] if chain.posture_dependent else None
        sc = _scaled(chain, robot.length_scale, Kt)
        free, fpos, tpos, qpos, fop = nbl.chain_layout(chain)
        Ks = np.ascontiguousarray(sc.K_free_s)
        out = []
        for internal in (True, False):
            N = len(x)
            K, st, fail = np.empty((N, 6, 6)), np.full(N, -7.0), np.empty(N, dtype=bool)
            nbl.loaded_stiffness(*chain.kernel_pack, free, fpos, fop, tpos, qpos, sc.col, sc.D,
                                 Ks, x, W, internal, K, st, fail)
            out.append((K, st, fail))
        (K1, st1, f1), (K0, st0, f0) = out
        assert np.array_equal(K1, K0) and np.array_equal(f1, f0)
        if len(free) > 6:
            assert np.all(st0 == -7.0)          # not computed without it
        # the backend function: the same K, and None for the stability as the numpy twin
        Kb, sb = nbm.loaded_stiffness(chain, sc, x, W, internal=False)
        Kf, sf = nbm.loaded_stiffness(chain, sc, x, W)
        assert sb is None and np.array_equal(Kb, Kf) and np.array_equal(Kf, c.stiffness)
        assert _backends._module("numpy").loaded_stiffness(chain, sc, x, W, internal=False)[1] \
            is None


@needs_numba
def test_cached_kernel_arguments_equal_fresh_ones():
    from pkmstiff._backends import _nb_loaded as nbl

    for name in ("orthoglide_3puu.yaml", "orthoglide_3prpar.yaml"):
        robot = pkmstiff.load(EXAMPLES / name)
        chain = robot.chains[0]
        layout = nbl.chain_layout(chain)
        assert nbl.chain_layout(chain) is layout
        fresh = nx.free_layout(chain) + (nbl.free_ops(chain),)
        assert all(np.array_equal(a, b) for a, b in zip(layout, fresh))
        x = np.tile(chain.initial, (4, 1))
        Kt = chain.spring_matrices(x)[0] if chain.posture_dependent else None
        sc = _scaled(chain, robot.length_scale, Kt)
        arrays = nbl.spring_arrays(chain, sc)
        KfT = np.ascontiguousarray(np.swapaxes(sc.K_free, 1, 2))
        fresh = (KfT,) + tuple(nbl.nonzero_rows(KfT)) + (sc.K_free_s, sc.k_ref)
        assert all(np.array_equal(a, b) for a, b in zip(arrays, fresh))
        if Kt is None:    # the chain's cached scalings: the same arrays again
            assert nbl.spring_arrays(chain, _scaled(chain, robot.length_scale, None)) is arrays
        # other springs (twice as stiff): rebuilt, not the cached ones
        sc2 = nx.Scaled(chain, robot.length_scale, 2.0 * chain.spring_stiffness[None])
        arrays2 = nbl.spring_arrays(chain, sc2)
        assert arrays2[3] is not arrays[3] and np.array_equal(arrays2[3], sc2.K_free_s)
        again = nbl.spring_arrays(chain, sc)
        assert all(np.array_equal(a, b) for a, b in zip(again, fresh))


def test_finite_totals_fast_path_and_its_errors(puu):
    rng = np.random.default_rng(0)
    chains = [ChainEquilibrium(c, rng.standard_normal((3, c.n_vars)), rng.standard_normal((3, 6)),
                               rng.standard_normal((3, 6, 6)), np.zeros(3, int), np.zeros(3))
              for c in puu.chains]
    K, W = _finite_totals(puu, chains)
    assert np.array_equal(K, chains[0].stiffness + chains[1].stiffness + chains[2].stiffness)
    assert np.array_equal(W, chains[0].wrench + chains[1].wrench + chains[2].wrench)
    for what, attr in (("loaded stiffness", "stiffness"), ("wrench", "wrench"),
                       ("equilibrium", "variables")):
        bad = [ChainEquilibrium(c.chain, c.variables.copy(), c.wrench.copy(), c.stiffness.copy(),
                                c.iterations, c.residual) for c in chains]
        getattr(bad[1], attr)[2].flat[0] = np.nan
        with pytest.raises(NumericalError, match=what) as info:
            _finite_totals(puu, bad)
        assert list(info.value.indices) == [2]
    big = [ChainEquilibrium(c.chain, c.variables, c.wrench, np.full((3, 6, 6), 1e308),
                            c.iterations, c.residual) for c in chains]
    with pytest.raises(NumericalError, match="overflows"):
        _finite_totals(puu, big)


def test_the_public_chain_solver_still_checks_its_options(puu):
    chain = puu.chains[0]
    x = chain.initial[None]
    p, R = np.zeros((1, 3)), np.eye(3)[None]
    for kwargs in ({"tol": 0.5}, {"max_iter": 0}, {"method": "bfgs"}, {"min_iter": 60}):
        with pytest.raises(InputError):
            chain_equilibrium(chain, x, p, R, puu.length_scale, **kwargs)


@needs_numba
@pytest.mark.parametrize("load", ["displacement", "wrench"])
def test_a_posture_does_not_depend_on_the_rest_of_the_batch(puu, load):
    rng = np.random.default_rng(11)
    with pkmstiff.backend("numba"):
        posture = puu.posture(rng.uniform(-60.0, 60.0, (7, 3)))
        value = DT if load == "displacement" else np.array([300.0, -200.0, 100.0, 1e4, 0, -5e3])
        whole = puu.loaded(posture, **{load: value})
        order = np.array([5, 2, 6, 0, 3, 1, 4])
        shuffled = puu.loaded(posture.select(order), **{load: value})
        alone = puu.loaded(posture.select(np.array([3])), **{load: value})
    for k in ("wrench", "stiffness", "stable", "min_eigenvalue", "iterations", "residual"):
        a, b = getattr(whole, k), getattr(shuffled, k)
        assert np.array_equal(a[order], b), k
        assert np.array_equal(a[3], getattr(alone, k)[0]), k
    for ca, cb in zip(whole.chains, shuffled.chains):
        assert np.array_equal(ca.variables[order], cb.variables)
