"""Lockstep compiled kernel (numba) of the batched inverse kinematics of one chain; called only
by :func:`pkmstiff._backends.numba.inverse_kinematics`.

:func:`_nb_kernels.inverse_kinematics` runs the Levenberg-Marquardt iteration one posture at a
time on tiny matrices (5 unknowns, 6 residuals for a 3-PUU leg): its loops do not vectorize.
:func:`lockstep_inverse_kinematics` runs the same iteration on a tile of up to :data:`LANES`
postures at once, as :mod:`pkmstiff._backends._nb_lockstep` does for the unloaded stiffness:
every scratch array with the tile's postures last (``(..., LANES)``), every step a loop over the
tile's postures innermost, so that LLVM vectorizes across postures. Each round evaluates the
residual and the unknowns' Jacobian rows of every posture of the tile at its trial variables
(op values, forward pass and Jacobian by :func:`_nb_lockstep._forward` and
:func:`_nb_lockstep._jacobian` on the unknowns' incidence terms), applies the acceptance test and
the damping update, and forms and solves the damped step (the Cholesky factor by
:func:`_nb_lockstep._cholesky`). The per-posture kernel's branches (accept or not, stop or not)
are selects, and every posture's arithmetic is the per-posture kernel's, operation for operation
in the same order (no fused multiply-add, no reassociation: numba compiles without fastmath), so
X, the costs and the iteration counts equal :func:`_nb_kernels.inverse_kinematics`'s bit for
bit, whatever the tile holds (tests/test_lockstep_ik.py). Every sum is accumulated in place,
one term for all the tile's lanes at a time (a loop over a sum's terms inside the loop over the
lanes would not vectorize), so each lane adds its terms in the per-posture order, from the same
zero. Two steps stay scalar, lane by lane: the cosines and sines of the op values (the calls of
:func:`_nb_core._trig`; LLVM would vectorize a loop of them only with Intel's SVML, whose vector
cosine may differ in the last bit: with SVML the numba backend does not call this kernel) and
the atan2 of the rotation vector of the orientation error; near an angle of pi that rotation
vector is :func:`_nb_core._rotvec` itself, lane by lane (its other branch is vectorized).

The postures do not all stop at the same round (most reachable ones after 4-6 steps, an
unreachable one after up to ``max_iter`` steps or when its damping reaches LM_LAMBDA_MAX). A
posture that stops leaves the tile at once (its results written to X, cost_out, it_out: they
never change again) and the next posture of the batch takes its lane, starting as the
per-posture kernel starts; once the batch is used up, the remaining postures are packed into
the first lanes (their state moved, not recomputed). A posture's arithmetic never reads another
lane, so its results do not depend on its lane or its neighbours. The batch-first inputs and
outputs (X, TP, TR) are copied posture by posture between their rows and the lanes.
"""

from __future__ import annotations

from math import atan2, sqrt

import numba
import numpy as np

from .._numerics import (LM_FLOOR, LM_GROW, LM_LAMBDA0, LM_LAMBDA_MAX, LM_LAMBDA_MIN, LM_SHRINK,
                         LM_TINY, ROTVEC_NEAR_PI, ROTVEC_SMALL)
from ._nb_core import _rotvec
from ._nb_lockstep import LANES, _cholesky, _forward, _jacobian

_jit = numba.njit(cache=True, nogil=True, error_model="numpy")
_inline = numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")

#: the smallest batch for which :func:`pkmstiff._backends.numba.inverse_kinematics` calls the
#: lockstep kernel: its set-up (the tile's scratch arrays) costs about 20 us, so the per-posture
#: kernel is faster up to about 8-12 postures on the examples (measured on a 2-core AMD EPYC)
MIN_BATCH = 16


@_jit
def _unknown_terms(top, tvar, tcoef, unknown, nv):
    """The incidence terms (op, variable, coefficient) of the unknowns, in the chain's term
    order, each variable renumbered by its position among the unknowns: the Jacobian rows of
    the unknowns are :func:`_nb_lockstep._jacobian`'s rows of these terms, summed in the order
    of :func:`_nb_kernels._ik_residual`."""
    pos = np.full(nv, -1, dtype=np.int64)
    for a in range(unknown.shape[0]):
        pos[unknown[a]] = a
    n = 0
    for t in range(top.shape[0]):
        n += pos[tvar[t]] >= 0
    top_u = np.empty(n, dtype=np.int64)
    tvar_u = np.empty(n, dtype=np.int64)
    tcoef_u = np.empty(n)
    n = 0
    for t in range(top.shape[0]):
        if pos[tvar[t]] >= 0:
            top_u[n], tvar_u[n], tcoef_u[n] = top[t], pos[tvar[t]], tcoef[t]
            n += 1
    return top_u, tvar_u, tcoef_u


@_inline
def _op_trig(axes, top, tvar, tcoef, Xt, nt, s, nz, CS, SN):
    """The op values s = P x (n_ops, LANES) of the tile's trial variables Xt (n_vars, LANES),
    term by term as :func:`_nb_core._trig` sums them; nz[k]: some lane has a nonzero value of op
    k; the cosines and sines of the rotation ops' values into CS, SN (n_ops, LANES), by the
    scalar calls of :func:`_nb_core._trig` (also where a lane's value is zero: the forward pass
    does not read them there)."""
    s[:, :nt] = 0.0
    for u in range(top.shape[0]):
        k, v, c = top[u], tvar[u], tcoef[u]
        for t in range(nt):
            s[k, t] += c * Xt[v, t]
    for k in range(axes.shape[0]):
        any_nz = False
        for t in range(nt):
            any_nz |= s[k, t] != 0.0
        nz[k] = any_nz
        if axes[k] >= 3 and any_nz:
            for t in range(nt):
                CS[k, t] = np.cos(s[k, t])
                SN[k, t] = np.sin(s[k, t])


@_inline
def _rotvec_lanes(E, nt, M, r, W, et):
    """:func:`_nb_core._rotvec` of E (9, LANES) (row by row) per lane into et[3:6]: its usual
    branch (angle below pi - 1e-3) vectorized but for the scalar atan2, its other branch (the
    axis from the symmetric part) by :func:`_nb_core._rotvec` itself, lane by lane (scratch
    W (6, LANES), M (3, 3), r (6,))."""
    for t in range(nt):
        v0 = 0.5 * (E[7, t] - E[5, t])
        v1 = 0.5 * (E[2, t] - E[6, t])
        v2 = 0.5 * (E[3, t] - E[1, t])
        W[0, t], W[1, t], W[2, t] = v0, v1, v2
        W[3, t] = sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        W[4, t] = 0.5 * (E[0, t] + E[4, t] + E[8, t] - 1.0)
    for t in range(nt):
        W[5, t] = atan2(W[3, t], W[4, t])
    for t in range(nt):
        s, angle = W[3, t], W[5, t]
        f = 1.0 + angle * angle / 6.0 if s < ROTVEC_SMALL else angle / s
        et[3, t], et[4, t], et[5, t] = W[0, t] * f, W[1, t] * f, W[2, t] * f
    for t in range(nt):
        if not W[4, t] > -1.0 + ROTVEC_NEAR_PI:
            for i in range(3):
                for j in range(3):
                    M[i, j] = E[3 * i + j, t]
            _rotvec(M, r)
            et[3, t], et[4, t], et[5, t] = r[3], r[4], r[5]


@_inline
def _pose_error(TPt, TRt, D, nt, Fr, E, M, r, W, et, cost):
    """:func:`_nb_core._pose_error` per lane: the scaled pose error et (6, LANES) of the tool
    frame Fr (rows 0-8 the rotation row by row, 9-11 the position) against the lanes' targets
    TPt (3, LANES), TRt (9, LANES) (rotation row by row), and its squared norm into cost
    (LANES,); scratch E (9, LANES) (E = TR R^T) and those of :func:`_rotvec_lanes`."""
    for i in range(3):
        for t in range(nt):
            et[i, t] = TPt[i, t] - Fr[9 + i, t]
        for j in range(3):
            for t in range(nt):
                E[3 * i + j, t] = (TRt[3 * i, t] * Fr[3 * j, t]
                                   + TRt[3 * i + 1, t] * Fr[3 * j + 1, t]
                                   + TRt[3 * i + 2, t] * Fr[3 * j + 2, t])
    _rotvec_lanes(E, nt, M, r, W, et)
    for t in range(nt):
        cost[t] = 0.0
    for i in range(6):
        d = D[i]
        for t in range(nt):
            v = et[i, t] * d
            et[i, t] = v
            cost[t] += v * v


@_inline
def _accept(unknown, tol, max_iter, nt, cost_t, et, Xt, Xa, ea, lam, cost, first, it, took, go):
    """The acceptance test and damping update of the per-posture loop, per lane: a lane whose
    trial cost cost_t is its first or lower than its cost takes the trial point (took[t]: Xa,
    ea, cost from Xt, et; the Jacobian rows by :func:`_take_rows`) and divides its damping lam
    (but at its first), else multiplies it; go[t]: the lane takes another step (the per-posture
    loop's test)."""
    nu = unknown.shape[0]
    for t in range(nt):
        ct, fst, lm = cost_t[t], first[t], lam[t]
        ok = fst | (ct < cost[t])
        lam_ok = lm if fst else max(lm / LM_SHRINK, LM_LAMBDA_MIN)
        lm = lam_ok if ok else lm * LM_GROW
        c = ct if ok else cost[t]
        lam[t], cost[t], first[t], took[t] = lm, c, False, ok
        go[t] = (it[t] < max_iter) & (nu > 0) & (sqrt(c) > tol) & (lm < LM_LAMBDA_MAX)
    for a in range(nu):         # the other variables' trial values are their accepted ones
        u = unknown[a]
        for t in range(nt):
            Xa[u, t] = Xt[u, t] if took[t] else Xa[u, t]
    for i in range(6):
        for t in range(nt):
            ea[i, t] = et[i, t] if took[t] else ea[i, t]


@_inline
def _take_rows(Ju, unknown, col, D, took, nt, Ja):
    """The scaled Jacobian rows of the unknowns, Ju D col (as :func:`_nb_kernels._ik_residual`
    scales them), into Ja (n_u, 6, LANES) in the lanes that took their trial point."""
    for a in range(unknown.shape[0]):
        cv = col[unknown[a]]
        for i in range(6):
            d = D[i]
            for t in range(nt):
                Ja[a, i, t] = Ju[a, i, t] * d * cv if took[t] else Ja[a, i, t]


@_inline
def _normal_equations(Ja, ea, lam, nt, g, A, top_d):
    """g = Js e (n_u, LANES) and the damped A = Js Js^T + lam (diag + floor) (n_u, n_u, LANES)
    of :func:`_nb_kernels._lm_step`, per lane (scratch top_d (LANES,)). Each sum is accumulated
    in place, one term for every lane at a time (the lanes innermost: a loop over the terms
    inside the loop over the lanes would not vectorize), in the per-posture order."""
    nu = Ja.shape[0]
    for t in range(nt):
        top_d[t] = 0.0
    for a in range(nu):
        for t in range(nt):
            g[a, t] = 0.0
        for i in range(6):
            for t in range(nt):
                g[a, t] += Ja[a, i, t] * ea[i, t]
        for b in range(a + 1):
            for t in range(nt):
                A[a, b, t] = 0.0
            for i in range(6):
                for t in range(nt):
                    A[a, b, t] += Ja[a, i, t] * Ja[b, i, t]
            for t in range(nt):
                A[b, a, t] = A[a, b, t]
        for t in range(nt):
            top_d[t] = max(top_d[t], A[a, a, t])
    for t in range(nt):
        top_d[t] = LM_FLOOR * top_d[t] + LM_TINY      # now: the floor
    for a in range(nu):
        for t in range(nt):
            d = A[a, a, t]
            A[a, a, t] = d + lam[t] * (d + top_d[t])


@_inline
def _solve(Lm, g, nt, step):
    """The step (n_u, LANES) from the Cholesky factor Lm (n_u, n_u, LANES) and g: the two
    substitutions of :func:`_nb_kernels._lm_step`, per lane (accumulated in place in step, the
    lanes innermost)."""
    nu = Lm.shape[0]
    for a in range(nu):          # L y = g
        for t in range(nt):
            step[a, t] = g[a, t]
        for b in range(a):
            for t in range(nt):
                step[a, t] -= Lm[a, b, t] * step[b, t]
        for t in range(nt):
            step[a, t] = step[a, t] / Lm[a, a, t]
    for a in range(nu - 1, -1, -1):   # L^T step = y
        for b in range(a + 1, nu):
            for t in range(nt):
                step[a, t] -= Lm[b, a, t] * step[b, t]
        for t in range(nt):
            step[a, t] = step[a, t] / Lm[a, a, t]


@_inline
def _trial(unknown, col, nt, Xa, step, go, it, Xt):
    """The next trial variables Xt = Xa + step col (the unknowns) of the lanes that go on, and
    their step count."""
    for a in range(unknown.shape[0]):    # the other variables: Xt = Xa from the start
        u, cu = unknown[a], col[unknown[a]]
        for t in range(nt):
            x = Xa[u, t]
            y = x + step[a, t] * cu
            Xt[u, t] = y if go[t] else x
    for t in range(nt):
        it[t] += 1 if go[t] else 0


@_inline
def _load(X, TP, TR, n, t, idx, Xt, Xa, TPt, TRt, lam, cost, first, it):
    """Posture n starts in lane t as the per-posture kernel starts it: its trial (and accepted)
    variables the row X[n], its target, damping LM_LAMBDA0, no cost, no step."""
    idx[t] = n
    for v in range(X.shape[1]):
        Xt[v, t] = Xa[v, t] = X[n, v]
    for i in range(3):
        TPt[i, t] = TP[n, i]
        for j in range(3):
            TRt[3 * i + j, t] = TR[n, i, j]
    lam[t], cost[t], first[t], it[t] = LM_LAMBDA0, np.inf, True, 0


@_inline
def _move(s, t, idx, Xt, Xa, ea, Ja, TPt, TRt, lam, cost, first, it):
    """Lane s's posture (its whole state) into lane t."""
    idx[t] = idx[s]
    for v in range(Xt.shape[0]):
        Xt[v, t], Xa[v, t] = Xt[v, s], Xa[v, s]
    for i in range(6):
        ea[i, t] = ea[i, s]
        for a in range(Ja.shape[0]):
            Ja[a, i, t] = Ja[a, i, s]
    for i in range(3):
        TPt[i, t] = TPt[i, s]
    for i in range(9):
        TRt[i, t] = TRt[i, s]
    lam[t], cost[t], first[t], it[t] = lam[s], cost[s], first[s], it[s]


@_inline
def _retire(X, TP, TR, nt, nxt, hi, go, idx, Xt, Xa, ea, Ja, TPt, TRt, lam, cost, first, it,
            cost_out, it_out):
    """The lanes that stop write their posture's results (X row, cost, steps) and take the next
    postures of the batch (from nxt, below hi); once there are none, the lanes still running are
    packed into the first ones. Returns (the lanes in use, the next posture)."""
    for t in range(nt):
        if not go[t]:
            n = idx[t]
            for v in range(X.shape[1]):
                X[n, v] = Xa[v, t]
            cost_out[n], it_out[n] = cost[t], it[t]
            if nxt < hi:
                _load(X, TP, TR, nxt, t, idx, Xt, Xa, TPt, TRt, lam, cost, first, it)
                go[t] = True
                nxt += 1
    m = 0
    for t in range(nt):
        if go[t]:
            if m != t:
                _move(t, m, idx, Xt, Xa, ea, Ja, TPt, TRt, lam, cost, first, it)
            m += 1
    return m, nxt


@_jit
def lockstep_inverse_kinematics(axes, consts, moves, top, tvar, tcoef, unknown, col, D, X, TP,
                                TR, tol, max_iter, cost_out, it_out):
    """Levenberg-Marquardt inverse kinematics of one chain, in place on X (N, n_vars), the
    postures in lockstep tiles of :data:`LANES`: the arguments and the results of
    :func:`_nb_kernels.inverse_kinematics`, bit for bit (module docs)."""
    N = X.shape[0]
    n_ops, nv, nu = axes.shape[0], X.shape[1], unknown.shape[0]
    top_u, tvar_u, tcoef_u = _unknown_terms(top, tvar, tcoef, unknown, nv)
    T = LANES
    s, CS, SN = np.empty((n_ops, T)), np.empty((n_ops, T)), np.empty((n_ops, T))
    nz = np.empty(n_ops, dtype=np.bool_)
    Fr, org, ax = np.empty((12, T)), np.empty((n_ops, 3, T)), np.empty((n_ops, 3, T))
    E, M, r, W = np.empty((9, T)), np.empty((3, 3)), np.zeros(6), np.empty((6, T))
    Ju, Ja = np.empty((nu, 6, T)), np.zeros((nu, 6, T))
    et, ea = np.empty((6, T)), np.zeros((6, T))
    Xt, Xa = np.empty((nv, T)), np.zeros((nv, T))
    TPt, TRt = np.empty((3, T)), np.empty((9, T))
    A, Lm = np.empty((nu, nu, T)), np.empty((nu, nu, T))
    g, step = np.empty((nu, T)), np.empty((nu, T))
    lam, cost, cost_t = np.empty(T), np.empty(T), np.empty(T)
    zero, top_d, ratio, tmp = np.zeros(T), np.empty(T), np.empty(T), np.empty(T)
    first, go, took = (np.empty(T, dtype=np.bool_), np.empty(T, dtype=np.bool_),
                       np.empty(T, dtype=np.bool_))
    it, idx = np.empty(T, dtype=np.int64), np.empty(T, dtype=np.int64)
    nt = min(T, N)
    for t in range(nt):
        _load(X, TP, TR, t, t, idx, Xt, Xa, TPt, TRt, lam, cost, first, it)
    nxt = nt
    while nt > 0:
        _op_trig(axes, top, tvar, tcoef, Xt, nt, s, nz, CS, SN)
        _forward(axes, consts, moves, s, nz, CS, SN, 0, nt, Fr, org, ax)
        _jacobian(axes, top_u, tvar_u, tcoef_u, nt, Fr, org, ax, Ju)
        _pose_error(TPt, TRt, D, nt, Fr, E, M, r, W, et, cost_t)
        _accept(unknown, tol, max_iter, nt, cost_t, et, Xt, Xa, ea, lam, cost, first, it, took, go)
        _take_rows(Ju, unknown, col, D, took, nt, Ja)
        _normal_equations(Ja, ea, lam, nt, g, A, top_d)
        _cholesky(A, Lm, zero, nt, tmp, ratio, top_d)
        _solve(Lm, g, nt, step)
        _trial(unknown, col, nt, Xa, step, go, it, Xt)
        nt, nxt = _retire(X, TP, TR, nt, nxt, N, go, idx, Xt, Xa, ea, Ja, TPt, TRt, lam, cost,
                          first, it, cost_out, it_out)
