"""Loaded mode: static equilibrium under an external load and the loaded stiffness (paper eq. 11-21).

Per chain, with the actuated coordinates locked at their unloaded values, the equilibrium for a
prescribed platform pose t (the paper's "dual problem", eq. 11) is (q, theta, W) with::

    t = f(q, theta),    J_theta^T W = K_theta theta,    J_q^T W = 0,

W the wrench applied to the chain at the tool point (force, moment; world frame). Two solvers:

``"newton"`` (default)  full Newton-Raphson on all three equations, the statics linearised with the
                        load Hessians H = d(J^T W)/dx (the enhancement the paper proposes);
``"fixed-point"``       the paper's scheme (eq. 14-15): the kinematics linearised, the statics
                        solved with the Jacobians of the previous iterate.

The loaded stiffness of a chain (eq. 21) is the 6x6 block of the inverse of::

    [ J_th k J_th^T            J_q + J_th k H_thq      ]         k = (K_theta - H_thth)^-1
    [ J_q^T + H_qth k J_th^T   H_qq + H_qth k H_thq    ]

and K^F = sum_i K_i^F maps a small further twist (dp', phi') of the loaded platform (new pose
(p + dp', exp([phi']x) R)) to the increment of the total wrench. For a prescribed external wrench
(the direct problem) the platform pose is found by Newton's method on the sum of the chain wrenches,
whose exact tangent is K^F, with load stepping.

Numerics: like the unloaded code, everything is solved in scaled coordinates (rotations times the
robot length scale L), so tolerances are in length and force units.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from .. import _backends
from .._backends import numpy as _np_backend
from .._backends.numpy import mv as _mv, solve as _solve
from .._numerics import STALL_TOL, Scaled as _Scaled, twist_scale as _twist_scale
from .._util import parallel
from .._util.checks import choice, finite_array, positive_float, positive_int
from ..errors import (ConvergenceError, InputError, InstabilityError, NumericalError, SingularStiffnessError,
                     names_robot_file)
from ..gravity import dead_loads, generalized_gravity
from ..kinematics import forward, jacobian, load_hessian
from ..model import RobotModel, frozen_record
from ..posture import SMALL_BATCH, Posture, _plain_array, limits_note
from ..transforms import matrix_from_rotvec, rotvec_from_matrix
from .chain import (MAX_ITER, MAX_STEPS, METHODS, _chain_solve, _k_theta, _relative_tolerance,
                    _rows, _scaled, chain_equilibrium, chain_internal_eigenvalue,
                    chain_internal_stability,
                    chain_loaded_compliance, chain_loaded_stiffness)
from .results import ChainEquilibrium, LoadedResult, LoadStep, _fmt6
from .segments import LINK_TOL, has_auto_links, solve_auto

__all__ = [
    "ChainEquilibrium",
    "LoadStep",
    "LoadedResult",
    "InstabilityError",
    "chain_equilibrium",
    "chain_loaded_stiffness",
    "chain_internal_stability",
    "solve_loaded",
    "MAX_STEPS",
    "MAX_ITER",
]




def _check_unloaded(robot, posture):
    """Refuse (NumericalError) a model that float64 cannot resolve at the starting postures, by
    the error checks of the unloaded stiffness (:func:`pkmstiff.stiffness.manipulator_stiffness`):
    the loaded solves linearise the same chains (eq. 21 is eq. 9 plus the load Hessians), and on
    such a model they return numbers without meaning (a prescribed displacement "solved", its
    result marked unstable) or fail with a misleading message. Costs one unloaded evaluation, a few
    per cent of a loaded one (benchmarks/README.md)."""
    from ..stiffness import manipulator_stiffness

    try:
        manipulator_stiffness(robot, posture, check=False)
    except NumericalError as exc:
        raise NumericalError(f"loaded mode: the unloaded stiffness at the starting posture cannot "
                             f"be computed: {exc}", indices=exc.indices, chain=exc.chain) from None


def _finite_totals(robot, chains):
    """The sums K (N, 6, 6) and W (N, 6) of the chains' loaded stiffnesses and wrenches, after
    checking that every chain's equilibrium (variables, wrench) and stiffness is finite: a value
    that overflowed (extreme springs or lengths) is a NumericalError naming the chain and the
    posture, never a NaN in the result (nor a LinAlgError of the eigensolver below)."""
    from ..stiffness import _not_finite, _numerical_error

    with np.errstate(over="ignore", invalid="ignore"):
        K = sum(c.stiffness for c in chains)
        W = sum(c.wrench for c in chains)
    # the common case in one test: a chain's NaN or inf entry makes the sums' entry NaN or inf,
    # so finite sums and finite variables mean that every array checked below is finite
    if (np.isfinite(K).all() and np.isfinite(W).all()
            and all(np.isfinite(c.variables).all() for c in chains)):
        return K, W
    L = robot.length_scale
    for c in chains:
        for what, a in (("equilibrium (joint and spring coordinates)", c.variables),
                        ("wrench", c.wrench), ("loaded stiffness (eq. 21)", c.stiffness)):
            bad = _not_finite(a)
            if bad.any():
                i = int(np.flatnonzero(bad)[0])
                raise _numerical_error(
                    c.chain, L, f"the {what} is not finite at the equilibrium reached (residual "
                    f"{c.residual[i]:.3g} after {int(c.iterations[i])} iterations)", bad)
    bad = _not_finite(K) | _not_finite(W)
    if bad.any():
        raise _numerical_error(None, L, "the loaded stiffness or wrench (the sum of the chains') "
                               "overflows the float range", bad, chains=robot.chains)
    return K, W


def _stability(K, L):
    """Smallest eigenvalue of the symmetric part of the scaled K and its unit twist direction.
    LAPACK (numpy's eigh, which releases the GIL) on every core for a large batch: each matrix
    is decomposed on its own, so the pieces' results are one call's."""
    D = _twist_scale(L)
    Ks = K / np.outer(D, D)
    S = 0.5 * (Ks + np.swapaxes(Ks, 1, 2))
    parts = parallel.pieces(len(S), _EIGH_PIECE)
    if len(parts) == 1:
        eig, vec = np.linalg.eigh(S)
    else:
        eig, vec = np.empty(S.shape[:2]), np.empty(S.shape)

        def piece(a, b):
            eig[a:b], vec[a:b] = np.linalg.eigh(S[a:b])

        parallel.run_pieces(piece, parts)
    direction = vec[:, :, 0] / D
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    stable = eig[:, 0] > 0.0
    return stable, eig[:, 0], direction


#: the fewest matrices of a piece of :func:`_stability` on a thread of its own (~5 us each)
_EIGH_PIECE = 128


def _is_serial(robot) -> bool:
    """One chain without passive joints: its compliance is computed without inverting K^F."""
    return len(robot.chains) == 1 and len(robot.chains[0].passive) == 0


def _unloaded_springs(robot, posture):
    """K_theta per chain at the unloaded posture (None for constant springs)."""
    return [c.spring_matrices(x)[0] if c.posture_dependent else None
            for c, x in zip(robot.chains, posture.variables)]


def _equilibria(robot, states, p, R, method, tol, max_iter, springs, min_iter=0, deads=None):
    """Solve every chain's dual problem at platform poses (p, R), warm-started from states;
    ``deads`` the chains' dead loads (:func:`_deads_at`) or None."""
    out = []
    # the options were checked by solve_loaded (tol, max_iter; min_iter 0 or 1 <= max_iter)
    max_iter = (50 if method == "newton" else 500) if max_iter is None else int(max_iter)
    for i, (chain, (x, W), Kt) in enumerate(zip(robot.chains, states, springs)):
        x, W, it, res, ok = _chain_solve(chain, x, p, R, robot.length_scale, W, method, tol,
                                         max_iter, Kt, min_iter, _dead(deads, i))
        out.append((x, W, it, res, ok))
    return out


def _weight(deads, N) -> np.ndarray:
    """The size (N,) of the chains' weights (force unit): the largest over the masses of a
    posture; zeros without dead loads."""
    out = np.zeros(N)
    for d in deads or ():
        if d is not None:
            out = np.maximum(out, np.abs(np.broadcast_to(d.force, (N,) + d.force.shape[1:]))
                             .max(axis=(1, 2)))
    return out


def _dead(deads, i):
    """Chain i's dead load (:class:`pkmstiff.gravity.DeadLoad`) or None."""
    return None if deads is None else deads[i]


def _deads_at(deads, idx=None, factor=None):
    """The chains' dead loads at the postures ``idx`` (None: all), times the load factor
    ``factor`` (a number or one per posture of ``idx``; None: 1); None without dead loads."""
    if deads is None:
        return None
    out = []
    for d in deads:
        if d is not None and idx is not None:
            d = d.rows(idx)
        if d is not None and factor is not None:
            d = d.scaled(factor)
        out.append(d)
    return out


def _raise_unconverged(robot, solved, method, what):
    for chain, (_, _, it, res, ok) in zip(robot.chains, solved):
        if not ok.all():
            i = int(np.nonzero(~ok)[0][0])
            raise ConvergenceError(
                f"chain {chain.name!r}: the {method} equilibrium solver did not converge {what} "
                f"(posture index {i}): residual {res[i]:.4g} after {int(it[i])} iterations; "
                f"{int((~ok).sum())} posture(s) failed. Try more load steps or the other method.",
                iterations=int(it[i]), residual=res[~ok], indices=np.nonzero(~ok)[0], chain=chain.name)


def _package(robot, posture, solved, p, R, method, curve, springs, displacement=None,
             internal=True, deads=None):
    """The LoadedResult of the equilibria ``solved`` at platform poses (p, R); ``displacement``
    (N, 6): the prescribed one (else it is computed from the poses). Without ``internal`` the
    chains' internal stability is not computed and ``stable`` is the platform's alone (the
    coarse levels of ``segments: auto``, never a user's result)."""
    L = robot.length_scale
    chains, internal, check_internal = [], [], internal
    for i, (chain, (x, W, it, res, _), Kt) in enumerate(zip(robot.chains, solved, springs)):
        sc = _scaled(chain, L, _k_theta(chain, x, Kt))
        if _dead(deads, i) is not None:
            K, lam_internal = _np_backend.loaded_stiffness(chain, sc, x, W, check_internal,
                                                           deads[i])
        else:
            K, lam_internal = _backends.current(len(x)).loaded_stiffness(
                chain, sc, x, W, internal=check_internal)
        internal.append(lam_internal)
        chains.append(ChainEquilibrium(chain, x, W, K, it, res))
    K, W = _finite_totals(robot, chains)
    stable, lam, direction = _stability(K, L)
    for lam_internal in internal if check_internal else ():
        stable &= lam_internal > 0.0
    if displacement is None:
        R0 = matrix_from_rotvec(posture.rotation)
        disp = np.concatenate([p - posture.position,
                               rotvec_from_matrix(R @ np.swapaxes(R0, 1, 2))], axis=1)
    else:
        disp = displacement
    shape = posture.batch_shape
    serial = None
    if _is_serial(robot):
        serial = chain_loaded_compliance(chains[0].chain, chains[0].variables, chains[0].wrench, L,
                                         springs[0], dead=_dead(deads, 0))
        serial = serial.reshape(shape + (6, 6))
    it = np.max([c.iterations for c in chains], axis=0)
    res = np.max([c.residual for c in chains], axis=0)
    return LoadedResult(disp.reshape(shape + (6,)), W.reshape(shape + (6,)),
                        K.reshape(shape + (6, 6)), stable.reshape(shape), lam.reshape(shape),
                        direction.reshape(shape + (6,)), method, tuple(chains),
                        it.reshape(shape), res.reshape(shape), curve, shape, L, serial)


def _flat6(value, N, name, batch_shape=None):
    """A prescribed displacement or wrench as (N, 6): (6,), one row per flat posture (N, 6), or an
    array broadcasting against the batch shape; every entry finite (the first bad row named)."""
    try:
        given = np.shape(value)
    except ValueError:  # a ragged list
        given = "a ragged list"
    if given == "a ragged list" or given[-1:] != (6,):
        raise InputError(f"{name} must have shape (6,) or (..., 6), got {given}", argument=name)
    value = finite_array(value, name, last=(6,))
    if value.ndim == 1 or value.shape[:-1] in ((N,), (1,)):
        flat = value.reshape(-1, 6)
    else:
        shape = tuple(batch_shape) if batch_shape is not None else (N,)
        try:
            flat = np.broadcast_to(value, shape + (6,)).reshape(-1, 6)
        except ValueError:
            raise InputError(f"{name} of shape {value.shape} does not match the postures (batch "
                             f"shape {shape}); give (6,), one row per posture ({N}, 6) or an "
                             f"array broadcasting against {shape + (6,)}", argument=name) from None
    return np.array(np.broadcast_to(flat, (N, 6)))


def _empty_result(robot, posture, method, steps) -> "LoadedResult":
    """The result for an empty batch: every array with the batch shape (a zero in it) in front;
    for a prescribed wrench a curve of ``steps`` nominal points, each empty."""
    shape = posture.batch_shape

    def z(*tail, dtype=float):
        return np.zeros(shape + tail, dtype=dtype)

    chains = tuple(ChainEquilibrium(c, np.zeros((0, c.n_vars)), np.zeros((0, 6)),
                                    np.zeros((0, 6, 6)), np.zeros(0, dtype=int), np.zeros(0))
                   for c in robot.chains)
    curve = None if steps is None else [LoadStep(k / steps, z(6), z(6), z(dtype=bool))
                                        for k in range(1, steps + 1)]
    return LoadedResult(z(6), z(6), z(6, 6), z(dtype=bool), z(), z(6), method, chains,
                        z(dtype=int), z(), curve, shape, robot.length_scale,
                        z(6, 6) if _is_serial(robot) else None)


@names_robot_file
def solve_loaded(robot, posture, *, displacement=None, wrench=None, gravity=None, steps=1,
                 method="newton", tol=1e-10, max_iter=None, on_unstable="raise", link_tol=LINK_TOL):
    """Loaded equilibrium and loaded stiffness K^F at every posture of a batch.

    Exactly one of ``displacement`` (the dual problem, eq. 11) or ``wrench`` (the direct problem);
    with ``gravity`` alone, the wrench is zero (the robot under its own weight).

    Parameters
    ----------
    robot : Robot
    posture : Posture, the unloaded postures (actuators are locked at their coordinates).
    displacement : (6,) or (..., 6), optional
        Platform displacement (dx, dy, dz, phi_x, phi_y, phi_z): new pose (p0 + dp, exp([phi]x) R0),
        phi a rotation vector of any length; ``result.displacement`` is this value exactly.
    wrench : (6,) or (..., 6), optional
        External wrench (force at the tool point, moment; world frame) applied to the platform.
        Both broadcast against the posture's batch shape (or give one row per flat posture).
    gravity : (3,), optional
        Gravity acceleration (world frame; force unit per mass unit, e.g. ``[0, 0, -9.81]`` N/kg
        for masses in kg and forces in N, whatever the length unit): the weights of the chains'
        masses and of the payload (:mod:`pkmstiff.gravity`) act where they sit, together with
        the wrench or the displacement; scaled with them by the load or displacement steps. The
        result's ``wrench`` is then the external wrench on the platform besides the weights
        (zero for gravity alone). Solved on the numpy backend (the compiled kernels know no
        dead loads); a zero vector, or a robot without masses, is the solve without gravity.
    steps : int, 1 to :data:`MAX_STEPS`
        Load steps (continuation) for a prescribed wrench, or displacement steps for a prescribed
        displacement (each step warm-starts the next).
    method : "newton" (default) or "fixed-point" (the paper's eq. 14-15 scheme)
    tol : relative tolerance of the equilibrium solves, in [machine epsilon, 0.1].
    max_iter : iteration limit per solve, 1 to :data:`MAX_ITER` (default 50 for Newton, 500 for
        the fixed-point scheme).
    on_unstable : "raise" (default) or "mark"
        For a prescribed wrench: what to do when an equilibrium along the load path is unstable
        (K^F not positive definite): raise :class:`InstabilityError` at the first unstable step, or
        carry on and mark ``stable`` False. With a prescribed displacement the equilibrium is
        always returned and ``stable`` tells.
    link_tol : relative tolerance, in [1e-8, 0.1], of the discretisation of ``segments: auto``
        links (:mod:`pkmstiff.loaded.segments`): default 1e-3 on the wrench and the loaded
        compliance; ignored for robots without such links.

    Returns
    -------
    LoadedResult
    """
    if gravity is not None:
        if displacement is None and wrench is None:
            wrench = np.zeros(6)
        extra = {"gravity": gravity}
    else:
        extra = {}
    if _auto_links(robot):
        result = _solve_auto_links(robot, posture, link_tol, displacement=displacement,
                                   wrench=wrench, steps=steps, method=method, tol=tol,
                                   max_iter=max_iter, on_unstable=on_unstable, **extra)
    else:
        result = _solve_model(robot, posture, displacement=displacement, wrench=wrench,
                              steps=steps, method=method, tol=tol, max_iter=max_iter,
                              on_unstable=on_unstable, **extra)
    if gravity is None:
        return result
    return dataclasses.replace(result, gravity=np.array(gravity, dtype=float))


def _solve_model(robot, posture, *, displacement, wrench, steps, method, tol, max_iter,
                 on_unstable, internal=True, unloaded_check=True, gravity=None, resolve=False):
    """:func:`solve_loaded` of the robot's chains as they are (``auto`` links as built); with
    ``resolve`` the chains' equilibria are solved at the start before the platform's (an
    elastic assembly: chains that do not close, :mod:`pkmstiff.loaded.assembly`); for a
    prescribed displacement without ``internal``, ``stable`` is the platform's alone (the chains'
    internal stability is not computed: the coarse levels of ``segments: auto``). Without
    ``unloaded_check`` the unloaded model's check (:func:`_check_unloaded`) is left out: the finer
    levels of ``segments: auto``, whose unloaded model is the first level's, checked."""
    internal = internal or wrench is not None
    deads = None
    if gravity is not None:
        deads = dead_loads(robot, gravity)     # checks gravity; None per chain without masses
        deads = deads if any(d is not None for d in deads) else None
    lean = None if deads is not None or resolve else _small_batch(
        robot, posture, displacement, wrench, steps, method, tol, max_iter, on_unstable, internal,
        unloaded_check)
    if lean is not None:
        return lean
    from ..posture import require_posture

    require_posture(robot, posture)
    if (displacement is None) == (wrench is None):
        raise InputError("give exactly one of displacement or wrench", argument="displacement")
    choice(method, "method", METHODS)
    choice(on_unstable, "on_unstable", ("raise", "mark"))
    steps = positive_int(steps, "steps", maximum=MAX_STEPS)
    tol = _relative_tolerance(tol)
    max_iter = None if max_iter is None else positive_int(max_iter, "max_iter",
                                                          maximum=MAX_ITER)
    if not np.all(posture.reachable):
        raise SingularStiffnessError(f"some postures of the batch are unreachable"
                                     f"{limits_note(posture)}; select the reachable ones first",
                                     indices=np.nonzero(~posture.reachable)[0])
    N = len(posture)
    given = "displacement" if displacement is not None else "wrench"
    load = _flat6(displacement if displacement is not None else wrench, N, given,
                  posture.batch_shape)
    if N == 0:
        return _empty_result(robot, posture, method, steps if wrench is not None else None)
    p0 = posture.position
    R0 = matrix_from_rotvec(posture.rotation)
    assembled = getattr(posture, "internal", None)     # an assembled (preloaded) state: its
    states = [(x.copy(), np.zeros((N, 6)) if assembled is None else np.array(assembled[i]))
              for i, x in enumerate(posture.variables)]   # chain wrenches are the start
    springs = _unloaded_springs(robot, posture)
    if unloaded_check:
        _check_unloaded(robot, posture)
    if displacement is not None:
        d = load
        for k in range(1, steps + 1):
            s = k / steps
            p, R = p0 + s * d[:, :3], matrix_from_rotvec(s * d[:, 3:]) @ R0
            solved = _equilibria(robot, states, p, R, method, tol, max_iter, springs,
                                 deads=_deads_at(deads, factor=s))
            _raise_unconverged(robot, solved, method, f"at displacement step {k} of {steps}")
            states = [(x, W) for x, W, *_ in solved]
        # the prescribed displacement as given: (p - p0, log(R R0^T)) would round the translation
        # and wrap a rotation vector longer than pi (10 rad -> -2.566 rad about the same axis)
        return _package(robot, posture, solved, p, R, method, None, springs, displacement=d,
                        internal=internal, deads=deads)
    return _solve_wrench(robot, posture, load, steps, method, tol, max_iter,
                         on_unstable, states, p0, R0, springs, deads, resolve)


def _auto_links(robot) -> bool:
    """Whether ``robot`` has ``segments: auto`` links (False for anything but a robot model)."""
    if not isinstance(robot, RobotModel):
        return False
    cache = robot.kernel_cache
    auto = cache.get("auto links")
    if auto is None:
        auto = cache["auto links"] = has_auto_links(robot)
    return auto


def _solve_auto_links(robot, posture, link_tol, *, displacement, wrench, on_unstable,
                      **options):
    """:func:`solve_loaded` for a robot with ``segments: auto`` links: each posture solved with
    them in 2, 4, ... segments until its estimated discretisation error is at most ``link_tol``
    (:func:`pkmstiff.loaded.segments.solve_auto`)."""
    from ..posture import require_posture

    require_posture(robot, posture)
    link_tol = positive_float(link_tol, "link_tol")
    if not 1e-8 <= link_tol <= 0.1:
        raise InputError(f"link_tol is a relative tolerance between 1e-8 and 0.1, got "
                         f"{link_tol:.3g}", argument="link_tol")
    choice(on_unstable, "on_unstable", ("raise", "mark"))
    if (displacement is None) == (wrench is None):
        raise InputError("give exactly one of displacement or wrench", argument="displacement")
    given = "displacement" if displacement is not None else "wrench"
    load = _flat6(displacement if displacement is not None else wrench, len(posture), given,
                  posture.batch_shape)
    if len(posture) == 0:
        return _solve_model(robot, posture, displacement=displacement, wrench=wrench,
                            on_unstable=on_unstable, **options)
    return solve_auto(robot, posture, link_tol, _solve_model, given=given, load=load,
                      on_unstable=on_unstable, options=options)


_EPS = float(np.finfo(float).eps)
_OUTER = {}  # np.outer(D, D) of the twist scale D per length scale (only read)
_EYE_1 = np.eye(3)[None]  # matrix_from_rotvec of a (+0) zero rotation vector (1, 3, 3), exactly


def _small_batch(robot, posture, displacement, wrench, steps, method, tol, max_iter,
                 on_unstable, check_internal=True, check_unloaded=True):
    """The :class:`LoadedResult` of a prescribed displacement at up to :data:`SMALL_BATCH`
    postures by :func:`solve_loaded`'s steps, cut to what plain arguments need (a Posture of this
    robot, all reachable; a real displacement (6,), (N, 6), (1, 6) or (batch shape, 6); steps=1,
    method "newton", a float tol, max_iter None or an int), or None: other arguments, a posture
    the unloaded check leaves to the robust path, a solve that fails, a total not finite or an
    unstable result go to the general path, which computes the same numbers by the same backend
    functions (chosen in the same order) and raises its errors (tests/test_loaded_single.py)."""
    if (wrench is not None or type(posture) is not Posture or posture.robot is not robot
            or posture.internal is not None
            or not isinstance(robot, RobotModel) or type(steps) is not int or steps != 1
            or type(method) is not str or method != "newton" or type(tol) is not float
            or not _EPS <= tol <= 0.1 or type(on_unstable) is not str
            or on_unstable not in ("raise", "mark")
            or not (max_iter is None or type(max_iter) is int and 1 <= max_iter <= MAX_ITER)):
        return None
    chains, variables, reachable = robot.chains, posture.variables, posture.reachable
    n, N, shape, p0, r0 = (len(robot.chains), len(posture.position), posture.batch_shape,
                           posture.position, posture.rotation)
    d = _plain_array(displacement)      # None for anything but an array, list or tuple
    if (not 0 < N <= SMALL_BATCH or type(variables) is not tuple or len(variables) != n
            or type(reachable) is not np.ndarray or reachable.shape != (N,)
            or not all(reachable.tolist()) or d is None or d.dtype.kind not in "iuf"
            or d.shape not in ((6,), (N, 6), (1, 6), tuple(shape) + (6,))
            or any(type(a) is not np.ndarray or a.shape != (N, 3) or a.dtype != np.float64
                   for a in (p0, r0))):
        return None
    d = np.array(d, dtype=float, order="C").reshape(-1, 6)
    if not math.isfinite(sum(d.ravel().tolist())):
        return None
    X = posture._packed
    if X is None:
        if any(type(x) is not np.ndarray or x.shape != (N, c.n_vars) or x.dtype != np.float64
               for c, x in zip(chains, variables)):
            return None
        X = np.concatenate(variables, axis=1)
    out = np.empty((n + 2, N, 6, 6))    # _check_unloaded: manipulator_stiffness's lean kernel call
    if check_unloaded and _backends.function("robot_stiffness", N * n)(
            robot, X, out[:n], out[n], out[n + 1]) is not None:
        return None
    d = d if len(d) == N else np.array(np.broadcast_to(d, (N, 6)))
    p, r = p0 + d[:, :3], d[:, 3:]      # p0 + s * d[:, :3] with s = 1.0 (steps=1)
    z = r.ravel().tolist() + r0.ravel().tolist()
    if any(z) or any(math.copysign(1.0, v) < 0.0 for v in z):
        R = matrix_from_rotvec(r) @ matrix_from_rotvec(r0)
    else:                               # (+0) zero rotations: eye @ eye is eye, exactly
        R = _EYE_1.copy() if N == 1 else np.array(np.broadcast_to(_EYE_1, (N, 3, 3)))
    L, W0 = robot.length_scale, np.zeros((N, 6))     # the backends copy their starts
    solved, result, internal, newton, stiffness = [], [], True, None, None
    for c, x in zip(chains, variables):
        Kt = c.spring_matrices(x)[0] if robot.kernel_pack.posture_dependent and \
            c.posture_dependent else None
        sc = _scaled(c, L, Kt)
        # chosen per chain as the general path does (numpy counts towards the automatic choice)
        if newton is None or newton is _np_backend.newton_equilibrium:
            newton = _backends.function("newton_equilibrium", N)
        x, W, it, res, ok = newton(c, sc, x, W0, p, R, tol, max_iter or 50, 0)
        if not all(ok.tolist()):
            return None
        solved.append((c, sc, Kt, x, W, it, res))
    for c, sc, Kt, x, W, it, res in solved:
        if stiffness is None or stiffness is _np_backend.loaded_stiffness:
            stiffness = _backends.function("loaded_stiffness", N)
        K, lam_internal = stiffness(c, sc, x, W, check_internal)
        if check_internal:
            internal = internal & (lam_internal > 0.0)
        result.append(frozen_record(ChainEquilibrium, chain=c, variables=x, wrench=W, stiffness=K,
                            iterations=it, residual=res))
    with np.errstate(over="ignore", invalid="ignore"):       # as _finite_totals
        K = sum(c.stiffness for c in result)
        W = sum(c.wrench for c in result)
        if not math.isfinite(sum(K.ravel().tolist()) + sum(W.ravel().tolist())
                             + sum([sum(c.variables.ravel().tolist()) for c in result])):
            return None
        D = sc.D                        # _twist_scale(L), as every chain's
        DD = _OUTER[L] if L in _OUTER else _OUTER.setdefault(L, np.outer(D, D))
        Ks = K / DD                                           # as _stability
        eig, vec = np.linalg.eigh(0.5 * (Ks + Ks.transpose(0, 2, 1)))
        if not math.isfinite(sum(eig.ravel().tolist())):      # (LAPACK did not converge)
            return None
    direction = vec[:, :, 0] / D
    direction /= np.sqrt(np.add.reduce(direction * direction, axis=1, keepdims=True))  # norm
    it, res = (functools.reduce(np.maximum, [getattr(c, a) for c in result] * (1 + (n == 1)))
               for a in ("iterations", "residual"))       # np.max(..., axis=0): a new array
    stable = (eig[:, 0] > 0.0) & internal
    if not all(stable.tolist()):
        return None                     # an unstable equilibrium: the general path reports it
    serial = None if not _is_serial(robot) else chain_loaded_compliance(
        chains[0], result[0].variables, result[0].wrench, L, solved[0][2]).reshape(shape + (6, 6))
    return frozen_record(LoadedResult, displacement=d.reshape(shape + (6,)), wrench=W.reshape(
        shape + (6,)), stiffness=K.reshape(shape + (6, 6)), stable=stable.reshape(shape),
        min_eigenvalue=eig[:, 0].reshape(shape), weakest_direction=direction.reshape(
            shape + (6,)), method=method, chains=tuple(result), iterations=it.reshape(shape),
        residual=res.reshape(shape), curve=None, batch_shape=shape, length_scale=L,
        serial_compliance=serial, discretisation=None, gravity=None)


#: halvings of a load increment before the load stepping gives up (per posture)
_MAX_HALVINGS = 12
# STALL_TOL (pkmstiff._numerics): the platform Newton's acceptance of a stalled iterate


def _solve_wrench(robot, posture, wrench, steps, method, tol, max_iter, on_unstable, states, p0, R0,
                  springs, deads=None, resolve=False):
    """The direct problem with load stepping, each posture on its own path: every posture reaches
    each nominal load factor k/steps, through increments that are halved for that posture alone
    when its equilibrium does not converge, so that a posture's result never depends on the others
    in the batch. The force-deflection curve lists the nominal load factors."""
    L = robot.length_scale
    D = _twist_scale(L)
    N = len(p0)
    unit = 1 << _MAX_HALVINGS                  # load factors as integers over steps * unit: exact
    total = steps * unit
    p, R = p0.copy(), R0.copy()
    solved = [(x, W, np.zeros(N, int), np.zeros(N), np.ones(N, bool)) for x, W in states]
    done = np.zeros(N, dtype=np.int64)
    increment = np.full(N, unit, dtype=np.int64)
    curve = []
    for k in range(1, steps + 1):
        goal = k * unit
        while True:
            active = np.nonzero(done < goal)[0]
            if not active.size:
                break
            lam = np.minimum(done[active] + increment[active], goal)
            target = (lam / total)[:, None] * wrench[active]
            sub, sub_springs = _rows_of(solved, active), _springs_of(springs, active)
            sub_deads = _deads_at(deads, active, lam / total)
            if _is_serial(robot):
                trial, tp, tR, ok = _serial_equilibrium(robot, sub, target, method, tol, max_iter,
                                                        sub_springs, _dead(sub_deads, 0))
            else:
                trial, tp, tR, ok = _platform_newton(robot, sub, p[active], R[active], target,
                                                     method, tol, max_iter, D, sub_springs,
                                                     deads=sub_deads, resolve=resolve)
            good, bad = active[ok], active[~ok]
            for full, part in zip(solved, trial):
                for a, b in zip(full, part):
                    a[good] = b[ok]
            p[good], R[good], done[good] = tp[ok], tR[ok], lam[ok]
            if bad.size:
                stalled = bad[increment[bad] == 1]
                if stalled.size:
                    i = int(stalled[0])
                    raise ConvergenceError(
                        f"load stepping stalled at load factor {done[i] / total:.6g} (posture "
                        f"index {i}): the platform equilibrium for the next increment did not "
                        f"converge even with the increment reduced to {1 / total:.3g} of the load"
                        f"; the wrench reached is {_fmt6(sum(s[1][i] for s in solved))} for a "
                        f"load of {_fmt6(wrench[i])} (if the structure is very stiff for this "
                        "load, its deflection is below the resolution of the poses, about the "
                        "unloaded posture's IK residual (posture.residual): the load cannot be "
                        "resolved; for so small a load the unloaded compliance times the load "
                        "is the answer)",
                        iterations=_MAX_HALVINGS, indices=stalled)
                increment[bad] //= 2
            between = good[done[good] < goal]    # after a reduced increment: stable so far?
            if between.size and on_unstable == "raise":
                between_deads = _deads_at(deads, between, done[between] / total)
                sub = _package(robot, posture.select(between), _rows_of(solved, between),
                               p[between], R[between], method, None, _springs_of(springs, between),
                               deads=between_deads)
                _check_stable(sub, between, k, done[between] / total, curve,
                              _springs_of(springs, between), between_deads)
        step_deads = _deads_at(deads, factor=k / steps)
        result = _package(robot, posture, solved, p, R, method, None, springs, deads=step_deads)
        curve.append(LoadStep(k / steps, result.wrench.copy(), result.displacement.copy(),
                              result.stable))
        if on_unstable == "raise":
            _check_stable(result, np.arange(N), k, np.full(N, k / steps), curve, springs,
                          step_deads)
    return LoadedResult(result.displacement, result.wrench, result.stiffness, result.stable,
                        result.min_eigenvalue, result.weakest_direction, method, result.chains,
                        result.iterations, result.residual, curve, result.batch_shape, L,
                        result.serial_compliance)


def _rows_of(solved, idx):
    """The chain states (x, W, iterations, residual, ok) at the postures idx."""
    return [tuple(a[idx] for a in s) for s in solved]


def _springs_of(springs, idx):
    """Each chain's per-posture spring stiffness (or None) at the postures idx."""
    return [_rows(Kt, idx) for Kt in springs]


def _check_stable(result, idx, step, load, curve, springs, deads=None):
    """Raise InstabilityError at the first unstable posture of ``result`` (flat indices idx of the
    batch, load factors ``load``; ``springs`` each chain's per-posture spring stiffness or None),
    naming what failed: the platform's tangent stiffness, or a chain's internal stability."""
    stable = np.ravel(result.stable)
    if stable.all():
        return
    j = int(np.nonzero(~stable)[0][0])
    eig = float(np.ravel(result.min_eigenvalue)[j])
    direction = result.weakest_direction.reshape(-1, 6)[j]
    from ..stiffness import describe_twist

    where = (f"at load step {step} (load factor {load[j]:.6g}, posture index {int(idx[j])})")
    if eig > 0.0:  # K^F is positive definite: some chain is internally unstable
        weakest = [(float(chain_internal_eigenvalue(
            c.chain, c.variables[j:j + 1], c.wrench[j:j + 1], result.length_scale,
            _rows(Kt, [j]), dead=_dead(_deads_at(deads, [j]), i))[0]), c.name)
            for i, (c, Kt) in enumerate(zip(result.chains, springs))]
        lam, name = min(weakest)
        raise InstabilityError(
            f"the loaded equilibrium is unstable {where}: chain {name!r} is internally unstable "
            f"(its energy Hessian with the tool point held fixed has the eigenvalue {lam:.4g}, "
            "scaled, force/length): it buckles inside while the platform's tangent stiffness is "
            f"still positive definite (smallest eigenvalue {eig:.4g}). A chain with one lumped "
            "spring per link can buckle falsely under axial load: give its links segments "
            "(link: {spring: NAME, segments: auto}, docs/loaded-mode.md)",
            step=step, load_factor=float(load[j]), eigenvalue=lam, direction=direction,
            curve=curve, indices=np.asarray(idx)[~stable], chain=name)
    raise InstabilityError(
        f"the loaded equilibrium is unstable {where}: the platform's tangent stiffness is not "
        f"positive definite, smallest eigenvalue {eig:.4g} (scaled, force/length) along "
        f"{describe_twist(direction)}; the structure buckles or snaps through before the full "
        "load", step=step, load_factor=float(load[j]), eigenvalue=eig, direction=direction,
        curve=curve, indices=np.asarray(idx)[~stable])


def _serial_equilibrium(robot, solved, wrench, method, tol, max_iter, springs, dead=None):
    """Prescribed wrench (N, 6) on a serial robot (one chain, no passive joints): the tool pose is
    free, so the equilibrium is K_theta theta = J_theta(theta)^T W alone, solved for theta by
    Newton (tangent K_theta - H_theta_theta) or by the fixed point theta = K_theta^-1 J_theta^T W,
    each posture until its own residual is small (with the dead loads ``dead``: K_theta theta =
    J_theta^T W + g_theta, tangent K_theta - H_theta_theta - dg_theta/dtheta). Returns (solved,
    p, R, converged (N,))."""
    chain, Kt = robot.chains[0], springs[0]
    sc = _Scaled(chain, robot.length_scale, _k_theta(chain, solved[0][0], Kt))
    th, col = chain.theta, sc.col
    x = solved[0][0].copy()
    N = len(x)
    W = np.broadcast_to(wrench, (N, 6))
    Ws = W / sc.D
    max_iter = (50 if method == "newton" else 500) if max_iter is None else int(max_iter)
    size = np.maximum(np.abs(Ws).max(axis=1), sc.k_ref * tol * sc.L)
    Kts = np.broadcast_to(sc.K_theta_s, (N,) + sc.K_theta_s.shape[1:])
    iterations, residual = np.zeros(N, dtype=int), np.full(N, np.inf)
    converged = np.zeros(N, dtype=bool)
    active = np.arange(N)
    for it in range(max_iter + 1):
        xa = x[active]
        frames, J = jacobian(chain, xa)
        Jt = J[:, :, th] * sc.D[:, None] * col[th]
        r = _mv(np.swapaxes(Jt, 1, 2), Ws[active]) - _mv(Kts[active], xa[:, th] / col[th])
        if dead is not None:
            g, Hg = generalized_gravity(chain, xa, dead.rows(active), th)
            r = r + g * col[th]
            if it == 0:  # the weights' size joins the wrench's in the tolerance
                size = np.maximum(size, np.abs(g * col[th]).max(axis=1))
        res = np.abs(r).max(axis=1)
        iterations[active], residual[active] = it, res
        done = np.isfinite(res) & (res <= tol * size[active]) & (it > 0)
        converged[active[done]] = True
        keep = ~done & np.isfinite(res)
        if not keep.any() or it == max_iter:
            break
        active, xa, Jt, r = active[keep], xa[keep], Jt[keep], r[keep]
        if method == "newton":
            H = load_hessian(chain, forward(chain, xa), W[active])[:, th][:, :, th]
            if dead is not None:
                H = H + Hg[keep]
            xa[:, th] += _solve(Kts[active] - H * np.outer(col[th], col[th]), r) * col[th]
        else:
            rhs = _mv(np.swapaxes(Jt, 1, 2), Ws[active])
            if dead is not None:
                rhs = rhs + g[keep] * col[th]
            xa[:, th] = _solve(Kts[active], rhs) * col[th]
        x[active] = xa
    frames = forward(chain, x)
    return ([(x, W.copy(), iterations, residual, converged)], frames.position, frames.rotation,
            converged)


def _platform_newton(robot, solved, p, R, target, method, tol, max_iter, D, springs, max_outer=30,
                     deads=None, resolve=False):
    """Newton on the platform pose until the chain wrenches sum to ``target`` (N, 6).

    Each posture iterates on its own (its own convergence test), so that a posture's result does
    not depend on the others in the batch. A posture has converged when its wrench error is below
    ``tol`` relative to the load, or, once the pose correction has fallen below the pose resolution
    ``tol * L`` (very stiff structures, where a pose error at round-off level is already a sizeable
    force), when a further correction no longer halves the error; then its iterate with the
    smallest wrench error is kept. Returns (solved, p, R, converged (N,)): a posture fails when a
    chain's equilibrium or the pose correction fails, or after ``max_outer`` corrections."""
    L = robot.length_scale
    N = len(p)
    if deads is not None or resolve:
        # the weights change with the load factor (or the chains do not close yet: an elastic
        # assembly): the chains' equilibria at the poses first
        solved = _equilibria(robot, [(s[0], s[1]) for s in solved], p, R, method, tol, max_iter,
                             springs, min_iter=1, deads=deads)
        ok = np.all([s[4] for s in solved], axis=0)
    xs = [s[0].copy() for s in solved]
    Ws = [s[1].copy() for s in solved]
    its = [s[2].copy() for s in solved]
    res = [s[3].copy() for s in solved]
    p, R = p.copy(), R.copy()
    weight = _weight(deads, N)      # the weights' size joins the load's in the tests below
    best = {"x": [x.copy() for x in xs], "W": [W.copy() for W in Ws], "p": p.copy(), "R": R.copy()}
    best_err = np.full(N, np.inf)
    resolved = np.zeros(N, dtype=bool)
    converged = np.zeros(N, dtype=bool)
    active = np.arange(N) if deads is None and not resolve else np.nonzero(ok)[0]
    for _ in range(max_outer):
        W = sum(Wc[active] for Wc in Ws)
        rs = (target[active] - W) / D
        err = np.abs(rs).max(axis=1)
        size = np.maximum(np.abs(target[active] / D).max(axis=1), np.abs(W / D).max(axis=1))
        size = np.maximum(size, weight[active])
        if resolve:   # an assembly: the chains' own (internal) wrenches set the force scale
            size = np.maximum(size, np.max([np.abs(Wc[active] / D).max(axis=1) for Wc in Ws],
                                           axis=0))
        done = err <= tol * size
        stalled = ~done & resolved[active] & ~(err < 0.5 * best_err[active])
        # a stalled posture keeps its best iterate only if that is close to the load: a stiff
        # structure under a small load, whose deflection is below the pose resolution (the IK
        # residual of the unloaded posture times the stiffness is a force of the load's size),
        # would otherwise "converge" at its start (a wrench of 0 for a load of 10 N): it fails
        load = np.maximum(np.abs(target[active] / D).max(axis=1),  # not |W|: that may be the
                          weight[active])                          # noise itself
        if resolve:
            load = np.maximum(load, size)
        hopeless = stalled & ~(np.minimum(err, best_err[active]) <= STALL_TOL * load)
        if hopeless.any():
            stalled &= ~hopeless
            failed = active[hopeless]
            for k in range(len(xs)):
                xs[k][failed], Ws[k][failed] = best["x"][k][failed], best["W"][k][failed]
            p[failed], R[failed] = best["p"][failed], best["R"][failed]
            active, err, size, done, stalled, rs, W = (a[~hopeless] for a in (
                active, err, size, done, stalled, rs, W))
        better = ~done & ~stalled & (err < best_err[active])
        if better.any():
            b = active[better]
            for k in range(len(xs)):
                best["x"][k][b], best["W"][k][b] = xs[k][b], Ws[k][b]
            best["p"][b], best["R"][b] = p[b], R[b]
            best_err[b] = err[better]
        if stalled.any():
            b = active[stalled]
            for k in range(len(xs)):
                xs[k][b], Ws[k][b] = best["x"][k][b], best["W"][k][b]
            p[b], R[b] = best["p"][b], best["R"][b]
        converged[active[done | stalled]] = True
        keep = ~(done | stalled)
        active, rs = active[keep], rs[keep]
        if not active.size:
            break
        sub_springs = _springs_of(springs, active)
        sub_deads = _deads_at(deads, active)
        K = sum(chain_loaded_stiffness(c, x[active], W[active], L, Kt, dead=_dead(sub_deads, i))
                for i, (c, x, W, Kt) in enumerate(zip(robot.chains, xs, Ws, sub_springs)))
        dts = _solve(K / np.outer(D, D), rs)
        finite = np.isfinite(dts).all(axis=1)
        active, dts = active[finite], dts[finite]
        sub_springs = _springs_of(springs, active)
        resolved[active] = np.abs(dts).max(axis=1) <= tol * L
        dt = dts / D
        p[active] = p[active] + dt[:, :3]
        R[active] = matrix_from_rotvec(dt[:, 3:]) @ R[active]
        out = _equilibria(robot, [(x[active], W[active]) for x, W in zip(xs, Ws)], p[active],
                          R[active], method, tol, max_iter, sub_springs, min_iter=1,
                          deads=_deads_at(deads, active))
        for k, o in enumerate(out):
            xs[k][active], Ws[k][active], its[k][active], res[k][active] = o[0], o[1], o[2], o[3]
        active = active[np.all([o[4] for o in out], axis=0)]
    return ([(x, W, it, r, converged.copy()) for x, W, it, r in zip(xs, Ws, its, res)], p, R,
            converged)
