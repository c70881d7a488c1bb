"""Tetrahedral meshes as numpy arrays: edges, boundary faces, the 1:8 split, size measures.

A mesh is ``points`` (nv, 3) vertex coordinates, ``t`` (ne, 4) vertex indices per tetrahedron and,
for quadratic elements, ``mid`` (ne, 6, 3) the edge mid-node coordinates in the order of
:data:`LOCAL_EDGES` (None for straight edges). Plain numpy, no gmsh or scikit-fem.
"""

from __future__ import annotations

import numpy as np

__all__ = ["LOCAL_EDGES"]

#: a tetrahedron's six edges as pairs of its local vertices 0-3: the order of the mid-nodes ``mid``
LOCAL_EDGES = ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))
# 1:8 split of a tetrahedron; local nodes 0-3 vertices, 4 + k the midpoint of LOCAL_EDGES[k]
_CHILDREN = np.array([(0, 4, 5, 6), (4, 1, 7, 8), (5, 7, 2, 9), (6, 8, 9, 3),
                      (4, 5, 6, 8), (5, 6, 8, 9), (5, 7, 8, 9), (4, 5, 7, 8)])


def _p2_shape(lam):
    """Quadratic tetrahedron shape functions (m, 10) at barycentric coordinates lam (m, 4)."""
    N = np.empty((lam.shape[0], 10))
    N[:, :4] = lam * (2 * lam - 1)
    for k, (a, b) in enumerate(LOCAL_EDGES):
        N[:, 4 + k] = 4 * lam[:, a] * lam[:, b]
    return N


def _split(points, t, mid, tris):
    """Uniform refinement: every tetrahedron into 8, every face triangle into 4.

    points (nv, 3), t (ne, 4), mid (ne, 6, 3) or None (straight edges), tris: list of (k, 3)
    vertex-index triangles. New vertices are the edge mid-nodes (curved for quadratic elements);
    the children's mid-nodes follow the parent's quadratic map, so curved faces stay curved.
    """
    nv = points.shape[0]
    e = np.sort(t[:, LOCAL_EDGES], axis=2)  # (ne, 6, 2)
    keys = e[..., 0] * nv + e[..., 1]
    uniq, first, inv = np.unique(keys.ravel(), return_index=True, return_inverse=True)
    inv = inv.reshape(keys.shape)
    if mid is None:
        newpts = 0.5 * (points[e[..., 0]] + points[e[..., 1]]).reshape(-1, 3)[first]
    else:
        newpts = mid.reshape(-1, 3)[first]
    points2 = np.vstack([points, newpts])
    nodes = np.hstack([t, nv + inv])  # (ne, 10) vertex indices of the refined mesh
    t2 = nodes[:, _CHILDREN].reshape(-1, 4)
    mid2 = None
    if mid is not None:
        I4 = np.eye(4)
        lam_nodes = np.vstack([I4, [0.5 * (I4[a] + I4[b]) for a, b in LOCAL_EDGES]])
        lam = np.array([[0.5 * (lam_nodes[c[a]] + lam_nodes[c[b]]) for a, b in LOCAL_EDGES]
                        for c in _CHILDREN]).reshape(-1, 4)  # (48, 4)
        X = np.concatenate([points[t], mid], axis=1)  # (ne, 10, 3)
        mid2 = np.einsum("mk,ekd->emd", _p2_shape(lam), X).reshape(-1, 6, 3)

    def edge_vertex(a, b):
        return nv + np.searchsorted(uniq, np.minimum(a, b) * nv + np.maximum(a, b))

    out = []
    for tri in tris:
        a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
        ab, bc, ac = edge_vertex(a, b), edge_vertex(b, c), edge_vertex(a, c)
        out.append(np.vstack([np.stack(x, axis=1) for x in
                              ((a, ab, ac), (ab, b, bc), (ac, bc, c), (ab, bc, ac))]))
    return points2, t2, mid2, out


def _boundary_facets(t):
    """Boundary triangles (k, 3) of a tetrahedral connectivity (ne, 4) (sorted vertex triples)."""
    faces = np.vstack([t[:, [1, 2, 3]], t[:, [0, 2, 3]], t[:, [0, 1, 3]], t[:, [0, 1, 2]]])
    faces = np.sort(faces, axis=1)
    uniq, counts = np.unique(faces, axis=0, return_counts=True)
    return uniq[counts == 1]


def _area_centroid(points, tri):
    """Area centroid (3,) of the triangles ``tri`` (k, 3) of vertex indices."""
    a, b, c = points[tri[:, 0]], points[tri[:, 1]], points[tri[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    return (area[:, None] * (a + b + c) / 3).sum(axis=0) / area.sum()


def _edge_keys(pairs, nv):
    """One integer per vertex pair (..., 2), the same for (a, b) and (b, a): min * nv + max."""
    p = np.sort(pairs, axis=-1).astype(np.int64)
    return p[..., 0] * nv + p[..., 1]


def _equivalent_size(points, t):
    """Edge of the regular tetrahedron whose volume is the mesh's mean element volume (a size
    measure of a given mesh that halves exactly when every element is split into 8)."""
    a, b, c, d = (points[t[:, k]] for k in range(4))
    v = np.abs(np.einsum("ij,ij->i", b - a, np.cross(c - a, d - a))).mean() / 6
    return float((6 * np.sqrt(2) * v) ** (1 / 3))
