"""Multi-beam links (paper section 4.2): a link made of a serial chain of straight beams.

The link compliance at its end frame is ``C_link = J_b C_b J_b^T`` with ``J_b`` the Jacobian of the
beams' virtual springs, computed by the same chain machinery as the manipulator (a chain of fixed
transforms and 6-dof springs, no passive joints) -- no second implementation of kinematics.
"""

from __future__ import annotations

import numpy as np

from ..kinematics import jacobian
from ..model import ChainBuilder
from ..transforms import elementary

__all__ = ["BeamSegment", "multibeam_compliance"]


class BeamSegment:
    """One straight segment: a constant transform ``before`` (4x4, turning the local x axis into
    the segment's direction), then a beam of ``length`` along local x whose tip compliance (6x6,
    tip frame) is ``compliance``."""

    def __init__(self, length: float, compliance, before=None):
        self.length = float(length)
        self.compliance = np.asarray(compliance, dtype=float)
        self.before = np.eye(4) if before is None else np.asarray(before, dtype=float)


def multibeam_compliance(segments, after=None):
    """Compliance of a link made of beam segments in series, at the link's end frame.

    Parameters
    ----------
    segments : sequence of BeamSegment, from the link's root (clamped) to its end.
    after : optional 4x4 transform from the last segment's tip to the link's end frame.

    Returns
    -------
    compliance : (6, 6) in the end frame (twists (translation, rotation) of the end frame's origin
        per wrench (force, moment) at it, both in end-frame axes).
    end : (4, 4) the end frame in the link's root frame.
    """
    b = ChainBuilder("link")
    for i, seg in enumerate(segments):
        b.fixed(seg.before @ elementary(0, seg.length))
        b.spring(f"segment{i}", np.linalg.inv(seg.compliance))
    chain = b.build(tool=after)
    frames, J = jacobian(chain, np.zeros(chain.n_vars))
    Jt = J[0][:, chain.theta]
    C_root = Jt @ chain.spring_compliance @ Jt.T  # root axes, at the end point
    R = frames.rotation[0]
    B = np.zeros((6, 6))
    B[:3, :3] = B[3:, 3:] = R.T
    C = B @ C_root @ B.T
    return 0.5 * (C + C.T), frames.matrix[0]
