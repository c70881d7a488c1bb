"""gmsh: build a parametric solid or read a mesh or CAD file, mesh it, and extract the tetrahedra.

Everything here takes the ``gmsh`` module of an open :class:`_Gmsh` session (gmsh is imported
only there, when an FEA runs). The tetrahedra come out as numpy arrays (:func:`_extract`: see
:mod:`.tetra` for the layout); the size of a CAD or surface model is measured before meshing
(:func:`_file_measures`) so that the guard can refuse work that would not fit.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Optional

import numpy as np

from ...errors import MeshFileError
from .geometry import MeshFile
from .tetra import LOCAL_EDGES

__all__ = ["SURFACE_FORMATS", "VOLUME_FORMATS"]

#: closed triangulated surfaces: remeshed and the volume inside them meshed
SURFACE_FORMATS = (".stl", ".ply2")
#: mesh formats whose own volume mesh is used (never remeshed from CAD solids)
VOLUME_FORMATS = (".msh", ".vtk", ".mesh", ".unv", ".med", ".inp", ".bdf")
#: formats read through OpenCASCADE
_CAD_FORMATS = (".step", ".stp", ".iges", ".igs", ".brep")


class _Gmsh:
    """A gmsh session holding one model; initializes gmsh if needed and cleans up after."""

    def __enter__(self):
        import gmsh

        self.gmsh = gmsh
        self.owner = not gmsh.isInitialized()
        if self.owner:
            gmsh.initialize(readConfigFiles=False, interruptible=False)
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("General.Verbosity", 1)
        self.name = f"pkmstiff-fea-{id(self)}"
        gmsh.model.add(self.name)
        return gmsh

    def __exit__(self, *exc):
        gmsh = self.gmsh
        try:
            gmsh.model.setCurrent(self.name)
            gmsh.model.remove()
        except Exception:  # pragma: no cover - cleanup only
            pass
        if self.owner:
            gmsh.finalize()
        return False


# -- meshing --------------------------------------------------------------------------------------

def _mesh_options(gmsh, size: float, order: int):
    """gmsh's options for a mesh of target size ``size`` (the elements are made linear; order 2
    is set by :func:`_generate`)."""
    gmsh.option.setNumber("Mesh.MeshSizeMax", size)
    gmsh.option.setNumber("Mesh.MeshSizeMin", 0.0)
    gmsh.option.setNumber("Mesh.MeshSizeFromPoints", 0)
    gmsh.option.setNumber("Mesh.MeshSizeExtendFromBoundary", 1)
    # the size alone sets the mesh (the quadratic elements follow curved faces): no extra
    # refinement from curvature, so that a convergence study halves the size everywhere
    gmsh.option.setNumber("Mesh.MeshSizeFromCurvature", 0)
    gmsh.option.setNumber("Mesh.ElementOrder", 1)
    gmsh.option.setNumber("Mesh.SecondOrderLinear", 0)


def _generate(gmsh, size, order, what):
    """Tetrahedral mesh of the current model; for order 2 quadratic elements on the geometry,
    untangled by gmsh's high-order optimizer where a curved element came out inverted.

    A failed C++ allocation in gmsh is a MemoryError; any other failure a MeshFileError naming
    ``what``."""
    try:
        gmsh.model.mesh.generate(3)
        if order == 2:
            gmsh.model.mesh.setOrder(2)
            quality = getattr(gmsh.model.mesh, "getElementQualities", None)
            for method in ("HighOrder", "HighOrderElastic"):
                tags, _ = gmsh.model.mesh.getElementsByType(11)
                if not tags.size:
                    break
                if quality is None:  # older gmsh: optimize once, the solve checks the Jacobians
                    gmsh.model.mesh.optimize(method)
                    break
                if quality(tags, "minSJ").min() > 0:
                    break  # every curved element valid (minimum scaled Jacobian > 0)
                gmsh.model.mesh.optimize(method)
    except MemoryError:
        raise
    except Exception as exc:
        if "bad_alloc" in str(exc) or "out of memory" in str(exc).lower():
            raise MemoryError(str(exc)) from None  # gmsh's C++ allocation failed
        raise MeshFileError(f"meshing {what} failed: {exc}") from None


def _make_mesh(gmsh, geometry, size, order, scale, guard):
    """Build (a parametric solid) or read (a :class:`MeshFile`) the geometry into the current
    model and mesh it. Returns ``(used, fixed, interface, reference)``: the mesh size used (None
    for a file's own mesh), the selectors of the two regions and the reference point (None: the
    interface's centroid)."""
    if isinstance(geometry, MeshFile):
        guard.stage = f"reading {geometry.describe()}"
        used = _load_file(gmsh, geometry, size, order, scale, guard=guard)
        return used, geometry.fixed, geometry.interface, geometry.reference
    fixed, interface, reference = geometry._build(gmsh)
    gmsh.model.occ.synchronize()
    guard.meshing(size)
    _mesh_options(gmsh, size, order)
    _generate(gmsh, size, order, geometry.describe())
    return size, fixed, interface, reference


# -- mesh and CAD files ---------------------------------------------------------------------------

def _load_file(gmsh, geom: MeshFile, size: Optional[float], order: int, scale: float = 1.0,
               guard=None):
    """Read the file into the current model and make sure it holds a volume mesh.
    Returns the mesh size used (None when the file's own mesh is used). With a ``guard``
    (:class:`~.guard._Guard`), a CAD or surface model is sized from its volume and area before
    meshing."""
    path = Path(os.fspath(geom.path))
    ext = _read_file(gmsh, path)
    has_tets = any(t in (4, 11) for t in gmsh.model.mesh.getElementTypes(3))
    if has_tets and ext not in SURFACE_FORMATS:
        return None  # use the file's mesh as it is
    if gmsh.model.getEntities(3) and ext not in SURFACE_FORMATS and ext not in VOLUME_FORMATS:
        size = _file_size(gmsh, path, size, scale, guard)
        _mesh_options(gmsh, size, order)
        _generate(gmsh, size, order, repr(str(path)))
        return size
    if ext in SURFACE_FORMATS and gmsh.model.getEntities(2):
        size = _file_size(gmsh, path, size, scale, guard)
        _mesh_surface_volume(gmsh, path, size, order)
        return size
    raise _no_volume(gmsh, path)


def _read_file(gmsh, path: Path) -> str:
    """Read a CAD file (OpenCASCADE) or merge any other file into the current model; returns the
    file's lower-case suffix."""
    if not path.is_file():
        raise MeshFileError(f"mesh file {str(path)!r} does not exist")
    ext = path.suffix.lower()
    try:
        if ext in _CAD_FORMATS:
            gmsh.model.occ.importShapes(str(path))
            gmsh.model.occ.synchronize()
        else:
            gmsh.merge(str(path))
    except Exception as exc:
        raise MeshFileError(f"cannot read {str(path)!r}: {exc}") from None
    return ext


def _file_size(gmsh, path, size, scale, guard):
    """The mesh size for a model read from a file (``size``, or the default from its bounding
    box divided by ``scale``); with a ``guard``, the model is sized before meshing."""
    size = size if size is not None else _default_size_from_bbox(gmsh) / scale
    if guard is not None:
        guard.geometry_read(_file_measures(gmsh, path), size)
    return size


def _mesh_surface_volume(gmsh, path, size, order):
    """Split a closed triangulated surface into faces at sharp edges, remesh it and mesh the
    volume inside (a MeshFileError "has no volume" where it does not close one)."""
    try:
        gmsh.model.mesh.classifySurfaces(40 * math.pi / 180, True, True, math.pi)
        gmsh.model.mesh.createGeometry()
        surfaces = [s for _, s in gmsh.model.getEntities(2)]
        loop = gmsh.model.geo.addSurfaceLoop(surfaces)
        gmsh.model.geo.addVolume([loop])
        gmsh.model.geo.synchronize()
    except Exception as exc:
        raise MeshFileError(f"{str(path)!r} has no volume: its surface does not close a "
                            f"volume ({exc})") from None
    _mesh_options(gmsh, size, order)
    try:
        _generate(gmsh, size, order, repr(str(path)))
    except MeshFileError as exc:
        raise MeshFileError(f"{str(path)!r} has no volume: its surface does not close a "
                            f"volume ({exc})") from None
    if not any(t in (4, 11) for t in gmsh.model.mesh.getElementTypes(3)):
        raise MeshFileError(f"{str(path)!r} has no volume: its surface does not close a volume")


def _no_volume(gmsh, path) -> MeshFileError:
    """The error for a file with neither tetrahedra nor solids nor a closed surface."""
    other = [gmsh.model.mesh.getElementProperties(t)[0] for t in gmsh.model.mesh.getElementTypes(3)]
    if other:
        return MeshFileError(f"{str(path)!r} has volume elements of type {', '.join(other)}; only "
                             "tetrahedra (4 or 10 nodes) are supported")
    return MeshFileError(f"{str(path)!r} has no volume: no 3D elements or solids (a surface mesh "
                         "can be given as .stl)")


def _default_size_from_bbox(gmsh) -> float:
    """A quarter of the smallest side of the model's bounding box."""
    x0, y0, z0, x1, y1, z1 = gmsh.model.getBoundingBox(-1, -1)
    ext = np.array([x1 - x0, y1 - y0, z1 - z0])
    ext = ext[ext > 0]
    if not ext.size:
        raise MeshFileError("the geometry is empty")
    return float(ext.min() / 4.0)


def _file_measures(gmsh, path):
    """(volume, surface, longest extent, thinnest wall) of a CAD or surface model read into gmsh,
    before meshing: OpenCASCADE's volumes and areas, or the closed triangulation of an STL;
    the bounding box where neither is known. The thinnest wall is not known (the extent's smallest
    side stands in for it)."""
    x0, y0, z0, x1, y1, z1 = gmsh.model.getBoundingBox(-1, -1)
    ext = np.array([x1 - x0, y1 - y0, z1 - z0], dtype=float)
    ext = ext[ext > 0]
    if not ext.size:
        raise MeshFileError(f"{str(path)!r}: the geometry is empty")
    lmax, tmin = float(ext.max()), float(ext.min())
    V, S = _occ_measures(gmsh)
    if V is None:
        V, S = _triangulation_measures(gmsh)
    box = float(np.prod(ext)) if ext.size == 3 else 0.0
    if not V or not math.isfinite(V) or V <= 0:
        V = box
    if not S or not math.isfinite(S) or S <= 0:
        S = 2.0 * (ext[0] * ext[1] + ext[1] * ext[2] + ext[0] * ext[2]) if ext.size == 3 else 0.0
    return float(V), float(S), lmax, tmin


def _occ_measures(gmsh):
    """(volume, area) of the model's OpenCASCADE solids and faces; (None, None) without solids
    or for a model that is not OpenCASCADE's."""
    try:
        vols = gmsh.model.occ.getEntities(3)
        if vols:
            V = sum(gmsh.model.occ.getMass(3, tag) for _, tag in vols)
            S = sum(gmsh.model.occ.getMass(2, tag) for _, tag in gmsh.model.occ.getEntities(2))
            return V, S
    except Exception:  # noqa: BLE001 - not an OpenCASCADE model: estimate from the triangles
        pass
    return None, None


def _triangulation_measures(gmsh):
    """(enclosed volume, area) of the model's surface triangles (divergence theorem); (None,
    None) without triangles."""
    tri_types = [t for t in gmsh.model.mesh.getElementTypes(2) if t in (2, 9)]
    if not tri_types:
        return None, None
    tags, coords, _ = gmsh.model.mesh.getNodes()
    index = np.full(int(tags.max()) + 1, -1, dtype=np.int64)
    index[tags.astype(np.int64)] = np.arange(tags.size)
    pts = coords.reshape(-1, 3)
    tris = np.vstack([gmsh.model.mesh.getElementsByType(t)[1].reshape(
        -1, 3 if t == 2 else 6)[:, :3] for t in tri_types]).astype(np.int64)
    a, b, c = (pts[index[tris[:, k]]] for k in range(3))
    cr = np.cross(b - a, c - a)
    S = float(0.5 * np.linalg.norm(cr, axis=1).sum())
    V = float(abs(np.einsum("ij,ij->i", a, cr).sum()) / 6.0)
    return V, S


# -- extraction -----------------------------------------------------------------------------------

def _extract(gmsh):
    """Tetrahedra of the current model: vertex coordinates (nv, 3), connectivity (ne, 4) in
    vertex indices, mid-edge node coordinates (ne, 6, 3) for quadratic tetrahedra (None for linear)
    in the order of LOCAL_EDGES, and the map gmsh node tag -> vertex index."""
    tags, coords, _ = gmsh.model.mesh.getNodes()
    coords = coords.reshape(-1, 3)
    tag_index = np.full(int(tags.max()) + 1 if tags.size else 1, -1, dtype=np.int64)
    tag_index[tags.astype(np.int64)] = np.arange(tags.size)
    blocks, mids = [], []
    for etype in (4, 11):
        _, enodes = gmsh.model.mesh.getElementsByType(etype)
        if not enodes.size:
            continue
        nn = 4 if etype == 4 else 10
        enodes = enodes.reshape(-1, nn).astype(np.int64)
        blocks.append(enodes[:, :4])
        if etype == 11:
            mids.append(coords[tag_index[enodes[:, _p2_edge_nodes(gmsh)]]])
    if not blocks:
        raise MeshFileError("the model has no tetrahedra")
    if len(blocks) == 2:
        raise MeshFileError("the mesh mixes linear and quadratic tetrahedra")
    tets = blocks[0]
    used = np.unique(tets)
    vindex = np.full(tag_index.size, -1, dtype=np.int64)
    vindex[used] = np.arange(used.size)
    points = coords[tag_index[used]]
    t = vindex[tets]
    mid = mids[0] if mids else None
    return points, t, mid, vindex


def _p2_edge_nodes(gmsh) -> list:
    """Local indices (6,) of the edge nodes of gmsh's 10-node tetrahedron in the order of
    LOCAL_EDGES, found from its reference-element node coordinates."""
    local = np.asarray(gmsh.model.mesh.getElementProperties(11)[4]).reshape(-1, 3)
    verts = local[:4]
    pairs = []
    for k in range(4, 10):
        for a in range(4):
            for b in range(a + 1, 4):
                if np.allclose((verts[a] + verts[b]) / 2, local[k]):
                    pairs.append((a, b, k))
    where = {(a, b): k for a, b, k in pairs}
    return [where[e] for e in LOCAL_EDGES]
