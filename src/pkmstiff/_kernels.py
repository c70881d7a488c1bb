"""Choice of the compute backend and the bridge to the compiled kernels.

Two backends compute the hot paths (unloaded stiffness, loaded Newton equilibrium and loaded
stiffness):

``"numba"``  compiled per-posture kernels (:mod:`pkmstiff._nb`), used when numba is installed
             (``pip install 'pkmstiff[fast]'``); compiled once per machine and cached on disk;
``"numpy"``  the pure-numpy batch-last path (:mod:`pkmstiff._soa`), always available.

``"auto"`` (default) takes numba when it can be imported. Choose with :func:`set_backend` or the
environment variable ``PKMSTIFF_BACKEND`` (``auto``, ``numba`` or ``numpy``). Both backends give
the same results to round-off; each on its own gives results that do not depend on the batch size.
"""

from __future__ import annotations

import contextlib
import os

import numpy as np

from .errors import PkmstiffError

__all__ = ["BACKENDS", "set_backend", "get_backend", "backend"]

BACKENDS = ("auto", "numba", "numpy")

_requested = None  # set_backend's choice; None: the environment variable, else "auto"
_numba_ok = None    # cached result of the import attempt


def _numba_available() -> bool:
    global _numba_ok
    if _numba_ok is None:
        try:
            from . import _nb  # noqa: F401  (compiles lazily, on first call)
            _numba_ok = True
        except ImportError:
            _numba_ok = False
    return _numba_ok


def set_backend(name: str) -> None:
    """Select the compute backend: ``"auto"``, ``"numba"`` or ``"numpy"`` (see module docs).

    Raises PkmstiffError for an unknown name, or for ``"numba"`` when numba is not installed."""
    global _requested
    _check(name, "set_backend")
    if name == "numba" and not _numba_available():
        raise PkmstiffError("the numba backend needs numba: pip install 'pkmstiff[fast]'")
    _requested = name


@contextlib.contextmanager
def backend(name: str):
    """Context manager: use backend ``name`` inside the block, then restore the previous choice."""
    global _requested
    previous = _requested
    set_backend(name)
    try:
        yield
    finally:
        _requested = previous


def get_backend() -> str:
    """The backend in use: ``"numba"`` or ``"numpy"``."""
    name = _requested
    if name is None:
        name = os.environ.get("PKMSTIFF_BACKEND", "auto").strip().lower() or "auto"
        _check(name, "PKMSTIFF_BACKEND")
    if name == "numpy":
        return "numpy"
    if _numba_available():
        return "numba"
    if name == "numba":
        raise PkmstiffError("PKMSTIFF_BACKEND=numba but numba is not installed: "
                            "pip install 'pkmstiff[fast]'")
    return "numpy"


def _check(name, where):
    if name not in BACKENDS:
        raise PkmstiffError(f"{where}: unknown backend {name!r}; choose from {', '.join(BACKENDS)}")


def use_numba() -> bool:
    return get_backend() == "numba"


def nb():
    """The compiled kernel module."""
    from . import _nb

    return _nb


def pack(chain) -> tuple:
    """The chain's kinematic description as kernel arguments (cached on the chain):
    (axes, consts, moves, top, tvar, tcoef)."""
    packed = chain.__dict__.get("_kernel_pack")
    if packed is None:
        consts = np.ascontiguousarray(chain.constants, dtype=float)
        eye = np.eye(4)
        moves = np.array([not np.array_equal(C, eye) for C in consts])
        top, tvar = np.nonzero(chain.incidence)
        tcoef = np.ascontiguousarray(chain.incidence[top, tvar], dtype=float)
        packed = (np.ascontiguousarray(chain.op_axes, dtype=np.int64), consts, moves,
                  top.astype(np.int64), tvar.astype(np.int64), tcoef)
        object.__setattr__(chain, "_kernel_pack", packed)
    return packed


def _trig_terms(chain) -> list:
    """[(op, [(variable, coefficient), ...])] for the rotation ops driven by some variable
    (cached on the chain)."""
    terms = chain.__dict__.get("_kernel_trig_terms")
    if terms is None:
        axes, _, _, top, tvar, tcoef = pack(chain)
        terms = [(k, [(int(tvar[t]), float(tcoef[t])) for t in np.nonzero(top == k)[0]])
                 for k in range(len(axes)) if axes[k] >= 3 and np.any(top == k)]
        object.__setattr__(chain, "_kernel_trig_terms", terms)
    return terms


def op_trig(chain, x, skip_zero=True):
    """Cosines and sines (n_ops, N) of the rotation ops' values s = P x for chain variables x
    (N, n_vars), by numpy's vectorized functions (each value computed on its own, so independent
    of the batch size). With ``skip_zero``, ops whose value is zero in the whole batch (the virtual
    springs of the unloaded posture) are left uninitialised: the kernels skip zero values."""
    n_ops, N = len(pack(chain)[0]), len(x)
    CS, SN = np.empty((n_ops, N)), np.empty((n_ops, N))
    for k, terms in _trig_terms(chain):
        s = None
        for v, c in terms:
            term = c * x[:, v]
            s = term if s is None else s + term
        if skip_zero and not s.any():
            continue
        np.cos(s, out=CS[k])
        np.sin(s, out=SN[k])
    return CS, SN


def _spring_factor(chain, length_scale):
    """(Lc (1, m, m), li, lj) of the chain's constant spring compliance for the unloaded kernel
    (cached on the chain per length scale): see :func:`chain_stiffness`."""
    cache = chain.__dict__.setdefault("_kernel_spring_factor", {})
    L = float(length_scale)
    if L not in cache:
        col = np.where(chain.var_prismatic, 1.0, 1.0 / L)[chain.theta]
        Lc = np.linalg.cholesky(chain.spring_compliance / np.outer(col, col))[None]
        cache[L] = _sparse_factor(Lc, col)
    return cache[L]


def _sparse_factor(Lc, col):
    """Cholesky factors Lc (M, m, m) of the scaled compliance with their rows multiplied by the
    springs' col (the kernel takes J_theta unscaled in its columns), and the (row, column) lists of
    their nonzero pattern (the springs' block structure)."""
    Lc = np.ascontiguousarray(Lc * col[:, None])
    li, lj = np.nonzero(np.any(Lc != 0.0, axis=0))
    return Lc, li.astype(np.int64), lj.astype(np.int64)


def chain_stiffness(chain, x, length_scale, spring_compliance_s=None, *, out):
    """Chain stiffness by the compiled kernel (eq. 9, null-space elimination).

    x : (N, n_vars); spring_compliance_s : (N, m, m) scaled K_theta^-1 for posture-dependent springs
    (default: the chain's constant compliance). Writes K into out (N, 6, 6), unscaled (world frame,
    tool point), exactly symmetric; returns ok (N,) as :func:`pkmstiff.stiffness.chain_stiffness_fast`."""
    from .stiffness import FAST_PIVOT_TOL

    L = float(length_scale)
    col = np.where(chain.var_prismatic, 1.0, 1.0 / L)
    D = np.array([1.0, 1.0, 1.0, L, L, L])
    th = chain.theta
    try:
        with np.errstate(all="ignore"):
            if spring_compliance_s is None:
                Lc, li, lj = _spring_factor(chain, L)
            else:
                Lc, li, lj = _sparse_factor(np.linalg.cholesky(spring_compliance_s), col[th])
    except np.linalg.LinAlgError:
        # the scaled compliance overflows or is not positive definite to working precision: the
        # robust path (no factor of the compliance) computes these postures or says what is wrong
        out[:] = 0.0
        return np.zeros(len(x), dtype=bool)
    x = np.ascontiguousarray(x, dtype=float)
    ok = np.empty(len(x), dtype=bool)
    nb().chain_stiffness(*pack(chain), th.astype(np.int64), chain.passive.astype(np.int64), col, D,
                         Lc, li, lj, x, *op_trig(chain, x), FAST_PIVOT_TOL, out, ok)
    return ok


def sum_and_invert(Kc, start, length_scale, K, C):
    """Sum K (n, 6, 6) of chain stiffnesses Kc[:, start:start + n] (Kc (n_chain, N, 6, 6)) and its
    inverse C (n, 6, 6), unscaled, written into K and C; returns the Cholesky pivot ratio (n,) in
    scaled coordinates, NaN where K or C is not finite (an overflow)."""
    L = float(length_scale)
    ratio = np.empty(len(K))
    nb().sum_and_invert(Kc, int(start), np.array([1.0, 1.0, 1.0, L, L, L]), K, C, ratio)
    return ratio


def _free_layout(chain):
    """free variables (sorted passive and springs), each variable's position among them (-1 for
    actuated), and the positions of the springs and passive joints among them."""
    free = np.sort(np.concatenate([chain.passive, chain.theta])).astype(np.int64)
    fpos = np.full(chain.n_vars, -1, dtype=np.int64)
    fpos[free] = np.arange(len(free))
    return free, fpos, fpos[chain.theta], fpos[chain.passive]


def newton_equilibrium(chain, sc, x0, W0, target_position, target_rotation, tol, max_iter,
                       min_iter):
    """:func:`pkmstiff.loaded.chain_equilibrium` (Newton) by the compiled kernel.

    sc : the chain's ``loaded._Scaled``. Returns x, W, iterations, residual, converged and the
    postures where a Newton matrix was exactly singular (to be redone by the numpy path)."""
    free, fpos, _, _ = _free_layout(chain)
    x = np.array(x0, dtype=float, order="C")
    W = np.array(W0, dtype=float, order="C")
    N = len(x)
    it, res, conv = np.empty(N, dtype=np.int64), np.empty(N), np.empty(N, dtype=bool)
    singular = np.empty(N, dtype=bool)
    nb().newton_equilibrium(*pack(chain), free, fpos, sc.col, sc.D,
                            np.ascontiguousarray(np.swapaxes(sc.K_free, 1, 2)),
                            np.ascontiguousarray(sc.K_free_s),
                            np.ascontiguousarray(sc.k_ref, dtype=float), x, W,
                            np.ascontiguousarray(target_position, dtype=float),
                            np.ascontiguousarray(target_rotation, dtype=float),
                            float(tol), int(max_iter), int(min_iter), it, res, conv, singular)
    return x, W, it.astype(int), res, conv, singular


def loaded_stiffness(chain, sc, x, W):
    """Loaded stiffness (N, 6, 6) by eq. (21) and internal stability ratio (N,) of one chain at
    its equilibrium (x, W) by the compiled kernel (sc: the chain's ``loaded._Scaled``), and the
    postures where a matrix was exactly singular (N,) (to be redone by the numpy path)."""
    free, fpos, tpos, qpos = _free_layout(chain)
    x = np.ascontiguousarray(x, dtype=float)
    W = np.ascontiguousarray(W, dtype=float)
    N = len(x)
    K, internal, fail = np.empty((N, 6, 6)), np.empty(N), np.empty(N, dtype=bool)
    nb().loaded_stiffness(*pack(chain), free, fpos, tpos, qpos, sc.col, sc.D,
                          np.ascontiguousarray(sc.K_free_s), x, W, K, internal, fail)
    return K, internal, fail


def inverse_kinematics(chain, x0, position, rotation_matrix, length_scale, tol, max_iter):
    """:func:`pkmstiff.posture.chain_ik` by the compiled kernel (before the angle wrapping):
    x (N, n_vars), residual (N,), iterations (the most LM steps of any posture)."""
    L = float(length_scale)
    col = np.where(chain.var_prismatic, 1.0, 1.0 / L)
    D = np.array([1.0, 1.0, 1.0, L, L, L])
    x = np.array(x0, dtype=float, order="C")
    N = len(x)
    cost, it = np.empty(N), np.zeros(N, dtype=np.int64)
    nb().inverse_kinematics(*pack(chain), chain.ik_unknowns.astype(np.int64), col, D, x,
                            np.ascontiguousarray(position, dtype=float),
                            np.ascontiguousarray(rotation_matrix, dtype=float), float(tol),
                            int(max_iter), cost, it)
    return x, np.sqrt(cost), int(it.max(initial=0))
