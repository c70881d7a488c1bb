"""Inverse kinematics of the rigid model (theta = 0): platform pose -> actuated and passive coordinates.

A general batched Levenberg-Marquardt solver on each chain's six pose equations, so that any chain a
robot file describes works (closed forms may be added later as fast paths). Rotations are weighed
against translations with the robot's length scale, so tolerances are in length units.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import _kernels
from .errors import UnreachablePoseError
from .kinematics import forward, pose_error
from .transforms import matrix_from_rotvec

__all__ = ["Posture", "solve_posture", "chain_ik"]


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
        Final IK residual, ``|(dp, L * dphi)|`` in length units (L = robot length scale).
    iterations : ndarray (n_chains,) of int
        Iterations the solver used per chain (the maximum over the batch).
    reachable : ndarray (N,) of bool
        False where some chain found no exact solution (only with ``on_unreachable="mark"``).
    batch_shape : tuple
        Shape of the batch as given by the caller; () for a single pose.
    """

    robot: object
    position: np.ndarray
    rotation: np.ndarray
    variables: tuple
    residual: np.ndarray
    iterations: np.ndarray
    reachable: np.ndarray
    batch_shape: tuple = ()

    def __len__(self) -> int:
        return len(self.position)

    def _chain_index(self, chain) -> int:
        if isinstance(chain, int):
            return chain
        return [c.name for c in self.robot.chains].index(chain)

    def select(self, which) -> "Posture":
        """The postures picked by ``which`` (a boolean mask or indices over the flat batch), as a
        flat batch, e.g. ``posture.select(posture.reachable)`` before computing stiffness."""
        idx = np.arange(len(self))[np.asarray(which).reshape(-1) if np.asarray(which).dtype == bool
                                   else np.asarray(which, dtype=int).reshape(-1)]
        return Posture(self.robot, self.position[idx], self.rotation[idx],
                       tuple(v[idx] for v in self.variables), self.residual[idx], self.iterations,
                       self.reachable[idx], (len(idx),))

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


def _weights(chain, L):
    """Scalings: twist rows (1,1,1,L,L,L) and variable columns (1 for lengths, 1/L for angles)."""
    rows = np.array([1.0, 1.0, 1.0, L, L, L])
    cols = np.where(chain.var_prismatic, 1.0, 1.0 / L)
    return rows, cols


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
    from . import _soa
    from .kinematics import jacobian_t, rotvec_t

    N = len(position)
    L = float(length_scale)
    tol = 1e-10 * L if tol is None else float(tol)
    rows, cols = _weights(chain, L)
    unknown = chain.ik_unknowns
    n_u = len(unknown)
    x0 = np.array(np.broadcast_to(chain.initial if initial is None else initial, (N, chain.n_vars)),
                  dtype=float)
    x0[:, chain.theta] = 0.0
    if _kernels.use_numba():
        x, residual, iterations = _kernels.inverse_kinematics(chain, x0, position, rotation_matrix,
                                                              L, tol, max_iter)
        return _wrap_angles(chain, x), residual, iterations
    xT = x0.T.copy()
    pT = np.ascontiguousarray(position.T)
    RT = np.ascontiguousarray(np.moveaxis(rotation_matrix, 0, -1))
    cu = cols[unknown][:, None]

    def evaluate(xv, sel):
        """Scaled pose error (6, n) and scaled Jacobian of the unknowns (6, n_u, n)."""
        J, R, p = jacobian_t(chain, xv, with_pose=True)
        e = np.empty((6, xv.shape[1]))
        e[:3] = pT[:, sel] - p
        e[3:] = rotvec_t(_soa.matmul_nt(RT[:, :, sel], R))
        return e * rows[:, None], J[:, unknown] * rows[:, None, None] * cu[None]

    e, Js = evaluate(xT, slice(None))
    cost = _soa._sum0(e ** 2)
    lam = np.full(N, 1e-3)
    iterations = 0
    while iterations < max_iter and n_u:
        active = (np.sqrt(cost) > tol) & (lam < 1e12)
        if not active.any():
            break
        iterations += 1
        idx = np.nonzero(active)[0]
        Ja, ea = Js[:, :, idx], e[:, idx]
        A = _soa.matmul_tn(Ja, Ja)
        g = _soa._sum0(Ja * ea[:, None])
        diag = A[np.arange(n_u), np.arange(n_u)]
        floor = 1e-6 * diag.max(axis=0) + 1e-300
        A[np.arange(n_u), np.arange(n_u)] += lam[idx] * (diag + floor)
        Lc, _ = _soa.cholesky(A)
        step = _soa.cho_solve(Lc, g[:, None, :])[:, 0, :]
        trial = xT[:, idx]
        trial[unknown] += step * cu
        e_t, Js_t = evaluate(trial, idx)
        cost_t = _soa._sum0(e_t ** 2)
        better = cost_t < cost[idx]
        acc = idx[better]
        xT[:, acc], e[:, acc], Js[:, :, acc] = trial[:, better], e_t[:, better], Js_t[:, :, better]
        cost[acc] = cost_t[better]
        lam[acc] = np.maximum(lam[acc] / 3.0, 1e-9)
        lam[idx[~better]] *= 4.0
    return _wrap_angles(chain, xT.T.copy()), np.sqrt(cost), iterations


def _wrap_angles(chain, x):
    """Revolute variables of x (N, n_vars) wrapped to (-pi, pi], in place."""
    revolute = ~chain.var_prismatic
    x[:, revolute] = np.mod(x[:, revolute] + np.pi, 2 * np.pi) - np.pi
    return x


def _batch(position, rotation):
    position = np.asarray(position, dtype=float)
    if position.shape[-1:] != (3,):
        raise ValueError(f"expected position of shape (..., 3), got {position.shape}")
    rotation = np.zeros_like(position) if rotation is None else np.asarray(rotation, dtype=float)
    if rotation.shape[-1:] != (3,):
        raise ValueError(f"expected rotation (rotation vector) of shape (..., 3), got {rotation.shape}")
    shape = np.broadcast_shapes(position.shape, rotation.shape)
    batch_shape = shape[:-1]
    flat_p = np.broadcast_to(position, shape).reshape(-1, 3).copy()
    flat_r = np.broadcast_to(rotation, shape).reshape(-1, 3).copy()
    if not (np.isfinite(flat_p).all() and np.isfinite(flat_r).all()):
        raise ValueError("position and rotation must be finite numbers")
    return flat_p, flat_r, batch_shape


def solve_posture(robot, position, rotation=None, *, initial=None, tol=None, max_iter=100,
                  on_unreachable="raise"):
    """Inverse kinematics of every chain for one platform pose or a batch of them.

    Parameters
    ----------
    robot : Robot
    position : array_like (..., 3)
        Tool point in the world frame (length unit of the robot file).
    rotation : array_like (..., 3), optional
        Platform orientation as a rotation vector (rad), world frame; default zero.
    initial : dict {chain name: (n_vars,) or (N, n_vars)}, optional
        Starting values replacing the elements' ``initial`` values (e.g. a neighbouring posture).
    tol : float, optional
        Residual tolerance in length units (default 1e-10 times the robot length scale).
    max_iter : int
    on_unreachable : ``"raise"`` (default) or ``"mark"``
        ``"raise"``: an :class:`UnreachablePoseError` naming the chain, the pose and the residual.
        ``"mark"``: return the posture with ``reachable`` False there (variables are the last iterate,
        finite but meaningless).

    Returns
    -------
    Posture
    """
    if on_unreachable not in ("raise", "mark"):
        raise ValueError(f"on_unreachable must be 'raise' or 'mark', got {on_unreachable!r}")
    p, r, batch_shape = _batch(position, rotation)
    Rm = matrix_from_rotvec(r)
    L = robot.length_scale
    tol_ = 1e-10 * L if tol is None else float(tol)
    variables, residuals, iterations = [], [], []
    for chain in robot.chains:
        start = None if initial is None else initial.get(chain.name)
        if start is not None:
            start = np.asarray(start, dtype=float)
            if start.ndim == 2:
                start = start.reshape(-1, chain.n_vars)
        x, res, it = chain_ik(chain, p, Rm, length_scale=L, initial=start, tol=tol_,
                              max_iter=max_iter)
        bad = ~(res <= tol_)
        if bad.any() and on_unreachable == "raise":
            i = int(np.nonzero(bad)[0][0])
            where = f" (posture index {i} of {len(p)})" if len(p) > 1 else ""
            raise UnreachablePoseError(
                f"chain {chain.name!r} cannot reach the pose position {_fmt(p[i])}, rotation "
                f"{_fmt(r[i])}{where}: IK residual {res[i]:.4g} (length units, rotations weighed by "
                f"{L:.4g}) after {it} iterations, tolerance {tol_:.3g}; "
                f"{int(bad.sum())} of {len(p)} poses unreachable by this chain",
                iterations=it, residual=res[bad], indices=np.nonzero(bad)[0], chain=chain.name)
        variables.append(x)
        residuals.append(res)
        iterations.append(it)
    residual = np.stack(residuals, axis=1)
    return Posture(robot, p, r, tuple(variables), residual, np.array(iterations),
                   np.all(residual <= tol_, axis=1), tuple(batch_shape))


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
