"""One linear-elastic solve of a meshed link: supports checked, system assembled and condensed
onto the rigid reference body, six unit loads solved, the 6x6 compliance checked.

The reduced system ``T^T K T`` (:mod:`.condensation`) is factorized once by sparse LU (SuperLU) in
reverse Cuthill-McKee order and solved for the unit wrenches Fx, Fy, Fz, Mx, My, Mz at the
reference point; the reference body's six displacements for each load are the columns of the
compliance. Before the factorization the guard sizes it from the real envelope of the ordered
system. scipy and scikit-fem are imported inside the functions.
"""

from __future__ import annotations

import time

import numpy as np

from ...errors import FEAError, SingularFEAError
from .assembly import _assemble_elasticity, _basis
from .condensation import _condensation, _face_nodes, _support_reaction

__all__ = []


def _solve(points, t, mid, fixed_tri, iface_tri, reference, E, nu, order,
           keep_fields, guard=None):
    """One linear-elastic solve. Returns compliance (6, 6), asymmetry, mesh counts, timings and
    fields. With a ``guard`` (:class:`~.guard._Guard`) the factorization is sized from the real
    envelope of the ordered system first (and refused when it would not fit).

    points (nv, 3), t (ne, 4), mid (ne, 6, 3) or None: the mesh (:mod:`.tetra`); fixed_tri,
    iface_tri (k, 3): the clamped and the interface triangles; reference (3,): the reference
    point; E, nu: the material; order: 1 or 2; keep_fields: also return the vertex
    displacements and the support reaction.
    """
    t0 = time.perf_counter()
    nv = points.shape[0]
    fixed_v, iface_v = _check_supports(t, nv, fixed_tri, iface_tri)
    basis, mesh1, curved = _basis(points, t, mid, order)
    lam, mu = E * nu / ((1 + nu) * (1 - 2 * nu)), E / (2 * (1 + nu))
    K = _assemble_elasticity(basis, lam, mu)
    t1 = time.perf_counter()

    ndof = K.shape[0]
    nnodes = ndof // 3
    fnodes = _face_nodes(basis, mesh1, nv, fixed_tri, fixed_v, order)
    inodes = _face_nodes(basis, mesh1, nv, iface_tri, iface_v, order)
    Tm, fdofs, nf = _condensation(basis, ndof, fnodes, inodes, reference)
    X = _solve_unit_loads(K, Tm, nf, t.shape[0], guard)
    t2 = time.perf_counter()

    C, asym = _compliance(X[nf:, :])
    info = {"nodes": int(nnodes), "elements": int(t.shape[0]), "order": int(order),
            "dofs": int(ndof), "curved": bool(curved)}
    fields = None
    if keep_fields:
        U = Tm @ X  # (ndof, 6) all displacements for the six unit loads
        vdofs = 3 * basis.nodal_dofs[0]
        disp = np.stack([U[vdofs + c, :].T for c in range(3)], axis=1)  # (6, 3, nv)
        W = _support_reaction(K, U, basis, fdofs, fnodes, reference)
        fields = {"points": points.T.copy(), "displacement": disp, "fixed": fixed_v,
                  "interface": iface_v, "reaction": W}
    return C, asym, info, {"assemble": t1 - t0, "solve": t2 - t1}, fields


def _check_supports(t, nv, fixed_tri, iface_tri):
    """The vertices of the fixed and of the interface region; an FEAError where they share
    vertices, a SingularFEAError where a connected part of the mesh (t (ne, 4) of ``nv``
    vertices) does not touch the fixed region (the system would be singular)."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    fixed_v = np.unique(fixed_tri)
    iface_v = np.unique(iface_tri)
    shared = np.intersect1d(fixed_v, iface_v)
    if shared.size:
        raise FEAError(f"the fixed and interface regions share {shared.size} nodes; they must be "
                       "separate faces")

    # every connected part of the link must reach the fixed face, or the system is singular
    rows = np.repeat(t, 4, axis=1).ravel()
    cols = np.tile(t, (1, 4)).ravel()
    graph = sp.coo_matrix((np.ones(rows.size, dtype=np.int8), (rows, cols)), shape=(nv, nv))
    ncomp, labels = connected_components(graph.tocsr(), directed=False)
    floating = np.setdiff1d(np.unique(labels), np.unique(labels[fixed_v]))
    if floating.size:
        nfloat = int(np.isin(labels, floating).sum())
        raise SingularFEAError(
            f"the FEA system is singular: the link is not fixed ({floating.size} of its "
            f"{ncomp} connected parts, {nfloat} nodes, do not touch the fixed region)")
    return fixed_v, iface_v


def _solve_unit_loads(K, Tm, nf, elements, guard):
    """X (nf + 6, 6): the reduced system ``Tm^T K Tm`` solved for the six unit wrenches on the
    reference DOFs (the last six unknowns); a SingularFEAError where it is singular or the
    solution's relative residual exceeds 1e-6."""
    from scipy.sparse.csgraph import reverse_cuthill_mckee
    from scipy.sparse.linalg import splu

    Kr = (Tm.T @ K @ Tm).tocsc()
    B = np.zeros((nf + 6, 6))
    B[nf:, :] = np.eye(6)
    # sparse LU (SuperLU) of the SPD reduced system in reverse Cuthill-McKee order: a narrow
    # band for slender links, and faster than SuperLU's own orderings on these meshes
    perm = reverse_cuthill_mckee(Kr.tocsr(), symmetric_mode=True)
    Kp = Kr[perm][:, perm].tocsc()
    if guard is not None:
        guard.before_factor(Kp.shape[0], K.nnz, _envelope(Kp), elements)
    try:
        lu = splu(Kp, permc_spec="NATURAL", diag_pivot_thresh=0.0,
                  options={"SymmetricMode": True})
        X = np.empty_like(B)
        X[perm] = lu.solve(B[perm])
    except RuntimeError as exc:
        raise SingularFEAError(f"the FEA system is singular ({exc}): is the link fixed?") from None
    resid = np.linalg.norm(Kr @ X - B) / np.linalg.norm(B)
    if not np.all(np.isfinite(X[nf:, :])) or resid > 1e-6:
        raise SingularFEAError(f"the FEA system is singular or ill-conditioned (relative residual "
                               f"{resid:.2g}): is the link fixed?")
    return X


def _envelope(A) -> int:
    """Envelope of a symmetric sparse matrix with a full diagonal: sum over columns j of j minus
    the first row stored in column j (the entries an LU without pivoting fills, per factor)."""
    A = A.tocsc()
    n = A.shape[0]
    j = np.arange(n)
    first = j.copy()
    nonempty = np.diff(A.indptr) > 0
    if n and nonempty.any():
        mins = np.minimum.reduceat(A.indices, A.indptr[:-1][nonempty])
        first[nonempty] = np.minimum(mins, j[nonempty])
    return int(np.sum(j - first))


def _compliance(Craw):
    """``(C, asymmetry)``: the symmetric part C (6, 6) of the computed compliance ``Craw`` and
    ``||Craw - Craw^T|| / ||Craw||``; a SingularFEAError unless C is positive definite (judged
    unit-free on its correlation matrix)."""
    asym = float(np.linalg.norm(Craw - Craw.T) / np.linalg.norm(Craw))
    C = 0.5 * (Craw + Craw.T)
    # positive definite, judged unit-free on the correlation matrix D^-1/2 C D^-1/2
    d = np.diag(C)
    w = np.linalg.eigvalsh(C / np.sqrt(np.outer(np.abs(d), np.abs(d)))) if np.all(d > 0) else [-1]
    if np.min(w) <= 1e-12:
        raise SingularFEAError(f"the FEA compliance is not positive definite (smallest eigenvalue "
                               f"of its correlation matrix {np.min(w):.3g}): is the link fixed?")
    return C, asym
