"""The fixed and interface regions of a mesh: boundary triangles by plane or by physical group.

A selector is either a plane ``"x=VALUE"`` / ``"y=..."`` / ``"z=..."`` (VALUE a number, ``min``
or ``max``: the boundary triangles whose three corners lie on it, to within 1e-5 of the mesh's
diagonal) or the name of a physical surface group of a mesh file. Triangles are (k, 3) vertex
indices of the extracted mesh (:func:`.mesh._extract`).
"""

from __future__ import annotations

import re

import numpy as np

from ...errors import InterfaceNotFoundError, MeshFileError

__all__ = []

#: a plane selector: axis = number, min or max
_PLANE = re.compile(r"^\s*([xyzXYZ])\s*=\s*"
                    r"(min|max|[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*$")


def _boundary_facets_by_group(gmsh, name: str, vindex, role: str):
    """Triangles (k, 3) of vertex indices of the physical surface group ``name``."""
    groups = {}
    for dim, tag in gmsh.model.getPhysicalGroups():
        groups.setdefault(gmsh.model.getPhysicalName(dim, tag), []).append((dim, tag))
    if name not in groups:
        surfaces = sorted(n for n, g in groups.items() if any(d == 2 for d, _ in g) and n)
        known = f"; surface groups in the mesh: {', '.join(surfaces)}" if surfaces else \
            "; the mesh has no named surface groups (select a face by a plane, e.g. 'x=0')"
        raise InterfaceNotFoundError(f"{role} region {name!r} not found{known}")
    tris = []
    for dim, tag in groups[name]:
        if dim != 2:
            continue
        for ent in gmsh.model.getEntitiesForPhysicalGroup(dim, tag):
            types, _, nodes = gmsh.model.mesh.getElements(2, ent)
            for et, nd in zip(types, nodes):
                nn = gmsh.model.mesh.getElementProperties(et)[3]
                nprim = gmsh.model.mesh.getElementProperties(et)[5]
                if nprim != 3:
                    raise MeshFileError(f"{role} region {name!r} has non-triangular faces")
                tris.append(nd.reshape(-1, nn)[:, :3].astype(np.int64))
    if not tris:
        raise InterfaceNotFoundError(f"{role} region {name!r} is not a surface group with "
                                     "triangles")
    tri = np.vstack(tris)
    if tri.max() >= vindex.size or np.any(vindex[tri] < 0):
        raise InterfaceNotFoundError(f"{role} region {name!r} is not on the volume mesh's boundary")
    return vindex[tri]



def _facets_by_plane(selector, points, boundary, role):
    """Triangles of ``boundary`` (k, 3) whose three corners lie on the plane ``selector``."""
    m = _PLANE.match(selector)
    axis = "xyz".index(m.group(1).lower())
    c = points[:, axis]
    value = {"min": c.min(), "max": c.max()}.get(m.group(2).lower()) \
        if m.group(2).lower() in ("min", "max") else float(m.group(2))
    diag = float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))
    tol = 1e-5 * diag
    on = np.abs(c - value) <= tol
    sel = boundary[np.all(on[boundary], axis=1)]
    if not sel.size:
        raise InterfaceNotFoundError(
            f"{role} region {selector!r} not found: no boundary face lies on the plane "
            f"{'xyz'[axis]} = {value:g} (the mesh spans {'xyz'[axis]} from {c.min():g} to "
            f"{c.max():g})")
    return sel


def _select(gmsh, selector, points, boundary, vindex, role):
    """Triangles (k, 3) of the region ``selector`` (a plane or a physical group) on the volume
    mesh's ``boundary``; ``role`` ("fixed" or "interface") names it in errors."""
    if _PLANE.match(selector):
        return _facets_by_plane(selector, points, boundary, role)
    tri = _boundary_facets_by_group(gmsh, selector.strip(), vindex, role)
    # keep the triangles that are faces of the volume mesh's boundary
    bset = {tuple(f) for f in boundary}
    tri = np.sort(tri, axis=1)
    keep = np.array([tuple(f) in bset for f in tri])
    if not keep.any():
        raise InterfaceNotFoundError(f"{role} region {selector!r} is not on the boundary of the "
                                     "volume mesh")
    return tri[keep]
