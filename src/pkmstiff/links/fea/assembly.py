"""The finite-element discretisation (scikit-fem): the basis on the tetrahedra and the
stiffness matrix of isotropic linear elasticity.

P2 elements (the default) are isoparametric where the mesh's edge mid-nodes are curved (gmsh puts
them on curved faces), straight otherwise; P1 for comparison. scikit-fem is imported inside the
functions, only when an FEA runs.
"""

from __future__ import annotations

import numpy as np

from ...errors import FEAError
from .tetra import LOCAL_EDGES, _edge_keys

__all__ = []


def _basis(points, t, mid, order):
    """The scalar Lagrange basis of the FE space on the mesh (points (nv, 3), t (ne, 4), mid
    (ne, 6, 3) or None). Returns ``(basis, mesh1, curved)``: the scikit-fem basis, the linear
    MeshTet1 of the vertices (its edges number the P2 edge DOFs) and whether the P2 elements are
    curved (an FEAError where a curved element is inverted)."""
    from skfem import Basis, ElementTetP1, ElementTetP2, MeshTet1

    mesh1 = MeshTet1(np.ascontiguousarray(points.T), np.ascontiguousarray(t.T))
    curved = False
    mesh = mesh1
    if order == 2:
        elem, intorder = ElementTetP2(), 2  # exact for grad.grad of P2 on affine tetrahedra
        if mid is not None:
            mesh2 = _curved_mesh(mesh1, points, t, mid)
            if mesh2 is not None:
                curved, intorder, mesh = True, 4, mesh2
    else:
        elem, intorder = ElementTetP1(), 0
    basis = Basis(mesh, elem, intorder=intorder)
    if curved:
        det = mesh._mapping().detDF(basis.quadrature[0])  # (nel, nq)
        if np.any(det.min(axis=1) * det.max(axis=1) <= 0):
            raise FEAError("the curved quadratic mesh has inverted elements; try a smaller mesh "
                           "size")
    return basis, mesh1, curved


def _curved_mesh(mesh1, points, t, mid):
    """The quadratic MeshTet2 whose edge nodes are the mesh's mid-nodes ``mid`` (ne, 6, 3), or
    None where every mid-node is at its edge's midpoint (to 1e-9 of the mesh's diagonal)."""
    from skfem import MeshTet2

    nv = points.shape[0]
    edge_pairs = np.array(LOCAL_EDGES)
    straight = 0.5 * (points[t[:, edge_pairs[:, 0]]] + points[t[:, edge_pairs[:, 1]]])
    scale = float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))
    if not np.abs(mid - straight).max() > 1e-9 * scale:
        return None
    mesh2 = MeshTet2.from_mesh(mesh1)
    # P2 edge nodes are numbered nv + edge index, located at the edge midpoints
    pos = _edge_index(mesh1, _edge_keys(t[:, edge_pairs], nv).ravel(), nv)
    doflocs = mesh2.doflocs.copy()
    doflocs[:, nv + pos] = mid.reshape(-1, 3).T
    return MeshTet2(doflocs, mesh2.t)


def _edge_index(mesh1, keys, nv):
    """Indices into ``mesh1.edges`` of the edges with :func:`~.tetra._edge_keys` ``keys``."""
    ekeys = _edge_keys(mesh1.edges.T, nv)
    order_e = np.argsort(ekeys)
    return order_e[np.searchsorted(ekeys, keys, sorter=order_e)]


def _assemble_elasticity(basis, lam, mu, chunk=8000):
    """Stiffness matrix (3N, 3N) of isotropic linear elasticity on a scalar Lagrange basis.

    DOF ``3 * node + c`` is displacement component c (x, y, z) of finite-element node ``node``
    (the scalar basis' DOF). With shape-function gradients g_a and quadrature weights dx, the
    block of nodes a, b is the integral of ``lam g_a g_b^T + mu (g_a . g_b) I + mu g_b g_a^T``
    (rows component i of a, columns component j of b): the weak form sigma(u) : eps(v).
    Vectorized over elements in chunks (scikit-fem provides the mesh mapping, quadrature and
    basis gradients).
    """
    import scipy.sparse as sp

    nb = len(basis.basis)
    G = np.stack([basis.basis[a][0].grad for a in range(nb)])  # (nb, 3, nel, nq)
    dx = basis.dx  # (nel, nq)
    edofs = basis.element_dofs.T  # (nel, nb)
    nel = dx.shape[0]
    N = 3 * basis.N
    K = sp.csr_matrix((N, N))
    comp = np.arange(3)
    for s in range(0, nel, chunk):
        e = slice(s, min(nel, s + chunk))
        Ge = G[:, :, e, :].transpose(2, 0, 1, 3).reshape(-1, 3 * nb, dx.shape[1])  # (ne, 3nb, nq)
        M = np.matmul(Ge * dx[e][:, None, :], Ge.transpose(0, 2, 1))  # (ne, (a,i), (b,j))
        M5 = M.reshape(-1, nb, 3, nb, 3)
        Ke = lam * M5 + mu * M5.transpose(0, 1, 4, 3, 2)
        S = np.einsum("eakbk->eab", M5)
        for i in range(3):
            Ke[:, :, i, :, i] += mu * S
        d = (3 * edofs[e][:, :, None] + comp).reshape(-1, 3 * nb)  # (ne, 3nb)
        rows = np.broadcast_to(d[:, :, None], (d.shape[0], 3 * nb, 3 * nb)).ravel()
        cols = np.broadcast_to(d[:, None, :], (d.shape[0], 3 * nb, 3 * nb)).ravel()
        K = K + sp.csr_matrix((Ke.reshape(-1), (rows, cols)), shape=(N, N))
    return K
