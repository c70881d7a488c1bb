"""The sweep kernels of the loaded mode (pkmstiff/_backends/_nb_sweep.py): for chains with links
in segments, the compiled backend solves each Newton step and eq. (21) by a sweep along the chain
(linear in the springs) instead of the dense systems. The numpy backend keeps the dense solves: it
is the independent reference here (the same equations, another algorithm)."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import pkmstiff
from helpers import (AXES, EPS, EXAMPLES, HYPOTHESIS, random_rigid,
                     random_spring_stiffness)
from pkmstiff.model import ChainBuilder
from pkmstiff._backends import numba as _numba_backend
from pkmstiff._backends import numpy as _numpy_backend
from pkmstiff._backends import _nb_sweep
from pkmstiff.loaded import _scaled
from pkmstiff.robotfile import read_robot_dict, robot_from_dict
from pkmstiff.transforms import matrix_from_rotvec

POINTS = [[0.0, 0.0, 0.0], [-73.65] * 3, [126.35] * 3, [40.0, -30.0, 60.0]]


def segmented(n, example="orthoglide_3puu_links.yaml"):
    data = copy.deepcopy(read_robot_dict(EXAMPLES / example))
    for element in data["chains"][0]["elements"]:
        if "link" in element:
            element["link"]["segments"] = n
    return robot_from_dict(data)


def test_long_chains_take_the_sweep_and_short_ones_do_not():
    lumped, long = pkmstiff.load(EXAMPLES / "orthoglide_3puu.yaml"), segmented(4)
    assert _numba_backend._sweep_units(lumped.chains[0]) is None  # 17 free variables: dense
    units = _numba_backend._sweep_units(long.chains[0])
    assert units is not None
    ustart, upass = units
    # actuator spring, 4 foot segments, U joint (2), 4 leg segments, U joint (2)
    assert list(np.diff(ustart)) == [1] + [6] * 4 + [1, 1] + [6] * 4 + [1, 1]
    assert list(upass) == [0] * 5 + [1, 1] + [0] * 4 + [1, 1]
    prpar = robot_from_dict({**read_robot_dict(EXAMPLES / "orthoglide_3prpar.yaml")})
    assert _nb_sweep.sweep_units(prpar.chains[0]) is None  # a parallelogram's q drives 2 ops


@pytest.mark.parametrize("n", [4, 8])
@pytest.mark.parametrize("load", ["displacement", "rotation", "wrench with moment"])
def test_sweep_results_equal_the_dense_reference(n, load):
    robot = segmented(n)
    posture = robot.posture(POINTS)
    kwargs = {"displacement": dict(displacement=[1.0, 1.0, 1.0, 0, 0, 0]),
              "rotation": dict(displacement=[0.5, -0.3, 0.2, 0.003, -0.002, 0.004]),
              "wrench with moment": dict(wrench=[3000.0, -1000.0, 2000.0, 2e4, -3e4, 1e4],
                                         steps=2)}[load]
    with pkmstiff.backend("numpy"):
        ref = robot.loaded(posture, **kwargs)
    with pkmstiff.backend("numba"):
        res = robot.loaded(posture, **kwargs)
    # both solve the same equations to the relative tolerance 1e-10 (wrench, pose): their
    # equilibria differ by at most ~1e-10 times the condition of the problem (~1e2 scaled):
    # 1e-8 is 100x that; K^F at two such equilibria differs by as much (its sensitivity ~1)
    scale = np.abs(ref.wrench).max()
    assert np.allclose(res.wrench, ref.wrench, rtol=0, atol=1e-8 * scale)
    assert np.allclose(res.displacement, ref.displacement, rtol=0,
                       atol=1e-8 * np.abs(ref.displacement).max())
    assert np.allclose(res.stiffness, ref.stiffness, rtol=0,
                       atol=1e-8 * np.abs(ref.stiffness).max())
    assert np.array_equal(res.stable, ref.stable)


def test_one_sweep_step_is_the_dense_newton_step():
    # from the same iterate (the unloaded posture, no wrench: the first, linear, step) and from a
    # loaded one (after that step), one step of each backend's kernel gives the same increments
    robot = segmented(8)
    chain = robot.chains[1]
    posture = robot.posture(POINTS)
    x0, L = posture.variables[1], robot.length_scale
    sc = _scaled(chain, L, None)
    d = np.array([1.0, 1.0, 1.0, 0.002, 0.0, -0.001])
    p = posture.position + d[:3]
    R = matrix_from_rotvec(d[3:]) @ matrix_from_rotvec(posture.rotation)
    W0 = np.zeros((len(x0), 6))
    nb, npy = _numba_backend, _numpy_backend
    for _ in range(2):
        a = nb.newton_equilibrium(chain, sc, x0, W0, p, R, 1e-10, 1, 1)
        b = npy.newton_equilibrium(chain, sc, x0, W0, p, R, 1e-10, 1, 1)
        step_x, step_w = b[0] - x0, b[1] - W0
        # the increments of one linear solve, the scaled Newton matrix's condition ~1e6 times
        # eps 2.2e-16: ~2e-10 of the step; 1e-8 leaves 50x
        assert np.abs(a[0] - b[0]).max() <= 1e-8 * np.abs(step_x).max()
        assert np.abs(a[1] - b[1]).max() <= 1e-8 * np.abs(step_w).max()
        x0, W0 = b[0], b[1]


def test_sweep_kernel_gives_the_loaded_stiffness_of_eq21():
    robot = segmented(8)
    posture = robot.posture(POINTS)
    with pkmstiff.backend("numpy"):
        res = robot.loaded(posture, displacement=[2.0, 2.0, 2.0, 0, 0, 0])
    L = robot.length_scale
    for c in res.chains:
        sc = _scaled(c.chain, L, None)
        K_sweep, stab_sweep = _numba_backend.loaded_stiffness(c.chain, sc, c.variables, c.wrench)
        K_dense, stab_dense = _numpy_backend.loaded_stiffness(c.chain, sc, c.variables,
                                                               c.wrench)
        # two factorizations of the same equilibrium: round-off times the condition of the
        # scaled bordered system (~1e4): 1e-10 of the largest entry leaves 50x
        assert np.abs(K_sweep - K_dense).max() <= 1e-10 * np.abs(K_dense).max()
        assert np.array_equal(stab_sweep > 0, stab_dense > 0)


def test_linear_time_internal_stability_has_the_dense_sign_and_the_euler_load():
    # a column pinned about y at both ends (passive ry), compressed by a prescribed displacement
    # of its tool: internally unstable beyond the pinned-pinned Euler load pi^2 EI / L^2 (8
    # segments overestimate it by O(1/n^2), a few %); the sign must be the dense test's
    from pkmstiff.links import sections
    from pkmstiff.links.straight import BeamPiece, StraightLink
    from pkmstiff.model import ChainBuilder
    from pkmstiff.robot import Robot

    L, E, G = 500.0, 70000.0, 26000.0
    section = sections.circle(10.0)
    EI, EA, k_a = E * section.Iz, E * section.A, 1e6
    beam = StraightLink([BeamPiece(L, E, G, section)])
    chain = (ChainBuilder("column").actuator("tx", k_a).passive("ry")
             .link("beam", beam, segments=8).passive("ry").build())
    robot = Robot(name="column", chains=(chain,))
    assert _numba_backend._sweep_units(chain) is not None
    posture = robot.posture([L, 0.0, 0.0])
    sc = _scaled(chain, robot.length_scale, None)
    P_cr = np.pi**2 * EI / L**2
    signs = {}
    for factor in (0.5, 0.9, 1.5, 2.0):
        delta = factor * P_cr * (L / EA + 1 / k_a)   # the axial compliance: beam and actuator
        with pkmstiff.backend("numpy"):
            res = robot.loaded(posture, displacement=[-delta, 0, 0, 0, 0, 0])
        c = res.chains[0]
        _, fast = _numba_backend.loaded_stiffness(chain, sc, c.variables, c.wrench)
        _, dense = _numpy_backend.loaded_stiffness(chain, sc, c.variables, c.wrench)
        assert (fast[0] > 0) == (dense[0] > 0), factor
        signs[factor] = bool(fast[0] > 0)
    assert signs == {0.5: True, 0.9: True, 1.5: False, 2.0: False}


@st.composite
def long_chains(draw):
    """A random chain long enough for the sweep: five 6-dof springs, up to four single-axis
    passive joints and some 1-dof springs and actuators in a random order, random rigid
    transforms between them; its free variables at random values and a random wrench (with a
    moment: a non-symmetric load Hessian)."""
    order = draw(st.permutations(["spring"] * 5 + ["passive"] * draw(st.integers(0, 4))
                                 + draw(st.lists(st.sampled_from(["actuator", "spring1"]),
                                                 max_size=3))))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    b = ChainBuilder("c", base=random_rigid(rng))
    for k in order:
        if k == "passive":
            b.passive(str(rng.choice(AXES)), initial=float(rng.uniform(-1, 1)))
        elif k == "spring":
            b.spring(f"s{len(b.elements)}", random_spring_stiffness(rng))
        elif k == "spring1":
            b.spring1(str(rng.choice(AXES)), stiffness=float(rng.uniform(1.0, 10.0)))
        else:
            b.actuator(str(rng.choice(AXES)), stiffness=float(rng.uniform(1.0, 10.0)))
        b.fixed(random_rigid(rng))
    chain = b.build()
    x = rng.uniform(-0.3, 0.3, (1, chain.n_vars))
    W = rng.normal(size=(1, 6)) * 0.3
    return chain, x, W


@HYPOTHESIS
@given(long_chains())
def test_sweep_equals_the_dense_solves_on_random_long_chains(case):
    chain, x, W = case
    if _numba_backend._sweep_units(chain) is None:  # fewer than 25 free variables
        return
    L = max(1.0, chain.length_scale())
    sc = _scaled(chain, L, None)
    K_fast, stab_fast = _numba_backend.loaded_stiffness(chain, sc, x, W)
    K_dense, stab_dense = _numpy_backend.loaded_stiffness(chain, sc, x, W)
    D = np.array([1, 1, 1, L, L, L])
    Ks, Kd = K_fast / np.outer(D, D), K_dense / np.outer(D, D)
    cond = np.linalg.cond(Kd[0])
    # two factorizations of the same (nf + 6) system: round-off ~ cond * eps per stage; the
    # scaled K's condition bounds its sensitivity: 1e3 * cond * eps of its largest entry
    assert np.abs(Ks - Kd).max() <= 1e3 * cond * EPS * np.abs(Kd).max()
    if abs(stab_dense[0]) > 1e-9:  # away from the stability limit the sign is decided
        assert (stab_fast[0] > 0) == (stab_dense[0] > 0)


def test_the_bunch_kaufman_inertia_counts_the_negative_eigenvalues():
    """_ldl_inertia (the sweep's test of its bordered Schur complement) against matrices of
    known spectrum, Q diag(lam) Q^T with |lam| >= 0.1 (so that round-off, ~1e-15 of the largest,
    cannot move an eigenvalue across zero), and saddle-point matrices [[A, B^T], [B, 0]], whose
    inertia is that of A on the null space of B plus m positive and m negative."""
    from pkmstiff._backends._nb_sweep import _ldl_inertia

    rng = np.random.default_rng(7)
    for _ in range(300):
        n = int(rng.integers(1, 17))
        lam = rng.uniform(0.1, 10.0, n) * rng.choice([-1.0, 1.0], n)
        Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
        T = (Q * lam) @ Q.T
        neg, ratio = _ldl_inertia(np.array(T), n)
        assert neg == int((lam < 0).sum())
        assert 0.0 < ratio <= 1.0
    for _ in range(100):
        na, m = int(rng.integers(2, 11)), int(rng.integers(1, 7))
        m = min(m, na)
        B = np.linalg.qr(rng.normal(size=(na, m)))[0].T * rng.uniform(0.5, 2.0)  # rank m, cond 1
        Z = np.linalg.svd(B)[2][m:].T                     # null space of B (na, na - m)
        mu = rng.uniform(0.1, 10.0, na - m) * rng.choice([-1.0, 1.0], na - m)
        A = Z @ np.diag(mu) @ Z.T + B.T @ rng.normal(size=(m, m)) @ B   # Z^T A Z = diag(mu)
        A = 0.5 * (A + A.T)
        M = np.block([[A, B.T], [B, np.zeros((m, m))]])
        neg, _ = _ldl_inertia(np.array(M), na + m)
        assert neg == int((mu < 0).sum()) + m
