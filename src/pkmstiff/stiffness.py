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

from dataclasses import dataclass, field

import numpy as np

from . import _backends
from ._backends.numpy import chain_stiffness_fast  # noqa: F401  (public here before the backends)
from ._numerics import (ACCURACY_TOL, EPS, FAST_PIVOT_TOL, MOBILITY_TOL, RANK_TOL,  # noqa: F401
                        ROUNDOFF_TOL, not_finite as _not_finite, twist_scale as _twist_scale,
                        variable_scale)
from .errors import ChainRigidityError, NumericalError, SingularStiffnessError, names_robot_file
from .kinematics import jacobian
from .model import frozen_record
from .posture import SMALL_BATCH, Posture, limits_note, require_posture
from .transforms import AXES

__all__ = [
    "ChainStiffness",
    "StiffnessResult",
    "chain_stiffness",
    "assert_chain_spans",
    "span_rank",
    "manipulator_stiffness",
    "describe_twist",
]

# the tolerances (RANK_TOL, MOBILITY_TOL, ROUNDOFF_TOL, ACCURACY_TOL, FAST_PIVOT_TOL) are
# pkmstiff._numerics', documented there; they stay importable from here


@dataclass(frozen=True, eq=False)
class ChainStiffness:
    """One chain's contribution.

    stiffness : (N, 6, 6) world frame at the tool point, (force, moment) per (translation, rotation).
    passive_rank : (N,) rank of J_q (less than n_passive at a chain-singular posture).
    constraint : (N, 6, 6) projector onto the chain's constraint wrenches in scaled coordinates
        (the complement of range J_q), used for the manipulator rank; None where the fast path of
        :func:`manipulator_stiffness` computed the stiffness.
    error : (N,) estimated relative error of ``stiffness`` (scaled coordinates, relative to its
        largest entry) from :func:`chain_stiffness`; None where the fast path computed it.
    """

    name: str
    stiffness: np.ndarray
    passive_rank: np.ndarray
    constraint: np.ndarray
    error: np.ndarray = None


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
    posture : Posture or None
        The posture the result is of (None for a result built by hand): it names the pose and
        the joints in :meth:`to_dict`.
    """

    stiffness: np.ndarray
    rank: np.ndarray
    singular: np.ndarray
    unconstrained: dict
    chains: tuple
    batch_shape: tuple
    _compliance: np.ndarray
    posture: object = field(default=None, repr=False)

    def to_dict(self, loaded=None) -> dict:
        """The result as the JSON-ready document of ``pkmstiff analyze --json``
        (docs/json-output.md): the same keys and numbers, lists and Python numbers only.

        Parameters
        ----------
        loaded : LoadedResult, optional
            The loaded mode at the same postures (:meth:`Robot.loaded`): added as the key
            ``"loaded"``, as with ``analyze --displacement`` / ``--wrench``.

        Returns
        -------
        dict
            For a single posture the document; for a batch ``{"batch_shape": [...],
            "postures": [document, ...]}``, one document per posture in flat (C) order.

        Raises
        ------
        InputError
            A result without its posture, or ``loaded`` of another batch shape.
        """
        from ._util.resultjson import stiffness_to_dict

        return stiffness_to_dict(self, loaded)

    def save(self, path, loaded=None):
        """Write :meth:`to_dict` to ``path`` as JSON (UTF-8, strict: no NaN), the text
        ``analyze --json`` prints; returns the path (:class:`pathlib.Path`).

        Raises
        ------
        PkmstiffError
            The file cannot be written.
        """
        from ._util.resultjson import save_document

        return save_document(self.to_dict(loaded), path)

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


def describe_twist(t, digits: int = 3) -> str:
    """A twist direction as text, scaled so that its largest component is 1 (sign included),
    components below ``10**-digits`` left out: e.g. ``'rz'``, ``'1 tx + 1 ty'`` for
    (0.707, 0.707, 0, 0, 0, 0), ``'1 tx - 0.5 rz'``."""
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


# -- numerical limits -------------------------------------------------------------------------------
# Extreme but finite inputs (a spring of 1e-308, a length of 1e14) can leave float64's range (a
# product overflows) or its resolution (springs or lengths more than ~1/EPS apart in scaled units,
# so that round-off swamps the result). Such results are refused with a NumericalError naming the
# chain and the posture, never returned as NaN or as a matrix no spring system can have.

def _chain_numbers(chains, length_scale) -> str:
    """The extreme numbers of a chain (or of a tuple of chains, naming the chain), for error
    messages: the springs' smallest and largest scaled stiffness (force/length; rotations weighed by
    L) with their names, and the constant offsets' lengths."""
    L = float(length_scale)
    many = isinstance(chains, (tuple, list))
    lo = hi = None
    offsets = [np.zeros(0)]
    with np.errstate(all="ignore"):
        for chain in (chains if many else (chains,)):
            col = variable_scale(chain, L)[chain.theta]
            for b in chain.springs:
                name = f"chain {chain.name!r} spring {b.name!r}" if many else f"{b.name!r}"
                d = np.abs(np.diag(np.asarray(b.stiffness, dtype=float))) * col[list(b.theta)] ** 2
                for v in d:
                    if lo is None or v < lo[0]:
                        lo = (float(v), name)
                    if hi is None or v > hi[0]:
                        hi = (float(v), name)
            offsets.append(np.linalg.norm(chain.constants[:, :3, 3], axis=1))
        offsets = np.concatenate(offsets)
    whose = "the" if many else "its"
    parts = []
    if lo is not None:
        parts.append(f"{whose} springs' scaled stiffnesses (force/length, rotations weighed by "
                     f"L = {L:.4g}) range from {lo[0]:.3g} ({lo[1]}) to {hi[0]:.3g} ({hi[1]})")
    nonzero = offsets[offsets > 0]
    if len(nonzero):
        parts.append(f"{whose} constant offsets from {nonzero.min():.3g} to {nonzero.max():.3g} "
                     "(length unit)")
    return "; ".join(parts)


def _numerical_error(chain, length_scale, what, bad, indices=None, *, chains=()) -> NumericalError:
    """NumericalError for chain ``chain`` (None: the whole manipulator, of ``chains``) at the
    postures where ``bad`` (N,) is True; ``indices`` (N,) maps them to the flat batch indices to
    report."""
    j = np.flatnonzero(bad)
    flat = j if indices is None else np.asarray(indices)[j]
    where = f"posture index {int(flat[0])}" + (f" (and {len(flat) - 1} more)" if len(flat) > 1
                                               else "")
    numbers = _chain_numbers(chain if chain is not None else tuple(chains), length_scale)
    return NumericalError(
        (f"chain {chain.name!r} at " if chain is not None else "at ") + f"{where}: {what}"
        + (f"; {numbers}" if numbers else "")
        + ". Values that far apart leave float64's range or resolution (about 16 significant "
        "digits): check the robot file for extreme magnitudes or units", indices=flat,
        chain=None if chain is None else chain.name)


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
        with np.errstate(all="ignore"):  # lengths that overflow: refused below, with the reason
            _, J = jacobian(chain, x)
    scale = _twist_scale(length_scale)
    col = variable_scale(chain, length_scale)
    with np.errstate(all="ignore"):
        Js = (J * scale[:, None] * col)[:, :, np.concatenate([chain.theta, chain.passive])]
    bad = _not_finite(Js)
    if bad.any():
        raise _numerical_error(chain, length_scale, "the Jacobian overflows the float range", bad)
    try:
        U, sv, _ = np.linalg.svd(Js, full_matrices=True)
    except np.linalg.LinAlgError:  # finite but extreme entries: LAPACK's iteration gave up
        raise _numerical_error(chain, length_scale, "the SVD of the scaled Jacobian did not "
                               "converge", np.ones(len(Js), dtype=bool)) from None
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
                    source: str | None = None, indices=None,
                    estimate: bool = True) -> ChainStiffness:
    """Stiffness of one chain at N postures by the bordered system (eq. 9).

    Parameters
    ----------
    chain : Chain
    x : (N, n_vars) chain variables (actuated and passive from IK, springs usually zero).
    length_scale : float
        L weighing rotations against translations (length unit).
    check : bool
        Verify that springs and passive joints span all six twist directions (ChainRigidityError).
    indices : optional (N,) flat batch indices of the postures x, named in error messages.
    estimate : bool
        Estimate the result's error (``ChainStiffness.error``) and refuse it above
        :data:`ACCURACY_TOL` (default). Without it (the parallelogram's bar chains, evaluated at
        every posture, whose sum is checked as part of the manipulator) only overflow is refused.

    Returns
    -------
    ChainStiffness with stiffness (N, 6, 6) in the world frame at the tool point.

    Raises
    ------
    NumericalError
        Where a number leaves float64's range (the spring compliance or the stiffness overflows),
        the bordered system is singular to working precision although the chain spans all twists,
        or the estimated relative error of the result (``ChainStiffness.error``: first-order
        bounds of the round-off in S, in the basis of range J_q and in the LU solve) exceeds
        :data:`ACCURACY_TOL` -- springs or lengths too many orders of magnitude apart.

    Notes
    -----
    The compliance S is formed from K_theta^-1 divided by a power of two (its largest entry's), and
    the bordered system is solved with S divided by another power of two (its largest diagonal
    entry's), so that S is O(1) against the orthonormal basis of J_q: exact rescalings that keep
    the LU solve's accuracy independent of the springs' magnitude (without them a stiff robot's
    tiny S would lose digits against the unit basis) and keep S from overflowing.
    """
    with np.errstate(all="ignore"):  # lengths that overflow: refused below, with the reason
        frames, J = jacobian(chain, x)
    N = J.shape[0]
    L = float(length_scale)
    scale = _twist_scale(L)
    col = variable_scale(chain, L)
    with np.errstate(all="ignore"):
        Js = J * scale[:, None] * col  # scaled Jacobian, O(1) entries
    th = chain.theta
    if check:
        assert_chain_spans(chain, x, L, source=source, J=J)
    bad = _not_finite(Js)
    if bad.any():
        raise _numerical_error(chain, L, "the Jacobian overflows the float range", bad, indices)
    S, S_abs, sigma = _scaled_compliance(chain, x, Js, L, col, indices, estimate)
    Ks, rank, projector, lu_error, u_error = _constrained_solve(chain, Js, S, L, indices,
                                                                estimate)
    K, error = _unscaled_with_error(Ks, S_abs, sigma, scale, len(th), lu_error, u_error,
                                    estimate)
    bad = _not_finite(K)
    if bad.any():
        raise _numerical_error(chain, L, "the chain stiffness overflows the float range", bad,
                               indices)
    bad = np.zeros(N, dtype=bool) if error is None else ~(error <= ACCURACY_TOL)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise _numerical_error(
            chain, L, f"the chain stiffness has lost its accuracy: its estimated relative error "
            f"is {error[i]:.2g} (round-off in the compliance J_theta K_theta^-1 J_theta^T, whose "
            "largest terms swamp the ones that fix the stiffness; the limit is "
            f"{ACCURACY_TOL:.0e})", bad, indices)
    return ChainStiffness(chain.name, K, rank, projector, error)


def _scaled_compliance(chain, x, Js, L, col, indices, estimate):
    """The chain's spring compliance in scaled coordinates, balanced: S / sigma (N, 6, 6) with
    S = Js_th Cs Js_th^T, its entrywise rounding bound S_abs (zeros without ``estimate``) in the
    same units, and sigma (N,) (a power of two per posture); NumericalError where it leaves the
    float range (or a posture-dependent spring is singular)."""
    N = len(Js)
    th = chain.theta
    # S in scaled coordinates: Js_th (Cs) Js_th^T with Cs = C / (col col^T), formed from Cs / 2^a
    # and then divided by 2^b (a, b per posture, from the diagonals: _balance), so that the
    # bordered system sees S / sigma, sigma = 2^(a+b), with its largest diagonal entry in [1, 2)
    with np.errstate(all="ignore"):
        try:
            C = chain.spring_matrices(x)[1] / np.outer(col[th], col[th])
        except np.linalg.LinAlgError:  # a posture-dependent spring stiffness that is singular
            raise _numerical_error(chain, L, "a posture-dependent spring stiffness (parallelogram) "
                                   "is singular to working precision", np.ones(N, dtype=bool),
                                   indices) from None
        C = np.broadcast_to(C, (N,) + C.shape[1:])
        bad = _not_finite(C)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            names = [b.name for b in chain.springs
                     if not np.isfinite(C[i][np.ix_(list(b.theta), list(b.theta))]).all()]
            raise _numerical_error(chain, L, "the compliance (inverse stiffness) of spring "
                                   f"{', '.join(map(repr, names)) or '?'} overflows the float "
                                   "range", bad, indices)
        sigma = _balance(C)
        Jt = Js[:, :, th]
        Cb = C / sigma[:, None, None]
        S = Jt @ Cb @ np.swapaxes(Jt, 1, 2)
        S = 0.5 * (S + np.swapaxes(S, 1, 2))
        # |Jt| |C| |Jt|^T bounds the rounding errors of S entry by entry (a sum that cancels can
        # have |S_ij| far below its terms: a soft spring's huge compliance in some directions)
        S_abs = (np.abs(Jt) @ np.abs(Cb) @ np.swapaxes(np.abs(Jt), 1, 2) if estimate
                 else np.zeros_like(S))
        b = _balance(S)
        S = S / b[:, None, None]
        S_abs = S_abs / b[:, None, None]
        sigma = sigma * b
    bad = _not_finite(S) | _not_finite(S_abs) | ~(sigma > 0)
    if bad.any():
        raise _numerical_error(chain, L, "the spring compliance J_theta K_theta^-1 J_theta^T "
                               "leaves the float range", bad, indices)
    return S, S_abs, sigma


def _constrained_solve(chain, Js, S, L, indices, estimate):
    """The bordered system of eq. (9) with an orthonormal basis of range J_q (from its SVD), for
    the balanced S (N, 6, 6): the balanced chain stiffness Ks (N, 6, 6) (not yet symmetrized),
    rank J_q (N,), the projector onto the constraint wrenches (N, 6, 6), and the error bounds
    (N,) of the LU solve and of the basis (zeros without ``estimate``)."""
    N = len(Js)
    qp = chain.passive
    n = len(qp)
    eye6 = np.broadcast_to(np.eye(6), (N, 6, 6))
    if n == 0:
        Ks, lu_error = _bordered_solve(S, eye6, chain, L, indices, estimate)
        u_error = np.zeros(N)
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
        X, lu_error = _bordered_solve(A, rhs, chain, L, indices, estimate)
        Ks = X[:, :6, :]
        projector = eye6 - Ub @ np.swapaxes(Ub, 1, 2)
        # first-order error from the basis U of range J_q, off by |dU| <= 4 EPS cond(J_q) per
        # entry (J_q's rounding and the SVD's backward error, amplified by its conditioning):
        # dK = -(K dU X21 + X21^T dU^T K), X21 the lower block of the solution. It is large where
        # a spring is so soft along the passive joints' motions that a tilt of range J_q by round-
        # off mixes that compliance into the constraint wrenches' (a leg of 1e14 mm)
        u_error = np.zeros(N)
        if estimate:
            with np.errstate(all="ignore"):
                kept_min = np.where(keep, sv[:, :nb], np.inf).min(axis=1)
                cond_q = np.where(rank > 0, sv[:, 0] / kept_min, 1.0)
                top = np.abs(Ks).max(axis=(1, 2))
                KU = (np.abs(Ks) / np.where(top > 0, top, 1.0)[:, None, None]) @ (
                    np.ones((6, nb)) @ np.abs(X[:, 6:, :]))
                u_error = 4 * EPS * cond_q * 2 * KU.max(axis=(1, 2))
    return Ks, rank, projector, lu_error, u_error


def _unscaled_with_error(Ks, S_abs, sigma, scale, n_springs, lu_error, u_error, estimate):
    """The chain stiffness K (N, 6, 6), symmetrized and unscaled (world frame, tool point), from
    the balanced Ks, and its estimated relative error (N,) (None without ``estimate``):
    first-order bounds of the round-off in S, in the basis of range J_q and in the LU solve."""
    with np.errstate(all="ignore"):
        Ks = 0.5 * (Ks + np.swapaxes(Ks, 1, 2))  # still times sigma (balanced units)
        # first-order error of K = (S restricted to the constraint wrenches)^-1 from the errors
        # dS of S: dK = -K dS K, |dS| <= gamma |Jt| |C| |Jt|^T (gamma: the longest sum of S, over
        # the springs' variables, plus the Jacobian's own rounding), so relative to max |K|
        error = None
        if estimate:
            gamma = (2 * n_springs + 4) * EPS
            absK = np.abs(Ks)
            top = absK.max(axis=(1, 2))
            # (|K| |S|) first, then times |K| / max|K|: no intermediate larger than the bound
            s_error = gamma * ((absK @ S_abs) @ (absK / np.where(top > 0, top, 1.0)[:, None, None])
                               ).max(axis=(1, 2))
            error = np.maximum(s_error + u_error + lu_error, ROUNDOFF_TOL)
        Ks = Ks / sigma[:, None, None]
        K = Ks * np.outer(scale, scale)
    return K, error


def _balance(M) -> np.ndarray:
    """The power of two (N,) at or below the largest diagonal entry of each of the symmetric
    positive semidefinite matrices M (N, k, k) (1 where there is none): dividing by it is exact
    and brings the largest entries to O(1), the scale of the unit basis of range J_q beside them.
    (Entries that it pushes below the normal float range are more than 1e290 times smaller than
    the largest: the error estimate of :func:`chain_stiffness` refuses such a chain anyway.)"""
    d = np.diagonal(M, axis1=-2, axis2=-1)
    with np.errstate(all="ignore"):
        hi = np.where(np.isfinite(d), d, 0.0).max(axis=-1, initial=0.0)
        ok = (hi > 0) & np.isfinite(hi)
        _, e = np.frexp(np.where(ok, hi, 1.0))
    return np.where(ok, np.ldexp(1.0, e - 1), 1.0)


def _bordered_solve(A, rhs, chain, length_scale, indices, estimate=True):
    """np.linalg.solve(A, rhs) for the (N, k, k) bordered systems of a chain; returns the solution
    and a bound (N,) of its relative error, k EPS cond(A) (zeros without ``estimate``): LU with
    partial pivoting is backward stable (a backward error of a few EPS ||A|| per step, growth
    aside), and the forward error is at most cond(A) times that. A system that is singular to
    working precision (LinAlgError) is a NumericalError naming the chain and posture (the chain
    spans all six twists, checked before, so the singularity is round-off)."""
    try:
        with np.errstate(all="ignore"):
            X = np.linalg.solve(A, rhs)
    except np.linalg.LinAlgError:
        X = None
    if X is not None:
        if not estimate:
            return X, np.zeros(len(A))
        try:
            with np.errstate(all="ignore"):
                sv = np.linalg.svd(A, compute_uv=False)
                error = A.shape[-1] * EPS * sv[:, 0] / sv[:, -1]
        except np.linalg.LinAlgError:  # extreme entries: LAPACK gave up, so no digit is sure
            error = np.full(len(A), np.inf)
        return X, np.where(np.isfinite(error), error, np.inf)
    bad = np.zeros(len(A), dtype=bool)
    for i in range(len(A)):  # which postures: only after a failure
        try:
            np.linalg.solve(A[i], rhs[i])
        except np.linalg.LinAlgError:
            bad[i] = True
    if not bad.any():  # pragma: no cover - the batch failed but no single system does
        bad[:] = True
    raise _numerical_error(chain, length_scale, "the bordered system of eq. (9) is singular to "
                           "working precision although the springs and passive joints span all "
                           "six twist directions", bad, indices)


@names_robot_file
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
    chains' constraint wrenches. An empty batch gives empty results of the batch's shape.
    """
    if getattr(posture, "internal", None) is not None:
        return _preloaded(robot, posture)
    lean = _small_batch(robot, posture, check, chunk)
    if lean is not None:
        return lean
    from ._util.checks import positive_int, short_repr
    from .errors import InputError

    require_posture(robot, posture)
    if not isinstance(check, (bool, np.bool_)):
        raise InputError(f"check must be True or False, got {short_repr(check)}",
                         argument="check")
    chunk = positive_int(chunk, "chunk")
    if not np.all(posture.reachable):
        n_bad = int(np.sum(~posture.reachable))
        raise SingularStiffnessError(
            f"{n_bad} posture(s) of the batch are unreachable (posture.reachable is False)"
            f"{limits_note(posture)}; select the reachable ones before computing stiffness: "
            "posture.select(posture.reachable)",
            indices=np.nonzero(~posture.reachable)[0])
    N = len(posture)
    n_chain = len(robot.chains)
    K_chain = np.empty((n_chain, N, 6, 6))
    passive_rank = np.empty((n_chain, N), dtype=int)
    K = np.empty((N, 6, 6))
    compliance = np.zeros((N, 6, 6))
    rank = np.full(N, 6, dtype=int)
    unconstrained = {}
    stiffness_chunk = _backends.current(N * n_chain).stiffness_chunk
    for start in range(0, N, chunk):
        sl = slice(start, min(N, start + chunk))
        slow = stiffness_chunk(robot.chains, [x[sl] for x in posture.variables],
                               robot.length_scale, K_chain, start, K[sl], compliance[sl])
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
        posture=posture,
    )


def _preloaded(robot, posture) -> StiffnessResult:
    """The stiffness of assembled postures with internal forces (preloads, an elastic assembly:
    :mod:`pkmstiff.preload`): the tangent stiffness, eq. (21) of each chain at its deflected
    variables and internal wrench, summed (not eq. 9: the internal forces' geometric stiffness
    counts). Rank and free twists from the eigenvalues of its scaled symmetric part (a direction
    of no stiffness is one whose eigenvalue is within RANK_TOL of the largest); an unstable
    state (a negative eigenvalue) is not singular but has a compliance that is not positive."""
    require_posture(robot, posture)
    if not np.all(posture.reachable):
        raise SingularStiffnessError(
            f"{int(np.sum(~posture.reachable))} posture(s) of the batch are unreachable"
            f"{limits_note(posture)}; select the reachable ones before computing stiffness",
            indices=np.nonzero(~posture.reachable)[0])
    N, L = len(posture), robot.length_scale
    tangents = _chain_tangents(robot, posture)
    K = sum(tangents)
    D = _twist_scale(L)
    Ks = K / np.outer(D, D)
    eig, vec = np.linalg.eigh(0.5 * (Ks + np.swapaxes(Ks, 1, 2)))
    small = np.abs(eig) <= RANK_TOL * np.abs(eig).max(axis=1, keepdims=True)
    rank = 6 - small.sum(axis=1)
    singular = rank < 6
    unconstrained = {int(n): _directions(vec[n][:, small[n]].T, D) for n in np.nonzero(singular)[0]}
    compliance = np.zeros((N, 6, 6))
    ok = ~singular
    if ok.any():
        compliance[ok] = np.linalg.inv(Ks[ok]) / np.outer(D, D)
    chains = tuple(ChainStiffness(c.name, K_i, np.full(N, len(c.passive)), None)
                   for c, K_i in zip(robot.chains, tangents))
    shape = posture.batch_shape
    return StiffnessResult(stiffness=K.reshape(shape + (6, 6)), rank=rank.reshape(shape),
                           singular=singular.reshape(shape), unconstrained=unconstrained,
                           chains=chains, batch_shape=shape,
                           _compliance=compliance.reshape(shape + (6, 6)), posture=posture)


def _chain_tangents(robot, posture) -> list:
    """Each chain's tangent stiffness (N, 6, 6) at an assembled posture (eq. 21)."""
    from ._numerics import Scaled

    return [_backends.numpy.loaded_stiffness(c, Scaled(c, robot.length_scale),
                                             posture.variables[i], posture.internal[i], False)[0]
            for i, c in enumerate(robot.chains)]


def _small_batch(robot, posture, check, chunk):
    """The :class:`StiffnessResult` of a small batch (up to :data:`pkmstiff.posture.SMALL_BATCH`
    postures) by one robot-level call of the backend's fast path, or None where the general path
    of :func:`manipulator_stiffness` is needed: a posture not solved by this robot object (or not
    of the shapes :func:`~pkmstiff.posture.solve_posture` makes), an option that is not plain
    (``check`` not a bool, ``chunk`` not an int at least the batch), an unreachable posture, or a
    posture the fast path hands to the robust one (a small pivot, a value that is not finite).
    The general path then computes the same numbers with the same kernels and raises its errors,
    so that results and messages do not depend on the path (tests/test_single_posture.py)."""
    if (type(posture) is not Posture or posture.robot is not robot
            or (check is not True and check is not False) or type(chunk) is not int):
        return None
    N = len(posture.position)
    chains, variables = robot.chains, posture.variables
    reachable = posture.reachable
    n = len(chains)
    if (not 0 < N <= min(SMALL_BATCH, chunk) or type(variables) is not tuple
            or len(variables) != n or type(reachable) is not np.ndarray
            or reachable.shape != (N,) or not all(reachable.tolist())):
        return None
    X = posture._packed   # one posture of the single-posture path: variables are its views
    if X is None:
        for c, x in zip(chains, variables):
            if type(x) is not np.ndarray or x.shape != (N, c.n_vars) or x.dtype != np.float64:
                return None
        X = np.concatenate(variables, axis=1)
    out = np.empty((n + 2, N, 6, 6))      # the chains' K, their sum K and its inverse C
    K_chain, K, compliance = out[:n], out[n], out[n + 1]
    if _backends.function("robot_stiffness", N * n)(robot, X, K_chain, K, compliance) is not None:
        return None  # some posture needs the robust path: the general path does it all
    shape = posture.batch_shape
    rank = np.empty(shape, dtype=int)      # (np.full and np.ones cost more than this, ~0.5 us)
    rank[...] = 6
    passive_rank = np.empty((n, N), dtype=int)
    passive_rank[:] = robot.kernel_pack.n_passive[:, None]
    return frozen_record(   # every field of StiffnessResult (tests/test_single_posture.py)
        StiffnessResult,
        stiffness=K.reshape(shape + (6, 6)),
        rank=rank,
        singular=np.zeros(shape, dtype=bool),
        unconstrained={},
        chains=tuple([frozen_record(ChainStiffness, name=c.name, stiffness=K_chain[i],
                                    passive_rank=passive_rank[i], constraint=None, error=None)
                      for i, c in enumerate(chains)]),
        batch_shape=shape,
        _compliance=compliance.reshape(shape + (6, 6)),
        posture=posture,
    )


def _robust(robot, posture, idx, check, K_chain, passive_rank, K, compliance, rank, unconstrained):
    """The robust path for postures idx: bordered solves with SVD, geometric rank, LU compliance.

    Every result is checked against round-off in scaled coordinates (:data:`ROUNDOFF_TOL`): a
    chain stiffness or their sum with an eigenvalue below minus the round-off bound is garbage
    (NumericalError); eigenvalues of the sum within the bound of zero are zero, so a posture that
    the chains' constraint wrenches make regular can still be singular to working precision (a
    spring many orders of magnitude softer than the rest); then its rank and unconstrained
    directions come from those eigenvalues. Unlike the fast path's Cholesky pivots, these checks
    cost an eigendecomposition per posture: only the robust path's few postures pay it."""
    L = robot.length_scale
    scale = _twist_scale(L)
    outer = np.outer(scale, scale)
    results = [chain_stiffness(c, x[idx], L, check=check, source=robot.source, indices=idx)
               for c, x in zip(robot.chains, posture.variables)]
    # error bound of the sum's eigenvalues: a chain's entries are off by at most error_i max|K_i|
    # <= error_i lambda_max(K_i) (K_i is semidefinite), its 2-norm by 6 times that (6 x 6). Below
    # minus that bound no round-off explains an eigenvalue: garbage. The a-priori bound is
    # pessimistic for springs far apart (a stiff direction's error says little about a soft one),
    # so zero eigenvalues (the rank) are decided on round-off alone (ROUNDOFF_TOL), as before.
    noise = np.zeros(len(idx))      # indefiniteness bound of the sum
    zero = np.zeros(len(idx))       # round-off bound of the sum (rank)
    for i, (c, cs) in enumerate(zip(robot.chains, results)):
        ev = np.linalg.eigvalsh(cs.stiffness / outer)
        tol = np.maximum(6 * cs.error, ROUNDOFF_TOL)
        bad = ev[:, 0] < -tol * ev[:, -1]
        if bad.any():
            j = int(np.flatnonzero(bad)[0])
            raise _numerical_error(
                c, L, f"the computed chain stiffness is indefinite (scaled eigenvalues from "
                f"{ev[j, 0]:.3g} to {ev[j, -1]:.3g}; its error bound allows {tol[j]:.2g} of the "
                "largest below zero): round-off has swamped it, so no spring system has it", bad,
                idx)
        noise += tol * ev[:, -1]
        zero += ROUNDOFF_TOL * ev[:, -1]
        K_chain[i, idx] = cs.stiffness
        passive_rank[i, idx] = cs.passive_rank
    with np.errstate(over="ignore", invalid="ignore"):
        Ksum = sum(cs.stiffness for cs in results)
    bad = _not_finite(Ksum)
    if bad.any():
        raise _numerical_error(None, L, "the manipulator stiffness (the sum of the chains') "
                               "overflows the float range", bad, idx, chains=robot.chains)
    K[idx] = Ksum
    Ks = Ksum / outer
    k_eig, k_vec = np.linalg.eigh(Ks)
    # a largest eigenvalue this small has lost digits to subnormal numbers (or is 0): underflow
    bad = ~(k_eig[:, -1] * ROUNDOFF_TOL >= np.finfo(float).tiny) | (k_eig[:, 0] < -noise)
    if bad.any():
        j = int(np.flatnonzero(bad)[0])
        what = ("is indefinite" if k_eig[j, 0] < -noise[j] else "underflows the float range")
        raise _numerical_error(
            None, L, f"the computed manipulator stiffness {what} (scaled eigenvalues from "
            f"{k_eig[j, 0]:.3g} to {k_eig[j, -1]:.3g}): the springs' stiffnesses or the lengths "
            "are too many orders of magnitude apart (or too extreme) for float64", bad, idx,
            chains=robot.chains)
    numeric = (k_eig > zero[:, None]).sum(axis=1)
    eig, vec = np.linalg.eigh(sum(cs.constraint for cs in results))
    r = (eig > MOBILITY_TOL).sum(axis=1)
    lost = (r == 6) & (numeric < 6)  # constrained geometrically, singular to working precision
    r = np.where(lost, numeric, r)
    rank[idx] = r
    for j in np.nonzero(r < 6)[0]:
        unconstrained[int(idx[j])] = (
            _null_directions(k_eig[j], k_vec[j], scale, zero[j]) if lost[j]
            else _null_directions(eig[j], vec[j], scale, MOBILITY_TOL))
    regular = r == 6
    if regular.any():
        Cs = np.linalg.solve(Ks[regular], np.broadcast_to(np.eye(6), Ks[regular].shape))
        with np.errstate(over="ignore", invalid="ignore"):
            Creg = 0.5 * (Cs + np.swapaxes(Cs, 1, 2)) / outer
        bad = _not_finite(Creg)
        if bad.any():
            raise _numerical_error(None, L, "the compliance K^-1 overflows the float range",
                                   bad, idx[regular], chains=robot.chains)
        compliance[idx[regular]] = Creg
