"""Batched forward kinematics and analytic geometric Jacobians of chains.

All functions take the chain's variable values ``x`` of shape (N, n_vars) (a leading batch axis of
postures) and work in the world (base) frame. Twists are (linear velocity of the tool point, angular
velocity); the Jacobian column of a variable is the twist of the tool frame per unit rate of that
variable, computed from the joint screws (never by finite differences).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ._numerics import ROTVEC_NEAR_PI, ROTVEC_SMALL, twist_scale
from .errors import InputError
from .transforms import rotvec_from_matrix

if TYPE_CHECKING:  # annotations only
    from .model import Chain

__all__ = ["ChainFrames", "forward", "op_frames", "op_jacobian", "jacobian", "pose_error",
           "mobility_projector"]

# For rotation about local axis a (3, 4, 5): the two other columns (i, j) with
# R E = [.., c R_i + s R_j, .., -s R_i + c R_j, ..].
_ROT_COLUMNS = {3: (1, 2), 4: (2, 0), 5: (0, 1)}


@dataclass(frozen=True)
class ChainFrames:
    """Forward kinematics of a chain for a batch of N variable vectors.

    rotation : (N, 3, 3), position : (N, 3)  -- the tool frame in the world frame.
    op_origin : (N, n_ops, 3)  -- origin of the frame in which each elementary op acts (world).
    op_axis : (N, n_ops, 3)    -- unit direction of each op's axis (world).
    """

    rotation: np.ndarray
    position: np.ndarray
    op_origin: np.ndarray
    op_axis: np.ndarray

    @property
    def matrix(self) -> np.ndarray:
        """Tool frames as homogeneous transforms (N, 4, 4)."""
        N = len(self.position)
        T = np.zeros((N, 4, 4))
        T[:, :3, :3] = self.rotation
        T[:, :3, 3] = self.position
        T[:, 3, 3] = 1.0
        return T


def _as_batch(chain: Chain, x) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if x.ndim == 1:
        x = x[None, :]
    if x.ndim != 2 or x.shape[1] != chain.n_vars:
        raise InputError(f"chain {chain.name!r}: expected variables of shape (N, {chain.n_vars}), "
                         f"got {x.shape}", argument="x")
    return x


def forward(chain: Chain, x) -> ChainFrames:
    """Forward kinematics T = C_0 E_1(s_1) C_1 ... E_n(s_n) C_n with op values s = P x.

    Parameters
    ----------
    chain : Chain
    x : array_like (N, n_vars) or (n_vars,)

    Returns
    -------
    ChainFrames
    """
    return _walk(chain, _as_batch(chain, x))


def _walk(chain: Chain, x: np.ndarray, after=None) -> ChainFrames:
    """:func:`forward` of the batch ``x`` (N, n_vars); with ``after`` = (R (N, n_ops, 3, 3),
    p (N, n_ops, 3)) also each op's frame A_k right after the op, before the constant after it
    (:func:`op_frames`), filled in place."""
    N = x.shape[0]
    s = x @ chain.incidence.T
    C = chain.constants
    R = np.broadcast_to(C[0, :3, :3], (N, 3, 3)).copy()
    p = np.broadcast_to(C[0, :3, 3], (N, 3)).copy()
    n_ops = chain.n_ops
    origins = np.empty((N, n_ops, 3))
    axes = np.empty((N, n_ops, 3))
    identity = np.eye(4)
    for k, a in enumerate(chain.op_axes):
        origins[:, k] = p
        axes[:, k] = R[:, :, a % 3]
        value = s[:, k]
        if a < 3:
            p = p + R[:, :, a] * value[:, None]
        else:
            i, j = _ROT_COLUMNS[a]
            c, sn = np.cos(value)[:, None], np.sin(value)[:, None]
            Ri, Rj = R[:, :, i].copy(), R[:, :, j]
            R[:, :, i] = c * Ri + sn * Rj
            R[:, :, j] = -sn * Ri + c * Rj
        if after is not None:
            after[0][:, k], after[1][:, k] = R, p
        Ck = C[k + 1]
        if not np.array_equal(Ck, identity):
            p = p + R @ Ck[:3, 3]
            R = R @ Ck[:3, :3]
    return ChainFrames(R, p, origins, axes)


def op_frames(chain: Chain, x) -> tuple[np.ndarray, np.ndarray]:
    """The frame each elementary op leaves: A_k = C_0 E_0(s_0) C_1 ... C_k E_k(s_k), s = P x.

    The joint frames of a drawing: op k acts in the frame A_{k-1} C_k (A_{-1} = I), whose origin
    and k-th axis :func:`forward` gives as ``op_origin`` and ``op_axis``; the tool frame is
    A_{n-1} C_n.

    Parameters
    ----------
    chain : Chain
    x : array_like (N, n_vars) or (n_vars,)

    Returns
    -------
    rotation : ndarray (N, n_ops, 3, 3)
        Orientation of A_k in the world frame (columns: its x, y, z axes).
    position : ndarray (N, n_ops, 3)
        Origin of A_k in the world frame (length unit).
    """
    x = _as_batch(chain, x)
    N = x.shape[0]
    after = (np.empty((N, chain.n_ops, 3, 3)), np.empty((N, chain.n_ops, 3)))
    _walk(chain, x, after)  # the forward kinematics' own walk, recording each op's frame
    return after


def op_jacobian(chain: Chain, frames: ChainFrames) -> np.ndarray:
    """Geometric Jacobian with respect to the op values s: (N, 6, n_ops), world frame, tool point.

    A translation op contributes the twist (a, 0), a rotation op (a x (p_tool - o), a), with a the
    op's world axis and o the origin of its frame.
    """
    a = frames.op_axis
    r = frames.position[:, None, :] - frames.op_origin
    prism = chain.op_prismatic
    J = np.zeros((a.shape[0], 6, a.shape[1]))
    lin = np.where(prism[None, :, None], a, np.cross(a, r))
    J[:, :3, :] = np.swapaxes(lin, 1, 2)
    J[:, 3:, :] = np.swapaxes(np.where(prism[None, :, None], 0.0, a), 1, 2)
    return J


def jacobian(chain: Chain, x) -> tuple[ChainFrames, np.ndarray]:
    """Forward kinematics and geometric Jacobian with respect to all chain variables.

    Returns
    -------
    frames : ChainFrames
    J : ndarray (N, 6, n_vars)
        Column v is the tool-frame twist (world frame, tool point) per unit rate of variable v.
        ``J[:, :, chain.theta]`` is the paper's J_theta, ``J[:, :, chain.passive]`` its J_q.
    """
    frames = forward(chain, x)
    return frames, op_jacobian(chain, frames) @ chain.incidence


def pose_error(frames: ChainFrames, position, rotation_matrix) -> np.ndarray:
    """Twist-like error (N, 6) that takes the chain's tool frame to a target pose (world frame):
    ``(p_target - p, log(R_target R^T))``, the rotation part as a rotation vector."""
    e = np.empty((len(frames.position), 6))
    e[:, :3] = position - frames.position
    e[:, 3:] = rotvec_from_matrix(rotation_matrix @ np.swapaxes(frames.rotation, 1, 2))
    return e


def load_hessian(chain: Chain, frames, wrench, variables=None) -> np.ndarray:
    """Derivative of the generalized forces J^T W with respect to the chain variables, W fixed in
    the world frame (the paper's eq. 20 blocks, all at once).

    Parameters
    ----------
    chain : Chain
    frames : ChainFrames at the chain variables x (from :func:`forward`), or the op Jacobian
        (N, 6, n_ops) there (from :func:`jacobian_fast`)
    wrench : (N, 6) wrench W = (force at the tool point, moment), world frame.
    variables : optional indices of the variables wanted (rows and columns), default all.

    Returns
    -------
    H : ndarray (N, n_vars, n_vars), ``H[:, a, b] = d (J_a . W) / d x_b``.
        ``H[:, theta][:, :, theta]`` is H_theta_theta, ``H[:, theta][:, :, passive]`` H_theta_q, etc.
        Not symmetric in general when W has a moment.

    Notes
    -----
    With op twists xi_k = (l_k, w_k) at the tool point (l_k = w_k x (p - o_k) for a rotation,
    the axis for a translation), an op j before op k rotates column k rigidly, and any op j at or
    after k only moves the tool point::

        d xi_k / d s_j = (w_j x l_k, w_j x w_k)   for j < k
        d xi_k / d s_j = (w_k x l_j, 0)           for j >= k

    so ``d(xi_k . W)/d s_j = w_j . (l_k x f + w_k x m)`` (j < k) and ``l_j . (f x w_k)`` (j >= k).
    The op-space matrix G becomes ``H = P^T G P`` with the incidence matrix P.
    """
    Jops = frames if isinstance(frames, np.ndarray) else op_jacobian(chain, frames)
    lin, ang = np.swapaxes(Jops[:, :3, :], 1, 2), np.swapaxes(Jops[:, 3:, :], 1, 2)  # (N, n_ops, 3)
    W = np.asarray(wrench, dtype=float)
    f, m = W[:, None, :3], W[:, None, 3:]
    u = np.cross(lin, f) + np.cross(ang, m)  # (N, n_ops, 3)
    w = np.cross(f, ang)
    before = u @ np.swapaxes(ang, 1, 2)  # valid where j < k
    after = w @ np.swapaxes(lin, 1, 2)   # valid where j >= k
    n = chain.n_ops
    lower = np.tril(np.ones((n, n), dtype=bool), k=-1)
    G = np.where(lower, before, after)
    P = chain.incidence if variables is None else chain.incidence[:, variables]
    if P.shape[0] == P.shape[1] and np.array_equal(P, np.eye(len(P))):
        return G  # one op per variable, in order (e.g. the free variables of a chain)
    return _ops_to_vars(P, _ops_to_vars(P, G, 1), 2)


def _ops_to_vars(P: np.ndarray, M: np.ndarray, axis: int) -> np.ndarray:
    """M contracted with an incidence matrix P (n_ops, n_vars) along ``axis`` (an op axis becomes
    a variable axis): a gather of each variable's first op plus the few extra terms of variables
    that drive several ops -- the same numbers as the matrix product, without its cost."""
    first = np.argmax(P != 0, axis=0)
    shape = [1] * M.ndim
    shape[axis] = P.shape[1]
    out = np.take(M, first, axis=axis) * P[first, np.arange(P.shape[1])].reshape(shape)
    for k, v in zip(*np.nonzero(P)):
        if k != first[v]:
            index = [slice(None)] * M.ndim
            index[axis] = v
            out[tuple(index)] += P[k, v] * np.take(M, k, axis=axis)
    return out


# -- batch-last ("structure of arrays") kernels ----------------------------------------------------
# The hot paths work on arrays with the batch axis LAST, so that every elementary operation is one
# numpy call on contiguous vectors of postures (no per-matrix loop inside LAPACK/gufuncs).

def jacobian_t(chain: Chain, xT: np.ndarray, *, with_pose: bool = False, with_ops: bool = False):
    """Geometric Jacobian with the batch axis last: (6, n_vars, N) for variables xT (n_vars, N).

    Same twists as :func:`jacobian` (world frame, tool point). Ops whose values are all zero in the
    batch (e.g. the virtual springs of the rigid model) are skipped in the forward pass: they
    change no frame. With ``with_pose`` also the tool frames: rotation (3, 3, N), position (3, N);
    with ``with_ops`` also the op-space Jacobian (6, n_ops, N) (last in the returned tuple).
    """
    xT = np.asarray(xT, dtype=float)
    s = chain.incidence @ xT
    C = chain.constants
    n = xT.shape[1]
    R = [[np.full(n, C[0, i, j]) for j in range(3)] for i in range(3)]
    p = [np.full(n, C[0, i, 3]) for i in range(3)]
    origins, axes = [], []
    for k, a in enumerate(chain.op_axes):
        origins.append(p)
        axes.append([R[0][a % 3], R[1][a % 3], R[2][a % 3]])
        v = s[k]
        if v.any():
            if a < 3:
                p = [p[i] + R[i][a] * v for i in range(3)]
            else:
                ci, cj = _ROT_COLUMNS[a]
                c, sn = np.cos(v), np.sin(v)
                for i in range(3):
                    Ri, Rj = R[i][ci], R[i][cj]
                    R[i] = list(R[i])
                    R[i][ci], R[i][cj] = c * Ri + sn * Rj, c * Rj - sn * Ri
        R, p = _times_constant(R, p, C[k + 1])
    J = np.empty((6, chain.n_ops, n))
    for k, a in enumerate(chain.op_axes):
        ax = axes[k]
        if a < 3:
            J[0, k], J[1, k], J[2, k] = ax
            J[3:, k] = 0.0
        else:
            r = [p[i] - origins[k][i] for i in range(3)]
            J[0, k] = ax[1] * r[2] - ax[2] * r[1]
            J[1, k] = ax[2] * r[0] - ax[0] * r[2]
            J[2, k] = ax[0] * r[1] - ax[1] * r[0]
            J[3, k], J[4, k], J[5, k] = ax
    Jv = _op_to_var_columns(chain, J)
    out = (Jv,)
    if with_pose:
        out += (np.array([[R[i][j] for j in range(3)] for i in range(3)]), np.array(p))
    if with_ops:
        out += (J,)
    return out if len(out) > 1 else Jv


def jacobian_fast(chain: Chain, x):
    """:func:`jacobian` by the batch-last kernel: tool rotation (N, 3, 3), position (N, 3),
    J (N, 6, n_vars) and the op Jacobian (N, 6, n_ops) (for :func:`load_hessian`)."""
    J, R, p, Jops = jacobian_t(chain, np.ascontiguousarray(np.atleast_2d(x).T), with_pose=True,
                               with_ops=True)
    return (np.moveaxis(R, -1, 0), np.ascontiguousarray(p.T), np.moveaxis(J, -1, 0),
            np.moveaxis(Jops, -1, 0))


def rotvec_t(M: np.ndarray) -> np.ndarray:
    """Rotation vectors (3, N) of rotation matrices M (3, 3, N), batch last.

    From the skew part and the trace (angle = atan2(|skew|, (tr - 1)/2)); angles within 1e-3 of pi,
    where that form loses accuracy, go through scipy's quaternion route."""
    v = 0.5 * np.array([M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]])
    s = np.sqrt(v[0] ** 2 + v[1] ** 2 + v[2] ** 2)
    c = 0.5 * (M[0, 0] + M[1, 1] + M[2, 2] - 1.0)
    angle = np.arctan2(s, c)
    small = s < ROTVEC_SMALL
    factor = np.where(small, 1.0 + angle ** 2 / 6.0, angle / np.where(small, 1.0, s))
    out = v * factor
    near_pi = c < -1.0 + ROTVEC_NEAR_PI
    if near_pi.any():
        out[:, near_pi] = rotvec_from_matrix(np.moveaxis(M[:, :, near_pi], -1, 0)).T
    return out


def _op_to_var_columns(chain: Chain, J: np.ndarray) -> np.ndarray:
    """J_vars = J_ops P for batch-last arrays (6, n_ops, N), as a gather plus the few extra terms
    of variables that drive several ops (exact: coefficients are applied as in P)."""
    P = chain.incidence
    first = np.argmax(P != 0, axis=0)
    out = J[:, first] * P[first, np.arange(P.shape[1])][None, :, None]
    for k, v in zip(*np.nonzero(P)):
        if k != first[v]:
            out[:, v] += P[k, v] * J[:, k]
    return out


def _times_constant(R, p, Ck):
    """(R, p) composed with a constant transform Ck on the right, skipping zero and unit entries."""
    plan = _constant_plan(Ck)
    if plan is None:
        return R, p
    t_terms, r_terms = plan
    if t_terms:
        p = [p[i] + _combine(R[i], t_terms) for i in range(3)]
    if r_terms is not None:
        R = [[_combine(R[i], r_terms[j]) for j in range(3)] for i in range(3)]
    return R, p


def _combine(row, terms):
    """sum_m row[m] * c_m over the (m, c_m) terms, with c = +-1 applied without multiplying."""
    out = None
    for m, c in terms:
        v = row[m] if c == 1.0 else (-row[m] if c == -1.0 else row[m] * c)
        out = v if out is None else out + v
    return out


_PLANS: dict = {}


def _constant_plan(Ck):
    key = Ck.tobytes()
    plan = _PLANS.get(key, False)
    if plan is False:
        t, Rc = Ck[:3, 3], Ck[:3, :3]
        t_terms = [(m, float(t[m])) for m in range(3) if t[m] != 0.0]
        r_terms = None
        if not np.array_equal(Rc, np.eye(3)):
            r_terms = [[(m, float(Rc[m, j])) for m in range(3) if Rc[m, j] != 0.0] for j in range(3)]
        plan = None if not t_terms and r_terms is None else (t_terms, r_terms)
        if len(_PLANS) < 100000:
            _PLANS[key] = plan
    return plan


#: relative singular value below which a twist direction counts as missing from a chain's motions
#: (the Jacobians' columns are normalised: a rank decision at 1e-9 is ~1e7 times their round-off)
MOBILITY_RANK_TOL = 1e-9


def mobility_projector(chains, variables, length_scale, joints) -> np.ndarray:
    """Orthogonal projectors (N, 6, 6) onto the platform twists that every chain allows with the
    joints ``joints(chain)`` (variable indices) free and the rest held, in twists scaled by
    :func:`~pkmstiff._numerics.twist_scale` (rotations times the length scale): the twists
    orthogonal to every chain's constraint wrenches (the w with J^T w = 0 over those joints), at
    the configurations ``variables`` (per chain (N, n_vars)). With the actuated and passive
    joints: the motions the actuators command (the identity for a 6-dof robot, the translations
    for a 3-PUU); with the passive joints alone: the mechanism left with the actuators locked."""
    D = twist_scale(length_scale)
    N = len(variables[0])
    walls = [[] for _ in range(N)]
    for chain, x in zip(chains, variables):
        _, J = jacobian(chain, x)
        Js = J[:, :, np.asarray(joints(chain), dtype=int)] * D[:, None]
        norms = np.linalg.norm(Js, axis=1, keepdims=True)
        U, sv, _ = np.linalg.svd(Js / np.where(norms > 0, norms, 1.0), full_matrices=True)
        rank = (sv > MOBILITY_RANK_TOL * np.maximum(sv[:, :1], 1e-300)).sum(axis=1) \
            if sv.shape[1] else np.zeros(N, dtype=int)
        for n in range(N):
            walls[n].append(U[n][:, rank[n]:])           # the chain's constraint wrenches
    P = np.empty((N, 6, 6))
    for n in range(N):
        W = np.concatenate(walls[n], axis=1)
        if W.shape[1] == 0:
            P[n] = np.eye(6)
            continue
        Uw, sw, _ = np.linalg.svd(W, full_matrices=True)
        M = Uw[:, int((sw > MOBILITY_RANK_TOL * max(sw[0], 1e-300)).sum()):]
        P[n] = M @ M.T
    return P
