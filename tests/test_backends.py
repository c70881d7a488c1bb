"""The compiled (numba) kernels against the pure-numpy path, which is tested against independent
references elsewhere: same results to round-off, batch-size independence on each backend, the
hand-over of hard postures, and the backend choice itself."""

import ast
import inspect
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given

import pkmstiff
from helpers import HYPOTHESIS, random_chains, spanning_chains, twist_scale
from pkmstiff import _backends, loaded
from pkmstiff._backends import numpy as numpy_backend
from pkmstiff.errors import PkmstiffError
from pkmstiff.kinematics import forward
from pkmstiff.loaded import chain_equilibrium, chain_loaded_stiffness
from pkmstiff.stiffness import chain_stiffness
from pkmstiff.transforms import rotvec_from_matrix

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
BACKENDS = ["numpy", "numba"]
needs_numba = pytest.mark.skipif(not _backends._numba_available(), reason="numba not installed")
PAPER_DT = np.array([0.5, 0.5, 0.5, 0.0, 0.0, 0.0])


# Tolerances: the two backends evaluate the same formulas on the same variables in a different
# order (compiled loops, FMA, no BLAS in the kernels), so they differ by round-off, EPS times the
# condition of the result: cond(K_scaled) <= 5e3 for the examples, i.e. ~ 1e-12 normwise for K
# (bound 1e-11; measured <= 5e-13 over the OpenBLAS kernels Haswell/Sandybridge/Nehalem/Prescott,
# numpy's SIMD levels and 1/2 threads), ~ cond x that for C = K^-1 along its small directions but
# normwise ~ 1e-13 (bound 1e-10; measured 4e-14). Iterative solves (IK, equilibria) take the same
# iterations on both (asserted), so their results also differ by round-off, amplified by the
# conditioning of the solve: 1e-10..1e-9 relative bounds (measured <= 1e-12).


def numba_backend():
    from pkmstiff._backends import numba

    return numba


def scaled_error(A, B, L):
    """max |A - B| over max |B|, both scaled to unit-free coordinates."""
    D = np.outer(twist_scale(L), twist_scale(L))
    return np.abs((A - B) / D).max() / np.abs(B / D).max()


def grid(n, lo=-73.65, hi=126.35):
    g = np.linspace(lo, hi, n)
    return np.stack(np.meshgrid(g, g, g, indexing="ij"), axis=-1).reshape(-1, 3)


def on(backend, fn, *args, **kwargs):
    with _backends.backend(backend):
        return fn(*args, **kwargs)


# -- unloaded ------------------------------------------------------------------------------------
@needs_numba
@pytest.mark.parametrize("name", ["orthoglide_3puu", "orthoglide_3prpar", "gough_stewart_6ups",
                                  "serial_arm"])
def test_unloaded_backends_agree_on_the_examples(name):
    robot = pkmstiff.load(EXAMPLES / f"{name}.yaml")
    if name.startswith("orthoglide"):
        points = grid(5)
    else:  # around the pose of the chains' initial variables
        points = _home_posture(robot).position + np.random.default_rng(0).uniform(-5, 5, (20, 3))
    posture = robot.posture(points, on_unreachable="mark")
    posture = posture.select(posture.reachable)
    assert len(posture) >= 10
    a = on("numpy", robot.stiffness, posture)
    b = on("numba", robot.stiffness, posture)
    L = robot.length_scale
    assert np.array_equal(a.rank, b.rank)
    # round-off of two implementations (module note): EPS cond ~ 1e-12, measured <= 5e-13
    assert scaled_error(b.stiffness, a.stiffness, L) <= 1e-11
    assert scaled_error(b.compliance, a.compliance, L) <= 1e-10
    for ca, cb in zip(a.chains, b.chains):
        assert scaled_error(cb.stiffness, ca.stiffness, L) <= 1e-11


def _home_posture(robot):
    """The pose of the chains' initial variables (the first chain's tool frame)."""
    chain = robot.chains[0]
    frames = forward(chain, chain.initial)
    return robot.posture(frames.position[0], rotvec_from_matrix(frames.rotation)[0])


@pytest.mark.parametrize("backend", [b for b in BACKENDS
                                     if b == "numpy" or _backends._numba_available()])
def test_unloaded_results_do_not_depend_on_the_chunk(puu, backend):
    posture = puu.posture(grid(4))
    whole = on(backend, puu.stiffness, posture)
    chunked = on(backend, puu.stiffness, posture, chunk=5)
    assert np.array_equal(whole.stiffness, chunked.stiffness)
    assert np.array_equal(whole.compliance, chunked.compliance)
    alone = on(backend, puu.stiffness, posture.select(np.array([7])))
    assert np.array_equal(alone.compliance[0], whole.compliance[7])


@needs_numba
@HYPOTHESIS
@given(spanning_chains())
def test_chain_kernel_equals_bordered_solve_on_random_chains(case):
    chain, x, _ = case
    L = 2.0
    K = np.empty((1, 6, 6))
    ok = numba_backend().chain_stiffness(chain, x[None], L, out=K)
    K_ref = chain_stiffness(chain, x[None], L).stiffness
    # random chains (cond of the systems < ~1e2, measured <= 9e-15): 1e-8 as in test_fast_path
    if ok[0]:
        assert scaled_error(K, K_ref, L) <= 1e-8


@needs_numba
@HYPOTHESIS
@given(random_chains())
def test_chain_kernel_flags_what_it_cannot_do(case):
    """Whatever the chain, where the kernel says ok it is finite and agrees with the robust solve."""
    chain, x = case
    L = 2.0
    K = np.empty((1, 6, 6))
    ok = numba_backend().chain_stiffness(chain, x[None], L, out=K)
    if ok[0]:
        assert np.isfinite(K).all()
        K_ref = chain_stiffness(chain, x[None], L, check=False).stiffness
        # any chain the kernel accepts (pivot ratio > FAST_PIVOT_TOL = 1e-9, cond < 1e9): error
        # up to ~ EPS / 1e-9 ~ 2e-7 in the worst accepted case (measured 4e-15)
        assert scaled_error(K, K_ref, L) <= 1e-6


@needs_numba
def test_singular_postures_go_to_the_robust_path_on_both_backends():
    """The 6-UPS with its platform in the base plane (rank 3, free twists tz, rx, ry) beside a
    regular posture: the kernel hands the singular one to the robust path."""
    hexapod = pkmstiff.load(EXAMPLES / "gough_stewart_6ups.yaml")
    posture = hexapod.posture([[0, 0, 700.0], [0, 0, 0.0]])
    a = on("numpy", hexapod.stiffness, posture)
    b = on("numba", hexapod.stiffness, posture)
    assert list(b.rank) == [6, 3] and list(a.rank) == [6, 3]
    assert sorted(b.unconstrained) == [1]
    # both from the numpy robust path (the kernel hands the posture over): identical
    np.testing.assert_allclose(b.unconstrained[1], a.unconstrained[1], atol=1e-12)
    assert scaled_error(b.compliance_masked()[0].data, a.compliance_masked()[0].data,
                        hexapod.length_scale) <= 1e-11


# -- inverse kinematics ------------------------------------------------------------------------
@needs_numba
@pytest.mark.parametrize("name", ["orthoglide_3puu", "orthoglide_3prpar", "gough_stewart_6ups"])
def test_inverse_kinematics_backends_agree_reachable_or_not(name):
    """The same LM iterations on both backends: reachability, iteration counts and the solved
    variables (to round-off), also for points beyond the workspace."""
    robot = pkmstiff.load(EXAMPLES / f"{name}.yaml")
    home = _home_posture(robot).position[0]
    points = home + grid(4, -250.0, 250.0)
    a = on("numpy", robot.posture, points, on_unreachable="mark")
    b = on("numba", robot.posture, points, on_unreachable="mark")
    assert a.reachable.any()
    if name.startswith("orthoglide"):  # legs of fixed length: the far corners are out of reach
        assert not a.reachable.all()
    assert np.array_equal(a.reachable, b.reachable)
    assert np.array_equal(a.iterations, b.iterations)
    ok = a.reachable
    for xa, xb in zip(a.variables, b.variables):
        assert np.abs(xb[ok] - xa[ok]).max() <= 1e-9 * max(1.0, np.abs(xa[ok]).max())
    alone = on("numba", robot.posture, points[ok][:1])
    assert all(np.array_equal(x1[0], xb[ok][0]) for x1, xb in zip(alone.variables, b.variables))


# -- loaded --------------------------------------------------------------------------------------
@needs_numba
@pytest.mark.parametrize("name", ["orthoglide_3puu", "orthoglide_3prpar"])
def test_loaded_backends_agree_on_the_paper_experiment(name):
    robot = pkmstiff.load(EXAMPLES / f"{name}.yaml")
    posture = robot.posture(grid(3))
    a = on("numpy", robot.loaded, posture, displacement=PAPER_DT)
    b = on("numba", robot.loaded, posture, displacement=PAPER_DT)
    L = robot.length_scale
    # the same Newton iterations on both (asserted below): round-off amplified by the solve's
    # condition, measured <= 9e-14 (module note)
    assert scaled_error(b.stiffness, a.stiffness, L) <= 1e-10
    assert np.abs(b.wrench - a.wrench).max() <= 1e-10 * np.abs(a.wrench).max()
    assert np.array_equal(a.stable, b.stable)
    assert np.array_equal(a.iterations, b.iterations)
    for ca, cb in zip(a.chains, b.chains):
        assert np.abs(cb.variables - ca.variables).max() <= 1e-10 * max(1.0, np.abs(ca.variables).max())


@needs_numba
def test_loaded_backends_agree_for_a_wrench_with_moment(puu):
    """The direct problem with a moment (non-symmetric load Hessians) and load steps."""
    posture = puu.posture(np.array([[0.0, 0.0, 0.0], [40.0, -30.0, 60.0]]))
    W = [3000.0, -1000.0, 2000.0, 1e5, -5e4, 2e4]
    a = on("numpy", puu.loaded, posture, wrench=W, steps=3)
    b = on("numba", puu.loaded, posture, wrench=W, steps=3)
    L = puu.length_scale
    assert np.abs(b.displacement - a.displacement).max() <= 1e-9 * np.abs(a.displacement).max()
    assert scaled_error(b.stiffness, a.stiffness, L) <= 1e-9


@needs_numba
@pytest.mark.parametrize("seed", range(6))
def test_loaded_kernels_agree_on_random_chains(seed):
    """Random chains with passive joints under a displacement with rotation: the equilibrium, its
    loaded stiffness and the internal stability sign agree with the numpy path."""
    from test_loaded import random_chain

    rng = np.random.default_rng(300 + seed)
    chain = random_chain(rng, n_passive=seed % 3)
    frames = forward(chain, chain.initial)
    p = frames.position + rng.normal(size=3) * 2.0
    R = frames.rotation
    x0 = chain.initial[None].copy()
    L = 100.0
    xa, Wa, ita, _, oka = on("numpy", chain_equilibrium, chain, x0, p, R, L)
    xb, Wb, itb, _, okb = on("numba", chain_equilibrium, chain, x0, p, R, L)
    assert oka.all() and okb.all() and np.array_equal(ita, itb)
    # the same iterations: round-off amplified by the conditioning (measured <= 1e-14; 1e-9)
    assert np.abs(xb - xa).max() <= 1e-9 * max(1.0, np.abs(xa).max())
    assert np.abs(Wb - Wa).max() <= 1e-9 * np.abs(Wa).max()
    Ka = on("numpy", chain_loaded_stiffness, chain, xa, Wa, L)
    Kb = on("numba", chain_loaded_stiffness, chain, xa, Wa, L)
    assert scaled_error(Kb, Ka, L) <= 1e-9
    sc = loaded._Scaled(chain, L)
    handed_back = []
    real = numpy_backend.loaded_stiffness

    def spy(*args, **kwargs):
        handed_back.append(1)
        return real(*args, **kwargs)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(numpy_backend, "loaded_stiffness", spy)
        _, internal = numba_backend().loaded_stiffness(chain, sc, xa, Wa)
    ref = on("numpy", loaded.chain_internal_stability, chain, xa, Wa, L)
    # the kernel did every posture itself (no hand-back to numpy) and agrees on the sign
    assert not handed_back and np.array_equal(internal > 0, ref > 0)


@needs_numba
def test_two_bars_buckle_at_the_classical_load_on_the_kernels():
    """The stability decision of the kernels (a different basis of the internal motions) at the
    closed-form buckling load of two bars in series: stable at 0.999, unstable at 1.001."""
    from test_loaded import bar_robot

    k, L = 1.0e5, 100.0
    robot = bar_robot(2, k, L)
    posture = robot.posture([2 * L, 0.0, 0.0])
    critical = (3 - np.sqrt(5)) / 2 * k / L
    # +-0.1 % of the load moves the smallest eigenvalue by ~ 1e-3 of its scale, far beyond the
    # model's ~1e-9 (stiff directions 1e9 times stiffer) and round-off
    with _backends.backend("numba"):
        below = robot.loaded(posture, wrench=[-0.999 * critical, 0, 0, 0, 0, 0], on_unstable="mark")
        above = robot.loaded(posture, wrench=[-1.001 * critical, 0, 0, 0, 0, 0], on_unstable="mark")
    assert bool(below.stable) and not bool(above.stable)


@needs_numba
def test_loaded_batch_composition_does_not_change_a_bit_on_the_kernels(puu):
    points = np.random.default_rng(2).uniform(-70, 120, (4, 3))
    with _backends.backend("numba"):
        batch = puu.loaded(puu.posture(points), displacement=PAPER_DT)
        for i, p in enumerate(points):
            alone = puu.loaded(puu.posture(p), displacement=PAPER_DT)
            assert np.array_equal(batch.stiffness[i], alone.stiffness)
            assert np.array_equal(batch.wrench[i], alone.wrench)


@needs_numba
def test_singular_newton_matrices_are_redone_by_the_numpy_path(puu, monkeypatch):
    """Postures that the kernel reports as exactly singular are solved again by the numpy path
    (least squares): their results are the numpy path's, the others the kernel's."""
    from pkmstiff._backends import _nb_kernels

    posture = puu.posture(grid(2))
    real = _nb_kernels.newton_equilibrium

    def flag_second(*args):
        real(*args)
        args[-1][1] = True   # singular_out: posture 1's Newton matrix "was exactly singular"

    reference = on("numpy", puu.loaded, posture, displacement=PAPER_DT)
    kernel = on("numba", puu.loaded, posture, displacement=PAPER_DT)
    monkeypatch.setattr(_nb_kernels, "newton_equilibrium", flag_second)
    mixed = on("numba", puu.loaded, posture, displacement=PAPER_DT)
    for cm, cr, ck in zip(mixed.chains, reference.chains, kernel.chains):
        assert np.array_equal(cm.variables[1], cr.variables[1])
        assert np.array_equal(cm.variables[0], ck.variables[0])


@needs_numba
def test_postures_the_stability_kernel_gives_up_on_are_redone_by_numpy(puu, monkeypatch):
    """Postures the eq. 21 / stability kernel flags (a singular matrix, or J without 6 good
    pivots) get the numpy path's stiffness and internal stability; the others keep the kernel's."""
    from pkmstiff._backends import _nb_kernels

    posture = puu.posture(grid(2))
    real = _nb_kernels.loaded_stiffness

    def flag_first(*args):
        real(*args)
        args[-1][0] = True   # fail_out: the kernel gives up on posture 0

    reference = on("numpy", puu.loaded, posture, displacement=PAPER_DT)
    kernel = on("numba", puu.loaded, posture, displacement=PAPER_DT)
    monkeypatch.setattr(_nb_kernels, "loaded_stiffness", flag_first)
    mixed = on("numba", puu.loaded, posture, displacement=PAPER_DT)
    L = puu.length_scale
    for cm, cr, ck in zip(mixed.chains, reference.chains, kernel.chains):
        K_numpy = on("numpy", chain_loaded_stiffness, cm.chain, cm.variables[:1], cm.wrench[:1], L)
        assert np.array_equal(cm.stiffness[0], K_numpy[0])
        # numpy's path against the kernels' at equal variables: round-off (measured 3e-15)
        assert scaled_error(cm.stiffness[:1], cr.stiffness[:1], L) <= 1e-10
        assert np.array_equal(cm.stiffness[1:], ck.stiffness[1:])
    assert np.array_equal(mixed.stable, kernel.stable)


# -- choosing the backend ------------------------------------------------------------------------
def test_backend_choice_and_errors(monkeypatch):
    with _backends.backend("numpy"):
        assert _backends.get_backend() == "numpy"
    with pytest.raises(PkmstiffError, match="unknown backend"):
        _backends.set_backend("fortran")
    monkeypatch.setattr(_backends, "_requested", None)
    monkeypatch.setenv("PKMSTIFF_BACKEND", "cuda")
    with pytest.raises(PkmstiffError, match="PKMSTIFF_BACKEND"):
        _backends.get_backend()
    monkeypatch.setenv("PKMSTIFF_BACKEND", "numpy")
    assert _backends.get_backend() == "numpy"


def test_without_numba_auto_falls_back_to_numpy_and_numba_is_refused(monkeypatch):
    monkeypatch.setattr(_backends, "_numba_ok", False)
    monkeypatch.setattr(_backends, "_requested", None)
    monkeypatch.delenv("PKMSTIFF_BACKEND", raising=False)
    assert _backends.get_backend() == "numpy"
    with pytest.raises(PkmstiffError, match=r"pkmstiff\[fast\]"):
        _backends.set_backend("numba")
    monkeypatch.setenv("PKMSTIFF_BACKEND", "numba")
    with pytest.raises(PkmstiffError, match=r"pkmstiff\[fast\]"):
        _backends.get_backend()


# -- one interface -------------------------------------------------------------------------------
def _backend_modules():
    modules = [numpy_backend]
    if _backends._numba_available():
        modules.append(numba_backend())
    return modules


def test_interface_is_declared_and_each_backend_implements_it_with_one_signature():
    """Every INTERFACE function exists in every backend module with the numpy reference's exact
    signature; a public function of a backend that is not in the interface (a kernel without its
    twin) fails too, except the documented helpers of each module."""
    assert len(_backends.INTERFACE) >= 5
    extras = {"numpy": {"chain_stiffness_fast", "fixed_point_equilibrium", "loaded_terms",
                        "eq21_stiffness", "internal_stability", "solve", "mv"},
              "numba": {"op_trig"}}
    for module in _backend_modules():
        kind = module.__name__.rsplit(".", 1)[1]
        for name in _backends.INTERFACE:
            fn = getattr(module, name, None)
            assert callable(fn), f"{module.__name__} lacks {name}"
            assert (inspect.signature(fn) == inspect.signature(getattr(numpy_backend, name))), \
                f"{module.__name__}.{name} has another signature than the numpy backend's"
        assert set(module.__all__) == set(_backends.INTERFACE) | extras[kind]
        public = {n for n, v in vars(module).items() if inspect.isfunction(v)
                  and v.__module__ == module.__name__ and not n.startswith("_")}
        assert public <= set(_backends.INTERFACE) | extras[kind], public


def test_current_is_the_chosen_backend_module():
    with _backends.backend("numpy"):
        assert _backends.current() is numpy_backend
    if _backends._numba_available():
        with _backends.backend("numba"):
            assert _backends.current() is numba_backend()


def test_library_code_never_changes_the_global_backend():
    """Only the dispatch module (and the package root, re-exporting it) may name set_backend or
    the backend context manager; a hand-back to numpy calls the numpy module directly."""
    root = Path(pkmstiff.__file__).parent
    allowed = {root / "_backends" / "__init__.py", root / "__init__.py"}
    for path in root.rglob("*.py"):
        if path in allowed:
            continue
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and node.attr in ("set_backend", "backend"):
                pytest.fail(f"{path.relative_to(root)}:{node.lineno} switches the backend")
            if isinstance(node, ast.ImportFrom) and any(a.name in ("set_backend", "backend")
                                                        for a in node.names):
                pytest.fail(f"{path.relative_to(root)}:{node.lineno} imports the backend switch")


@needs_numba
def test_interface_functions_agree_between_the_backends(puu):
    """Each INTERFACE function called directly on both backends: the same results to round-off
    (the unloaded stiffness and the Newton step use different algorithms: docs/architecture.md)."""
    nb_ = numba_backend()
    posture = puu.posture(grid(3))
    L = puu.length_scale
    xs = list(posture.variables)
    c, x = puu.chains[0], xs[0]
    Ka, Kb = np.empty((len(x), 6, 6)), np.empty((len(x), 6, 6))
    oka = numpy_backend.chain_stiffness(c, x, L, out=Ka)
    okb = nb_.chain_stiffness(c, x, L, out=Kb)
    # bounds: the module's "Tolerances" comment (EPS cond(K_scaled) <= 5e3: ~1e-12 for K)
    assert oka.all() and okb.all() and scaled_error(Kb, Ka, L) <= 1e-11  # EPS cond, cond <= 5e3
    out = []
    for module in (numpy_backend, nb_):
        Kc, K, C = np.empty((3, len(x), 6, 6)), np.empty((len(x), 6, 6)), np.empty((len(x), 6, 6))
        slow = module.stiffness_chunk(puu.chains, xs, L, Kc, 0, K, C)
        out.append((slow, K, C))
    assert not out[0][0].any() and not out[1][0].any()
    assert scaled_error(out[1][1], out[0][1], L) <= 1e-11  # K: EPS cond (module comment)
    assert scaled_error(out[1][2], out[0][2], L) <= 1e-10  # C = K^-1: cond x that, normwise
    from pkmstiff.kinematics import forward as fk

    frames = fk(c, x)
    p = frames.position + PAPER_DT[:3]
    sc = loaded._Scaled(c, L)
    # the solver's own tolerance 1e-10 (residual, scaled): the same on both backends
    ra = numpy_backend.newton_equilibrium(c, sc, x, np.zeros((len(x), 6)), p, frames.rotation,
                                          1e-10, 50, 0)  # the solver's tolerance, not a bound
    rb = nb_.newton_equilibrium(c, sc, x, np.zeros((len(x), 6)), p, frames.rotation,
                                1e-10, 50, 0)  # the solver's tolerance, not a bound
    assert ra[4].all() and rb[4].all() and np.array_equal(ra[2], rb[2])
    assert np.abs(rb[1] - ra[1]).max() <= 1e-10 * np.abs(ra[1]).max()  # iterative: cond x EPS
    Ka, ia = numpy_backend.loaded_stiffness(c, sc, ra[0], ra[1])
    Kb, ib = nb_.loaded_stiffness(c, sc, ra[0], ra[1])
    # K^F: the same formula on different round-off paths, EPS times cond(K^F_scaled) <~ 1e4
    # (the loaded stiffness near the equilibrium) ~ 1e-12: 1e-10 leaves a margin of 100
    assert scaled_error(Kb, Ka, L) <= 1e-10 and np.array_equal(ia > 0, ib > 0)
    x0 = np.broadcast_to(c.initial, x.shape).copy()
    x0[:, c.theta] = 0.0
    tol = 1e-10 * L  # the IK's own residual tolerance (its default), not a bound of the test
    ia_ = numpy_backend.inverse_kinematics(c, x0, frames.position, frames.rotation, L, tol, 100)
    ib_ = nb_.inverse_kinematics(c, x0, frames.position, frames.rotation, L, tol, 100)
    # the same LM iterations on both (asserted); the solutions differ by round-off amplified by
    # the IK's conditioning (module comment: 1e-10..1e-9 relative bounds, measured <= 1e-12)
    assert ia_[2] == ib_[2]
    assert np.abs(ib_[0] - ia_[0]).max() <= 1e-9 * max(1.0, np.abs(ia_[0]).max())  # cond x eps
