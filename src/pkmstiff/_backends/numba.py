"""The numba backend: the :data:`pkmstiff._backends.INTERFACE` functions by the compiled
per-posture kernels of :mod:`pkmstiff._backends._nb_kernels`.

Each function has the signature and the contract of its twin in :mod:`pkmstiff._backends.numpy`
(the reference); the postures a kernel cannot do (an exactly singular matrix, a basis without
good pivots) are handed to that twin directly, never by switching the global backend. The chain's
kernel arguments come from :attr:`pkmstiff.model.Chain.kernel_pack`, built with the chain.

The batched kernels' posture loops of a large batch are cut into contiguous pieces of rows run
on threads at once (:mod:`pkmstiff._util.parallel`; every kernel computes each posture on its
own, so the results are one call's); the decisions made for a whole chunk (the lockstep kernel's
finiteness test, the robust path's postures) are taken before or after the pieces, as before.
"""

from __future__ import annotations

from types import SimpleNamespace

import numba  # noqa: F401  (an ImportError here tells the dispatcher that numba is missing)
import numpy as np

from .. import _numerics as nx
from .._util import parallel
from ..robotpack import RobotPack
from . import _nb_eigen as nbe
from . import _nb_kernels as nb
from . import _nb_loaded as nbk
from . import _nb_sweep as nbs
from . import _nb_lockstep as nbl
from . import _nb_lockstep_ik as nbi
from . import _nb_robot as nbr
from . import numpy as reference

__all__ = ["chain_stiffness", "stiffness_chunk", "newton_equilibrium", "loaded_stiffness",
           "inverse_kinematics", "robot_inverse_kinematics", "robot_stiffness", "eigh_3x3",
           "op_trig"]


#: the fewest postures of a loaded kernel's piece on a thread of its own (a posture's Newton
#: solve or eq. 21 costs 5-30 us a chain: fewer rows than the unloaded kernels' pieces pay)
_LOADED_PIECE = 64


def op_trig(chain, x, skip_zero=True):
    """Cosines and sines (n_ops, N) of the rotation ops' values s = P x for chain variables x
    (N, n_vars), by numpy's vectorized functions (each value computed on its own, so independent
    of the batch size). With ``skip_zero``, ops whose value is zero in the whole batch (the virtual
    springs of the unloaded posture) are left uninitialised: the kernels skip zero values."""
    n_ops, N = len(chain.kernel_pack[0]), len(x)
    CS, SN = np.empty((n_ops, N)), np.empty((n_ops, N))
    for k, terms in chain.trig_terms:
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
    (in the chain's kernel cache, per length scale): see :func:`chain_stiffness`."""
    cache = chain.kernel_cache.setdefault("spring_factor", {})
    L = float(length_scale)
    if L not in cache:
        col = nx.variable_scale(chain, L)[chain.theta]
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
    """Chain stiffness by the compiled kernel (eq. 9, null-space elimination with a basis of the
    constraint wrenches from pivoted Gaussian elimination of J_q): as
    :func:`pkmstiff._backends.numpy.chain_stiffness`."""
    L = float(length_scale)
    col = nx.variable_scale(chain, L)
    th = chain.theta
    if spring_compliance_s is None and chain.posture_dependent:
        try:
            with np.errstate(all="ignore"):
                spring_compliance_s = chain.spring_matrices(x)[1] / np.outer(col[th], col[th])
        except np.linalg.LinAlgError:  # a singular spring: the robust path explains it
            out[:] = 0.0
            return np.zeros(len(x), dtype=bool)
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
    nb.chain_stiffness(*chain.kernel_pack, th.astype(np.int64), chain.passive.astype(np.int64),
                       col, nx.twist_scale(L), Lc, li, lj, x, *op_trig(chain, x),
                       nx.FAST_PIVOT_TOL, out, ok)
    return ok


def stiffness_chunk(chains, xs, length_scale, K_chain, start, K, C):
    """The fast path of the unloaded stiffness for a chunk of postures, by the compiled kernels:
    as :func:`pkmstiff._backends.numpy.stiffness_chunk`. Robots whose springs are all constant
    (and whose chains have fewer than 6 passive joints each) go through the lockstep kernel
    (:func:`_nb_lockstep.lockstep_stiffness`: tiles of postures vectorized across postures,
    bit for bit the per-posture kernels' results), the others through :func:`chain_stiffness`
    per chain and :func:`_nb_kernels.sum_and_invert`."""
    L = float(length_scale)
    n = len(xs[0])
    arrays = _lockstep_arrays(chains, L)
    if arrays is not None and n:
        I, F, n_ops = arrays
        X = np.concatenate([np.asarray(x, dtype=float) for x in xs], axis=1)
        S = np.empty((n_ops, n))
        if nbl.lockstep_op_values(I, F, X, S):  # else a value is not finite: per chain
            slow = np.empty(n, dtype=bool)
            ops = np.flatnonzero(S.any(axis=1))       # the kernel skips zero values

            def piece(a, b):   # the trigonometry of the piece's postures, then their kernel
                CS, SN = np.empty((n_ops, b - a)), np.empty((n_ops, b - a))
                for k in ops:
                    np.cos(S[k, a:b], out=CS[k])
                    np.sin(S[k, a:b], out=SN[k])
                nbl.lockstep_stiffness(I, F, X[a:b], CS, SN, K_chain, int(start) + a, K[a:b],
                                       C[a:b], slow[a:b])

            parallel.run_pieces(piece, parallel.pieces(n))
            return slow
    sl = slice(start, start + n)
    slow = np.zeros(n, dtype=bool)
    for i, (c, x) in enumerate(zip(chains, xs)):
        slow |= ~chain_stiffness(c, x, L, out=K_chain[i, sl])
    # the kernel's ratio is NaN where K or C is not finite (an overflow): robust path
    ratio = np.empty(n)
    nb.sum_and_invert(K_chain, int(start), nx.twist_scale(L), K, C, ratio)
    return slow | ~(ratio > nx.FAST_PIVOT_TOL)


def _lockstep_arrays(chains, L):
    """(I, F, n_ops) of :func:`_nb_robot.pack` for the lockstep kernel (every chain's constant
    spring factor, :func:`_spring_factor`), or None where it does not apply: a chain with
    posture-dependent springs or 6 or more passive joints, a scaled compliance without a
    Cholesky factor. Kept in the first chain's kernel cache, per length scale, with the chains
    it was built for."""
    cache = chains[0].kernel_cache.setdefault("lockstep", {})
    hit = cache.get(L)
    if hit is not None and len(hit[0]) == len(chains) and all(
            a is b for a, b in zip(hit[0], chains)):
        return hit[1]
    arrays = None
    if not any(c.posture_dependent or len(c.passive) >= 6 for c in chains):
        try:
            with np.errstate(all="ignore"):
                factor = [_spring_factor(c, L) for c in chains]
        except np.linalg.LinAlgError:
            factor = None
        if factor is not None:
            pack = RobotPack.of(SimpleNamespace(chains=tuple(chains), length_scale=L))
            arrays = nbr.pack(pack, factor) + (pack.n_ops,)
    cache[L] = (tuple(chains), arrays)
    return arrays


def newton_equilibrium(chain, sc, x0, W0, target_position, target_rotation, tol, max_iter,
                       min_iter, dead=None):
    """Newton's method for one chain's dual problem by the compiled kernel (each step by the null
    space of J, the full bordered system where J has no 6 good pivots): as
    :func:`pkmstiff._backends.numpy.newton_equilibrium`. Postures whose Newton matrix is exactly
    singular are redone by the numpy backend (least squares); so is a chain under dead loads
    (``dead``: the kernels know no gravity)."""
    if dead is not None:
        return reference.newton_equilibrium(chain, sc, x0, W0, target_position, target_rotation,
                                            tol, max_iter, min_iter, dead)
    x = np.array(x0, dtype=float, order="C")
    W = np.array(W0, dtype=float, order="C")
    N = len(x)
    it, res, conv = np.empty(N, dtype=np.int64), np.empty(N), np.empty(N, dtype=bool)
    singular = np.empty(N, dtype=bool)
    targets = (np.ascontiguousarray(target_position, dtype=float),
               np.ascontiguousarray(target_rotation, dtype=float))
    units = _sweep_units(chain)
    # long chains (links in segments): the sweep, linear in the springs
    kernel = nb.newton_equilibrium if units is None else nbs.sweep_newton_equilibrium
    extra = () if units is None else units

    def piece(a, b):
        rows = slice(a, b)
        kernel(*_chain_args(chain, sc.subset(rows), "newton"), *extra, x[rows], W[rows],
               targets[0][rows], targets[1][rows], float(tol), int(max_iter), int(min_iter),
               it[rows], res[rows], conv[rows], singular[rows])

    parallel.run_pieces(piece, parallel.pieces(N, _LOADED_PIECE))
    out = (x, W, it if it.dtype == int else it.astype(int), res, conv)
    redo = singular.nonzero()[0]
    if len(redo):
        sub = reference.newton_equilibrium(
            chain, sc.subset(redo), np.array(x0, dtype=float)[redo],
            np.array(W0, dtype=float)[redo], target_position[redo], target_rotation[redo], tol,
            max_iter, min_iter)
        for full, part in zip(out, sub):
            full[redo] = part
    return out


def loaded_stiffness(chain, sc, x, W, internal=True, dead=None):
    """Loaded stiffness (eq. 21) and internal stability of one chain by the compiled kernel: as
    :func:`pkmstiff._backends.numpy.loaded_stiffness`, except that the internal stability is the
    Cholesky pivot ratio of Z^T (K - H) Z with Z from pivoted Gaussian elimination of J (not
    orthonormal: the same sign, another value); without ``internal`` it is skipped (None, as
    there; K is the same). Postures where a matrix is exactly singular, or J has no 6 good pivots
    are redone by the numpy backend; so is a chain under dead loads (``dead``)."""
    if dead is not None:
        return reference.loaded_stiffness(chain, sc, x, W, internal, dead)
    xc = np.ascontiguousarray(x, dtype=float)
    Wc = np.ascontiguousarray(W, dtype=float)
    N = len(xc)
    internal = bool(internal)
    K, stability, fail = np.empty((N, 6, 6)), np.empty(N), np.empty(N, dtype=bool)
    units = _sweep_units(chain)

    def piece(a, b):
        rows = slice(a, b)
        part = sc.subset(rows)
        if units is not None:  # long chains: K and the internal stability in linear time
            free, _, _, _, fop = nbk.chain_layout(chain)
            nbs.sweep_loaded_stiffness(*chain.kernel_pack, free, fop, part.col, part.D,
                                       nbk.spring_arrays(chain, part)[3], *units, xc[rows],
                                       Wc[rows], internal, K[rows], stability[rows], fail[rows])
        else:
            nb.loaded_stiffness(*_chain_args(chain, part, "stiffness"), xc[rows], Wc[rows],
                                int(internal), K[rows], stability[rows], fail[rows])

    parallel.run_pieces(piece, parallel.pieces(N, _LOADED_PIECE))
    redo = fail.nonzero()[0]
    if len(redo):
        K_redo, stability_redo = reference.loaded_stiffness(
            chain, sc.subset(redo), x[redo], W[redo], internal=internal)
        K[redo] = K_redo
        if internal:
            stability[redo] = stability_redo
    return K, (stability if internal else None)


def _sweep_units(chain):
    """The sweep's units of ``chain`` (:func:`_nb_sweep.sweep_units`) where the sweep replaces
    the dense solves (more than :data:`_nb_sweep.SWEEP_MIN_FREE` free variables), else None."""
    free = nbk.chain_layout(chain)[0]
    return nbs.sweep_units(chain) if len(free) > nbs.SWEEP_MIN_FREE else None


def _chain_args(chain, sc, kind):
    """The leading arguments of the chain kernel ``kind`` ("newton": the Newton equilibrium's,
    through the spring arrays; "stiffness": the loaded stiffness's, through Kfs) for the scalings
    ``sc`` of ``chain``: the chain's kernel pack, :func:`_nb_loaded.chain_layout` and
    :func:`_nb_loaded.spring_arrays`. Where the springs are one for the batch they are kept in the
    chain's kernel cache with ``sc`` and the pack, and reused while those are the same objects
    (the single-posture path saves ~1.5 us a call; nothing is copied: the kernels only read)."""
    cache = chain.kernel_cache
    hit = cache.get(("loaded_args", kind))
    pack = chain.kernel_pack
    if hit is not None and hit[0] is sc and hit[1] is pack:
        return hit[2]
    free, fpos, tpos, qpos, fop = nbk.chain_layout(chain)
    springs = nbk.spring_arrays(chain, sc)
    args = ((*pack, free, fpos, fop, sc.col, sc.D, *springs) if kind == "newton"
            else (*pack, free, fpos, fop, tpos, qpos, sc.col, sc.D, springs[3]))
    if len(sc.K_free) == 1:
        cache[("loaded_args", kind)] = (sc, pack, args)
    return args


def inverse_kinematics(chain, x0, position, rotation_matrix, length_scale, tol, max_iter):
    """Levenberg-Marquardt inverse kinematics of one chain by the compiled kernel: as
    :func:`pkmstiff._backends.numpy.inverse_kinematics` (the same iterations). Batches of
    :data:`_nb_lockstep_ik.MIN_BATCH` postures or more go through the lockstep kernel
    (:func:`_nb_lockstep_ik.lockstep_inverse_kinematics`: tiles of postures vectorized across
    postures, bit for bit the per-posture kernel's results), smaller ones through
    :func:`_nb_kernels.inverse_kinematics`."""
    L = float(length_scale)
    x = np.array(x0, dtype=float, order="C")
    N = len(x)
    cost, it = np.empty(N), np.zeros(N, dtype=np.int64)
    kernel = nb.inverse_kinematics
    # not with SVML: its vectorized cosine and sine (the lockstep kernel's loop of them) may
    # differ from the scalar calls in the last bit, and by the lane of a posture
    if N >= nbi.MIN_BATCH and not numba.config.USING_SVML:
        kernel = nbi.lockstep_inverse_kinematics
    args = (*chain.kernel_pack, chain.ik_unknowns.astype(np.int64), nx.variable_scale(chain, L),
            nx.twist_scale(L))
    P = np.ascontiguousarray(position, dtype=float)
    R = np.ascontiguousarray(rotation_matrix, dtype=float)

    def piece(a, b):
        kernel(*args, x[a:b], P[a:b], R[a:b], float(tol), int(max_iter), cost[a:b], it[a:b])

    parallel.run_pieces(piece, parallel.pieces(N))
    return x, np.sqrt(cost), int(it.max(initial=0))


# -- robot-level: every chain in one compiled call (small batches, one posture) -----------------

def _robot_arrays(robot):
    """The robot's arrays for the robot-level kernels, (I, F) of :func:`_nb_robot.pack`, and
    whether they hold every chain's constant spring factor (:func:`_spring_factor`; not where a
    chain's springs depend on the posture or its scaled compliance has no Cholesky factor: then
    the unloaded stiffness goes through :func:`stiffness_chunk`). Built once per robot, in its
    kernel cache."""
    cache = robot.kernel_cache
    if "numba" not in cache:
        factor = None
        if not robot.kernel_pack.posture_dependent:
            try:
                with np.errstate(all="ignore"):
                    factor = [_spring_factor(c, robot.length_scale) for c in robot.chains]
            except np.linalg.LinAlgError:
                factor = None
        I, F = nbr.pack(robot.kernel_pack, factor)
        cache["numba"] = (I, F, factor is not None)
    return cache["numba"]


def robot_stiffness(robot, X, K_chain, K, C):
    """The fast path of the unloaded stiffness of every chain of ``robot`` and its sum, by one
    compiled call: as :func:`pkmstiff._backends.numpy.robot_stiffness`, with the arithmetic of
    :func:`stiffness_chunk` (the same steps, the same cosines and sines: bit for bit the same
    results). Robots with posture-dependent springs go through :func:`stiffness_chunk`."""
    I, F, factored = _robot_arrays(robot)
    X = np.ascontiguousarray(X, dtype=float)
    S = np.empty((robot.kernel_pack.n_ops, len(X)))
    if not factored or not nbr.robot_op_values(I, F, X, S):
        slow = stiffness_chunk(robot.chains, [X[:, s] for s in robot.kernel_pack.var_slices],
                               robot.length_scale, K_chain, 0, K, C)
        return slow if slow.any() else None
    slow = np.empty(len(X), dtype=bool)
    if nbr.robot_stiffness(I, F, X, np.cos(S), np.sin(S), K_chain, K, C, slow):
        return None
    return slow


def robot_inverse_kinematics(robot, X, position, rotation_matrix, tol, max_iter):
    """Inverse kinematics of every chain of ``robot`` by one compiled call: as
    :func:`pkmstiff._backends.numpy.robot_inverse_kinematics` (the iterations of
    :func:`inverse_kinematics`, bit for bit)."""
    I, F, _ = _robot_arrays(robot)
    res = np.empty((len(X), len(robot.chains)))
    it = np.empty(len(robot.chains), dtype=np.int64)
    reached = nbr.robot_inverse_kinematics(I, F, X, np.ascontiguousarray(position, dtype=float),
                                           np.ascontiguousarray(rotation_matrix, dtype=float),
                                           float(tol), int(max_iter), res, it)
    return res, it, reached


def eigh_3x3(A, vectors=False):
    """As :func:`pkmstiff._backends.numpy.eigh_3x3`, by the cyclic Jacobi kernel
    (:func:`_nb_eigen.eigh_3x3`, under 0.1 us a matrix against LAPACK's ~1 us): the same values
    and vectors to round-off (a few ulps of the largest eigenvalue), not bit for bit. A matrix the
    kernel does not converge on goes to LAPACK; one with an entry that is not finite gets NaN."""
    A = np.ascontiguousarray(A, dtype=float)
    N = len(A)
    w, ok = np.empty((N, 3)), np.empty(N, dtype=bool)
    V = np.empty((N, 3, 3)) if vectors else np.empty((0, 3, 3))
    nbe.eigh_3x3(A, w, V, bool(vectors), ok)
    redo = np.flatnonzero(~ok)
    if len(redo):
        redo = redo[np.isfinite(np.tril(A[redo])).all(axis=(1, 2))]
    if len(redo):   # pragma: no cover - finite 3 x 3 matrices converge in a few sweeps
        w[redo], V_redo = reference.eigh_3x3(A[redo], vectors)
        if vectors:
            V[redo] = V_redo
    return w, (V if vectors else None)
