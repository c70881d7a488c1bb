"""Dead loads: the weights of the masses a chain carries, as generalized forces and their Hessian.

A chain's :class:`~pkmstiff.model.PointMass` ``m`` moves with the frame A_k of its op k
(:func:`pkmstiff.kinematics.op_frames`); under a gravity acceleration g (world frame) its weight
F = m g acts at its centre of mass c(x) = A_k(x) point. Its contribution to the chain's statics
(the paper's ``J^T W = K theta``, now ``J^T W + g(x) = K theta`` and ``J_q^T W + g_q(x) = 0``) is
the generalized force ``g(x) = J_c(x)^T (F, 0)``, J_c the Jacobian of the point c (the ops up to k:
those after it do not move the mass), and the equilibrium's tangent and eq. (21) gain its
derivative ``dg/dx``: the load Hessian of the force F at c for the chain cut after op k
(:func:`pkmstiff.kinematics.load_hessian`'s formula, symmetric here: a force without moment is the
gradient of the potential ``-F . c(x)``).

Units: a mass in the robot's mass unit times g gives the force unit, so g is in force unit per mass
unit (9.81 N/kg = 9.81 m/s^2 for masses in kg and forces in N, whatever the length unit).

A payload (:attr:`pkmstiff.model.RobotModel.payload`) is a mass rigidly fixed to the platform: the
chains' tool frames all coincide with the platform's at every equilibrium (eq. 11), so it is carried
exactly as a mass of the first chain's last body (:func:`chain_masses`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._util.checks import finite_array
from .errors import InputError
from .kinematics import _ops_to_vars, _walk

__all__ = ["DeadLoad", "dead_loads", "chain_masses", "generalized_gravity", "mass_positions",
           "potential_energy", "total_mass"]


def chain_masses(robot, index: int) -> tuple:
    """The masses of chain ``index`` of ``robot``: its own, and for the first chain the robot's
    payload as a mass of its last body (its tool-frame centre of mass carried into that body's
    frame by the chain's last constant transform)."""
    chain = robot.chains[index]
    payload = getattr(robot, "payload", None)
    if index != 0 or payload is None:
        return chain.masses
    from .model import PointMass

    C = chain.constants[-1]
    point = C[:3, :3] @ np.asarray(payload.point, dtype=float) + C[:3, 3]
    return chain.masses + (PointMass(payload.label, payload.mass, chain.n_ops - 1,
                                     tuple(point.tolist()), payload.element),)


def total_mass(robot) -> float:
    """The total of every chain's masses and the payload (mass unit)."""
    return float(sum(sum(m.mass for m in chain_masses(robot, i)) for i in range(len(robot.chains))))


@dataclass(frozen=True, eq=False)
class DeadLoad:
    """The weights on one chain's moving masses at a batch of postures.

    after : (M,) int, the op each mass moves with (>= 0); point : (M, 3) their centres of mass in
    those ops' frames; force : (N, M, 3) or (1, M, 3) their weights m g (world frame, force
    unit), already times the load factor of a load step."""

    after: np.ndarray
    point: np.ndarray
    force: np.ndarray

    def rows(self, idx) -> "DeadLoad":
        """The load at the postures ``idx`` of the batch (a load broadcast over it stays)."""
        if len(self.force) == 1:
            return self
        return DeadLoad(self.after, self.point, self.force[idx])

    def scaled(self, factor) -> "DeadLoad":
        """The load times ``factor`` (a number, or (N,) per posture: a load step)."""
        f = np.asarray(factor, dtype=float)
        return DeadLoad(self.after, self.point,
                        self.force * (f if f.ndim == 0 else f[:, None, None]))


def _gravity_vector(gravity) -> np.ndarray:
    g = finite_array(gravity, "gravity")
    if g.shape != (3,):
        raise InputError(f"gravity is an acceleration vector [gx, gy, gz] (world frame, force "
                         f"unit per mass unit, e.g. [0, 0, -9.81] N/kg), got shape {g.shape}",
                         argument="gravity")
    return g


def dead_loads(robot, gravity) -> list:
    """One :class:`DeadLoad` (or None: no moving mass, or no gravity) per chain of ``robot`` for the
    gravity acceleration ``gravity`` (3,) (None: no gravity)."""
    if gravity is None:
        return [None] * len(robot.chains)
    g = _gravity_vector(gravity)
    out = []
    for i in range(len(robot.chains)):
        moving = [m for m in chain_masses(robot, i) if m.after_op >= 0]
        if not moving or not g.any():
            out.append(None)
            continue
        after = np.array([m.after_op for m in moving], dtype=int)
        point = np.array([m.point for m in moving], dtype=float).reshape(-1, 3)
        force = np.array([m.mass for m in moving])[None, :, None] * g[None, None, :]
        out.append(DeadLoad(after, point, force))
    return out


def mass_positions(chain, x, load: DeadLoad):
    """World centres of mass (N, M, 3) of the load's masses at chain variables x (N, n_vars), and
    the chain's frames (:class:`pkmstiff.kinematics.ChainFrames`)."""
    x = np.asarray(x, dtype=float)
    N = len(x)
    after = (np.empty((N, chain.n_ops, 3, 3)), np.empty((N, chain.n_ops, 3)))
    frames = _walk(chain, x, after)
    R, p = after[0][:, load.after], after[1][:, load.after]  # (N, M, 3, 3), (N, M, 3)
    return p + np.einsum("nmij,mj->nmi", R, load.point), frames


def _point_columns(chain, frames, c, load):
    """Linear (N, M, n_ops, 3) and angular (N, M, n_ops, 3) op twists at the mass points c
    (N, M, 3), zero for the ops after each mass's own (they do not move it)."""
    a = frames.op_axis[:, None]                                  # (N, 1, n_ops, 3)
    r = c[:, :, None, :] - frames.op_origin[:, None]             # (N, M, n_ops, 3)
    prism = chain.op_prismatic[None, None, :, None]
    moves = (np.arange(chain.n_ops)[None, :] <= load.after[:, None])[None, :, :, None]
    lin = np.where(moves, np.where(prism, a, np.cross(a, r)), 0.0)
    ang = np.where(moves & ~prism, a, 0.0)
    return lin, ang


def generalized_gravity(chain, x, load: DeadLoad | None, variables=None, *, hessian=True):
    """The dead loads' generalized forces and their derivative at chain variables x (N, n_vars).

    Returns
    -------
    g : (N, n) ``sum_m J_m^T (F_m, 0)`` over the variables ``variables`` (default all, n_vars):
        add to ``J^T W`` in the statics.
    H : (N, n, n) ``dg/dx`` (symmetric), or None without ``hessian``: add to the load Hessian.
    Both zero (and H zero) where ``load`` is None.
    """
    x = np.asarray(x, dtype=float)
    N = len(x)
    P = chain.incidence if variables is None else chain.incidence[:, variables]
    n = P.shape[1]
    if load is None:
        return np.zeros((N, n)), (np.zeros((N, n, n)) if hessian else None)
    c, frames = mass_positions(chain, x, load)
    lin, ang = _point_columns(chain, frames, c, load)
    F = np.broadcast_to(load.force, (N,) + load.force.shape[1:])[:, :, None, :]  # (N, M, 1, 3)
    g_ops = (lin * F).sum(axis=(1, 3))                                          # (N, n_ops)
    g = g_ops @ P
    if not hessian:
        return g, None
    # load_hessian's op-space formula for the wrench (F, 0) at c: for j < k (op j rotates the
    # twist of op k) w_j . (l_k x F); for j >= k (op j only moves the point) l_j . (F x w_k)
    u = np.cross(lin, F)                                                        # (N, M, n_ops, 3)
    w = np.cross(F, ang)
    before = np.einsum("nmki,nmji->nkj", u, ang)
    after = np.einsum("nmki,nmji->nkj", w, lin)
    k = chain.n_ops
    G = np.where(np.tril(np.ones((k, k), dtype=bool), k=-1), before, after)
    if P.shape[0] == P.shape[1] and np.array_equal(P, np.eye(len(P))):
        return g, G
    return g, _ops_to_vars(P, _ops_to_vars(P, G, 1), 2)


def potential_energy(chain, x, load: DeadLoad | None) -> np.ndarray:
    """The dead loads' potential ``-sum_m F_m . c_m(x)`` (N,) (force times length): its gradient
    is ``-g`` of :func:`generalized_gravity` (for tests and energy checks)."""
    x = np.asarray(x, dtype=float)
    if load is None:
        return np.zeros(len(x))
    c, _ = mass_positions(chain, x, load)
    F = np.broadcast_to(load.force, c.shape)
    return -(F * c).sum(axis=(1, 2))

