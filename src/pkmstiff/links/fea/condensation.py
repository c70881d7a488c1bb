"""The rigid reference body: the condensation of the FE system onto the interface's six DOFs.

Every finite-element node ``i`` of the interface face moves as a rigid body with the reference
point ``x_ref``: ``u_i = U + Theta x (x_i - x_ref)`` (:func:`rigid_body_matrix`). A condensation
matrix ``T`` (ndof, nf + 6) maps the unknowns -- the nf free displacement DOFs, then U and Theta
-- to all DOFs: identity on the free DOFs, the rigid-body rows on the interface, zero rows on the
clamped face. DOF ``3 * node + c`` is displacement component c of FE node ``node``.
"""

from __future__ import annotations

import numpy as np

from .assembly import _edge_index
from .tetra import _edge_keys

__all__ = ["rigid_body_matrix"]


def rigid_body_matrix(points, reference) -> np.ndarray:
    """Rigid-body map R (n, 3, 6) of a reference body: ``u_i = R[i] @ (U, Theta)``, that is
    ``u_i = U + Theta x (x_i - x_ref)`` (small rotations).

    points : (n, 3) node positions x_i; reference : (3,) x_ref.
    """
    r = np.asarray(points, dtype=float) - np.asarray(reference, dtype=float)
    n = r.shape[0]
    R = np.zeros((n, 3, 6))
    R[:, 0, 0] = R[:, 1, 1] = R[:, 2, 2] = 1.0
    # Theta x r = (ty rz - tz ry, tz rx - tx rz, tx ry - ty rx)
    R[:, 0, 4], R[:, 0, 5] = r[:, 2], -r[:, 1]
    R[:, 1, 3], R[:, 1, 5] = -r[:, 2], r[:, 0]
    R[:, 2, 3], R[:, 2, 4] = r[:, 1], -r[:, 0]
    return R


def _face_nodes(basis, mesh1, nv, tri, verts, order):
    """FE nodes of a face (triangles ``tri`` (k, 3) of the ``nv`` vertices, its vertices
    ``verts``): its vertices, plus the mid-nodes of its edges (P2)."""
    nodes = [basis.nodal_dofs[0, verts]]
    if order == 2:
        fe = np.stack([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [0, 2]]], axis=1)
        k = np.unique(_edge_keys(fe, nv).ravel())
        nodes.append(basis.edge_dofs[0, _edge_index(mesh1, k, nv)])
    return np.concatenate(nodes)


def _condensation(basis, ndof, fnodes, inodes, reference):
    """The condensation matrix T (ndof, nf + 6) of a clamped face (FE nodes ``fnodes``) and a
    rigid interface (``inodes``) with reference point ``reference`` (3,). Returns
    ``(T, fixed_dofs, nf)``."""
    import scipy.sparse as sp

    fdofs = (3 * fnodes[:, None] + np.arange(3)).ravel()
    idofs = 3 * inodes[:, None] + np.arange(3)  # (m, 3)
    R = rigid_body_matrix(basis.doflocs[:, inodes].T, reference)  # (m, 3, 6)

    is_free = np.ones(ndof, dtype=bool)
    is_free[fdofs] = False
    is_free[idofs.ravel()] = False
    free = np.flatnonzero(is_free)
    nf = free.size
    # identity on the free DOFs, rigid-body rows on the interface, zero rows on the fixed face;
    # the unknowns are (free DOFs, U, Theta)
    rows_i = np.repeat(idofs.ravel(), 6)
    cols_i = np.tile(np.arange(6), idofs.size) + nf
    Tm = sp.coo_matrix((np.concatenate([np.ones(nf), R.reshape(-1)]),
                        (np.concatenate([free, rows_i]), np.concatenate([np.arange(nf), cols_i]))),
                       shape=(ndof, nf + 6)).tocsr()
    return Tm, fdofs, nf


def _support_reaction(K, U, basis, fdofs, fnodes, reference):
    """(6, 6): column j the resultant wrench (force, moment about ``reference``) that the clamped
    face exerts on the link under the displacements ``U[:, j]`` (ndof, 6): (K U) at the fixed DOFs
    (no external load there)."""
    reac = (K @ U)[fdofs].reshape(-1, 3, 6)
    arm = basis.doflocs[:, fnodes].T - np.asarray(reference)
    W = np.zeros((6, 6))
    W[:3] = reac.sum(axis=0)
    W[3:] = np.cross(arm[:, :, None], reac, axis=1).sum(axis=0)
    return W
