"""Unloaded Cartesian stiffness by the bordered system of the paper's eq. (9).

For each chain at its posture (q, theta = 0)::

    [ S      J_q ] [ F  ]   [ dt ]
    [ J_q^T  0   ] [ dq ] = [ 0  ],      S = J_theta K_theta^-1 J_theta^T,

and the chain stiffness K_i is the upper-left 6x6 block of the inverse, found by a batched linear
solve with the right-hand side [I_6; 0]. The manipulator stiffness is K = sum_i K_i.

Numerics. Rotations are weighed against translations with the robot length scale L (twists
(v, L w), wrenches (f, m / L)) so every rank decision is unit-free. J_q is replaced by an orthonormal
basis of its range (from its SVD): the 6x6 block is unchanged, the system is better conditioned, and at
chain-singular postures (dependent passive joints, rank J_q < n) the dependent columns drop out exactly
instead of making the bordered matrix singular.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ChainRigidityError, SingularStiffnessError
from .kinematics import jacobian, jacobian_t
from .transforms import AXES
from ._kernels import use_numba

__all__ = [
    "ChainStiffness",
    "StiffnessResult",
    "chain_stiffness",
    "assert_chain_spans",
    "span_rank",
    "manipulator_stiffness",
    "describe_twist",
]

#: relative singular-value tolerance for the rank of scaled Jacobians
RANK_TOL = 1e-9
#: eigenvalue tolerance of the summed constraint projectors (manipulator rank)
MOBILITY_TOL = 1e-12


@dataclass(frozen=True, eq=False)
class ChainStiffness:
    """One chain's contribution.

    stiffness : (N, 6, 6) world frame at the tool point, (force, moment) per (translation, rotation).
    passive_rank : (N,) rank of J_q (less than n_passive at a chain-singular posture).
    constraint : (N, 6, 6) projector onto the chain's constraint wrenches in scaled coordinates
        (the complement of range J_q), used for the manipulator rank; None where the fast path of
        :func:`manipulator_stiffness` computed the stiffness.
    """

    name: str
    stiffness: np.ndarray
    passive_rank: np.ndarray
    constraint: np.ndarray


@dataclass(frozen=True, eq=False)
class StiffnessResult:
    """Cartesian stiffness of a manipulator for a batch of postures.

    Arrays have the posture's ``batch_shape`` in front (nothing for a single pose).

    Attributes
    ----------
    stiffness : (..., 6, 6)
        K with w = K t: w = (force at the tool point, moment), t = (translation, rotation), world frame.
    rank : (...,) int
        Rank of K (6 except at manipulator singularities).
    singular : (...,) bool
    unconstrained : dict {flat posture index: (k, 6) array}
        Unit twist directions (translation, rotation) along which K has no stiffness, for singular
        postures only.
    chains : tuple of ChainStiffness (flat batch axis N)
    """

    stiffness: np.ndarray
    rank: np.ndarray
    singular: np.ndarray
    unconstrained: dict
    chains: tuple
    batch_shape: tuple
    _compliance: np.ndarray

    @property
    def compliance(self) -> np.ndarray:
        """C = K^-1 (..., 6, 6). Raises :class:`SingularStiffnessError` where K is singular; use
        :meth:`compliance_masked` for a batch with singular postures."""
        if np.any(self.singular):
            flat = np.nonzero(np.ravel(self.singular))[0]
            i = int(flat[0])
            dirs = self.unconstrained[i]
            raise SingularStiffnessError(
                f"stiffness matrix is singular at {len(flat)} posture(s) (first: flat index {i}, "
                f"rank {int(np.ravel(self.rank)[i])}); unconstrained twist directions: "
                + "; ".join(describe_twist(d) for d in dirs),
                rank=np.ravel(self.rank)[flat], directions=[self.unconstrained[j] for j in flat],
                indices=flat)
        return self._compliance

    def compliance_masked(self) -> np.ma.MaskedArray:
        """Compliance as a masked array, masked at singular postures."""
        mask = np.broadcast_to(self.singular[..., None, None], self._compliance.shape)
        return np.ma.MaskedArray(self._compliance, mask=mask)

    @property
    def translational_compliance(self) -> np.ndarray:
        """Upper-left 3x3 block of the compliance (length/force), the paper's k_tran."""
        return self.compliance[..., :3, :3]

    @property
    def rotational_compliance(self) -> np.ndarray:
        """Lower-right 3x3 block of the compliance (rad/(force length)), the paper's k_rot."""
        return self.compliance[..., 3:, 3:]


def _twist_scale(L: float) -> np.ndarray:
    return np.array([1.0, 1.0, 1.0, L, L, L])


def describe_twist(t, digits: int = 3) -> str:
    """A unit twist direction as text, e.g. ``'rz'`` or ``'0.707 tx + 0.707 ty'``."""
    t = np.asarray(t, dtype=float)
    t = t / (np.abs(t).max() or 1.0)
    k = np.argmax(np.abs(t))
    t = t * np.sign(t[k])
    terms = [(c, AXES[i]) for i, c in enumerate(t) if abs(c) > 10 ** -digits]
    if len(terms) == 1:
        return terms[0][1]
    return " + ".join(f"{c:.{digits}g} {name}" for c, name in terms).replace("+ -", "- ")


def _directions(B, scale):
    """Unit twist directions (k, 6) from a basis B (k, 6) of a subspace in scaled coordinates.

    A basis from an eigen- or singular-vector solver is arbitrary, and after unscaling its members
    can all look alike (e.g. three vectors ~ tz for the space tz, rx, ry). The basis is therefore put
    in reduced row-echelon form first (pivots by QR with column pivoting, in axis order), so an
    axis-aligned subspace reads as pure axes.
    """
    B = np.asarray(B, dtype=float)
    k = len(B)
    if k > 1:
        from scipy.linalg import qr

        piv = np.sort(qr(B, pivoting=True, mode="r")[1][:k])
        B = np.linalg.solve(B[:, piv], B)
        B[np.abs(B) < 1e-12] = 0.0
    dirs = B / scale
    return dirs / np.linalg.norm(dirs, axis=1, keepdims=True)


def _null_directions(G_eig, G_vec, scale, tol):
    """Unit twist directions (k, 6) spanning the eigenvectors of small eigenvalues, unscaled."""
    return _directions(G_vec[:, G_eig <= tol].T, scale)


def span_rank(chain, x, length_scale: float, J=None):
    """How many twist directions the chain's springs and passive joints span at postures x.

    Returns
    -------
    rank : (N,) int, the rank of the scaled [J_theta, J_q] (relative singular-value tolerance
        ``RANK_TOL``; at a generic configuration a missing direction shows as a round-off-sized
        singular value, not an exact 0).
    missing : callable i -> (6 - rank[i], 6) unit twist directions not spanned at posture i.
    J : optional (N, 6, n_vars) Jacobian at x, if already computed.
    """
    if J is None:
        _, J = jacobian(chain, x)
    scale = _twist_scale(length_scale)
    col = np.where(chain.var_prismatic, 1.0, 1.0 / length_scale)
    Js = (J * scale[:, None] * col)[:, :, np.concatenate([chain.theta, chain.passive])]
    U, sv, _ = np.linalg.svd(Js, full_matrices=True)
    rank = (sv > RANK_TOL * np.maximum(sv[:, :1], 1e-300)).sum(axis=1)
    return rank, lambda i: _directions(U[i][:, rank[i]:].T, scale)


def assert_chain_spans(chain, x, length_scale: float, *, source: str | None = None,
                       J=None) -> None:
    """Raise :class:`ChainRigidityError` if, at any of the postures x (N, n_vars), the chain's virtual
    springs and passive joints together do not span all six twist directions."""
    rank, missing = span_rank(chain, x, length_scale, J)
    if np.all(rank >= 6):
        return
    i = int(np.nonzero(rank < 6)[0][0])
    dirs = missing(i)
    where = f" at posture index {i}" if len(rank) > 1 else ""
    raise ChainRigidityError(
        f"its virtual springs and passive joints span only {int(rank[i])} of 6 twist directions"
        f"{where}, so the chain would be rigid along: " + "; ".join(describe_twist(d) for d in dirs)
        + " (twists at the tool point, world frame). Add a virtual spring (spring, spring1) or a "
        "passive joint for the missing direction(s).", missing=dirs, file=source, chain=chain.name)


def chain_stiffness(chain, x, length_scale: float, *, check: bool = True,
                    source: str | None = None) -> ChainStiffness:
    """Stiffness of one chain at N postures by the bordered system (eq. 9).

    Parameters
    ----------
    chain : Chain
    x : (N, n_vars) chain variables (actuated and passive from IK, springs usually zero).
    length_scale : float
        L weighing rotations against translations (length unit).
    check : bool
        Verify that springs and passive joints span all six twist directions (ChainRigidityError).

    Returns
    -------
    ChainStiffness with stiffness (N, 6, 6) in the world frame at the tool point.
    """
    frames, J = jacobian(chain, x)
    N = J.shape[0]
    L = float(length_scale)
    scale = _twist_scale(L)
    col = np.where(chain.var_prismatic, 1.0, 1.0 / L)
    Js = J * scale[:, None] * col  # scaled Jacobian, O(1) entries
    th, qp = chain.theta, chain.passive
    if check:
        assert_chain_spans(chain, x, L, source=source, J=J)
    # S in scaled coordinates: Js_th (Cs) Js_th^T with Cs = C / (col col^T)
    C = chain.spring_matrices(x)[1] / np.outer(col[th], col[th])
    Jt = Js[:, :, th]
    S = Jt @ C @ np.swapaxes(Jt, 1, 2)
    S = 0.5 * (S + np.swapaxes(S, 1, 2))
    n = len(qp)
    eye6 = np.broadcast_to(np.eye(6), (N, 6, 6))
    if n == 0:
        Ks = np.linalg.solve(S, eye6)
        rank = np.zeros(N, dtype=int)
        projector = eye6.copy()
    else:
        U, sv, _ = np.linalg.svd(Js[:, :, qp], full_matrices=True)
        nb = min(n, 6)
        keep = sv[:, :nb] > RANK_TOL * np.maximum(sv[:, :1], 1.0)
        rank = keep.sum(axis=1)
        Ub = U[:, :, :nb] * keep[:, None, :]
        A = np.zeros((N, 6 + nb, 6 + nb))
        A[:, :6, :6] = S
        A[:, :6, 6:] = Ub
        A[:, 6:, :6] = np.swapaxes(Ub, 1, 2)
        A[:, 6 + np.arange(nb), 6 + np.arange(nb)] = ~keep
        rhs = np.zeros((N, 6 + nb, 6))
        rhs[:, :6, :] = np.eye(6)
        Ks = np.linalg.solve(A, rhs)[:, :6, :]
        projector = eye6 - Ub @ np.swapaxes(Ub, 1, 2)
    Ks = 0.5 * (Ks + np.swapaxes(Ks, 1, 2))
    K = Ks * np.outer(scale, scale)
    return ChainStiffness(chain.name, K, rank, projector)


#: pivot ratio below which the fast (Cholesky) path hands a posture to the robust (SVD) path
FAST_PIVOT_TOL = 1e-9


def chain_stiffness_fast(chain, xT, length_scale: float):
    """Chain stiffness by the null-space elimination of the bordered system, batch axis last.

    The second block row of eq. (9), J_q^T F = 0, says that the chain's wrench lies in the
    constraint space spanned by the columns of N (an orthonormal basis of the complement of
    range J_q, from a Householder QR of J_q). Writing F = N f, the first row projected on N gives
    N^T S N f = N^T dt, so the bordered system's 6x6 block is::

        K = N (N^T S N)^-1 N^T,        S = J_theta K_theta^-1 J_theta^T,

    and N^T S N is positive definite exactly when springs and passive joints span all six twist
    directions. Computed with unrolled Householder and Cholesky steps on (k, k, N) arrays
    (:mod:`pkmstiff._soa`); S itself is never formed (N^T S N = (N^T A)(N^T A)^T with
    A = J_theta chol(K_theta^-1)).

    Parameters
    ----------
    chain : Chain
    xT : (n_vars, N) chain variables, batch last.
    length_scale : float

    Returns
    -------
    Ks : (6, 6, N) chain stiffness in scaled coordinates (wrench (f, m/L) per twist (v, L w)).
    ok : (N,) bool, False where a pivot was too small (rigid direction, dependent passive joints,
        or a very ill-conditioned chain): those postures need :func:`chain_stiffness`.
    """
    from . import _soa

    L = float(length_scale)
    scale = _twist_scale(L)
    col = np.where(chain.var_prismatic, 1.0, 1.0 / L)
    J = jacobian_t(chain, xT) * scale[:, None, None] * col[None, :, None]
    th, qp = chain.theta, chain.passive
    Jt = J[:, th]
    # A = J_theta chol(K_theta^-1), so that S = A A^T
    if chain.posture_dependent:
        Lc = np.linalg.cholesky(chain.spring_matrices(xT.T)[1] / np.outer(col[th], col[th]))
        A = _soa.matmul(Jt, np.ascontiguousarray(np.moveaxis(Lc, 0, -1)))
    else:
        Lc = np.linalg.cholesky(chain.spring_compliance / np.outer(col[th], col[th]))
        A = _soa.matmul_const(Jt, Lc)
    if len(qp) == 0:
        Ls, ratio = _soa.cholesky(_soa.matmul_nt(A, A))             # S = A A^T
        return _soa.spd_inverse(Ls), ratio > FAST_PIVOT_TOL
    if len(qp) >= 6:  # no constraint wrench unless the passive joints are dependent: robust path
        return np.zeros((6, 6, J.shape[2])), np.zeros(J.shape[2], dtype=bool)
    Nc, ratio_q = _soa.complement_basis(J[:, qp])               # constraint wrenches (6, 6-n, N)
    B = _soa.matmul_tn(Nc, A)                                   # N^T A
    W = _soa.matmul_nt(B, B)                                    # N^T S N, (6-n, 6-n, N)
    Lw, ratio = _soa.cholesky(W, reference=_soa._sum0(_soa._sum0(A ** 2)))  # vs trace S
    K = _soa.matmul_nt(_soa.matmul(Nc, _soa.spd_inverse(Lw)), Nc)
    K = 0.5 * (K + np.swapaxes(K, 0, 1))
    ok = (ratio > FAST_PIVOT_TOL) & (ratio_q > 1e-6) & np.isfinite(K).all(axis=(0, 1))
    return K, ok


def manipulator_stiffness(robot, posture, *, check: bool = True, chunk: int = 4096) -> StiffnessResult:
    """Cartesian stiffness K = sum_i K_i of the manipulator at every posture of a batch.

    Parameters
    ----------
    robot : Robot
    posture : Posture (from :meth:`Robot.posture`)
    check : bool
        Check that every chain's springs and passive joints span all six twist directions
        (postures where they do not raise :class:`ChainRigidityError`).
    chunk : int
        Postures evaluated at once (memory is about 20 kB per posture and chain).

    Returns
    -------
    StiffnessResult
        Singular postures (rank < 6) are reported in ``rank``, ``singular`` and ``unconstrained``;
        their compliance is not defined (``compliance`` raises, ``compliance_masked`` masks them).

    Notes
    -----
    Regular postures take the fast path (:func:`chain_stiffness_fast`, Cholesky on batch-last
    arrays); any posture where a pivot is small -- a chain-singular posture, a manipulator
    singularity, a rigid direction, or springs many orders of magnitude apart -- is recomputed by
    the robust bordered solve (:func:`chain_stiffness`, SVD of J_q) and its rank decided from the
    chains' constraint wrenches.
    """
    if not np.all(posture.reachable):
        n_bad = int(np.sum(~posture.reachable))
        raise SingularStiffnessError(
            f"{n_bad} posture(s) of the batch are unreachable (posture.reachable is False); select "
            "the reachable ones before computing stiffness: posture.select(posture.reachable)",
            indices=np.nonzero(~posture.reachable)[0])
    N = len(posture)
    n_chain = len(robot.chains)
    K_chain = np.empty((n_chain, N, 6, 6))
    passive_rank = np.empty((n_chain, N), dtype=int)
    K = np.empty((N, 6, 6))
    compliance = np.zeros((N, 6, 6))
    rank = np.full(N, 6, dtype=int)
    unconstrained = {}
    fast_chunk = _fast_chunk_numba if use_numba() else _fast_chunk_numpy
    for start in range(0, N, chunk):
        sl = slice(start, min(N, start + chunk))
        slow = fast_chunk(robot, [x[sl] for x in posture.variables], K_chain, sl, K[sl],
                          compliance[sl])
        for i in range(n_chain):
            passive_rank[i, sl] = len(robot.chains[i].passive)
        if slow.any():
            idx = np.arange(sl.start, sl.stop)[slow]
            _robust(robot, posture, idx, check, K_chain, passive_rank, K, compliance, rank,
                    unconstrained)
    singular = rank < 6
    compliance[singular] = 0.0
    chains = tuple(ChainStiffness(c.name, K_chain[i], passive_rank[i], None)
                   for i, c in enumerate(robot.chains))
    shape = posture.batch_shape
    return StiffnessResult(
        stiffness=K.reshape(shape + (6, 6)),
        rank=rank.reshape(shape),
        singular=singular.reshape(shape),
        unconstrained=unconstrained,
        chains=chains,
        batch_shape=shape,
        _compliance=compliance.reshape(shape + (6, 6)),
    )


def _fast_chunk_numpy(robot, xs, K_chain, sl, K, C):
    """Fast path on the numpy backend for the chunk sl (chain variables xs, (n, n_vars) each):
    writes the chain stiffnesses K_chain[:, sl] (K_chain (n_chain, N, 6, 6)), their sum K and its
    inverse C (n, 6, 6), all exactly symmetric, and returns the postures that need the robust path
    (n,) bool."""
    from . import _soa

    L = robot.length_scale
    n = len(xs[0])
    Ks_sum = np.zeros((6, 6, n))
    slow = np.zeros(n, dtype=bool)
    fast = []
    for c, x in zip(robot.chains, xs):
        Ks, ok = chain_stiffness_fast(c, np.ascontiguousarray(x.T), L)
        fast.append(Ks)
        slow |= ~ok
        Ks_sum += Ks
    Lk, ratio = _soa.cholesky(Ks_sum)
    slow |= ~(ratio > FAST_PIVOT_TOL)
    C_fast = _soa.spd_inverse(Lk)
    outer = np.outer(_twist_scale(L), _twist_scale(L))
    K_chain[:, sl] = np.moveaxis(np.array(fast), -1, 1) * outer
    Ks = np.moveaxis(Ks_sum, -1, 0)
    K[:] = 0.5 * (Ks + np.swapaxes(Ks, 1, 2)) * outer
    C[:] = np.moveaxis(C_fast, -1, 0) / outer
    return slow


def _fast_chunk_numba(robot, xs, K_chain, sl, K, C):
    """:func:`_fast_chunk_numpy` by the compiled kernels."""
    from . import _kernels

    L = robot.length_scale
    n = len(xs[0])
    slow = np.zeros(n, dtype=bool)
    for i, (c, x) in enumerate(zip(robot.chains, xs)):
        Cs = None
        if c.posture_dependent:
            col = np.where(c.var_prismatic, 1.0, 1.0 / L)[c.theta]
            Cs = c.spring_matrices(x)[1] / np.outer(col, col)
        slow |= ~_kernels.chain_stiffness(c, x, L, Cs, out=K_chain[i, sl])
    slow |= ~(_kernels.sum_and_invert(K_chain, sl.start, L, K, C) > FAST_PIVOT_TOL)
    return slow


def _robust(robot, posture, idx, check, K_chain, passive_rank, K, compliance, rank, unconstrained):
    """The robust path for postures idx: bordered solves with SVD, geometric rank, LU compliance."""
    L = robot.length_scale
    scale = _twist_scale(L)
    results = [chain_stiffness(c, x[idx], L, check=check, source=robot.source)
               for c, x in zip(robot.chains, posture.variables)]
    for i, cs in enumerate(results):
        K_chain[i, idx] = cs.stiffness
        passive_rank[i, idx] = cs.passive_rank
    Ksum = sum(cs.stiffness for cs in results)
    K[idx] = Ksum
    eig, vec = np.linalg.eigh(sum(cs.constraint for cs in results))
    r = (eig > MOBILITY_TOL).sum(axis=1)
    rank[idx] = r
    for j in np.nonzero(r < 6)[0]:
        unconstrained[int(idx[j])] = _null_directions(eig[j], vec[j], scale, MOBILITY_TOL)
    regular = r == 6
    if regular.any():
        Ks = Ksum[regular] / np.outer(scale, scale)
        Cs = np.linalg.solve(Ks, np.broadcast_to(np.eye(6), Ks.shape))
        compliance[idx[regular]] = 0.5 * (Cs + np.swapaxes(Cs, 1, 2)) / np.outer(scale, scale)
