"""Inverse kinematics of the rigid model (theta = 0): platform pose -> actuated and passive coordinates.

A general batched Levenberg-Marquardt solver on each chain's six pose equations, so that any chain a
robot file describes works (closed forms may be added later as fast paths). Rotations are weighed
against translations with the robot's length scale, so tolerances are in length units.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from . import _backends
from ._util.checks import choice, positive_float, positive_int, short_repr
from .errors import InputError, UnreachablePoseError
from .model import RobotModel, frozen_record
from .kinematics import forward, pose_error
from .transforms import is_rotation, matrix_from_rotvec, rotvec_from_matrix

__all__ = ["Posture", "LimitViolation", "solve_posture", "chain_ik", "limits_check", "MAX_ITER",
           "ROTATION_FORMS"]

#: the largest ``max_iter`` accepted: the solver converges in tens of iterations where it converges
#: at all (the default is 100; a hopeless pose stops once its damping passes 1e12), so a larger
#: limit only turns a mistyped value into a long run
MAX_ITER = 10_000
#: how an array given as ``rotation`` is read (a scipy ``Rotation`` needs no form)
ROTATION_FORMS = ("auto", "rotvec", "matrix")


@dataclass(frozen=True, eq=False)
class Posture:
    """Configurations of the rigid model for a batch of platform poses.

    Attributes
    ----------
    robot : Robot
    position : ndarray (N, 3)
        Tool point in the world frame (length unit).
    rotation : ndarray (N, 3)
        Platform orientation as a rotation vector (rad), world frame.
    variables : tuple of ndarray, one (N, n_vars) per chain
        All chain variables (springs at zero).
    residual : ndarray (N, n_chains)
        Final IK residual, ``|(dp, L * dphi)|`` in length units (L = robot length scale); inf for
        a pose that was not finite (marked, not solved).
    iterations : ndarray (n_chains,) of int
        Iterations the solver used per chain (the maximum over the batch).
    reachable : ndarray (N,) of bool
        False where some chain found no exact solution, where the solution puts a joint outside
        its limits (:attr:`out_of_limits`), or where the pose was not finite (only with
        ``on_unreachable="mark"``).
    batch_shape : tuple
        Shape of the batch as given by the caller; () for a single pose.
    limit_violation : LimitViolation or None
        The first joint outside its limits at each posture (chain order), None where no chain
        has limits; see :attr:`out_of_limits`.
    internal : tuple of ndarray (N, 6) per chain, or None
        For an assembled equilibrium with internal forces (preloaded springs, an elastic
        assembly: :mod:`pkmstiff.preload`): the wrench (force at the tool point, moment; world
        frame) the platform applies to each chain, summing to zero; ``variables`` then hold the
        springs' deflections theta_0. None for the rigid model (springs zero, no internal force).
    """

    robot: object
    position: np.ndarray
    rotation: np.ndarray
    variables: tuple
    residual: np.ndarray
    iterations: np.ndarray
    reachable: np.ndarray
    batch_shape: tuple = ()
    limit_violation: "LimitViolation | None" = None
    internal: tuple | None = None
    # the single-posture path's robot-level variables (1, n_vars total), of which ``variables``
    # are views (column blocks), so that the stiffness need not pack them again; None otherwise
    # (not an argument: a Posture built or replaced by hand never has it)
    _packed: np.ndarray = field(default=None, init=False, repr=False)

    def __len__(self) -> int:
        return len(self.position)

    @property
    def out_of_limits(self) -> np.ndarray:
        """(N,) bool: True where every chain reached the pose but some joint lies outside its
        limits (such a posture is not :attr:`reachable`); all False for a robot without limits.
        :attr:`limit_violation` names the joint and its value."""
        v = self.limit_violation
        return np.zeros(len(self.position), dtype=bool) if v is None else v.chain >= 0

    def __repr__(self) -> str:
        # a summary: the dataclass's default would print the whole robot and every array
        n, reachable = len(self.position), int(np.count_nonzero(self.reachable))
        name = getattr(self.robot, "name", None)
        return (f"Posture(robot={name!r}, postures={n}, batch_shape={tuple(self.batch_shape)}, "
                f"reachable={reachable} of {n})")

    def _chain_index(self, chain) -> int:
        names = [c.name for c in self.robot.chains]
        if isinstance(chain, (int, np.integer)) and not isinstance(chain, (bool, np.bool_)):
            if -len(names) <= chain < len(names):
                return int(chain) % len(names)
            raise InputError(f"chain index {int(chain)} is out of range for a robot with "
                             f"{len(names)} chains", argument="chain")
        if isinstance(chain, str) and chain in names:
            return names.index(chain)
        raise InputError(f"no chain named {short_repr(chain)}; the robot's chains are "
                         f"{_names(names)}", argument="chain")

    def select(self, which) -> "Posture":
        """The postures picked by ``which`` (a boolean mask or indices over the flat batch), as a
        flat batch, e.g. ``posture.select(posture.reachable)`` before computing stiffness."""
        idx = _selection(which, len(self))
        v = self.limit_violation
        return Posture(self.robot, self.position[idx], self.rotation[idx],
                       tuple(v[idx] for v in self.variables), self.residual[idx], self.iterations,
                       self.reachable[idx], (len(idx),), None if v is None else v.select(idx),
                       None if self.internal is None else tuple(w[idx] for w in self.internal))

    def actuated(self, chain) -> np.ndarray:
        """Actuated coordinates of one chain (by name or index), shape batch_shape + (n_actuated,)."""
        i = self._chain_index(chain)
        values = self.variables[i][:, self.robot.chains[i].actuated]
        return values.reshape(self.batch_shape + values.shape[1:])

    def passive(self, chain) -> np.ndarray:
        """Passive joint coordinates of one chain, shape batch_shape + (n_passive,)."""
        i = self._chain_index(chain)
        values = self.variables[i][:, self.robot.chains[i].passive]
        return values.reshape(self.batch_shape + values.shape[1:])


@dataclass(frozen=True, eq=False)
class LimitViolation:
    """The first joint outside its limits at each posture of a batch (chains in order, then
    their variables in order), for a robot with joint limits.

    Attributes
    ----------
    robot : Robot
    chain : ndarray (N,) of int
        Index of the chain, -1 where every joint is within its limits (or the pose was not
        reached, so that its joint values mean nothing).
    variable : ndarray (N,) of int
        Index of the joint among that chain's variables (``chain.variables[i].label`` names
        it), -1 where none.
    value : ndarray (N,)
        Its value (length unit, or rad as the posture reports it: revolute values in
        (-pi, pi]), NaN where none.
    count : ndarray (N,) of int
        How many joints of all chains lie outside their limits at the posture.
    """

    robot: object
    chain: np.ndarray
    variable: np.ndarray
    value: np.ndarray
    count: np.ndarray

    def select(self, idx) -> "LimitViolation":
        """The rows ``idx`` (flat indices or a mask)."""
        return LimitViolation(self.robot, self.chain[idx], self.variable[idx], self.value[idx],
                              self.count[idx])

    def describe(self, i: int) -> str:
        """Posture ``i``'s first violation in words: the chain, the joint, its value and limits;
        "" where it has none."""
        c = int(self.chain[i])
        if c < 0:
            return ""
        chain, v = self.robot.chains[c], int(self.variable[i])
        lo, hi = (float(b[v]) for b in chain.joint_limits)
        angle = not chain.variables[v].prismatic
        more = f" ({int(self.count[i])} joints out of limits)" if self.count[i] > 1 else ""
        return (f"chain {chain.name!r} needs joint {chain.variables[v].label!r} at "
                f"{_joint_value(self.value[i], angle)}, outside its limits "
                f"[{_joint_value(lo, angle)}, {_joint_value(hi, angle)}]{more}")


def _joint_value(value, angle) -> str:
    """A joint value for a message: a length, or an angle in rad with its degrees."""
    value = float(value)
    return f"{value:.6g}" if not angle or not np.isfinite(value) else \
        f"{value:.6g} rad ({np.rad2deg(value):.4g} deg)"


def _outside(chain, x, tol, L) -> np.ndarray:
    """(N, k) bool: which of the chain's limited joints (:attr:`Chain.limited`) lie outside their
    limits at its variables x (N, n_vars).

    A value within the IK's resolution of a bound (``tol`` for lengths, ``tol / L`` rad) is
    within. A revolute joint with both bounds finite is compared modulo 2 pi (the IK reports it
    in (-pi, pi]: limits [0, 270deg] hold -100deg, i.e. 260deg)."""
    k = chain.limited
    lower, upper = chain.joint_limits
    lo, hi, xk = lower[k], upper[k], x[:, k]
    prismatic = chain.var_prismatic[k]
    slack = np.where(prismatic, tol, tol / L)
    out = (xk < lo - slack) | (xk > hi + slack)
    periodic = ~prismatic & np.isfinite(lo) & np.isfinite(hi)
    if periodic.any():
        lo_p, span, s = lo[periodic], (hi - lo)[periodic], slack[periodic]
        d = np.mod(xk[:, periodic] - lo_p + s, 2 * np.pi) - s   # in [-s, 2 pi - s)
        out[:, periodic] = (span < 2 * np.pi - 2 * s) & (d > span + s)
    return out


def limits_check(robot, variables, reached, tol) -> LimitViolation | None:
    """The joints outside their limits at N postures: a :class:`LimitViolation`, or None for a
    robot without joint limits.

    Parameters
    ----------
    robot : RobotModel
    variables : tuple of ndarray, one (N, n_vars) per chain
    reached : ndarray (N,) of bool
        The postures whose joint values mean something (every chain reached the pose); the
        others are never reported out of limits.
    tol : float
        The IK tolerance (length units), the slack at the bounds.
    """
    if not robot.has_joint_limits:
        return None
    N, L = len(reached), robot.length_scale
    chain_of, variable = np.full(N, -1), np.full(N, -1)
    value, count = np.full(N, np.nan), np.zeros(N, dtype=int)
    for c, (chain, x) in enumerate(zip(robot.chains, variables)):
        if not len(chain.limited):
            continue
        with np.errstate(invalid="ignore"):  # a marked pose's NaN values: not reached
            out = _outside(chain, np.asarray(x), tol, L) & reached[:, None]
        count += out.sum(axis=1)
        first = out.any(axis=1) & (chain_of < 0)
        if first.any():
            v = chain.limited[np.argmax(out[first], axis=1)]
            chain_of[first], variable[first] = c, v
            value[first] = np.asarray(x)[first, v]
    return LimitViolation(robot, chain_of, variable, value, count)


def _raise_out_of_limits(violation, p, r, residual):
    """An UnreachablePoseError for the first posture of ``violation`` outside the limits (poses
    p, r (N, 3)), naming the chain, the joint, its value and its limits."""
    bad = np.flatnonzero(violation.chain >= 0)
    i = int(bad[0])
    where = f" (posture index {i} of {len(p)})" if len(p) > 1 else ""
    chain = violation.robot.chains[int(violation.chain[i])]
    v = int(violation.variable[i])
    err = UnreachablePoseError(
        f"the pose position {_fmt(p[i])}, rotation {_fmt(r[i])}{where} is out of the joint "
        f"limits: {violation.describe(i)}; {bad.size} of {len(p)} poses out of limits "
        "(on_unreachable='mark' marks them in posture.out_of_limits and solves the others)",
        residual=residual[bad], indices=bad, chain=chain.name)
    err.joint, err.value = chain.variables[v].label, float(violation.value[i])
    err.limits = tuple(float(b[v]) for b in chain.joint_limits)
    raise err


def limits_note(posture) -> str:
    """The out-of-limits part of a refusal of unreachable postures (``robot.stiffness``,
    ``robot.loaded``): "" where none of ``posture``'s postures is out of its joint limits (a
    robot without limits: the message as before), else ``", k of them out of the joint limits
    (posture.out_of_limits; the first, posture index i: <LimitViolation.describe(i)>)"``."""
    v = getattr(posture, "limit_violation", None)
    if v is None:
        return ""
    out = np.flatnonzero(np.asarray(v.chain) >= 0)
    if not out.size:
        return ""
    i = int(out[0])
    return (f", {out.size} of them out of the joint limits (posture.out_of_limits; the first, "
            f"posture index {i}: {v.describe(i)})")


def chain_ik(chain, position, rotation_matrix, *, length_scale, initial=None, tol=None,
             max_iter=100):
    """Solve one chain's inverse kinematics for N target tool poses (batched Levenberg-Marquardt).

    Parameters
    ----------
    chain : Chain
    position : (N, 3) target tool points, world frame.
    rotation_matrix : (N, 3, 3) target tool orientations, world frame.
    length_scale : float, L weighing rotations (rad) against lengths.
    initial : optional (N, n_vars) or (n_vars,) starting values; default the chain's ``initial``.
    tol : residual tolerance in length units; default ``1e-10 * L``.
    max_iter : iteration limit.

    Returns
    -------
    x : (N, n_vars) variable values (springs zero), revolute values wrapped to (-pi, pi].
    residual : (N,) final residual (length units).
    iterations : int
    """
    N = len(position)
    L = positive_float(length_scale, "length_scale")
    tol = _ik_tolerance(tol, L)
    max_iter = positive_int(max_iter, "max_iter", maximum=MAX_ITER)
    x0 = np.array(np.broadcast_to(chain.initial if initial is None else initial, (N, chain.n_vars)),
                  dtype=float)
    x0[:, chain.theta] = chain.preload_deflection
    if initial is None:   # every row starts alike: the start's one row says which columns move
        start = np.array(chain.initial, dtype=float)
        start[chain.theta] = chain.preload_deflection
    else:
        start = x0.copy()
    x, residual, iterations = _backends.current(N).inverse_kinematics(
        chain, x0, position, rotation_matrix, L, tol, max_iter)
    return _wrap_angles(chain, x, start), residual, iterations


def _wrap_angles(chain, x, start):
    """Revolute variables of x (N, n_vars) wrapped to (-pi, pi], in place: those the IK solves
    for, and the others (kept at their values in ``start``, (n_vars,) or (N, n_vars)) where not
    all +0 (the springs, mostly: on +0 the wrap gives +0, bit for bit, so these are skipped)."""
    revolute = ~chain.var_prismatic
    cols = revolute.copy()
    others = np.flatnonzero(revolute)
    others = others[~np.isin(others, chain.ik_unknowns)]
    if len(others):
        block = start[..., others].reshape(-1, len(others))
        cols[others[~np.any((block != 0.0) | np.signbit(block), axis=0)]] = False
    if cols.any():
        x[:, cols] = np.mod(x[:, cols] + np.pi, 2 * np.pi) - np.pi
    return x


def _names(names, limit=12) -> str:
    """Chain names for a message: ``'x', 'y', 'z'`` (the first ``limit`` and a count)."""
    names = list(names)
    text = ", ".join(short_repr(n, 40) for n in names[:limit])
    return text + (f", ... ({len(names)} chains)" if len(names) > limit else "")


def _selection(which, n) -> np.ndarray:
    """Flat indices (k,) picked by a boolean mask of length n or by integer indices in [-n, n)."""
    try:
        w = np.asarray(which)
    except Exception:  # noqa: BLE001 - ragged or odd input: say what is accepted
        w = np.asarray(None)
    if w.dtype == bool:
        w = w.reshape(-1)
        if len(w) != n:
            raise InputError(f"a boolean selection must have one entry per posture ({n}), got "
                             f"{len(w)}", argument="which")
        return np.flatnonzero(w)
    if w.dtype.kind not in "iu" and not (w.size == 0 and w.dtype.kind == "f"):
        raise InputError("which must be a boolean mask or integer indices over the flat batch, "
                         f"got {short_repr(which)}", argument="which")
    w = w.astype(int).reshape(-1)
    out = (w < -n) | (w >= n)
    if out.any():
        raise InputError(f"posture index {int(w[out][0])} is out of range for a batch of {n}",
                         argument="which", rows=np.flatnonzero(out))
    return np.arange(n)[w]


def _real_array(value, name) -> np.ndarray:
    """``value`` as a float array; strings, bools, complex numbers and ragged lists are refused
    (not coerced), a number too large for a float is an error naming ``name``."""
    try:
        a = np.asarray(value)
    except (TypeError, ValueError, OverflowError):
        a = None
    if a is not None and a.dtype.kind == "O":
        import numbers

        if all(isinstance(v, numbers.Real) and not isinstance(v, bool) for v in a.flat):
            try:
                a = a.astype(float)
            except OverflowError:
                raise InputError(f"{name} has a number too large for a float",
                                 argument=name) from None
    if a is None or a.dtype.kind not in "iuf":
        what = "complex numbers" if a is not None and a.dtype.kind == "c" else short_repr(value)
        raise InputError(f"{name} must be an array of real numbers, got {what}", argument=name)
    return a.astype(float, copy=False)


def _broadcasts(a, b) -> bool:
    try:
        np.broadcast_shapes(a, b)
    except ValueError:
        return False
    return True


def _rotation_defect(R):
    """Per matrix of R (..., 3, 3): largest entry of |R^T R - I| and the determinant (NaN where R
    is not finite)."""
    finite = np.isfinite(R).all(axis=(-2, -1))
    Rf = np.where(finite[..., None, None], R, np.eye(3))
    defect = np.abs(np.swapaxes(Rf, -1, -2) @ Rf - np.eye(3)).max(axis=(-2, -1), initial=0.0)
    det = np.linalg.det(Rf) if Rf.size else np.zeros(Rf.shape[:-2])
    return np.where(finite, defect, np.nan), np.where(finite, det, np.nan)


def _matrix_limit(tol_rot) -> float:
    """The largest deviation from orthonormality, max |R^T R - I|, accepted in a rotation matrix.

    A rotation matrix computed in float64 (products of a few elementary rotations) is orthonormal
    to a few machine epsilons per product; 64 eps leaves room for ~20 products. Beyond the IK's own
    rotation resolution ``tol / L`` (rad; 1e-10 by default) the orientation asked for is not
    defined to the precision the IK solves to (the nearest rotation is about half the deviation
    away), so a larger deviation is a wrong matrix, not round-off."""
    return max(float(tol_rot), 64 * np.finfo(float).eps)


def _check_matrices(R, limit, *, hint=""):
    """Raise InputError at the first finite matrix of R (..., 3, 3) that is not a rotation."""
    defect, det = _rotation_defect(R)
    bad = (defect > limit) | (det <= 0)
    if bad.any():
        flat = np.flatnonzero(bad.reshape(-1))
        i = int(flat[0])
        where = (f" at batch index {tuple(map(int, np.unravel_index(i, bad.shape)))}"
                 if bad.ndim else "")
        d, dt = float(defect.reshape(-1)[i]), float(det.reshape(-1)[i])
        what = (f"has determinant {dt:.3g} (a reflection, not a rotation)" if dt <= 0 else
                f"is not orthonormal: max |R^T R - I| = {d:.3g}, more than {limit:.3g}")
        raise InputError(
            f"rotation matrix{where} {what}; pass orthonormal matrices with determinant +1 "
            f"(scipy's Rotation.from_matrix(R) takes the nearest rotation of a rough one){hint}",
            argument="rotation", rows=flat)


def _rotation_vectors(rotation, position_shape, rotation_form, tol_rot):
    """The rotation argument as rotation vectors (..., 3), NaN where it is not finite.

    Accepted: None (zero), a scipy ``Rotation`` (single or stacked), rotation vectors (..., 3) and
    rotation matrices (..., 3, 3). ``rotation_form`` ("auto", "rotvec", "matrix") says how an
    array is read; "auto" reads an array ending in (3, 3) as matrices when its leading shape is the
    positions' batch shape (a single 3x3 matrix for a single position), otherwise as rotation
    vectors, unless both readings are possible, which is an error saying how to choose."""
    choice(rotation_form, "rotation_form", ROTATION_FORMS)
    if rotation is None:
        return np.zeros(3)
    if is_rotation(rotation):
        if rotation_form != "auto":
            raise InputError(f"rotation_form={rotation_form!r} applies to arrays; a scipy "
                             "Rotation needs none (leave rotation_form='auto')",
                             argument="rotation_form")
        return rotation.as_rotvec()
    a = _real_array(rotation, "rotation")
    batch = tuple(position_shape[:-1])
    is_3x3 = a.ndim >= 2 and a.shape[-2:] == (3, 3)
    limit = _matrix_limit(tol_rot)
    how = ("; say how to read it with rotation_form='matrix' or rotation_form='rotvec', or pass a "
           "scipy Rotation (Rotation.from_matrix(R) or Rotation.from_rotvec(r))")
    if rotation_form == "rotvec" or (rotation_form == "auto" and not is_3x3):
        if a.shape[-1:] != (3,):
            raise InputError("rotation must be rotation vectors of shape (..., 3), rotation "
                             f"matrices of shape (..., 3, 3) or a scipy Rotation, got shape "
                             f"{a.shape}", argument="rotation")
        return a
    if not is_3x3:
        raise InputError(f"rotation_form='matrix' needs rotation of shape (..., 3, 3), got shape "
                         f"{a.shape}", argument="rotation")
    lead_m, lead_v = a.shape[:-2], a.shape[:-1]
    if rotation_form == "auto" and lead_m != batch:
        m_ok = _broadcasts(lead_m, batch)
        if m_ok:
            defect, det = _rotation_defect(a)
            m_ok = bool(np.all((defect <= limit) & (det > 0)))
        v_ok = _broadcasts(lead_v, batch)
        if m_ok and v_ok:
            raise InputError(
                f"rotation of shape {a.shape} with positions of shape {tuple(position_shape)} is "
                f"ambiguous: it reads as rotation matrices (batch shape {lead_m}) and as rotation "
                f"vectors (batch shape {lead_v}){how}", argument="rotation")
        if v_ok:
            return a
        if not _broadcasts(lead_m, batch):
            raise InputError(f"rotation of shape {a.shape} does not broadcast against positions "
                             f"of shape {tuple(position_shape)}, as rotation vectors or as "
                             f"rotation matrices", argument="rotation")
    _check_matrices(a, limit, hint="" if rotation_form == "matrix" else
                    "; if these are rotation vectors, say rotation_form='rotvec'")
    out = np.full(a.shape[:-1], np.nan)
    finite = np.isfinite(a).all(axis=(-2, -1))
    if finite.any():
        out[finite] = rotvec_from_matrix(a[finite])
    return out


def _batch(position, rotation, rotation_form="auto", tol_rot=0.0):
    """Flat positions and rotation vectors (N, 3) (non-finite rows kept), the batch shape and the
    flat rows that are not finite."""
    position = _real_array(position, "position")
    if position.shape[-1:] != (3,):
        raise InputError(f"position must have shape (..., 3), got {position.shape}",
                         argument="position")
    rotation = _rotation_vectors(rotation, position.shape, rotation_form, tol_rot)
    try:
        shape = np.broadcast_shapes(position.shape, rotation.shape)
    except ValueError:
        raise InputError(f"rotation of shape {rotation.shape} (as rotation vectors) does not "
                         f"broadcast against positions of shape {position.shape}",
                         argument="rotation") from None
    batch_shape = shape[:-1]
    flat_p = np.broadcast_to(position, shape).reshape(-1, 3).copy()
    flat_r = np.broadcast_to(rotation, shape).reshape(-1, 3).copy()
    bad = np.flatnonzero(~(np.isfinite(flat_p).all(axis=1) & np.isfinite(flat_r).all(axis=1)))
    return flat_p, flat_r, batch_shape, bad


def _ik_tolerance(tol, L) -> float:
    """The IK residual tolerance (length units): default 1e-10 L; at least eps L, because the
    residual is a difference of coordinates of size ~L, each rounded to about eps L."""
    if tol is None:
        return 1e-10 * L
    tol = positive_float(tol, "tol")
    floor = np.finfo(float).eps * L
    if tol < floor:
        raise InputError(f"tol must be at least {floor:.3g} (machine epsilon times the robot's "
                         f"length scale {L:.4g}, the round-off of a pose error), got {tol:.3g}",
                         argument="tol")
    return tol


def _initial_values(robot, initial, N, batch_shape):
    """{chain name: (n_vars,) or (N, n_vars)} from the ``initial`` argument, checked."""
    if initial is None:
        return {}
    if not isinstance(initial, Mapping):
        raise InputError("initial must be a dict {chain name: starting values}, got "
                         f"{short_repr(initial)}", argument="initial")
    names = [c.name for c in robot.chains]
    unknown = [k for k in initial if k not in names]
    if unknown:
        raise InputError(f"initial names no chain of this robot: {_names(unknown, 5)}; the "
                         f"robot's chains are {_names(names)}", argument="initial")
    out = {}
    for chain in robot.chains:
        value = initial.get(chain.name)
        if value is None:
            continue
        name = f"initial[{chain.name!r}]"
        v = _real_array(value, name)
        n = chain.n_vars
        if v.shape[-1:] != (n,) or v.shape[:-1] not in ((), (N,), tuple(batch_shape)):
            raise InputError(f"{name} must have shape ({n},) (all the chain's variables) or one "
                             f"row per pose, ({N}, {n}), got {v.shape}", argument="initial")
        v = v.reshape(-1, n) if v.ndim > 1 else v
        bad = np.flatnonzero(~np.isfinite(v.reshape(-1, n)).all(axis=1))
        if bad.size:
            raise InputError(f"{name} must be finite numbers; NaN or inf found"
                             + (f" (row {int(bad[0])})" if v.ndim > 1 else ""),
                             argument="initial", rows=bad)
        out[chain.name] = v
    return out


def require_posture(robot, posture, name: str = "posture") -> None:
    """Raise InputError unless ``posture`` is a :class:`Posture` solved for ``robot`` (the same
    object, or a robot with the same chains and geometry, e.g. one differing in stiffness only)."""
    if not isinstance(robot, RobotModel):
        raise InputError(f"robot must be a pkmstiff Robot (pkmstiff.load or Robot(...)), got "
                         f"{short_repr(robot)}", argument="robot")
    if not isinstance(posture, Posture):
        raise InputError(f"{name} must be a Posture from robot.posture(position, rotation), got "
                         f"{short_repr(posture)}", argument=name)
    if posture.robot is not robot and not _same_geometry(posture.robot, robot):
        other = getattr(posture.robot, "name", None)
        raise InputError(f"{name} was solved for another robot ({short_repr(other)}, not "
                         f"{short_repr(robot.name)}): its chains or geometry differ; solve it "
                         f"with this robot's posture()", argument=name)
    N = len(posture.position)
    if len(posture.variables) != len(robot.chains) or np.shape(posture.reachable) != (N,):
        raise InputError(f"{name} does not match the robot: {len(posture.variables)} chains' "
                         f"variables for {len(robot.chains)} chains; build postures with "
                         "robot.posture()", argument=name)
    for chain, x in zip(robot.chains, posture.variables):
        if np.shape(x) != (N, chain.n_vars):
            raise InputError(f"{name}: chain {chain.name!r} variables have shape {np.shape(x)}, "
                             f"expected ({N}, {chain.n_vars}); build postures with "
                             "robot.posture()", argument=name)


def _same_geometry(a, b) -> bool:
    """True if robots a and b have the same chains (names, variables, ops, constant transforms)."""
    chains_a, chains_b = getattr(a, "chains", None), getattr(b, "chains", None)
    if chains_a is None or len(chains_a) != len(chains_b):
        return False
    for ca, cb in zip(chains_a, chains_b):
        if (ca.name != cb.name or ca.n_vars != cb.n_vars
                or not np.array_equal(ca.op_axes, cb.op_axes)
                or not np.array_equal(ca.incidence, cb.incidence)
                or not np.array_equal(ca.constants, cb.constants)
                or [v.role for v in ca.variables] != [v.role for v in cb.variables]):
            return False
    return True


def _solve_chain(chain, start, rows, ps, rs, Rm, L, tol, max_iter, on_unreachable):
    """One chain's IK at the poses solved (ps, rs; rotation matrices Rm), from its starting
    values ``start`` ((n_vars,), (N, n_vars) over the whole batch, or None); raises
    UnreachablePoseError for an unreachable pose unless ``on_unreachable`` is "mark"."""
    if start is not None and start.ndim == 2:
        start = start[rows]
    # a pose far outside the float range of the chain (1e308) overflows the pose error: its
    # residual is inf and the pose is reported unreachable below, so numpy need not warn
    with np.errstate(over="ignore", invalid="ignore"):
        x, res, it = chain_ik(chain, ps, Rm, length_scale=L, initial=start, tol=tol,
                              max_iter=max_iter)
    bad = ~(res <= tol)
    if bad.any() and on_unreachable == "raise":
        i = int(np.nonzero(bad)[0][0])
        where = f" (posture index {i} of {len(ps)})" if len(ps) > 1 else ""
        raise UnreachablePoseError(
            f"chain {chain.name!r} cannot reach the pose position {_fmt(ps[i])}, rotation "
            f"{_fmt(rs[i])}{where}: IK residual {res[i]:.4g} (length units, rotations weighed "
            f"by {L:.4g}) after {it} iterations, tolerance {tol:.3g}; "
            f"{int(bad.sum())} of {len(ps)} poses unreachable by this chain",
            iterations=it, residual=res[bad], indices=np.nonzero(bad)[0], chain=chain.name)
    return x, res, it


def _with_marked_rows(chain, given, rows, x, res, N):
    """The chain's variables (N, n_vars) and residuals (N,) over the whole batch: the solved rows
    from x, res, the marked (not finite) ones at the starting values with residual inf."""
    full = np.empty((N, chain.n_vars))
    full[:] = chain.initial if given is None else given       # (n_vars,) or (N, n_vars)
    full[:, chain.theta] = chain.preload_deflection
    full[rows] = x
    res_full = np.full(N, np.inf)
    res_full[rows] = res
    return full, res_full


#: the most poses :func:`solve_posture` (and :func:`pkmstiff.stiffness.manipulator_stiffness`)
#: solve by the lean path for small batches (:func:`_small_batch`): one call of the backend's
#: robot-level kernel for every chain, with the argument handling cut to what plain arguments
#: need; larger batches amortise the general path's fixed cost (about 0.2 ms)
SMALL_BATCH = 64
_IDENTITY = np.eye(3)  # matrix_from_rotvec of a zero rotation vector, exactly (test_transforms)
_IDENTITY.setflags(write=False)
# the same for one pose, as the kernel takes it ((1, 3, 3); it only reads it, and a read-only
# array would be another type to the compiled kernels)
_IDENTITY_1 = np.eye(3)[None].copy()


def _small_batch(robot, position, rotation, initial, tol, max_iter, on_unreachable,
                 rotation_form):
    """The :class:`Posture` of up to :data:`SMALL_BATCH` poses by one robot-level IK call, or
    None where the arguments need the general path of :func:`solve_posture`.

    Taken only for plain arguments: a real array of positions (3,) or (N, 3), no rotation or one
    rotation vector (3,) for all, no ``initial``, the default ``rotation_form``, an int
    ``max_iter``, every number finite. Everything else -- and a pose some chain cannot reach
    under ``on_unreachable="raise"`` -- goes to the general path, which then computes the same
    numbers (the same kernels, per chain) and raises its errors, so that results and messages do
    not depend on the path (tests/test_single_posture.py compares them bit for bit)."""
    if (initial is not None or rotation_form != "auto" or not isinstance(robot, RobotModel)
            or not isinstance(on_unreachable, str) or on_unreachable not in ("raise", "mark")
            or type(max_iter) is not int or not 1 <= max_iter <= MAX_ITER):
        return None
    position = _plain_array(position)
    if (position is None or position.dtype.kind not in "iuf" or position.shape[-1:] != (3,)
            or position.ndim > 2):
        return None
    N = 1 if position.ndim == 1 else len(position)
    if not 0 < N <= SMALL_BATCH:
        return None
    p = position.reshape(N, 3).astype(float)
    if rotation is None:
        r = np.zeros((N, 3))
    else:
        rotation = _plain_array(rotation)
        if rotation is None or rotation.dtype.kind not in "iuf" or rotation.shape != (3,):
            return None
        r = np.empty((N, 3))
        r[:] = rotation
    # a finite sum means every number is finite (a NaN or inf makes it NaN or inf); a sum that
    # overflows only sends finite poses to the general path, which checks them one by one
    if not math.isfinite(sum(p.ravel().tolist()) + sum(r.ravel().tolist())):
        return None
    tol_ = _ik_tolerance(tol, robot.length_scale)
    if rotation is None:    # matrix_from_rotvec of zero rotation vectors, exactly
        Rm = _IDENTITY_1 if N == 1 else np.broadcast_to(_IDENTITY, (N, 3, 3)).copy()
    else:
        Rm = matrix_from_rotvec(r)
    pack = robot.kernel_pack
    X = np.empty((N, pack.n_vars))
    X[:] = pack.start
    ik = _backends.function("robot_inverse_kinematics", N * len(robot.chains))
    residual, iterations, reached = ik(robot, X, p, Rm, tol_, max_iter)
    if not reached and on_unreachable == "raise":
        return None  # the general path raises the UnreachablePoseError, with the same numbers
    # one posture: views of X (disjoint columns, each contiguous); more: contiguous copies
    variables = (tuple([X[:, s] for s in pack.var_slices]) if N == 1
                 else tuple([X[:, s].copy() for s in pack.var_slices]))
    if reached:
        reachable = np.empty(N, dtype=bool)
        reachable[:] = True
    else:
        reachable = np.all(residual <= tol_, axis=1)
    violation = None
    if robot.has_joint_limits:
        violation = limits_check(robot, variables, reachable, tol_)
        out = violation.chain >= 0
        if on_unreachable == "raise" and out.any():
            return None  # the general path raises the UnreachablePoseError, with the same numbers
        reachable &= ~out
    # every field of Posture (tests/test_single_posture.py), without the frozen dataclass's init
    return frozen_record(Posture, robot=robot, position=p, rotation=r, variables=variables,
                         residual=residual, iterations=iterations, reachable=reachable,
                         batch_shape=tuple(position.shape[:-1]), limit_violation=violation,
                         internal=None, _packed=X if N == 1 else None)


def _plain_array(value):
    """``value`` if it is an ndarray, as an ndarray if it is a list or tuple numpy reads, else
    None (anything else is for the general path's checks)."""
    if type(value) is np.ndarray:
        return value
    if type(value) not in (list, tuple):
        return None
    try:
        return np.asarray(value)
    except Exception:  # noqa: BLE001 - ragged or odd: the general path says what is wrong
        return None


def solve_posture(robot, position, rotation=None, *, initial=None, tol=None, max_iter=100,
                  on_unreachable="raise", rotation_form="auto"):
    """Inverse kinematics of every chain for one platform pose or a batch of them.

    Parameters
    ----------
    robot : Robot
    position : array_like (..., 3)
        Tool point in the world frame (length unit of the robot file). A batch may be empty.
    rotation : optional
        Platform orientation, world frame; default none (identity). Rotation vectors (..., 3)
        (rad, ``R = exp([r]x)``), rotation matrices (..., 3, 3) (orthonormal, determinant +1) or a
        scipy ``Rotation`` (single or stacked); broadcast against the positions.
    initial : dict {chain name: (n_vars,) or (N, n_vars)}, optional
        Starting values replacing the elements' ``initial`` values (e.g. a neighbouring posture).
        A name that is no chain of the robot is an error.
    tol : float, optional
        Residual tolerance in length units (default 1e-10 times the robot length scale L); at
        least machine epsilon times L.
    max_iter : int, 1 to :data:`MAX_ITER`
    on_unreachable : ``"raise"`` (default) or ``"mark"``
        ``"raise"``: an :class:`UnreachablePoseError` naming the chain, the pose and the residual;
        an :class:`InputError` naming the row for a pose that is not finite.
        ``"mark"``: return the posture with ``reachable`` False there (variables are the last
        iterate, finite but meaningless). A pose with NaN or inf is marked too (variables the
        chains' starting values, residual inf); the other poses are solved as if alone.
        A pose whose solution puts a joint outside its limits (``limits`` of the robot file's
        ``actuator`` and ``passive`` elements) is unreachable too: raised with the chain, the
        joint, its value and its limits, or marked in ``reachable`` and ``out_of_limits``
        (variables the solution found; ``limit_violation`` names the joint).
    rotation_form : ``"auto"`` (default), ``"rotvec"`` or ``"matrix"``
        How an array ``rotation`` is read. ``"auto"``: an array ending in (3, 3) is rotation
        matrices when its leading shape is the positions' batch shape (one 3x3 matrix for a single
        position), otherwise rotation vectors, and an error when it could be either (say which).

    Returns
    -------
    Posture
        ``position`` and ``rotation`` (rotation vectors) hold the poses as requested.

    Raises
    ------
    InputError
        A bad argument (shape, type, range, unknown chain in ``initial``), naming it.
    """
    lean = _small_batch(robot, position, rotation, initial, tol, max_iter, on_unreachable,
                        rotation_form)
    if lean is not None:
        return lean
    if not isinstance(robot, RobotModel):
        raise InputError(f"robot must be a pkmstiff Robot (pkmstiff.load or Robot(...)), got "
                         f"{short_repr(robot)}", argument="robot")
    choice(on_unreachable, "on_unreachable", ("raise", "mark"))
    L = robot.length_scale
    tol_ = _ik_tolerance(tol, L)
    max_iter = positive_int(max_iter, "max_iter", maximum=MAX_ITER)
    p, r, batch_shape, nonfinite = _batch(position, rotation, rotation_form, tol_ / L)
    N = len(p)
    starts = _initial_values(robot, initial, N, batch_shape)
    if nonfinite.size and on_unreachable == "raise":
        i = int(nonfinite[0])
        where = (f" (index {tuple(map(int, np.unravel_index(i, batch_shape)))} of the batch of "
                 f"shape {tuple(batch_shape)})" if len(batch_shape) > 1 else "")
        raise InputError(
            f"pose row {i}{where} is not finite: position {_fmt(p[i])}, rotation {_fmt(r[i])}; "
            f"{nonfinite.size} of {N} poses have NaN or inf. Positions and rotations must be "
            "finite numbers (on_unreachable='mark' marks such poses unreachable and solves the "
            "others)", argument="position", rows=nonfinite)
    # the poses solved: all, or the finite ones (each pose's IK is independent of the others)
    rows = np.setdiff1d(np.arange(N), nonfinite) if nonfinite.size else slice(None)
    ps, rs = p[rows], r[rows]
    Rm = matrix_from_rotvec(rs)
    variables, residuals, iterations = [], [], []
    for chain in robot.chains:
        x, res, it = _solve_chain(chain, starts.get(chain.name), rows, ps, rs, Rm, L, tol_,
                                  max_iter, on_unreachable)
        if nonfinite.size:  # the marked rows: the chain's starting values, no residual reached
            x, res = _with_marked_rows(chain, starts.get(chain.name), rows, x, res, N)
        variables.append(x)
        residuals.append(res)
        iterations.append(it)
    residual = np.stack(residuals, axis=1)
    reachable = np.all(residual <= tol_, axis=1)
    violation = limits_check(robot, variables, reachable, tol_)
    if violation is not None:
        if on_unreachable == "raise" and (violation.chain >= 0).any():
            _raise_out_of_limits(violation, p, r, residual)
        reachable &= violation.chain < 0
    return Posture(robot, p, r, tuple(variables), residual, np.array(iterations), reachable,
                   tuple(batch_shape), violation)
def _fmt(v) -> str:
    return "(" + ", ".join(f"{float(t):.6g}" for t in v) + ")"


def check_round_trip(posture) -> np.ndarray:
    """Largest tool-pose error (length units) of FK of the solved coordinates, per posture (N,)."""
    R = matrix_from_rotvec(posture.rotation)
    L = posture.robot.length_scale
    errs = []
    for chain, x in zip(posture.robot.chains, posture.variables):
        e = pose_error(forward(chain, x), posture.position, R)
        e[:, 3:] *= L
        errs.append(np.linalg.norm(e, axis=1))
    return np.max(errs, axis=0)
