"""Parallelogram element (paper eq. 22): the stiffness of a two-bar parallelogram.

In a chain, the element ``R_axis(q) Tx(L) R_axis(-q) V_s(theta)`` is a passive joint q followed by a
6-dof spring. The spring's stiffness comes from the two bars: each bar is a chain

    offset(+-d/2) R_axis(q1) Tx(L) V_s(bar) R_axis(q2) offset(-+d/2),     q1 = q, q2 = -q,

from the parallelogram's base frame to its end frame (the frame after R_axis(-q)), with the bar's
6-dof spring at its far end before the far joint, like the core's beam springs. The bars' axes are
``width`` apart along the direction perpendicular to both the bar (local x) and the joint axis:
z for axis ry, y for axis rz, y for axis rx is not allowed (the bar would turn about itself).
The two bar chains act in parallel: K_pa = K_upper + K_lower (bordered system of eq. 9 for each).

K_pa is singular along the parallelogram's own motion (a translation of the end frame along
d/dq (R_axis(q) L e_x), no rotation). In the chain that direction is carried by the passive joint q,
so any positive stiffness added along it leaves the chain stiffness unchanged; it is added here so
that the spring is positive definite (``free_stiffness``, default: the mean translational diagonal
of K_pa).
"""

from __future__ import annotations

import numpy as np

from .._util.checks import short_repr
from ..errors import NumericalError
from ..errors import InputError, ModelError
from ..model import ChainBuilder, is_spd_scaled
from ..stiffness import chain_stiffness
from ..transforms import elementary

__all__ = ["PARALLELOGRAM_AXES", "parallelogram", "parallelogram_stiffness", "parallelogram_motion"]

#: joint axis -> (axis index, offset axis index between the bars)
PARALLELOGRAM_AXES = {"ry": (4, 2), "rz": (5, 1)}


def parallelogram_motion(axis: str, length: float, q) -> np.ndarray:
    """Unit twist directions (N, 6) of the parallelogram's own motion at angles q (N,)."""
    a, _ = PARALLELOGRAM_AXES[axis]
    q = np.atleast_1d(np.asarray(q, dtype=float))
    # the bars' direction (x turned by q + pi/2 about the axis), batched (an empty q gives (0, 6))
    d = (elementary(a, q)[:, :3, :3] @ elementary(a, np.pi / 2)[:3, :3])[:, :, 0]
    t = np.zeros((len(q), 6))
    t[:, :3] = d / np.linalg.norm(d, axis=1, keepdims=True)
    return t


def parallelogram(builder: ChainBuilder, axis: str, length: float, width: float, bar_stiffness, *,
                  initial: float = 0.0, free_stiffness=None,
                  name: str = "parallelogram") -> ChainBuilder:
    """Add a parallelogram (paper eq. 22) to ``builder``: passive q with R_axis(q) Tx(length)
    R_axis(-q), then a 6-dof spring whose stiffness comes from the two bars
    (:func:`parallelogram_stiffness`), evaluated at the posture's q. Returns the builder.

    ``axis`` "ry" or "rz"; ``length`` and ``width`` positive (length unit); ``bar_stiffness``
    (6, 6) symmetric positive definite; ``free_stiffness`` positive or None (the default)."""
    where = dict(chain=builder.name, element=len(builder.elements))
    if axis not in PARALLELOGRAM_AXES:
        raise ModelError(f"parallelogram axis must be one of {', '.join(PARALLELOGRAM_AXES)}, "
                         f"got {axis!r}", **where)
    for what, v in (("length", length), ("width", width), ("free_stiffness", free_stiffness)):
        if (v is not None or what != "free_stiffness") and not (np.isfinite(v) and v > 0):
            raise ModelError(f"parallelogram {what} must be a positive number, got {v!r}", **where)
    bar = np.array(bar_stiffness, dtype=float)
    if bar.shape != (6, 6):
        raise ModelError(f"parallelogram bar stiffness must be 6x6, got shape {bar.shape}", **where)
    if not is_spd_scaled(bar):
        raise ModelError("parallelogram bar stiffness must be symmetric positive definite "
                         "(checked after scaling by its diagonal)", **where)

    def stiffness(q):
        return parallelogram_stiffness(axis, length, width, bar, q, free_stiffness)

    return builder.parallelogram_joint(axis, length, stiffness, initial=initial, name=name)


def _bar_chain(axis: str, length: float, offset: float, bar_stiffness) -> object:
    a, o = PARALLELOGRAM_AXES[axis]
    return (ChainBuilder("bar", base=elementary(o, offset))
            .passive(axis).fixed(elementary(0, length)).spring("bar", bar_stiffness)
            .passive(axis).build(tool=elementary(o, -offset)))


def parallelogram_stiffness(axis: str, length: float, width: float, bar_stiffness, q,
                            free_stiffness: float | None = None) -> np.ndarray:
    """6x6 spring stiffness of a parallelogram at angles q, in its end frame at the end point.

    Parameters
    ----------
    axis : "ry" or "rz", the joint axis of the parallelogram's revolute joints.
    length : bar length L (joint centre to joint centre).
    width : distance d between the two bars' axes.
    bar_stiffness : (6, 6) stiffness of one bar's 6-dof spring (at its far end, bar frame).
    q : (N,) parallelogram angles.
    free_stiffness : stiffness added along the parallelogram's own motion (force/length); default
        the mean of K_pa's translational diagonal.

    Returns
    -------
    (N, 6, 6) symmetric positive definite.
    """
    if axis not in PARALLELOGRAM_AXES:
        raise InputError(f"parallelogram axis must be one of {', '.join(PARALLELOGRAM_AXES)}, "
                         f"got {short_repr(axis)}", argument="axis")
    q = np.atleast_1d(np.asarray(q, dtype=float))
    scale = max(float(length), float(width))
    K = 0.0
    for offset in (0.5 * width, -0.5 * width):
        chain = _bar_chain(axis, length, offset, bar_stiffness)
        x = np.zeros((len(q), chain.n_vars))
        x[:, chain.passive[0]], x[:, chain.passive[1]] = q, -q
        try:
            # no error estimate (evaluated at every posture of every batch; the chain that holds
            # the parallelogram's spring is checked as a whole): overflow is still refused
            K = K + chain_stiffness(chain, x, scale, check=False, estimate=False).stiffness
        except NumericalError as exc:  # say which element it is: the bar chain is internal
            raise NumericalError(f"parallelogram (axis {axis}, length {float(length):.6g}, width "
                                 f"{float(width):.6g}): the stiffness of its bars cannot be "
                                 f"computed in float64: {exc}", indices=exc.indices) from None
    n = parallelogram_motion(axis, length, q)
    with np.errstate(all="ignore"):
        k_free = (np.trace(K[:, :3, :3], axis1=1, axis2=2) / 3.0 if free_stiffness is None
                  else np.full(len(q), float(free_stiffness)))
        K = K + k_free[:, None, None] * np.einsum("ni,nj->nij", n, n)
        K = 0.5 * (K + np.swapaxes(K, 1, 2))
    if not np.isfinite(K).all():
        raise NumericalError(f"parallelogram (axis {axis}, length {float(length):.6g}, width "
                             f"{float(width):.6g}): its stiffness overflows the float range "
                             "(bar stiffness or free_stiffness too large)")
    return K

