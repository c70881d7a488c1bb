"""The loaded mode's linear systems of one chain by a sweep along the chain (numba), in time
linear in the number of springs: the Newton step of the dual problem and eq. (21).

Both solve, in the scaled coordinates of :mod:`pkmstiff._backends._nb_loaded`,

    J dx = e,    (H - K) dx + J^T dW = -r

over the free variables (passive joints and springs) for a chain whose every free variable
drives one op with coefficient 1 (``fop``), in op order. The load Hessian is never formed: with
the op twists ``xi_k = (l_k, w_k)`` at the tool point, ``U_k = l_k x f + w_k x m`` and
``F_k = f x w_k`` (:func:`_nb_loaded._op_terms`), row k of ``H y`` (``y`` the unscaled variable
increments) is ``U_k . Om_k + F_k . La_k`` with the prefix and suffix sums
``Om_k = sum_{j<k} w_j y_j`` and ``La_k = sum_{j>=k} l_j y_j = e_lin - Pi_k``,
``Pi_k = sum_{j<k} l_j y_j`` (the pose equation gives the total). Sweeping from the base, every
quantity is kept as an affine function of the global unknowns ``g = (dW, dq)`` (the wrench and
the passive joints: a passive joint's equation has no stiffness of its own, so it cannot be
solved where it sits) and of the right-hand side; each spring block's 1 or 6 equations are solved
for its deflections on the spot (a 6x6 matrix, ``-K_b`` plus the load terms among its own ops).
At the tool, the pose equations and the passive joints' equations (6 + n_passive) give ``g``.
For 16 segments of two links this is ~50 kflop a step instead of ~5 Mflop for the dense system.
"""

from __future__ import annotations

import numba
import numpy as np

from ._nb_core import _jacobian, _kinematics_scratch, _trig
from ._nb_loaded import _newton_residuals, _op_terms

_jit = numba.njit(cache=True, nogil=True, error_model="numpy")
_loop = numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False)
#: the sweep replaces the dense solves of a chain with more free variables than this (a chain
#: with one 6-dof spring per link has ~17: those keep the dense solves, and their bits)
SWEEP_MIN_FREE = 24

#: a spring block's pivot below this fraction of its largest entry: the sweep declines (the
#: dense solve handles the step); a spring's own stiffness dominates these blocks by far
SWEEP_PIVOT_TOL = 1e-12


@_loop
def _block_solve(Mb, Rb, s, m, prow):
    """Solve Mb[:s, :s] X = Rb[:s, :m] in place (Gaussian elimination, partial pivoting, on the
    block equilibrated by its diagonal, so that a spring 1e30 times stiffer in one direction than
    in another is no obstacle); False where a pivot is below SWEEP_PIVOT_TOL of the equilibrated
    block's largest entry. prow (>= s,) holds the scales."""
    for i in range(s):
        a = abs(Mb[i, i])
        prow[i] = 1.0 / np.sqrt(a) if a > 0.0 and np.isfinite(a) else 1.0
    for i in range(s):
        for j in range(s):
            Mb[i, j] *= prow[i] * prow[j]
        for j in range(m):
            Rb[i, j] *= prow[i]
    if not _gauss(Mb, Rb, s, m, SWEEP_PIVOT_TOL):
        return False
    for i in range(s):
        for j in range(m):
            Rb[i, j] *= prow[i]
    return True


@_loop
def _gauss(Mb, Rb, s, m, tol):
    """Gaussian elimination with partial pivoting of Mb[:s, :s] X = Rb[:s, :m] in place; False
    where a pivot is not above ``tol`` times the largest entry (``tol`` 0: exactly zero or NaN)."""
    big = 0.0
    for i in range(s):
        for j in range(s):
            big = max(big, abs(Mb[i, j]))
    for c in range(s):
        piv, best = c, abs(Mb[c, c])
        for i in range(c + 1, s):
            if abs(Mb[i, c]) > best:
                piv, best = i, abs(Mb[i, c])
        if not best > tol * big:
            return False
        if piv != c:
            for j in range(s):
                Mb[c, j], Mb[piv, j] = Mb[piv, j], Mb[c, j]
            for j in range(m):
                Rb[c, j], Rb[piv, j] = Rb[piv, j], Rb[c, j]
        inv = 1.0 / Mb[c, c]
        for i in range(c + 1, s):
            f = Mb[i, c] * inv
            if f != 0.0:
                for j in range(c + 1, s):
                    Mb[i, j] -= f * Mb[c, j]
                for j in range(m):
                    Rb[i, j] -= f * Rb[c, j]
    for i in range(s - 1, -1, -1):
        inv = 1.0 / Mb[i, i]
        for j in range(m):
            Rb[i, j] *= inv
        for k in range(i):
            f = Mb[k, i]
            if f != 0.0:
                for j in range(m):
                    Rb[k, j] -= f * Rb[i, j]
    return True


@_loop
def sweep(Jops, U, Fw, fop, ustart, upass, cf, D, Ksn, e, r, newton, Om, Pi, El, Ea, F, Xs, Mb,
          Rb, Fm, Fr, prow):
    """The sweep (module docstring) at one posture. ``newton``: the Newton step, right-hand side
    (e, r), one constant column; else eq. (21): r = 0 and e the 6 unit twists (6 columns).

    Jops (n_ops, 6) unscaled op twists at the tool; U, Fw (n_ops, 3) their load terms; fop (nf,)
    each free variable's op (increasing); ustart (nu + 1,) the units (spring blocks of 1 or 6
    free variables, passive joints of 1) as ranges of free variables, upass (nu,) 1 for a passive
    unit; cf (nf,) column scales; D (6,) row scales; Ksn (nf, nf) scaled spring stiffness. On
    success Fr[:ng, :c] holds g = (dW, dq) (scaled) per column and Xs[:nf, :ng + c] the free
    variables' increments (scaled) as affine functions of (g, column); returns False where a
    block pivot fails. Scratch: Om, Pi, El, Ea (3, ng + 6), F (ng, ng + 6), Xs (nf, ng + 6),
    Mb (6, 6), Rb (6, ng + 6), Fm (ng, ng), Fr (ng, 6), prow (ng,)."""
    nu = upass.shape[0]
    n_p = 0
    for u in range(nu):
        n_p += upass[u]
    ng = 6 + n_p
    c = 1 if newton else 6
    m = ng + c
    for i in range(3):
        for j in range(m):
            Om[i, j] = 0.0
            Pi[i, j] = 0.0
            El[i, j] = 0.0
            Ea[i, j] = 0.0
        if newton:
            El[i, ng] = e[i] / D[i]
            Ea[i, ng] = e[3 + i] / D[3 + i]
        else:
            El[i, ng + i] = 1.0 / D[i]
            Ea[i, ng + 3 + i] = 1.0 / D[3 + i]
    p = 0
    for u in range(nu):
        a0, a1 = ustart[u], ustart[u + 1]
        s = a1 - a0
        # the rows' right-hand sides (affine): -r - Jr^T dW - c_a (U . Om + F . (El - Pi))
        for i in range(s):
            a = a0 + i
            k = fop[a]
            ca = cf[a]
            for j in range(m):
                acc = 0.0
                for q in range(3):
                    acc += U[k, q] * Om[q, j] + Fw[k, q] * (El[q, j] - Pi[q, j])
                Rb[i, j] = -ca * acc
            for q in range(6):
                Rb[i, q] -= Jops[k, q] * D[q] * ca
            if newton:
                Rb[i, ng] -= r[a]
        if upass[u] == 1:
            # a passive joint: its increment is the global 6 + p; its equation a final row
            a = a0
            for j in range(m):
                F[6 + p, j] = -Rb[0, j]
                Xs[a, j] = 0.0
            Xs[a, 6 + p] = 1.0
            p += 1
        else:
            for i in range(s):
                ai = a0 + i
                ki = fop[ai]
                for mm in range(s):
                    am = a0 + mm
                    v = -Ksn[ai, am]
                    if mm < i:
                        km = fop[am]
                        h = 0.0
                        for q in range(3):
                            h += U[ki, q] * Jops[km, 3 + q] - Fw[ki, q] * Jops[km, q]
                        v += cf[ai] * cf[am] * h
                    Mb[i, mm] = v
            if not _block_solve(Mb, Rb, s, m, prow):
                return False
            for i in range(s):
                for j in range(m):
                    Xs[a0 + i, j] = Rb[i, j]
        # the sums move past this unit: Om += w y, Pi += l y (y = c_a x_a, affine)
        for i in range(s):
            a = a0 + i
            k = fop[a]
            ca = cf[a]
            for q in range(3):
                wq, lq = Jops[k, 3 + q] * ca, Jops[k, q] * ca
                for j in range(m):
                    Om[q, j] += wq * Xs[a, j]
                    Pi[q, j] += lq * Xs[a, j]
    # the tool: Pi = El, Om = Ea (the pose), and the passive rows: F g + F_const = 0
    for q in range(3):
        for j in range(m):
            F[q, j] = Pi[q, j] - El[q, j]
            F[3 + q, j] = Om[q, j] - Ea[q, j]
    for i in range(ng):
        for j in range(ng):
            Fm[i, j] = F[i, j]
        for j in range(c):
            Fr[i, j] = -F[i, ng + j]
    return _gauss(Fm, Fr, ng, c, 0.0)  # singular only where the dense system is


@_loop
def sweep_increments(Xs, Fr, nf, ng, column, dx):
    """The free variables' increments (scaled) of one column of the sweep's solution:
    dx[a] = Xs[a, :ng] . g + Xs[a, ng + column], g = Fr[:ng, column]."""
    for a in range(nf):
        acc = Xs[a, ng + column]
        for j in range(ng):
            acc += Xs[a, j] * Fr[j, column]
        dx[a] = acc


def sweep_units(chain):
    """(ustart, upass) of :func:`sweep` for ``chain``, or None where the sweep does not apply
    (a free variable driving several ops or not in op order: the dense solves then). Kept in the
    chain's kernel cache."""
    cache = chain.kernel_cache
    if "sweep_units" in cache:
        return cache["sweep_units"]
    from ._nb_loaded import chain_layout

    free, fpos, tpos, qpos, fop = chain_layout(chain)
    units = None
    if len(fop) == len(free) and np.all(np.diff(fop) > 0):
        owner = np.full(len(free), -1, dtype=np.int64)
        for b, block in enumerate(chain.springs):
            owner[fpos[chain.theta[list(block.theta)]]] = b
        starts, passive = [0], []
        for a in range(len(free)):
            if a > 0 and (owner[a] < 0 or owner[a] != owner[a - 1]):
                starts.append(a)
            if a == starts[-1]:
                passive.append(1 if owner[a] < 0 else 0)
        starts.append(len(free))
        sizes = np.diff(starts)
        if np.all((sizes == 1) | ((sizes <= 6) & (np.array(passive) == 0))):
            units = (np.array(starts, dtype=np.int64), np.array(passive, dtype=np.int64))
    cache["sweep_units"] = units
    return units


@_jit
def _sweep_scratch(nf, ng):
    """The sweep's scratch arrays (:func:`sweep`) for nf free variables and ng globals."""
    m = ng + 6
    return (np.empty((3, m)), np.empty((3, m)), np.empty((3, m)), np.empty((3, m)),
            np.empty((ng, m)), np.empty((nf, m)), np.empty((6, 6)), np.empty((6, m)),
            np.empty((ng, ng)), np.empty((ng, 6)), np.empty(max(ng, 6)))


@_jit
def sweep_newton_equilibrium(axes, consts, moves, top, tvar, tcoef, free, fpos, fop, col, D, KfT,
                             kptr, kcol, Kfs, kref, ustart, upass, X, W, TP, TR, tol, max_iter,
                             min_iter, it_out, res_out, conv_out, singular_out):
    """:func:`pkmstiff._backends._nb_loaded.newton_equilibrium` with each Newton step by the
    sweep (:func:`sweep`): the same residuals, tolerances and outputs; a posture whose sweep
    declines is marked in singular_out (the caller redoes it by the dense numpy path)."""
    n_ops, nv, nf = axes.shape[0], X.shape[1], free.shape[0]
    s, CS, SN, org, ax, R, p, Jops, Jv = _kinematics_scratch(n_ops, nv)
    U = np.empty((n_ops, 3))
    Fw = np.empty((n_ops, 3))
    E = np.empty((3, 3))
    e = np.empty(6)
    r = np.empty(nf)
    dx = np.empty(nf)
    ng = 6
    for u in range(upass.shape[0]):
        ng += upass[u]
    Om, Pi, El, Ea, F, Xs, Mb, Rb, Fm, Fr, prow = _sweep_scratch(nf, ng)
    cf = np.empty(nf)
    for f in range(nf):
        cf[f] = col[free[f]]
    _sweep_newton_postures(axes, consts, moves, top, tvar, tcoef, free, fop, D, KfT, kptr, kcol,
                           Kfs, kref, ustart, upass, X, W, TP, TR, tol, max_iter, min_iter,
                           it_out, res_out, conv_out, singular_out, s, CS, SN, org, ax, R, p,
                           Jops, Jv, U, Fw, E, e, r, dx, Om, Pi, El, Ea, F, Xs, Mb, Rb, Fm, Fr,
                           prow, cf, ng)


@_loop
def _sweep_newton_postures(axes, consts, moves, top, tvar, tcoef, free, fop, D, KfT, kptr, kcol,
                           Kfs, kref, ustart, upass, X, W, TP, TR, tol, max_iter, min_iter,
                           it_out, res_out, conv_out, singular_out, s, CS, SN, org, ax, R, p,
                           Jops, Jv, U, Fw, E, e, r, dx, Om, Pi, El, Ea, F, Xs, Mb, Rb, Fm, Fr,
                           prow, cf, ng):
    """The posture loop of :func:`sweep_newton_equilibrium` (the loop of
    :func:`_nb_loaded._newton_postures` with the sweep's step)."""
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
            _op_terms(Jops, w, U, Fw)
            if not sweep(Jops, U, Fw, fop, ustart, upass, cf, D, Ksn, e, r, True, Om, Pi, El, Ea,
                         F, Xs, Mb, Rb, Fm, Fr, prow):
                singular_out[n] = True
                break
            sweep_increments(Xs, Fr, nf, ng, 0, dx)
            for f in range(nf):
                x[free[f]] += dx[f] * cf[f]
            for i in range(6):
                w[i] += Fr[i, 0] * D[i]


@_jit
def sweep_loaded_stiffness(axes, consts, moves, top, tvar, tcoef, free, fop, col, D, Kfs,
                           ustart, upass, X, W, internal, K_out, internal_out, fail_out):
    """The loaded stiffness K_i^F (eq. 21) of one chain by the sweep (:func:`sweep`, right-hand
    sides the 6 unit twists), per posture, unscaled into K_out (N, 6, 6), and with ``internal``
    its internal stability (:func:`sweep_internal_stability`) into internal_out (N,); fail_out
    (N,) where either declines (the caller computes these by the dense path)."""
    n_ops, nv, nf = axes.shape[0], X.shape[1], free.shape[0]
    s, CS, SN, org, ax, R, p, Jops, Jv = _kinematics_scratch(n_ops, nv)
    U = np.empty((n_ops, 3))
    Fw = np.empty((n_ops, 3))
    e = np.zeros(6)
    r = np.zeros(nf)
    ng = 6
    for u in range(upass.shape[0]):
        ng += upass[u]
    Om, Pi, El, Ea, F, Xs, Mb, Rb, Fm, Fr, prow = _sweep_scratch(nf, ng)
    nq, nr = ng - 6, ng
    stab = (np.empty((6, 6)), np.empty((6, 6)), np.empty((6, 6)), np.empty((6, 6)),
            np.empty((6, 6)), np.empty(6), np.empty(6), np.empty((6, 6 + nr)), np.empty((6, nr)),
            np.empty((6, nr)), np.empty((nr, nr)), np.empty((nr, nr)), np.empty((6, max(nq, 1))),
            np.empty((6, max(nq, 1))))
    cf = np.empty(nf)
    for f in range(nf):
        cf[f] = col[free[f]]
    _sweep_stiffness_postures(axes, consts, moves, top, tvar, tcoef, fop, D, Kfs, ustart, upass,
                              X, W, internal, K_out, internal_out, fail_out, s, CS, SN, org, ax,
                              R, p, Jops, Jv, U, Fw, e, r, Om, Pi, El, Ea, F, Xs, Mb, Rb, Fm, Fr,
                              prow, cf, *stab)


@_loop
def _sweep_stiffness_postures(axes, consts, moves, top, tvar, tcoef, fop, D, Kfs, ustart, upass,
                              X, W, internal, K_out, internal_out, fail_out, s, CS, SN, org, ax,
                              R, p, Jops, Jv, U, Fw, e, r, Om, Pi, El, Ea, F, Xs, Mb, Rb, Fm, Fr,
                              prow, cf, M, Pb, Qb, Qt, Dm, dv, sv, Wb, Zb, V, RSR, T, Pq, qq):
    """The posture loop of :func:`sweep_loaded_stiffness`."""
    N = X.shape[0]
    for n in range(N):
        x = X[n]
        Ksn = Kfs[0] if Kfs.shape[0] == 1 else Kfs[n]
        _trig(axes, top, tvar, tcoef, x, s, CS, SN)
        _jacobian(axes, consts, moves, top, tvar, tcoef, x, s, CS, SN, 0, org, ax, R, p, Jops, Jv)
        _op_terms(Jops, W[n], U, Fw)
        ok = sweep(Jops, U, Fw, fop, ustart, upass, cf, D, Ksn, e, r, False, Om, Pi, El, Ea, F,
                   Xs, Mb, Rb, Fm, Fr, prow)
        fail_out[n] = not ok
        if ok:
            for i in range(6):
                for j in range(6):
                    K_out[n, i, j] = Fr[i, j] * D[i] * D[j]
        if ok and internal:
            ok, internal_out[n] = sweep_internal_stability(
                Jops, U, Fw, fop, ustart, upass, cf, D, Ksn, M, Pb, Qb, Qt, Dm, dv, sv, Wb, Zb, V,
                RSR, T, Pq, qq)
            fail_out[n] = not ok


# -- internal stability in linear time ---------------------------------------------------------
# The chain is internally stable where Z^T S Z is positive definite, S = sym(K - H) over the free
# variables and Z the motions that keep the tool frame (null space of J). With the springs theta
# and the passive joints q, the bordered matrix B = [[S, J^T], [J, 0]] has the inertia of
# Z^T S Z plus (6 positive, 6 negative), and (Haynsworth) the inertia of S_thth plus that of
# T = [[S_qq, J_q^T], [J_q, 0]] - R^T S_thth^-1 R,  R = [S_thq, J_th^T]:
#     negatives(Z^T S Z) = negatives(S_thth) + negatives(T) - 6.
# sym(H) is block semiseparable in op order: for an op b before an op a,
# sym(H)_ab = -P_a . q_b with P_a = -c_a (U_a, l_a), q_b = c_b (w_b, F_b) / 2 (the generators of
# the sweep), so S_thth has a block LDL^T in linear time: eliminating the spring blocks in order
# leaves the generators q~ = q - M P with M = sum q~ D^-1 q~^T (6 x 6), each block's pivot
# D = S_bb - P_b^T M P_b (Sylvester: the pivots' inertia is S_thth's); R^T S_thth^-1 R follows by
# the same recursion (forward substitution with an accumulated 6 x (n_q + 6) V).


@_loop
def _generators(Jops, U, Fw, k, ca, P, q, col):
    """The generators P (6,) and q (6,) of op k with column scale ca into column ``col``."""
    for i in range(3):
        P[i, col] = -ca * U[k, i]
        P[3 + i, col] = -ca * Jops[k, i]
        q[i, col] = 0.5 * ca * Jops[k, 3 + i]
        q[3 + i, col] = 0.5 * ca * Fw[k, i]


@_loop
def _ldl(Dm, s, d, sv):
    """In place LDL^T (no pivoting) of the symmetric Dm[:s, :s] equilibrated by its diagonal
    (scales in sv (s,); a congruence: the pivots' signs are Dm's): unit lower L below the
    diagonal, the pivots in d (s,). False where a pivot is below SWEEP_PIVOT_TOL of the
    largest entry."""
    for i in range(s):
        a = abs(Dm[i, i])
        sv[i] = 1.0 / np.sqrt(a) if a > 0.0 and np.isfinite(a) else 1.0
    for i in range(s):
        for j in range(s):
            Dm[i, j] *= sv[i] * sv[j]
    big = 0.0
    for i in range(s):
        for j in range(s):
            big = max(big, abs(Dm[i, j]))
    for j in range(s):
        acc = Dm[j, j]
        for k in range(j):
            acc -= Dm[j, k] * Dm[j, k] * d[k]
        d[j] = acc
        if not abs(acc) > SWEEP_PIVOT_TOL * big:
            return False
        for i in range(j + 1, s):
            acc = Dm[i, j]
            for k in range(j):
                acc -= Dm[i, k] * Dm[j, k] * d[k]
            Dm[i, j] = acc / d[j]
    return True


@_loop
def _ldl_solve(Dm, d, sv, s, B, ncol):
    """B[:s, :ncol] <- D^-1 B with D = S^-1 L diag(d) L^T S^-1 from :func:`_ldl` (S = diag(sv))."""
    for j in range(ncol):
        for i in range(s):
            B[i, j] *= sv[i]
        for i in range(s):
            acc = B[i, j]
            for k in range(i):
                acc -= Dm[i, k] * B[k, j]
            B[i, j] = acc
        for i in range(s):
            B[i, j] /= d[i]
        for i in range(s - 1, -1, -1):
            acc = B[i, j]
            for k in range(i + 1, s):
                acc -= Dm[k, i] * B[k, j]
            B[i, j] = acc
        for i in range(s):
            B[i, j] *= sv[i]


#: Bunch and Kaufman's pivoting threshold, (1 + sqrt(17)) / 8: it bounds the growth of the
#: entries of the symmetric indefinite LDL^T (Golub and Van Loan, 4.4.4)
_BK_ALPHA = (1.0 + np.sqrt(17.0)) / 8.0


@_loop
def _swap_symmetric(T, n, i, j):
    """Rows and columns i and j of the symmetric T[:n, :n] exchanged, in place."""
    for k in range(n):
        T[i, k], T[j, k] = T[j, k], T[i, k]
    for k in range(n):
        T[k, i], T[k, j] = T[k, j], T[k, i]


@_loop
def _ldl_inertia(T, n):
    """The number of negative eigenvalues of the symmetric T[:n, :n] (destroyed) by its
    symmetric indefinite factorization P T P^T = L D L^T with Bunch and Kaufman's partial
    pivoting (1 x 1 and 2 x 2 pivots; Sylvester: D has T's inertia), and the smallest |eigenvalue|
    of D's blocks over the largest; (-1, 0) where a pivot is exactly zero (T singular)."""
    neg, lo, hi = 0, np.inf, 0.0
    k = 0
    while k < n:
        colmax, r = 0.0, k
        for i in range(k + 1, n):
            if abs(T[i, k]) > colmax:
                colmax, r = abs(T[i, k]), i
        akk = abs(T[k, k])
        size = 1
        if akk < _BK_ALPHA * colmax:
            rowmax = 0.0
            for j in range(k, n):
                if j != r:
                    rowmax = max(rowmax, abs(T[r, j]))
            if akk * rowmax >= _BK_ALPHA * colmax * colmax:
                pass
            elif abs(T[r, r]) >= _BK_ALPHA * rowmax:
                _swap_symmetric(T, n, k, r)
            else:
                _swap_symmetric(T, n, k + 1, r)
                size = 2
        if size == 1:
            d = T[k, k]
            if d == 0.0:
                return -1, 0.0
            if d < 0.0:
                neg += 1
            lo, hi = min(lo, abs(d)), max(hi, abs(d))
            for i in range(k + 1, n):
                f = T[i, k] / d
                for j in range(k + 1, n):
                    T[i, j] -= f * T[k, j]
            k += 1
            continue
        a, b, c = T[k, k], T[k + 1, k], T[k + 1, k + 1]
        det = a * c - b * b
        if det == 0.0:
            return -1, 0.0
        half, root = 0.5 * (a + c), np.sqrt(0.25 * (a - c) * (a - c) + b * b)
        for lam in (half - root, half + root):
            if lam < 0.0:
                neg += 1
            lo, hi = min(lo, abs(lam)), max(hi, abs(lam))
        for i in range(k + 2, n):   # the trailing block less [T_ik T_ik+1] E^-1 [T_kj; T_k+1j]
            u = (c * T[i, k] - b * T[i, k + 1]) / det
            v = (a * T[i, k + 1] - b * T[i, k]) / det
            for j in range(k + 2, n):
                T[i, j] -= u * T[k, j] + v * T[k + 1, j]
        k += 2
    return neg, (lo / hi if hi > 0.0 else 0.0)


@_loop
def sweep_internal_stability(Jops, U, Fw, fop, ustart, upass, cf, D, Ksn, M, Pb, Qb, Qt, Dm, dv,
                             sv, Wb, Zb, V, RSR, T, Pq, qq):
    """Internal stability of one chain at one posture in linear time (the comment above): returns
    (ok, value), value > 0 exactly where Z^T sym(K - H) Z is positive definite (the smallest
    |pivot| or |eigenvalue| ratio met, or minus the number of unstable directions); ok False
    where a block pivot is too small to decide (the dense test then). Scratch: M (6, 6),
    Pb, Qb, Qt, Dm (6, 6), dv, sv (6,), Wb (6, 6 + nr), Zb (6, nr), V (6, nr), RSR (nr, nr), T (nr, nr),
    Pq, qq (6, n_passive); nr = n_passive + 6."""
    nu = upass.shape[0]
    nq = 0
    for u in range(nu):
        nq += upass[u]
    nr = nq + 6
    for i in range(6):
        for j in range(6):
            M[i, j] = 0.0
        for j in range(nr):
            V[i, j] = 0.0
    for i in range(nr):
        for j in range(nr):
            RSR[i, j] = 0.0
    c = 0   # the passive joints' generators, in op order
    for u in range(nu):
        if upass[u] == 1:
            a = ustart[u]
            _generators(Jops, U, Fw, fop[a], cf[a], Pq, qq, c)
            c += 1
    negatives, value = 0, np.inf
    for u in range(nu):
        if upass[u] == 1:
            continue
        a0, a1 = ustart[u], ustart[u + 1]
        s = a1 - a0
        for i in range(s):
            _generators(Jops, U, Fw, fop[a0 + i], cf[a0 + i], Pb, Qb, i)
        # the block: S_bb - P^T M P, and q~ = q - M P; M P once per block, in Wb[:, :6] (free
        # until the block's solve below; the same sums in the same order as per entry)
        for m in range(s):
            for t in range(6):
                mp = 0.0
                for r in range(6):
                    mp += M[t, r] * Pb[r, m]
                Wb[t, m] = mp
        for i in range(s):
            ki = fop[a0 + i]
            for m in range(i + 1):
                if m == i:
                    h = 0.0
                    for t in range(3):
                        h += Jops[ki, t] * Fw[ki, t]
                    v = Ksn[a0 + i, a0 + i] - cf[a0 + i] * cf[a0 + i] * h
                else:
                    v = Ksn[a0 + i, a0 + m]
                    for t in range(6):
                        v += Pb[t, i] * Qb[t, m]
                for t in range(6):
                    v -= Pb[t, i] * Wb[t, m]
                Dm[i, m] = v
                Dm[m, i] = v
        for i in range(s):
            for t in range(6):
                Qt[t, i] = Qb[t, i] - Wb[t, i]
        # the block's rows of R: S(theta, q) (the later op's P with the earlier op's q) and J^T
        c = 0
        for uu in range(nu):
            if upass[uu] == 1:
                kc = fop[ustart[uu]]
                for i in range(s):
                    v = 0.0
                    if kc < fop[a0 + i]:
                        for t in range(6):
                            v += Pb[t, i] * qq[t, c]
                    else:
                        for t in range(6):
                            v += Pq[t, c] * Qb[t, i]
                    Zb[i, c] = v
                c += 1
        for i in range(s):
            k = fop[a0 + i]
            for j in range(6):
                Zb[i, nq + j] = Jops[k, j] * D[j] * cf[a0 + i]
            for j in range(nr):   # z = R - P^T V
                acc = 0.0
                for t in range(6):
                    acc += Pb[t, i] * V[t, j]
                Zb[i, j] -= acc
        if not _ldl(Dm, s, dv, sv):
            return False, np.nan
        big = 0.0
        for i in range(s):
            big = max(big, abs(dv[i]))
        for i in range(s):
            if dv[i] < 0.0:
                negatives += 1
            value = min(value, abs(dv[i]) / big)
        # Wb = D^-1 [q~^T | z]: then M += q~ D^-1 q~^T, V += q~ D^-1 z, RSR += z^T D^-1 z
        for i in range(s):
            for t in range(6):
                Wb[i, t] = Qt[t, i]
            for j in range(nr):
                Wb[i, 6 + j] = Zb[i, j]
        _ldl_solve(Dm, dv, sv, s, Wb, 6 + nr)
        for t in range(6):
            for r in range(6):
                acc = 0.0
                for i in range(s):
                    acc += Qt[t, i] * Wb[i, r]
                M[t, r] += acc
            for j in range(nr):
                acc = 0.0
                for i in range(s):
                    acc += Qt[t, i] * Wb[i, 6 + j]
                V[t, j] += acc
        for i2 in range(nr):
            for j in range(nr):
                acc = 0.0
                for i in range(s):
                    acc += Zb[i, i2] * Wb[i, 6 + j]
                RSR[i2, j] += acc
    # T = [[S_qq, J_q^T], [J_q, 0]] - R^T S_thth^-1 R
    for i in range(nr):
        for j in range(nr):
            T[i, j] = -RSR[i, j]
    c = 0
    for u in range(nu):
        if upass[u] == 1:
            a = ustart[u]
            k = fop[a]
            h = 0.0
            for t in range(3):
                h += Jops[k, t] * Fw[k, t]
            T[c, c] -= cf[a] * cf[a] * h
            for d2 in range(c):   # an earlier passive joint d2: P_c . q_d2
                v = 0.0
                for t in range(6):
                    v += Pq[t, c] * qq[t, d2]
                T[c, d2] += v
                T[d2, c] += v
            for j in range(6):
                v = Jops[k, j] * D[j] * cf[a]
                T[c, nq + j] += v
                T[nq + j, c] += v
            c += 1
    for i in range(nr):
        for j in range(i):
            v = 0.5 * (T[i, j] + T[j, i])
            T[i, j] = v
            T[j, i] = v
    neg_T, ratio = _ldl_inertia(T, nr)
    if neg_T < 0:
        return False, np.nan
    unstable = negatives + neg_T - 6
    if unstable < 0:
        return False, np.nan
    if unstable > 0:
        return True, -float(unstable)
    return True, min(value, ratio)
