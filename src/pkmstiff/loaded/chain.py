"""One chain in the loaded mode: its equilibrium for a prescribed tool pose (the dual problem,
eq. 11), its loaded stiffness (eq. 21), compliance and internal stability."""

from __future__ import annotations

import numpy as np

from .. import _backends
from .._backends import numpy as _np_backend
from .._backends.numpy import loaded_terms as _terms, solve as _solve
from .._numerics import Scaled as _Scaled
from .._util.checks import choice, positive_float, positive_int
from ..errors import InputError
from ..gravity import generalized_gravity
from ..kinematics import jacobian_fast, load_hessian

METHODS = ("newton", "fixed-point")
#: the most load (or displacement) steps: 10,000 steps already resolve the force-deflection curve
#: to 1e-4 of the load (and each step may halve its increment 12 more times), while each step is a
#: full equilibrium solve of the batch and adds a curve entry of ~13 numbers per posture, so more
#: would only turn a mistyped value into hours of work and gigabytes of curve
MAX_STEPS = 10_000
#: the largest ``max_iter``: Newton converges in a few iterations, the fixed-point scheme in tens
#: to hundreds (default 500); beyond 10,000 a solve is not converging, only running
MAX_ITER = 10_000


def _relative_tolerance(tol) -> float:
    """The loaded solves' relative tolerance: finite, at least machine epsilon (a relative error
    below the round-off of float64 cannot be met) and at most 0.1 (a looser "equilibrium" is not
    one)."""
    tol = positive_float(tol, "tol")
    eps = float(np.finfo(float).eps)
    if not eps <= tol <= 0.1:
        raise InputError(f"tol is a relative tolerance and must be between {eps:.3g} (machine "
                         f"epsilon) and 0.1, got {tol:.3g}", argument="tol")
    return tol


def chain_equilibrium(chain, x0, target_position, target_rotation, length_scale, *,
                      wrench0=None, method="newton", tol=1e-10, max_iter=None, spring_stiffness=None,
                      min_iter=0):
    """Equilibrium of one chain whose tool frame is held at target poses (the dual problem, eq. 11).

    Parameters
    ----------
    chain : Chain
    x0 : (N, n_vars) starting variables; the actuated ones stay locked at these values.
    target_position : (N, 3), target_rotation : (N, 3, 3) tool poses, world frame.
    length_scale : float
    wrench0 : (N, 6) starting wrench (default zero).
    method : "newton" or "fixed-point"
    tol : relative tolerance: pose error <= tol * L (length units), static residual <= tol times the
        wrench size (force units).
    max_iter : iteration limit (default 50 for Newton, 500 for the fixed-point scheme).
    spring_stiffness : (N, m, m) K_theta to use (default ``chain.spring_matrices(x0)``: a
        posture-dependent spring is evaluated at the starting, normally unloaded, posture).
    min_iter : iterations made even if the start already meets the tolerance (a warm start after
        a tiny pose change still updates the wrench to the new pose).

    Returns
    -------
    x : (N, n_vars), W : (N, 6), iterations : (N,), residual : (N,), converged : (N,) bool
    """
    choice(method, "method", METHODS)
    tol = _relative_tolerance(tol)
    max_iter = ((50 if method == "newton" else 500) if max_iter is None
                else positive_int(max_iter, "max_iter", maximum=MAX_ITER))
    min_iter = positive_int(min_iter, "min_iter", minimum=0, maximum=max_iter)
    positive_float(length_scale, "length_scale")
    return _chain_solve(chain, x0, target_position, target_rotation, length_scale, wrench0,
                        method, tol, max_iter, spring_stiffness, min_iter)


def _chain_solve(chain, x0, target_position, target_rotation, length_scale, wrench0, method, tol,
                 max_iter, spring_stiffness, min_iter, dead=None):
    """:func:`chain_equilibrium` after its argument checks (``max_iter`` an int): the loaded
    solves call it with arguments :func:`solve_loaded` has checked once. ``dead``: the chain's
    dead loads under gravity (:class:`pkmstiff.gravity.DeadLoad`), solved on numpy."""
    x = np.array(x0, dtype=float)
    if spring_stiffness is None and chain.posture_dependent:
        spring_stiffness = chain.spring_matrices(x)[0]
    sc = _scaled(chain, length_scale, spring_stiffness)
    W = np.zeros((len(x), 6)) if wrench0 is None else np.array(wrench0, dtype=float)
    if dead is not None:
        solve = (_np_backend.newton_equilibrium if method == "newton"
                 else _np_backend.fixed_point_equilibrium)
        return solve(chain, sc, x, W, target_position, target_rotation, tol, max_iter, min_iter,
                     dead)
    solve = (_backends.current(len(x)).newton_equilibrium if method == "newton"
             else _np_backend.fixed_point_equilibrium)
    return solve(chain, sc, x, W, target_position, target_rotation, tol, max_iter, min_iter)


def chain_loaded_stiffness(chain, x, W, length_scale, spring_stiffness=None, *,
                           terms=None, dead=None) -> np.ndarray:
    """Loaded stiffness K_i^F (N, 6, 6) of one chain at its equilibrium (x, W) by eq. (21).

    With W = 0 this is the unloaded stiffness of eq. (9). ``spring_stiffness`` (N, m, m): K_theta to
    use; pass the unloaded posture's for posture-dependent springs (default: evaluated at x).
    ``dead``: the chain's dead loads (:class:`pkmstiff.gravity.DeadLoad`), whose Hessian joins
    the load Hessian.
    """
    sc = _scaled(chain, length_scale, _k_theta(chain, x, spring_stiffness))
    if dead is not None:
        return _np_backend.eq21_stiffness(chain, sc, *_terms(chain, x, W, dead))
    if terms is None:
        return _backends.current(len(x)).loaded_stiffness(chain, sc, x, W, internal=False)[0]
    return _np_backend.eq21_stiffness(chain, sc, *terms)


def _rows(a, idx):
    """Rows idx of a per-posture array (None and batches of one broadcast as they are)."""
    if a is None:
        return None
    a = np.asarray(a)
    return a if a.ndim < 3 or len(a) == 1 else a[idx]


def chain_loaded_compliance(chain, x, W, length_scale, spring_stiffness=None, *,
                            dead=None) -> np.ndarray:
    """Loaded compliance (N, 6, 6) of a chain without passive joints:
    J_theta (K_theta - H_theta_theta)^-1 J_theta^T, computed without inverting K^F (H with the
    dead loads' Hessian where ``dead`` is given)."""
    if len(chain.passive):
        raise InputError(f"chain {chain.name!r} has passive joints: its stiffness is singular, "
                         "so it has no compliance of its own", argument="chain")
    sc = _Scaled(chain, length_scale, _k_theta(chain, x, spring_stiffness))
    _, _, J, Jops = jacobian_fast(chain, x)
    th, col, D = chain.theta, sc.col, sc.D
    H = load_hessian(chain, Jops, W)[:, th][:, :, th]
    if dead is not None:
        H = H + generalized_gravity(chain, x, dead, th)[1]
    H = H * np.outer(col[th], col[th])
    Jt = J[:, :, th] * D[:, None] * col[th]
    A = sc.K_theta_s - H
    Cs = Jt @ _solve(A, np.swapaxes(Jt, 1, 2))
    return Cs / np.outer(D, D)


def chain_internal_stability(chain, x, W, length_scale, spring_stiffness=None, *,
                             terms=None, dead=None) -> np.ndarray:
    """Internal stability of a chain at (x, W): positive where the chain's energy Hessian with its
    tool frame held fixed is positive definite, (N,).

    The symmetric part of ``Z^T (K - H) Z`` over the free variables (passive and springs, scaled),
    Z an orthonormal basis of the motions that leave the tool frame in place (null space of J),
    is factorized by Cholesky; the value returned is its smallest pivot relative to its largest
    diagonal entry (positive exactly when the matrix is positive definite; about its inverse
    condition number), +inf where the chain has no such motions.
    """
    sc = _Scaled(chain, length_scale, _k_theta(chain, x, spring_stiffness))
    J, H = terms or _terms(chain, x, W, dead)
    return _np_backend.internal_stability(chain, sc, J, H)


def chain_internal_eigenvalue(chain, x, W, length_scale, spring_stiffness=None, *,
                              dead=None) -> np.ndarray:
    """The smallest eigenvalue (N,) of the symmetric part of a chain's energy Hessian with its
    tool frame held fixed, ``Z^T (K - H) Z`` (scaled: force/length; +inf where the chain has no
    such motions): what :func:`chain_internal_stability` tests the sign of, for messages."""
    sc = _Scaled(chain, length_scale, _k_theta(chain, x, spring_stiffness))
    J, H = _terms(chain, x, W, dead)
    cf = sc.col[sc.free]
    if sc.nf <= 6:
        return np.full(len(J), np.inf)
    Jfs = J[:, :, sc.free] * sc.D[:, None] * cf
    Q, _ = np.linalg.qr(np.swapaxes(Jfs, 1, 2), mode="complete")
    Z = Q[:, :, 6:]
    M = np.swapaxes(Z, 1, 2) @ (sc.K_free_s - H * np.outer(cf, cf)) @ Z
    return np.linalg.eigvalsh(0.5 * (M + np.swapaxes(M, 1, 2)))[:, 0]


def _scaled(chain, length_scale, K_theta):
    """The loaded mode's scalings of a chain (:class:`pkmstiff._numerics.Scaled`); for constant
    springs (``K_theta`` None) one object per length scale, kept in the chain's kernel cache and
    only read (each solve and each loaded stiffness of a batch used to build its own)."""
    if K_theta is not None:
        return _Scaled(chain, length_scale, K_theta)
    cache = chain.kernel_cache.setdefault("loaded_scaled", {})
    L = float(length_scale)
    sc = cache.get(L)
    if sc is None:
        sc = cache[L] = _Scaled(chain, L)
    return sc


def _k_theta(chain, x, spring_stiffness):
    if spring_stiffness is not None:
        return spring_stiffness
    return chain.spring_matrices(x)[0] if chain.posture_dependent else None

