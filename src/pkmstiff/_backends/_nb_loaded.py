"""Compiled per-posture kernels (numba) of the loaded mode (paper eq. 11-21): the Newton equilibrium
of one chain's dual problem and its loaded stiffness with the internal-stability test; re-exported
by :mod:`pkmstiff._backends._nb_kernels` and called only by :mod:`pkmstiff._backends.numba`.

Every kernel loops over the postures of a batch and computes each posture on its own, with
fixed-size scratch arrays, so that results do not depend on the batch size or composition. The
chain description and scalings are those of :mod:`pkmstiff._backends._nb_kernels`; ``fop`` (nf,)
is :func:`free_ops`: the op of each free variable where every free variable drives exactly one
op with coefficient 1 (then the load Hessian over the free variables is read off the op-space
matrix directly, :func:`_free_hessian`), else empty (the general form, :func:`_load_hessian`).
"""

from __future__ import annotations

from math import sqrt

import numba
import numpy as np

from .._numerics import PIVOT_TOL
from . import _nb_core as core
from ._nb_core import (_cholesky, _hessian_scratch, _inline, _jacobian, _kinematics_scratch,
                       _pose_error, _trig)

_jit = numba.njit(cache=True, nogil=True, error_model="numpy")
#: the posture loops and the helpers they call are compiled without numba's reference counting
#: (NRT): they allocate nothing (each kernel allocates its scratch arrays, then calls its loop),
#: and with it every array argument of an inlined helper and every row view cost an atomic
#: increment and decrement of a reference count, a fifth of these kernels' time
_loop = numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
# the helpers of _nb_core these loops call, compiled the same way from the same source (the same
# arithmetic)
_pivot_columns = _loop(core._pivot_columns.py_func)
_null_coefficients_t = _loop(core._null_coefficients_t.py_func)
_load_hessian = _loop(core._load_hessian.py_func)
_lu_solve = _loop(core._lu_solve.py_func)


def free_ops(chain) -> np.ndarray:
    """(nf,) int64: the op driven by each free variable (passive and springs, in the order of
    :func:`pkmstiff._numerics.free_layout`) where each of them appears in exactly one incidence
    triplet with coefficient 1 (every chain the builder makes); else an empty array. Kept in the
    chain's kernel cache."""
    cache = chain.kernel_cache
    if "free_ops" not in cache:
        from .._numerics import free_layout

        free = free_layout(chain)[0]
        _, _, _, top, tvar, tcoef = chain.kernel_pack
        fop = np.empty(len(free), dtype=np.int64)
        for a, v in enumerate(free):
            hits = np.nonzero(tvar == v)[0]
            if len(hits) != 1 or tcoef[hits[0]] != 1.0:
                fop = np.empty(0, dtype=np.int64)
                break
            fop[a] = top[hits[0]]
        cache["free_ops"] = fop
    return cache["free_ops"]


def chain_layout(chain):
    """(free, fpos, tpos, qpos) of :func:`pkmstiff._numerics.free_layout` and :func:`free_ops`
    of ``chain``, kept in its kernel cache (the kernels only read them)."""
    cache = chain.kernel_cache
    hit = cache.get("loaded_layout")
    if hit is None:
        from .._numerics import free_layout

        hit = cache["loaded_layout"] = tuple(free_layout(chain)) + (free_ops(chain),)
    return hit


def spring_arrays(chain, sc):
    """The kernels' spring arguments for the scalings ``sc`` (:class:`pkmstiff._numerics.Scaled`)
    of ``chain``: (KfT, kptr, kcol, Kfs, kref), KfT = K_free transposed and contiguous, (kptr,
    kcol) its :func:`nonzero_rows`, Kfs = K_free_s and kref = k_ref contiguous. Where the springs
    are one for the batch (constant springs: ``sc`` is the chain's cached one) they are kept in
    the chain's kernel cache with the arrays they were made from, and reused while those are the
    same objects (Scaled's arrays are only read, never changed in place)."""
    K, Ks, kref = sc.K_free, sc.K_free_s, sc.k_ref
    cache = chain.kernel_cache
    hit = cache.get("loaded_springs")
    if hit is not None and hit[0] is K and hit[1] is Ks and hit[2] is kref:
        return hit[3]
    KfT = np.ascontiguousarray(np.swapaxes(K, 1, 2))
    out = (KfT,) + tuple(nonzero_rows(KfT)) + (np.ascontiguousarray(Ks),
                                               np.ascontiguousarray(kref, dtype=float))
    if len(K) == 1:
        cache["loaded_springs"] = (K, Ks, kref, out)
    return out


def nonzero_rows(M):
    """The nonzero pattern of M (B, k, k) over its first axis, row by row: (kptr (k + 1,), kcol)
    int64, row i's nonzero columns kcol[kptr[i]:kptr[i + 1]] in ascending order. (A kernel that
    skips the entries outside it skips exact zeros only: no value depends on the batch.)"""
    rows, cols = np.nonzero(np.any(M != 0.0, axis=0))
    kptr = np.searchsorted(rows, np.arange(M.shape[1] + 1)).astype(np.int64)
    return kptr, cols.astype(np.int64)


@_inline
def _op_terms(Jops, w, U, Fw):
    """The per-op vectors of the op-space load Hessian (:func:`_load_hessian`) for the wrench
    w = (f, m): U (n_ops, 3) = l_k x f + w_k x m and Fw (n_ops, 3) = f x w_k."""
    f0, f1, f2, m0, m1, m2 = w[0], w[1], w[2], w[3], w[4], w[5]
    for k in range(Jops.shape[0]):
        l0, l1, l2 = Jops[k, 0], Jops[k, 1], Jops[k, 2]
        a0, a1, a2 = Jops[k, 3], Jops[k, 4], Jops[k, 5]
        U[k, 0] = l1 * f2 - l2 * f1 + a1 * m2 - a2 * m1   # l_k x f + w_k x m
        U[k, 1] = l2 * f0 - l0 * f2 + a2 * m0 - a0 * m2
        U[k, 2] = l0 * f1 - l1 * f0 + a0 * m1 - a1 * m0
        Fw[k, 0] = f1 * a2 - f2 * a1                         # f x w_k
        Fw[k, 1] = f2 * a0 - f0 * a2
        Fw[k, 2] = f0 * a1 - f1 * a0


@_inline
def _free_hessian(Jops, w, fop, U, Fw, H):
    """The load Hessian H (nf, nf) over the free variables where free variable a drives op
    fop[a] alone with coefficient 1: H[a, b] = G[fop[a], fop[b]], G the op-space matrix of
    :func:`_load_hessian` (the same products in the same order: the same values)."""
    nf = H.shape[0]
    _op_terms(Jops, w, U, Fw)
    for a in range(nf):
        k = fop[a]
        u0, u1, u2 = U[k, 0], U[k, 1], U[k, 2]
        c0, c1, c2 = Fw[k, 0], Fw[k, 1], Fw[k, 2]
        for b in range(nf):
            j = fop[b]
            if j < k:       # op j before op k: w_j . (l_k x f + w_k x m)
                H[a, b] = Jops[j, 3] * u0 + Jops[j, 4] * u1 + Jops[j, 5] * u2
            else:           # op j at or after op k: l_j . (f x w_k)
                H[a, b] = Jops[j, 0] * c0 + Jops[j, 1] * c1 + Jops[j, 2] * c2


@_inline
def _hessian(Jops, w, top, tvar, tcoef, fpos, fop, G, U, Fw, JT, Gv, H):
    """The load Hessian over the free variables into H: :func:`_free_hessian` where ``fop`` is
    given, else :func:`_load_hessian`."""
    if fop.shape[0] > 0:
        _free_hessian(Jops, w, fop, U, Fw, H)
    else:
        _load_hessian(Jops, w, top, tvar, tcoef, fpos, G, U, Fw, JT, Gv, H)


@_inline
def _newton_residuals(axes, consts, moves, top, tvar, tcoef, free, D, cf, Kn, kptr, kcol, x, w,
                      TP, TR, n, s, CS, SN, org, ax, R, p, Jops, Jv, E, e, r):
    """Kinematics at posture n and the residuals of one Newton iterate (x, w): the scaled pose
    error e (6,) and static residual r (nf,) written in place; returns (|e|, |r|, the largest
    scaled wrench entry)."""
    _trig(axes, top, tvar, tcoef, x, s, CS, SN)
    _jacobian(axes, consts, moves, top, tvar, tcoef, x, s, CS, SN, 0, org, ax, R, p, Jops, Jv)
    pose = sqrt(_pose_error(TP, TR, n, R, p, E, e, D))
    stat = 0.0
    wmax = 0.0
    for i in range(6):
        wmax = max(wmax, abs(w[i] / D[i]))
    nf = free.shape[0]
    for f in range(nf):
        v = free[f]
        acc = 0.0
        for i in range(6):
            acc += Jv[v, i] * w[i]
        r[f] = acc
    for g in range(nf):      # r -= K x, column by column (KfT = K^T: rows), its nonzeros only
        xg = x[free[g]]
        if xg != 0.0:
            for q in range(kptr[g], kptr[g + 1]):
                f = kcol[q]
                r[f] -= Kn[g, f] * xg
    for f in range(nf):
        r[f] *= cf[f]
        stat += r[f] * r[f]
    return pose, sqrt(stat), wmax


@_inline
def _newton_matrices(Jops, Jv, w, top, tvar, tcoef, free, fpos, fop, D, cf, Ksn, G, U, Fw, JT,
                     Gv, H, Jr, A):
    """The Newton matrix blocks at the current iterate: Jr (6, nf) the scaled J over the free
    variables and A (nf, nf) = H - K (scaled), H the load Hessian (zero without a load)."""
    nf = free.shape[0]
    loaded = False
    for i in range(6):
        if w[i] != 0.0:
            loaded = True
    for f in range(nf):
        v = free[f]
        for i in range(6):
            Jr[i, f] = Jv[v, i] * D[i] * cf[f]
    if loaded and fop.shape[0] > 0:
        _free_newton_matrix(Jops, w, fop, U, Fw, cf, Ksn, A)
        return
    if loaded:
        _load_hessian(Jops, w, top, tvar, tcoef, fpos, G, U, Fw, JT, Gv, H)
    else:
        H[:, :] = 0.0
    for f in range(nf):
        for g in range(nf):
            A[f, g] = H[f, g] * cf[f] * cf[g] - Ksn[f, g]


@_inline
def _free_newton_matrix(Jops, w, fop, U, Fw, cf, Ksn, A):
    """A = H - K (scaled) with the load Hessian of :func:`_free_hessian` computed entry by entry
    into it (the same operations as H first, then ``H[f, g] * cf[f] * cf[g] - Ksn[f, g]``)."""
    nf = A.shape[0]
    _op_terms(Jops, w, U, Fw)
    for a in range(nf):
        k = fop[a]
        u0, u1, u2 = U[k, 0], U[k, 1], U[k, 2]
        c0, c1, c2 = Fw[k, 0], Fw[k, 1], Fw[k, 2]
        ca = cf[a]
        for b in range(nf):
            j = fop[b]
            if j < k:
                h = Jops[j, 3] * u0 + Jops[j, 4] * u1 + Jops[j, 5] * u2
            else:
                h = Jops[j, 0] * c0 + Jops[j, 1] * c1 + Jops[j, 2] * c2
            A[a, b] = h * ca * cf[b] - Ksn[a, b]


@_inline
def _full_newton_step(Jv, free, D, cf, A, e, r, M, z, prow, x, w):
    """The Newton step by the full bordered system [J 0; A J^T] (nf + 6 unknowns), LU with
    partial pivoting, applied to x and w; returns False where the matrix is exactly singular."""
    nf = free.shape[0]
    M[:, :] = 0.0
    for f in range(nf):
        v = free[f]
        for i in range(6):
            jfs = Jv[v, i] * D[i] * cf[f]
            M[i, f] = jfs
            M[6 + f, nf + i] = jfs
        for g in range(nf):
            M[6 + f, g] = A[f, g]
    for i in range(6):
        z[i, 0] = e[i]
    for f in range(nf):
        z[6 + f, 0] = -r[f]
    if not _lu_solve(M, z, prow):
        return False
    for f in range(nf):
        x[free[f]] += z[f, 0] * cf[f]
    for i in range(6):
        w[i] += z[nf + i, 0] * D[i]
    return True


@_jit
def newton_equilibrium(axes, consts, moves, top, tvar, tcoef, free, fpos, fop, col, D, KfT, kptr,
                       kcol, Kfs, kref, X, W, TP, TR, tol, max_iter, min_iter, it_out, res_out,
                       conv_out, singular_out):
    """Newton's method for the dual problem of one chain (eq. 11), per posture, in place on the
    variables X (N, n_vars) and wrenches W (N, 6): as :func:`pkmstiff.loaded.chain_equilibrium`
    with ``method="newton"``, each step by the null space of J (:func:`_reduced_newton_step`),
    or by the full bordered system where J has no 6 good pivots or nf <= 6.

    free (nf,) free variables (passive and springs), fpos (n_vars,) their positions (-1: actuated);
    KfT, Kfs (1 or N, nf, nf) spring stiffness over the free variables, unscaled and transposed,
    and scaled; kptr (nf + 1,), kcol: the nonzero pattern of KfT over the batch, row g's columns
    kcol[kptr[g]:kptr[g + 1]] ascending (:func:`nonzero_rows`); kref (1 or N,) largest scaled
    diagonal; TP (N, 3), TR (N, 3, 3) target tool poses; tol, max_iter,
    min_iter as there. Outputs it_out (N,) iterations, res_out (N,) final residual, conv_out (N,),
    singular_out (N,): the Newton matrix was exactly singular (the numpy path, which falls back to
    least squares, must redo these postures).
    """
    n_ops, nv, nf = axes.shape[0], X.shape[1], free.shape[0]
    s, CS, SN, org, ax, R, p, Jops, Jv = _kinematics_scratch(n_ops, nv)
    G, U, Fw, JT, Gv, H = _hessian_scratch(n_ops, nf)
    E = np.empty((3, 3))
    e = np.empty(6)
    r = np.empty(nf)
    M = np.empty((nf + 6, nf + 6))
    z = np.empty((nf + 6, 1))
    prow = np.empty(nf + 6)
    nz = max(nf - 6, 1)
    Jr = np.empty((6, nf))
    A = np.empty((nf, nf))
    perm = np.empty(nf, dtype=np.int64)
    G6 = np.empty((6, nz))
    AZ = np.empty((nf, nz))
    Mr = np.empty((nz, nz))
    t = np.empty(nf)
    u = np.empty((nz, 1))
    dx = np.empty(nf)
    dW = np.empty(6)
    cf = np.empty(nf)
    for f in range(nf):
        cf[f] = col[free[f]]
    _newton_postures(axes, consts, moves, top, tvar, tcoef, free, fpos, fop, D, KfT, kptr, kcol,
                     Kfs, kref, X, W, TP, TR, tol, max_iter, min_iter, it_out, res_out, conv_out,
                     singular_out, s, CS, SN, org, ax, R, p, Jops, Jv, G, U, Fw, JT, Gv, H, E, e,
                     r, M, z, prow, Jr, A, perm, G6, AZ, Mr, t, u, dx, dW, cf)


@_loop
def _newton_postures(axes, consts, moves, top, tvar, tcoef, free, fpos, fop, D, KfT, kptr, kcol,
                     Kfs, kref, X, W, TP, TR, tol, max_iter, min_iter, it_out, res_out, conv_out,
                     singular_out, s, CS, SN, org, ax, R, p, Jops, Jv, G, U, Fw, JT, Gv, H, E, e,
                     r, M, z, prow, Jr, A, perm, G6, AZ, Mr, t, u, dx, dW, cf):
    """The posture loop of :func:`newton_equilibrium` (its arguments, then its scratch arrays)."""
    N = X.shape[0]
    nf = free.shape[0]
    tol_len = tol * D[3]
    for n in range(N):
        x = X[n]
        w = W[n]
        Kn = KfT[0] if KfT.shape[0] == 1 else KfT[n]
        Ksn = Kfs[0] if Kfs.shape[0] == 1 else Kfs[n]
        kr = kref[0] if kref.shape[0] == 1 else kref[n]
        conv_out[n] = False
        singular_out[n] = False
        for it in range(max_iter + 1):
            pose, stat, wmax = _newton_residuals(axes, consts, moves, top, tvar, tcoef, free, D,
                                                 cf, Kn, kptr, kcol, x, w, TP, TR, n, s, CS, SN,
                                                 org, ax, R, p, Jops, Jv, E, e, r)
            tol_force = tol * max(wmax, kr * tol_len)
            finite = np.isfinite(pose) and np.isfinite(stat)
            res_out[n] = max(pose, stat) if finite else np.inf
            it_out[n] = it
            if finite and pose <= tol_len and stat <= tol_force and it >= min_iter:
                conv_out[n] = True
                break
            if not finite or it == max_iter:
                break
            _newton_matrices(Jops, Jv, w, top, tvar, tcoef, free, fpos, fop, D, cf, Ksn, G, U, Fw,
                             JT, Gv, H, Jr, A)
            if nf > 6 and _reduced_newton_step(Jr, A, e, r, perm, G6, AZ, Mr, t, u, dx, dW, prow):
                for f in range(nf):
                    x[free[f]] += dx[f] * cf[f]
                for i in range(6):
                    w[i] += dW[i] * D[i]
                continue
            # the full bordered system (few free variables, or J without 6 good pivots)
            if not _full_newton_step(Jv, free, D, cf, A, e, r, M, z, prow, x, w):
                singular_out[n] = True
                break


@_loop
def _reduced_hessian(Jr, S, perm, G, SG, Mz):
    """Z^T S Z into Mz (nz, nz), nz = nf - 6, for a basis Z of the null space of J = Jr (6, nf)
    (destroyed) built from 6 pivot variables (:func:`_pivot_columns`,
    :func:`_null_coefficients_t`). Not orthonormal, but positive definiteness of Z^T S Z does not
    depend on the basis. S (nf, nf). Returns False where the pivots fail (use an orthonormal
    basis then)."""
    nz = Jr.shape[1] - 6
    if not _pivot_columns(Jr, perm) > PIVOT_TOL:
        return False
    _null_coefficients_t(Jr, G)
    # SG = S11 G + S12; Mz = S22 + S21 G + G^T SG; each entry summed over the 6 pivots in order,
    # their multipliers held in scalars (the loops over the columns vectorize)
    # (2-d indexing throughout: a row view would cost a reference count, an atomic operation)
    p0, p1, p2, p3, p4, p5 = perm[0], perm[1], perm[2], perm[3], perm[4], perm[5]
    for i in range(6):
        pi = perm[i]
        s0, s1, s2, s3, s4, s5 = S[pi, p0], S[pi, p1], S[pi, p2], S[pi, p3], S[pi, p4], S[pi, p5]
        for a in range(nz):
            SG[i, a] = (S[pi, perm[6 + a]] + s0 * G[0, a] + s1 * G[1, a] + s2 * G[2, a]
                        + s3 * G[3, a] + s4 * G[4, a] + s5 * G[5, a])
    for a in range(nz):
        pa = perm[6 + a]
        s0, s1, s2, s3, s4, s5 = S[pa, p0], S[pa, p1], S[pa, p2], S[pa, p3], S[pa, p4], S[pa, p5]
        g0, g1, g2, g3, g4, g5 = G[0, a], G[1, a], G[2, a], G[3, a], G[4, a], G[5, a]
        for b in range(nz):
            Mz[a, b] = (S[pa, perm[6 + b]] + (s0 * G[0, b] + g0 * SG[0, b])
                        + (s1 * G[1, b] + g1 * SG[1, b]) + (s2 * G[2, b] + g2 * SG[2, b])
                        + (s3 * G[3, b] + g3 * SG[3, b]) + (s4 * G[4, b] + g4 * SG[4, b])
                        + (s5 * G[5, b] + g5 * SG[5, b]))
    return True


@_loop
def _reduced_newton_step(Jr, A, e, r, perm, G, AZ, Mr, t, u, dx, dW, prow):
    """Solve the Newton system  J dx = e,  A dx + J^T dW = -r  (J = Jr (6, nf), A (nf, nf)) by
    the null space of J: dx = dx_p + Z u with J dx_p = e from the 6 pivot variables, the reduced
    system (Z^T A Z) u = -Z^T (r + A dx_p) (nf - 6 unknowns instead of nf + 6), and dW from the
    pivot rows of J^T dW = -r - A dx. Jr is destroyed. Returns False where the pivots fail (J
    without 6 well-conditioned columns, or a singular reduced matrix): solve the full system then.
    """
    nf = Jr.shape[1]
    nz = nf - 6
    if not _pivot_columns(Jr, perm) > PIVOT_TOL:
        return False
    _null_coefficients_t(Jr, G)
    # J = U^T [L1^T L2^T] P: e_hat = U^-T e, then the pivot part of dx_p = L1^-T e_hat
    for i in range(6):
        acc = e[i]
        for m in range(i):
            acc -= Jr[i, m] * dW[m]
        dW[i] = acc / Jr[i, i]       # dW holds e_hat for now
    for i in range(5, -1, -1):
        acc = dW[i]
        for m in range(i + 1, 6):
            acc -= Jr[i, m] * dx[perm[m]]
        dx[perm[i]] = acc
    for a in range(nz):
        dx[perm[6 + a]] = 0.0
    # AZ = A Z (nf, nz); t = r + A dx_p. Each entry is summed in a scalar over the 6 pivot
    # variables, i = 0..5 in order (the 6 multipliers held in scalars, so that the loop over the
    # columns vectorizes)
    # (2-d indexing throughout: a row view would cost a reference count, an atomic operation)
    p0, p1, p2, p3, p4, p5 = perm[0], perm[1], perm[2], perm[3], perm[4], perm[5]
    for f in range(nf):
        a0, a1, a2, a3, a4, a5 = A[f, p0], A[f, p1], A[f, p2], A[f, p3], A[f, p4], A[f, p5]
        for a in range(nz):
            AZ[f, a] = (A[f, perm[6 + a]] + a0 * G[0, a] + a1 * G[1, a] + a2 * G[2, a]
                        + a3 * G[3, a] + a4 * G[4, a] + a5 * G[5, a])
        t[f] = (r[f] + a0 * dx[p0] + a1 * dx[p1] + a2 * dx[p2] + a3 * dx[p3] + a4 * dx[p4]
                + a5 * dx[p5])
    # Mr = Z^T AZ (nz, nz), u = -Z^T t (the same order: the free rows first, then i = 0..5)
    t0, t1, t2, t3, t4, t5 = t[p0], t[p1], t[p2], t[p3], t[p4], t[p5]
    for a in range(nz):
        pa = perm[6 + a]
        g0, g1, g2, g3, g4, g5 = G[0, a], G[1, a], G[2, a], G[3, a], G[4, a], G[5, a]
        for b in range(nz):
            Mr[a, b] = (AZ[pa, b] + g0 * AZ[p0, b] + g1 * AZ[p1, b] + g2 * AZ[p2, b]
                        + g3 * AZ[p3, b] + g4 * AZ[p4, b] + g5 * AZ[p5, b])
        u[a, 0] = -t[pa] - g0 * t0 - g1 * t1 - g2 * t2 - g3 * t3 - g4 * t4 - g5 * t5
    if not _lu_solve(Mr, u, prow):
        return False
    # dx = dx_p + Z u
    for i in range(6):
        acc = 0.0
        for a in range(nz):
            acc += G[i, a] * u[a, 0]
        dx[perm[i]] += acc
    for a in range(nz):
        dx[perm[6 + a]] = u[a, 0]
    # J^T dW = q = -r - A dx on the pivot rows: L1 U dW = q_1
    for i in range(6):
        pi = perm[i]
        acc = -r[pi]
        for g in range(nf):
            acc -= A[pi, g] * dx[g]
        for m in range(i):
            acc -= Jr[m, i] * dW[m]
        dW[i] = acc                  # L1 y = q_1 (unit lower)
    for i in range(5, -1, -1):
        acc = dW[i]
        for m in range(i + 1, 6):
            acc -= Jr[m, i] * dW[m]
        dW[i] = acc / Jr[i, i]       # U dW = y
    return True


@_inline
def _eq21(Ksn, H, Jf, tpos, qpos, D, A, kJH, B, rhs, prow, K):
    """Eq. (21) at one posture, unscaled into K (6, 6): k = (K_theta - H_thth)^-1 applied to
    [J_theta^T, H_theta_q], then the 6x6 block of the inverse of the bordered matrix B. Ksn, H
    (nf, nf) scaled spring stiffness and load Hessian, Jf (nf, 6) scaled J over the free
    variables. Returns False where a matrix is exactly singular (K undefined)."""
    nth, nq = tpos.shape[0], qpos.shape[0]
    for a in range(nth):
        for b in range(nth):
            A[a, b] = Ksn[tpos[a], tpos[b]] - H[tpos[a], tpos[b]]
        for i in range(6):
            kJH[a, i] = Jf[tpos[a], i]
        for b in range(nq):
            kJH[a, 6 + b] = H[tpos[a], qpos[b]]
    if not _lu_solve(A, kJH, prow):
        return False
    B[:, :] = 0.0
    for a in range(nth):
        for i in range(6):
            v = Jf[tpos[a], i]
            for j in range(6 + nq):
                B[i, j] += v * kJH[a, j]
        for b in range(nq):
            v = H[qpos[b], tpos[a]]
            for j in range(6 + nq):
                B[6 + b, j] += v * kJH[a, j]
    for b in range(nq):
        for i in range(6):
            B[i, 6 + b] += Jf[qpos[b], i]
            B[6 + b, i] += Jf[qpos[b], i]
        for c in range(nq):
            B[6 + b, 6 + c] += H[qpos[b], qpos[c]]
    rhs[:, :] = 0.0
    for i in range(6):
        rhs[i, i] = 1.0
    if not _lu_solve(B, rhs, prow):
        return False
    for i in range(6):
        for j in range(6):
            K[i, j] = rhs[i, j] * D[i] * D[j]
    return True


@_inline
def _internal_stability(Ksn, H, Jf, Sf, Jr, perm, G6, SG, Mz, Lz):
    """Internal stability at one posture (nf > 6): the Cholesky pivot ratio of Z^T sym(K - H) Z
    over the motions Z that keep the tool frame, Z from pivoted Gaussian elimination of J
    (:func:`_reduced_hessian`). Returns (False, nan) where J has no 6 good pivots."""
    nf = Sf.shape[0]
    nz = Mz.shape[0]
    for f in range(nf):
        for g in range(nf):
            Sf[f, g] = Ksn[f, g] - 0.5 * (H[f, g] + H[g, f])   # sym(K - H)
        for i in range(6):
            Jr[i, f] = Jf[f, i]
    if not _reduced_hessian(Jr, Sf, perm, G6, SG, Mz):
        return False, np.nan
    for a in range(nz):
        for b in range(a):
            v = 0.5 * (Mz[a, b] + Mz[b, a])
            Mz[a, b] = v
            Mz[b, a] = v
    return True, _cholesky(Mz, Lz, 0.0)


@_jit
def loaded_stiffness(axes, consts, moves, top, tvar, tcoef, free, fpos, fop, tpos, qpos, col, D,
                     Kfs, X, W, internal, K_out, internal_out, fail_out):
    """Loaded stiffness K_i^F of one chain by eq. (21) and its internal stability, per posture:
    as :func:`pkmstiff.loaded.chain_loaded_stiffness` and
    :func:`pkmstiff.loaded.chain_internal_stability` (the latter with another basis of the
    motions that keep the tool frame, :func:`_reduced_hessian`: the same sign, another value).

    tpos, qpos : positions of the springs and passive joints among the free variables;
    Kfs (1 or N, nf, nf) scaled spring stiffness; X (N, n_vars), W (N, 6) the equilibrium.
    K_out (N, 6, 6) unscaled; internal_out (N,) Cholesky pivot ratio (+inf if nf <= 6);
    fail_out (N,): a matrix of eq. 21 was exactly singular, or J has no 6 well-conditioned pivot
    columns for the basis of the internal motions: the numpy path (least squares, an orthonormal
    basis) must redo these postures. ``internal`` (an int) 1: both; 0 (the platform Newton's
    tangent of the direct problem): the internal stability is skipped but for its pivot test
    (internal_out left as it is; K_out and fail_out the same). One kernel for both: a second one
    would cost ~10 s of compilation for nothing.
    """
    n_ops, nv, nf = axes.shape[0], X.shape[1], free.shape[0]
    nth, nq = tpos.shape[0], qpos.shape[0]
    s, CS, SN, org, ax, R, p, Jops, Jv = _kinematics_scratch(n_ops, nv)
    G, U, Fw, JT, Gv, H = _hessian_scratch(n_ops, nf)
    Jf = np.empty((nf, 6))            # scaled J over the free variables, one row per variable
    A = np.empty((nth, nth))
    kJH = np.empty((nth, 6 + nq))
    B = np.empty((6 + nq, 6 + nq))
    rhs = np.empty((6 + nq, 6))
    prow = np.empty(max(nth, 6 + nq))
    nz = max(nf - 6, 1)
    Jr = np.empty((6, nf))
    Sf = np.empty((nf, nf))
    perm = np.empty(nf, dtype=np.int64)
    G6 = np.empty((6, nz))
    SG = np.empty((6, nz))
    Mz = np.empty((nz, nz))
    Lz = np.empty((nz, nz))
    cf = np.empty(nf)
    for f in range(nf):
        cf[f] = col[free[f]]
    _stiffness_postures(axes, consts, moves, top, tvar, tcoef, free, fpos, fop, tpos, qpos, D,
                        Kfs, X, W, K_out, internal_out, fail_out, internal, s, CS, SN, org, ax, R,
                        p, Jops, Jv, G, U, Fw, JT, Gv, H, Jf, A, kJH, B, rhs, prow, Jr, Sf, perm,
                        G6, SG, Mz, Lz, cf)


@_loop
def _stiffness_postures(axes, consts, moves, top, tvar, tcoef, free, fpos, fop, tpos, qpos, D,
                        Kfs, X, W, K_out, internal_out, fail_out, internal, s, CS, SN, org, ax, R,
                        p, Jops, Jv, G, U, Fw, JT, Gv, H, Jf, A, kJH, B, rhs, prow, Jr, Sf, perm,
                        G6, SG, Mz, Lz, cf):
    """The posture loop of :func:`loaded_stiffness` (its arguments, then its scratch arrays)."""
    N = X.shape[0]
    nf = free.shape[0]
    for n in range(N):
        x = X[n]
        w = W[n]
        Ksn = Kfs[0] if Kfs.shape[0] == 1 else Kfs[n]
        fail_out[n] = False
        _trig(axes, top, tvar, tcoef, x, s, CS, SN)
        _jacobian(axes, consts, moves, top, tvar, tcoef, x, s, CS, SN, 0, org, ax, R, p, Jops, Jv)
        _hessian(Jops, w, top, tvar, tcoef, fpos, fop, G, U, Fw, JT, Gv, H)
        for f in range(nf):
            for g in range(nf):
                H[f, g] *= cf[f] * cf[g]
            for i in range(6):
                Jf[f, i] = Jv[free[f], i] * D[i] * cf[f]
        if not _eq21(Ksn, H, Jf, tpos, qpos, D, A, kJH, B, rhs, prow, K_out[n]):
            fail_out[n] = True
            continue
        if nf > 6 and internal == 0:
            # the pivot test of the internal stability alone: a posture without 6 good pivots
            # goes to the numpy path as with it (its K from there: the same results)
            for f in range(nf):
                for i in range(6):
                    Jr[i, f] = Jf[f, i]
            if not _pivot_columns(Jr, perm) > PIVOT_TOL:
                fail_out[n] = True
            continue
        if nf <= 6:
            internal_out[n] = np.inf
            continue
        ok, internal_out[n] = _internal_stability(Ksn, H, Jf, Sf, Jr, perm, G6, SG, Mz, Lz)
        if not ok:
            fail_out[n] = True   # J without 6 well-conditioned pivots: the numpy path (QR basis)


