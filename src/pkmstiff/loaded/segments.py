"""``segments: auto`` links in the loaded mode: the discretisation chosen by successive doubling.

A ``link`` element built with ``segments="auto"`` has one segment in the robot (the unloaded
results do not depend on the number). The loaded mode solves the robot with every auto link in
``n = 1, 2, 4, ...`` segments, the same ``n`` for all of them and for the whole batch, and stops at
the first ``n`` whose results changed, from ``n / 2``, by at most ``3 tol`` relative (wrench and
loaded compliance, each posture). The lumped model's error falls as ``1/n^2`` with the number of
segments (measured: 4x per doubling, docs/validation.md), so the change from ``n / 2`` to ``n``
is about three times the error left at ``n``: :attr:`LinkDiscretisation.estimated_error` (the
change over 3) is below ``tol``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._numerics import twist_scale
from ..model import MAX_LINK_SEGMENTS, with_link_segments
from ..posture import Posture

__all__ = ["LinkDiscretisation", "has_auto_links", "refined", "carry_posture", "result_change",
           "LINK_TOL", "MAX_AUTO_SEGMENTS"]

#: the default relative tolerance of ``segments: auto`` on the loaded wrench and compliance
LINK_TOL = 1e-3
#: the most segments that doubling reaches: each segment adds a 6-dof spring (6 chain variables)
#: and the loaded Newton system of a chain is solved dense, so 32 segments of two links make it
#: ~390 unknowns
MAX_AUTO_SEGMENTS = min(32, MAX_LINK_SEGMENTS)


@dataclass(frozen=True)
class LinkDiscretisation:
    """How the ``segments: auto`` links of a loaded solve were discretised.

    segments : the number of segments of every auto link in the returned results.
    estimated_error : (...,) per posture, the estimated relative error of the results against the
        continuous beams: the change of wrench and loaded compliance from ``segments / 2`` over 3.
    tolerance : the tolerance it was chosen for.
    history : ((n, largest estimated error over the batch), ...) for each n solved after the first.
    """

    segments: int
    estimated_error: np.ndarray
    tolerance: float
    history: tuple


def has_auto_links(robot) -> bool:
    """True if some chain of ``robot`` has a ``segments="auto"`` link."""
    return any(e.auto for c in robot.chains for e in c.elements)


def refined(robot, n: int):
    """``robot`` with its auto links in ``n`` segments (of the robot's own type; built once)."""
    if n == 1:
        return robot
    cache = robot.kernel_cache.setdefault("link segments", {})
    if n not in cache:
        chains = tuple(with_link_segments(c, n) for c in robot.chains)
        cache[n] = type(robot)(name=robot.name, chains=chains, units=robot.units,
                               source=robot.source)
    return cache[n]


def carry_posture(posture: Posture, robot) -> Posture:
    """``posture`` (of the robot with one segment per auto link) as a posture of its refined
    ``robot``: the same platform poses, actuated and passive coordinates; springs at zero."""
    if robot is posture.robot:
        return posture
    variables = []
    for x, old, new in zip(posture.variables, posture.robot.chains, robot.chains):
        y = np.zeros((len(x), new.n_vars))
        y[:, new.ik_unknowns] = x[:, old.ik_unknowns]
        variables.append(y)
    return Posture(robot=robot, position=posture.position, rotation=posture.rotation,
                   variables=tuple(variables), residual=posture.residual,
                   iterations=posture.iterations, reachable=posture.reachable,
                   batch_shape=posture.batch_shape)


def result_change(coarse, fine, prescribed: str = "displacement") -> np.ndarray:
    """(N,) per posture, the relative change from the ``coarse`` to the ``fine`` loaded result:
    the larger of the response's (the wrench for a prescribed displacement, the displacement for
    a prescribed wrench: relative change of its scaled norm) and the loaded compliance's (largest
    entry of the change of the scaled compliance over its largest entry; the scaled stiffness's
    where a stiffness is singular); inf where the two differ in stability. Moments and rotations
    are scaled by the robot's length scale."""
    D = twist_scale(fine.length_scale)
    if prescribed == "displacement":
        r0, r1 = coarse.wrench.reshape(-1, 6) / D, fine.wrench.reshape(-1, 6) / D
    else:
        r0, r1 = coarse.displacement.reshape(-1, 6) * D, fine.displacement.reshape(-1, 6) * D
    dr = np.linalg.norm(r1 - r0, axis=1) / np.maximum(np.linalg.norm(r1, axis=1),
                                                       np.finfo(float).tiny)
    S = np.outer(D, D)
    K0, K1 = coarse.stiffness.reshape(-1, 6, 6) / S, fine.stiffness.reshape(-1, 6, 6) / S
    dc = np.empty(len(K1))
    for i in range(len(K1)):
        A, B = K0[i], K1[i]
        try:
            A, B = np.linalg.inv(A), np.linalg.inv(B)
        except np.linalg.LinAlgError:
            pass  # compare the stiffnesses
        dc[i] = np.abs(B - A).max() / max(np.abs(B).max(), np.finfo(float).tiny)
    change = np.maximum(dr, dc)
    change[np.ravel(coarse.stable) != np.ravel(fine.stable)] = np.inf
    return np.where(np.isfinite(change), change, np.inf)
