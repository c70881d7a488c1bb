"""Batched rigid-body transforms (SE(3)) in homogeneous 4x4 form.

Everything here works on stacks: a transform array has shape ``(..., 4, 4)``, a rotation ``(..., 3, 3)``,
a rotation vector ``(..., 3)``, a twist or wrench ``(..., 6)``. Rotation vectors follow
``scipy.spatial.transform.Rotation.from_rotvec``: ``R = exp([r]x)``.

Elementary axes are named ``tx ty tz rx ry rz`` (translation along / rotation about the local x, y, z
axes) and numbered 0..5 in that order, the order of the 6-dof virtual springs.
"""

from __future__ import annotations

import sys

import numpy as np

from ._util.checks import short_repr
from .errors import InputError

__all__ = [
    "AXES",
    "axis_index",
    "is_prismatic",
    "elementary",
    "identity",
    "skew",
    "pose_matrix",
    "rotvec_from_matrix",
    "matrix_from_rotvec",
    "inverse",
    "adjoint",
    "wrench_transform",
]

AXES = ("tx", "ty", "tz", "rx", "ry", "rz")

_ROTATION = []  # scipy's Rotation, imported on first use: scipy.spatial costs ~0.4 s to import


def _rotation():
    """``scipy.spatial.transform.Rotation`` (imported by the first call, so that ``import pkmstiff``
    does not pay for scipy.spatial)."""
    if not _ROTATION:
        from scipy.spatial.transform import Rotation

        _ROTATION.append(Rotation)
    return _ROTATION[0]


def is_rotation(value) -> bool:
    """Whether ``value`` is a scipy ``Rotation``, without importing scipy.spatial where no
    ``Rotation`` can exist yet (its module not imported: a map or a CLI call saves ~0.2 s)."""
    module = sys.modules.get("scipy.spatial.transform")
    return module is not None and isinstance(value, module.Rotation)


def axis_index(name: str) -> int:
    """Index 0..5 of an elementary axis name (``tx`` .. ``rz``); an InputError (a ValueError) for
    anything else."""
    try:
        return AXES.index(name)
    except ValueError:
        raise InputError(f"unknown axis {short_repr(name)}; expected one of {', '.join(AXES)}",
                         argument="axis") from None


def is_prismatic(axis: int) -> bool:
    """True for the translation axes tx, ty, tz (indices 0..2)."""
    return axis < 3


def identity(batch_shape=()) -> np.ndarray:
    """Identity transforms, shape ``batch_shape + (4, 4)``."""
    return np.broadcast_to(np.eye(4), tuple(batch_shape) + (4, 4)).copy()


def elementary(axis: int, value) -> np.ndarray:
    """Elementary transform along/about a local axis.

    Parameters
    ----------
    axis : int
        0..5 for tx, ty, tz, rx, ry, rz.
    value : array_like, shape (...)
        Translation (length unit) or rotation angle (rad).

    Returns
    -------
    ndarray, shape (..., 4, 4)
    """
    value = np.asarray(value, dtype=float)
    T = identity(value.shape)
    if axis < 3:
        T[..., axis, 3] = value
        return T
    i, j = [(1, 2), (2, 0), (0, 1)][axis - 3]
    c, s = np.cos(value), np.sin(value)
    T[..., i, i] = c
    T[..., j, j] = c
    T[..., i, j] = -s
    T[..., j, i] = s
    return T


def skew(v) -> np.ndarray:
    """Cross-product matrices ``[v]x``, shape (..., 3, 3), of vectors of shape (..., 3)."""
    v = np.asarray(v, dtype=float)
    S = np.zeros(v.shape[:-1] + (3, 3))
    S[..., 0, 1] = -v[..., 2]
    S[..., 0, 2] = v[..., 1]
    S[..., 1, 0] = v[..., 2]
    S[..., 1, 2] = -v[..., 0]
    S[..., 2, 0] = -v[..., 1]
    S[..., 2, 1] = v[..., 0]
    return S


def matrix_from_rotvec(rotvec) -> np.ndarray:
    """Rotation matrices ``exp([r]x)``, shape (..., 3, 3), from rotation vectors (..., 3)."""
    rotvec = np.asarray(rotvec, dtype=float)
    if rotvec.shape[-1:] == (3,) and not rotvec.any() and not np.signbit(rotvec).any():
        # only (+0) zero rotations (the common case of translational robots): the identity,
        # exactly scipy's result for them (a -0.0 gives scipy signed zeros: left to scipy;
        # tests/test_transforms.py), without scipy.spatial's import (0.4 s)
        return np.array(np.broadcast_to(np.eye(3), rotvec.shape[:-1] + (3, 3)))
    flat = np.array(rotvec.reshape(-1, 3))  # a copy: scipy rejects read-only (e.g. broadcast) views
    return _rotation().from_rotvec(flat).as_matrix().reshape(rotvec.shape[:-1] + (3, 3))


def rotvec_from_matrix(R) -> np.ndarray:
    """Rotation vectors (..., 3) of rotation matrices (..., 3, 3) (angle in [0, pi])."""
    R = np.asarray(R, dtype=float)
    flat = np.array(R.reshape(-1, 3, 3))  # a copy: scipy rejects read-only (e.g. broadcast) views
    return _rotation().from_matrix(flat).as_rotvec().reshape(R.shape[:-2] + (3,))


def pose_matrix(position, rotvec=None) -> np.ndarray:
    """Homogeneous transforms (..., 4, 4) from positions (..., 3) and rotation vectors (..., 3)."""
    position = np.asarray(position, dtype=float)
    if rotvec is None:
        rotvec = np.zeros_like(position)
    rotvec = np.asarray(rotvec, dtype=float)
    shape = np.broadcast_shapes(position.shape, rotvec.shape)
    T = identity(shape[:-1])
    T[..., :3, :3] = matrix_from_rotvec(np.broadcast_to(rotvec, shape))
    T[..., :3, 3] = np.broadcast_to(position, shape)
    return T


def inverse(T) -> np.ndarray:
    """Inverse of rigid transforms (..., 4, 4) (uses R^T, no general matrix inverse)."""
    T = np.asarray(T, dtype=float)
    Ti = identity(T.shape[:-2])
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    Ti[..., :3, :3] = Rt
    Ti[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, T[..., :3, 3])
    return Ti


def adjoint(T) -> np.ndarray:
    """Twist adjoint of rigid transforms, shape (..., 6, 6).

    For twists ordered (linear velocity of the frame origin, angular velocity), the twist of a body
    expressed in frame B, ``t_B``, becomes ``t_A = adjoint(T_AB) @ t_B`` in frame A, with
    ``adjoint(T) = [[R, [p]x R], [0, R]]``.
    """
    T = np.asarray(T, dtype=float)
    R = T[..., :3, :3]
    A = np.zeros(T.shape[:-2] + (6, 6))
    A[..., :3, :3] = R
    A[..., 3:, 3:] = R
    A[..., :3, 3:] = skew(T[..., :3, 3]) @ R
    return A


def wrench_transform(T) -> np.ndarray:
    """Wrench map (..., 6, 6): ``w_A = wrench_transform(T_AB) @ w_B`` for (force, moment) wrenches.

    The transpose-inverse of the twist adjoint: ``[[R, 0], [[p]x R, R]]``.
    """
    T = np.asarray(T, dtype=float)
    R = T[..., :3, :3]
    W = np.zeros(T.shape[:-2] + (6, 6))
    W[..., :3, :3] = R
    W[..., 3:, 3:] = R
    W[..., 3:, :3] = skew(T[..., :3, 3]) @ R
    return W


#: the op order of a segment spring's rotations: odd segments (1st, 3rd, ...) Rx Ry Rz, even ones
#: Rz Ry Rx (translations first in both), so that the second-order term by which the rotation
#: angles of one order differ from those of a rotation vector cancels between neighbours
SEGMENT_ORDERS = ((0, 1, 2, 3, 4, 5), (0, 1, 2, 5, 4, 3))


def segment_spring(K: np.ndarray, length: float, i: int):
    """The spring of segment ``i`` (0-based) of a discretised link, at the segment's middle:
    its stiffness (6, 6), the segment's tip stiffness ``K`` carried rigidly back ``length / 2``
    along local x (so that the translation ``length / 2``, this spring and the other half compose
    to exactly ``K`` at the tip in the unloaded analysis; for a uniform beam the middle is the
    elastic centre and the matrix is diagonal), and the order of its ops (:data:`SEGMENT_ORDERS`).

    Why the middle and alternating orders (docs/loaded-mode.md, "Discretised links"): with the
    spring at the tip, a segment's chord keeps the slope of its root, and rotation angles of one
    fixed order accumulate a spurious twist under bending in two planes; both errors are of
    first order in 1 / n. Midpoint springs and alternating orders make the discretisation error
    fall as 1 / n^2 (measured against 64 segments and the corotational FEM, docs/validation.md).
    """
    d = 0.5 * length
    A = np.eye(6)
    A[1, 5], A[2, 4] = d, -d  # the twist at the tip of a rigid body turning at the middle
    # K at the tip to the middle: C_mid = A^-1 C_tip A^-T, so K_mid = A^T K_tip A
    K = A.T @ np.asarray(K, dtype=float) @ A
    return 0.5 * (K + K.T), SEGMENT_ORDERS[i % 2]
