"""Elastic assembly: the equilibrium of chains that do not meet rigidly.

With prescribed actuator values an overconstrained robot (more constraints than degrees of
freedom: the 3-PUU, a Tripteron) whose parts are not exactly to size has no rigid posture: its
chains cannot all close. Assembled, the springs deflect until the platform is in equilibrium under
the chains' wrenches alone: the loaded mode's direct problem (the platform pose found by Newton's
method on the sum of the chain wrenches, each chain's equilibrium at that pose with its actuators
locked: :func:`pkmstiff.loaded.solve_loaded`) with no external load, started from the rigid
model's least-squares posture. That is the minimum of the springs' energy over the configurations
that close. The result is a posture whose ``internal`` holds each chain's assembly wrench (summing
to zero) and whose ``variables`` the deflected springs: :func:`pkmstiff.stiffness.manipulator_stiffness`
gives its tangent stiffness and :func:`pkmstiff.loaded.solve_loaded` starts from it.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..errors import ConvergenceError

__all__ = ["elastic_assembly", "ASSEMBLY_TOL"]

#: the largest closure residual of the rigid least-squares posture (relative to the robot's length
#: scale) that an elastic assembly takes up: manufacturing errors are far below 1e-3 of a robot's
#: size; a larger gap is joint values outside the workspace, not an assembly to force
ASSEMBLY_TOL = 1e-3


def elastic_assembly(robot, rigid, *, tol=1e-10, on_unstable="raise"):
    """The elastic assembly from the rigid model's least-squares posture ``rigid`` (from
    :func:`pkmstiff.direct.solve_direct` with ``on_unreachable="mark"``; its actuated values
    locked): a :class:`~pkmstiff.posture.Posture` with the assembled tool pose, the chains'
    deflected variables and their assembly wrenches (``internal``), ``reachable`` True.

    Raises :class:`~pkmstiff.errors.ConvergenceError` where some chain is farther than
    :data:`ASSEMBLY_TOL` times the length scale from closing, or the equilibrium is not found;
    :class:`~pkmstiff.errors.InstabilityError` where it is unstable (``on_unstable="mark"``:
    kept, see the loaded result's ``stable``)."""
    from . import _solve_model

    L = robot.length_scale
    gap = np.max(rigid.residual, axis=1)
    far = ~(gap <= ASSEMBLY_TOL * L)
    if far.any():
        i = int(np.flatnonzero(far)[0])
        raise ConvergenceError(
            f"the chains do not close by {gap[i]:.4g} (length units, rotations times L = {L:.4g}) "
            f"at row {i}: more than an elastic assembly takes up ({ASSEMBLY_TOL:g} L); the joint "
            "values lie outside the workspace or the start is too far",
            residual=gap[far], indices=np.flatnonzero(far))
    start = dataclasses.replace(rigid, reachable=np.ones(len(rigid), dtype=bool),
                                limit_violation=None)
    res = _solve_model(robot, start, displacement=None, wrench=np.zeros(6), steps=1,
                       method="newton", tol=tol, max_iter=None, on_unstable=on_unstable,
                       resolve=True)
    d = res.displacement.reshape(-1, 6)
    from ..transforms import matrix_from_rotvec, rotvec_from_matrix

    R = matrix_from_rotvec(d[:, 3:]) @ matrix_from_rotvec(rigid.rotation)
    return dataclasses.replace(
        start, position=rigid.position + d[:, :3], rotation=rotvec_from_matrix(R),
        variables=tuple(np.array(c.variables) for c in res.chains),
        internal=tuple(np.array(c.wrench) for c in res.chains))
