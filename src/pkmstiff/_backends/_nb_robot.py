"""Robot-level compiled kernels (numba): every chain of a robot in one call; called only by
:mod:`pkmstiff._backends.numba`.

For one posture the per-chain kernels of :mod:`pkmstiff._backends._nb_kernels` spend more time
being called than computing: a call into compiled code costs about 0.1 us per array argument, and
the per-chain path makes a dozen numpy calls per chain around each. These kernels take the whole
robot as two flat arrays (:func:`pack`: every chain's kernel pack, index arrays, scalings and
spring factors side by side) and run each chain's steps on its slices, with the building blocks
of the per-chain kernels (:func:`_nb_kernels._ik_residual`, :func:`_nb_kernels._lm_step`,
:func:`_nb_core._jacobian`, :func:`_nb_kernels._spring_rows`, ...) in the same order, so that the
arithmetic is exactly theirs: a posture computed here equals, bit for bit, the same posture
computed by the batched path (tests/test_single_posture.py checks it on every example robot).

The variables of N postures are one array X (N, n_vars total), chain c's in the columns
``offsets[c, VARS]:offsets[c + 1, VARS]``.

Layout of the two arrays (:func:`pack` builds them from :class:`pkmstiff.robotpack.RobotPack`):
``I`` (int64): I[0] the number of chains, I[1:2 + NI] the bounds of the NI integer sections,
I[2 + NI:3 + NI + NF] the bounds of the NF float sections in ``F`` (float64); the sections are
named by the ``I_*`` and ``F_*`` constants below. ``offsets`` (n_chain + 1, N_COLUMNS) holds the
cumulative starts of each chain's entries per kind (the ``*`` column constants).
"""

from __future__ import annotations

from math import isfinite, sqrt

import numba
import numpy as np

from .._numerics import (BASIS_PIVOT_TOL, FAST_PIVOT_TOL, LM_GROW, LM_LAMBDA0, LM_LAMBDA_MAX,
                         LM_LAMBDA_MIN, LM_SHRINK)
from ._nb_core import _inline, _jacobian, _kinematics_scratch
from ._nb_kernels import (_constraint_basis, _ik_residual, _lm_step, _spring_rows,
                          _stiffness_from_basis, sum_and_invert)

_jit = numba.njit(cache=True, nogil=True, error_model="numpy")

TWO_PI = 2 * np.pi

# integer sections of I, float sections of F
I_OFFSETS, I_AXES, I_MOVES, I_TOP, I_TVAR, I_THETA, I_PASSIVE, I_UNKNOWN, I_LI, I_LJ, \
    I_REVOLUTE = range(11)
NI = 11
F_CONSTS, F_TCOEF, F_COL, F_D, F_LC = range(5)
NF = 5
# columns of the offsets: ops, constants (n_ops + 1 per chain), incidence triplets, variables,
# springs, passive joints, IK unknowns (as robotpack.PACK_COLUMNS), then the spring factor's nonzeros
# (li, lj) and its entries (m x m per chain, flat)
OPS, CONSTS, TERMS, VARS, THETA, PASSIVE, UNKNOWN, NONZERO, FACTOR = range(9)
N_COLUMNS = 9


def pack(robot_pack, factor):
    """(I, F) of a robot from its :class:`pkmstiff.robotpack.RobotPack` and its chains' spring
    factors ``factor`` (a list of (Lc (m, m), li, lj) per chain, as the numba backend's
    ``_spring_factor`` makes them, or None: then the stiffness kernel must not be called)."""
    (offsets, axes, consts, moves, top, tvar, tcoef, theta, passive, unknown, col,
     D) = robot_pack.arrays
    n = len(offsets) - 1
    if factor is None:
        factor = [(np.zeros((0, 0)), np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))
                  ] * n
    extra = np.zeros((n + 1, 2), dtype=np.int64)
    extra[1:, 0] = np.cumsum([len(f[1]) for f in factor])
    extra[1:, 1] = np.cumsum([f[0].size for f in factor])
    ints = [np.concatenate([offsets, extra], axis=1).ravel(), axes, moves.astype(np.int64), top,
            tvar, theta, passive, unknown,
            np.concatenate([f[1] for f in factor]), np.concatenate([f[2] for f in factor]),
            robot_pack.revolute.astype(np.int64)]
    floats = [consts.ravel(), tcoef, col, D, np.concatenate([f[0].ravel() for f in factor])]
    head = 3 + NI + NF
    i_bounds = head + np.concatenate([[0], np.cumsum([len(a) for a in ints])])
    f_bounds = np.concatenate([[0], np.cumsum([len(a) for a in floats])])
    I = np.concatenate([[n], i_bounds, f_bounds] + ints).astype(np.int64)
    F = np.ascontiguousarray(np.concatenate(floats), dtype=float)
    return I, F


@_inline
def _ints(I, k):
    return I[I[1 + k]:I[2 + k]]


@_inline
def _floats(I, F, k):
    return F[I[2 + NI + k]:I[3 + NI + k]]


@_inline
def _offsets(I):
    return _ints(I, I_OFFSETS).reshape((I[0] + 1, N_COLUMNS))


@_inline
def _largest(offsets, column):
    """The most entries any chain has in ``column`` of the offsets (its scratch size)."""
    most = 0
    for c in range(offsets.shape[0] - 1):
        most = max(most, offsets[c + 1, column] - offsets[c, column])
    return most


@_jit
def robot_inverse_kinematics(I, F, X, TP, TR, tol, max_iter, res_out, it_out):
    """Levenberg-Marquardt inverse kinematics of every chain, in place on X (N, n_vars total)
    (the starting values in, the solution out, revolute variables wrapped to (-pi, pi] as
    :func:`pkmstiff.posture._wrap_angles` does): the iteration of
    :func:`_nb_kernels.inverse_kinematics` per chain and posture (its residual and step, the same
    damping rule and acceptance test), on scratch arrays shared by the chains. TP (N, 3),
    TR (N, 3, 3) target tool poses; tol in length units. Outputs res_out (N, n_chain) the final
    residual (length units), it_out (n_chain,) the most LM steps of any posture (0 for an empty
    batch). Returns whether every residual is at most tol."""
    N = X.shape[0]
    offsets = _offsets(I)
    n_chain = offsets.shape[0] - 1
    axes, moves, top, tvar = _ints(I, I_AXES), _ints(I, I_MOVES), _ints(I, I_TOP), _ints(I, I_TVAR)
    unknown, revolute = _ints(I, I_UNKNOWN), _ints(I, I_REVOLUTE)
    consts = _floats(I, F, F_CONSTS).reshape((offsets[n_chain, CONSTS], 4, 4))
    tcoef, col, D = _floats(I, F, F_TCOEF), _floats(I, F, F_COL), _floats(I, F, F_D)
    n_ops, nv, nu = _largest(offsets, OPS), _largest(offsets, VARS), _largest(offsets, UNKNOWN)
    s0, CS0, SN0, org0, ax0, R, p, Jops0, Jv0 = _kinematics_scratch(n_ops, nv)
    E = np.empty((3, 3))
    e = np.empty(6)
    e_t = np.empty(6)
    Js0 = np.empty((nu, 6))
    Js_t0 = np.empty((nu, 6))
    xt0 = np.empty(nv)
    A0 = np.empty((max(nu, 1), max(nu, 1)))
    Lc0 = np.empty((max(nu, 1), max(nu, 1)))
    g = np.empty(max(nu, 1))
    step = np.empty(max(nu, 1))
    reached = True
    for c in range(n_chain):
        o0, o1 = offsets[c, OPS], offsets[c + 1, OPS]
        k0, k1 = offsets[c, CONSTS], offsets[c + 1, CONSTS]
        t0, t1 = offsets[c, TERMS], offsets[c + 1, TERMS]
        v0, v1 = offsets[c, VARS], offsets[c + 1, VARS]
        u0, u1 = offsets[c, UNKNOWN], offsets[c + 1, UNKNOWN]
        ax_c, cs_c, mv_c = axes[o0:o1], consts[k0:k1], moves[k0:k1]
        tp_c, tv_c, tc_c = top[t0:t1], tvar[t0:t1], tcoef[t0:t1]
        un_c, col_c = unknown[u0:u1], col[v0:v1]
        m_ops, m_v, m_u = o1 - o0, v1 - v0, u1 - u0
        s, CS, SN, org, ax = s0[:m_ops], CS0[:m_ops], SN0[:m_ops], org0[:m_ops], ax0[:m_ops]
        Jops, Jv, xt = Jops0[:m_ops], Jv0[:m_v], xt0[:m_v]
        Js, Js_t = Js0[:m_u], Js_t0[:m_u]
        A, Lc = A0[:max(m_u, 1), :max(m_u, 1)], Lc0[:max(m_u, 1), :max(m_u, 1)]
        most = 0
        for n in range(N):
            x = X[n, v0:v1]
            for v in range(m_v):
                xt[v] = x[v]
            lam = LM_LAMBDA0
            it = 0
            cost = np.inf
            first = True
            while True:  # one evaluation site (the residual is inlined once)
                cost_t = _ik_residual(ax_c, cs_c, mv_c, tp_c, tv_c, tc_c, un_c, col_c, D, xt, TP,
                                      TR, n, s, CS, SN, org, ax, R, p, Jops, Jv, E, e_t, Js_t)
                if first or cost_t < cost:
                    for v in range(m_v):
                        x[v] = xt[v]
                    for i in range(6):
                        e[i] = e_t[i]
                        for a in range(m_u):
                            Js[a, i] = Js_t[a, i]
                    if not first:
                        lam = max(lam / LM_SHRINK, LM_LAMBDA_MIN)
                    cost = cost_t
                    first = False
                else:
                    lam *= LM_GROW
                if not (it < max_iter and m_u > 0 and sqrt(cost) > tol and lam < LM_LAMBDA_MAX):
                    break
                it += 1
                _lm_step(Js, e, lam, A, Lc, g, step)
                for v in range(m_v):
                    xt[v] = x[v]
                for a in range(m_u):
                    xt[un_c[a]] += step[a] * col_c[un_c[a]]
            res = sqrt(cost)
            res_out[n, c] = res
            if not res <= tol:
                reached = False
            most = max(most, it)
        it_out[c] = most
    for n in range(N):
        for v in range(X.shape[1]):
            if revolute[v]:
                X[n, v] = np.mod(X[n, v] + np.pi, TWO_PI) - np.pi
    return reached


@_jit
def robot_op_values(I, F, X, S):
    """The rotation ops' values S (n_ops total, N) = P x of every chain at X (N, n_vars total),
    summed term by term in the incidence order (as :func:`pkmstiff._backends.numba.op_trig`
    sums them; other ops get 0), for numpy's cosines and sines. Returns False where a value is
    not finite (the caller leaves such postures to the batched path)."""
    N = X.shape[0]
    offsets = _offsets(I)
    axes, top, tvar = _ints(I, I_AXES), _ints(I, I_TOP), _ints(I, I_TVAR)
    tcoef = _floats(I, F, F_TCOEF)
    finite = True
    for c in range(offsets.shape[0] - 1):
        o0, o1 = offsets[c, OPS], offsets[c + 1, OPS]
        t0, t1 = offsets[c, TERMS], offsets[c + 1, TERMS]
        v0 = offsets[c, VARS]
        for n in range(N):
            for k in range(o0, o1):
                S[k, n] = 0.0
            for t in range(t0, t1):
                k = o0 + top[t]
                if axes[k] >= 3:
                    S[k, n] += tcoef[t] * X[n, v0 + tvar[t]]
            for k in range(o0, o1):
                if not isfinite(S[k, n]):
                    finite = False
                    S[k, n] = 0.0
    return finite


@_jit
def robot_stiffness(I, F, X, CS, SN, K_chain, K, C, slow_out):
    """The fast path of the unloaded stiffness of every chain and their sum: per chain and
    posture the steps of :func:`_nb_kernels.chain_stiffness` (the chain's constant spring factor
    from F) into K_chain (n_chain, N, 6, 6), on scratch arrays shared by the chains, then
    :func:`_nb_kernels.sum_and_invert` into K, C (N, 6, 6). CS, SN (n_ops total, N) the cosines
    and sines of the op values. slow_out (N,): True where a posture needs the robust path (a
    small pivot, a value that is not finite). Returns whether no posture does."""
    N = X.shape[0]
    offsets = _offsets(I)
    n_chain = offsets.shape[0] - 1
    axes, moves, top, tvar = _ints(I, I_AXES), _ints(I, I_MOVES), _ints(I, I_TOP), _ints(I, I_TVAR)
    theta, passive, li, lj = _ints(I, I_THETA), _ints(I, I_PASSIVE), _ints(I, I_LI), _ints(I, I_LJ)
    consts = _floats(I, F, F_CONSTS).reshape((offsets[n_chain, CONSTS], 4, 4))
    tcoef, col, D = _floats(I, F, F_TCOEF), _floats(I, F, F_COL), _floats(I, F, F_D)
    Lc = _floats(I, F, F_LC)
    n_ops, nv, nth = _largest(offsets, OPS), _largest(offsets, VARS), _largest(offsets, THETA)
    s0 = np.empty(n_ops)
    org0 = np.empty((n_ops, 3))
    ax0 = np.empty((n_ops, 3))
    R = np.empty((3, 3))
    p = np.empty(3)
    Jops0 = np.empty((n_ops, 6))
    Jv0 = np.empty((nv, 6))
    A0 = np.empty((nth, 6))
    Jq0 = np.empty((6, 6))
    Q0 = np.empty((6, 6))
    permq = np.empty(6, dtype=np.int64)
    Gq0 = np.empty((6, 6))
    Y = np.empty(6)
    B0 = np.empty((6, nth))
    Wm0 = np.empty((6, 6))
    Lw0 = np.empty((6, 6))
    Wi0 = np.empty((6, 6))
    QW0 = np.empty((6, 6))
    for n in range(N):
        slow_out[n] = False
    for c in range(n_chain):
        o0, o1 = offsets[c, OPS], offsets[c + 1, OPS]
        k0, k1 = offsets[c, CONSTS], offsets[c + 1, CONSTS]
        t0, t1 = offsets[c, TERMS], offsets[c + 1, TERMS]
        v0, v1 = offsets[c, VARS], offsets[c + 1, VARS]
        h0, h1 = offsets[c, THETA], offsets[c + 1, THETA]
        q0, q1 = offsets[c, PASSIVE], offsets[c + 1, PASSIVE]
        f0, f1 = offsets[c, NONZERO], offsets[c + 1, NONZERO]
        nq, m_th = q1 - q0, h1 - h0
        m = 6 - nq
        if nq >= 6:  # no constraint wrench unless the passive joints are dependent: robust path
            for n in range(N):
                K_chain[c, n] = 0.0
                slow_out[n] = True
            continue
        ax_c, cs_c, mv_c = axes[o0:o1], consts[k0:k1], moves[k0:k1]
        tp_c, tv_c, tc_c = top[t0:t1], tvar[t0:t1], tcoef[t0:t1]
        th_c, pq_c, col_c = theta[h0:h1], passive[q0:q1], col[v0:v1]
        L_c = Lc[offsets[c, FACTOR]:offsets[c + 1, FACTOR]].reshape((m_th, m_th))
        li_c, lj_c = li[f0:f1], lj[f0:f1]
        CS_c, SN_c = CS[o0:o1], SN[o0:o1]
        s, org, ax = s0[:o1 - o0], org0[:o1 - o0], ax0[:o1 - o0]
        Jops, Jv, A = Jops0[:o1 - o0], Jv0[:v1 - v0], A0[:m_th]
        Jq, Gq = Jq0[:max(nq, 1)], Gq0[:max(nq, 1), :m]
        Q, B, Wm, Lw = Q0[:, :m], B0[:m, :m_th], Wm0[:m, :m], Lw0[:m, :m]
        Wi, QW = Wi0[:m, :m], QW0[:, :m]
        for n in range(N):
            _jacobian(ax_c, cs_c, mv_c, tp_c, tv_c, tc_c, X[n, v0:v1], s, CS_c, SN_c, n, org, ax,
                      R, p, Jops, Jv)
            trace = _spring_rows(Jv, L_c, li_c, lj_c, th_c, pq_c, col_c, D, Jq, A)
            ratio_q, trace = _constraint_basis(A, Jq, permq, Gq, Q, B, trace, nq)
            r, finite = _stiffness_from_basis(B, Q, D, Wm, Lw, Wi, QW, Y, trace, K_chain[c, n])
            if not (r > FAST_PIVOT_TOL and ratio_q > BASIS_PIVOT_TOL and finite):
                slow_out[n] = True
    ratio = np.empty(N)
    sum_and_invert(K_chain, 0, D, K, C, ratio)
    fast = True
    for n in range(N):
        if not ratio[n] > FAST_PIVOT_TOL:
            slow_out[n] = True
        if slow_out[n]:
            fast = False
    return fast
