"""FEA-based identification of link stiffness (paper section 4.3).

A link is meshed with tetrahedra (gmsh), its origin face is clamped (all displacements zero) and
a *pseudo-rigid reference body* is attached to its other interface: every finite-element node of
the interface face moves as a rigid body with a reference point ``x_ref`` at the interface's
centre::

    u_i = U + Theta x (x_i - x_ref)      for every node i of the interface

This is an exact rigid-body constraint, eliminated from the linear-elasticity system (scikit-fem,
isotropic material, P2 tetrahedra by default): a condensation matrix ``T`` maps the unknowns
(free displacement DOFs, the 6 reference DOFs U, Theta) to all DOFs, and the reduced system
``T^T K T`` is solved for the unit wrenches Fx, Fy, Fz, Mx, My, Mz at the reference point in turn.
The reference body's six displacements for each load are the columns of the link's 6x6
compliance -- exactly the inverse of the stiffness condensed onto the reference body.

Frames and units
----------------
All results are expressed in the *link frame*: the coordinate axes of the geometry (for the
parametric solids: x along the link from the fixed face at x = 0 to the interface at x = L, as the
beams of :mod:`pkmstiff.links.beams`), with the origin moved to the reference point. The
compliance relates the wrench (force, moment) applied at the reference point to the twist
(translation, rotation) of the reference body, order ``tx ty tz rx ry rz`` -- the frame and order
of a 6-dof virtual spring placed at the link's end. Units are those of the inputs: lengths in the
geometry's unit, ``E`` in force / length^2, so that translational compliance comes out in
length / force, rotational in rad / (force length). For the default millimetres and MPa (= N/mm^2)
the result is in mm/N, rad/N, rad/(N mm).

The heavy dependencies (scikit-fem, gmsh) are optional: ``pip install pkmstiff[fea]``. They are
imported only when an FEA is run.
"""

from __future__ import annotations

import math
import os
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional, Sequence, Union

import numpy as np

from ..errors import ModelError

__all__ = [
    "FEAError",
    "FEADependencyError",
    "MeshFileError",
    "InterfaceNotFoundError",
    "SingularFEAError",
    "Bar",
    "Cylinder",
    "Tube",
    "LBracket",
    "MeshFile",
    "LinkFEAResult",
    "link_compliance_fea",
    "rigid_body_matrix",
    "significant_terms",
]


# -- errors ---------------------------------------------------------------------------------------

class FEAError(ModelError):
    """An FEA input that cannot be analysed (bad geometry, material, mesh, options)."""


class FEADependencyError(FEAError, ImportError):
    """scikit-fem or gmsh is not installed (``pip install pkmstiff[fea]``)."""


class MeshFileError(FEAError):
    """A mesh or CAD file that does not exist, cannot be read, or holds no volume."""


class InterfaceNotFoundError(FEAError):
    """The fixed or interface region named by the user is not in the mesh."""


class SingularFEAError(FEAError, ArithmeticError):
    """The FEA system is singular: (part of) the link is not attached to its fixed face."""


def _require():
    """Import scikit-fem and gmsh, or raise FEADependencyError."""
    import importlib

    missing = []
    try:
        importlib.import_module("skfem")
    except ImportError:
        missing.append("scikit-fem")
    try:
        importlib.import_module("gmsh")
    except ImportError:
        missing.append("gmsh")
    except OSError as exc:  # the wheel's shared libraries (libGLU, libXft, ...) are missing
        missing.append(f"gmsh ({exc}; see docs/fea.md for the system libraries)")
    if missing:
        raise FEADependencyError(
            f"FEA needs {' and '.join(missing)}: install pkmstiff[fea] "
            "(pip install 'pkmstiff[fea]')")


# -- geometries -----------------------------------------------------------------------------------

def _positive(**values):
    for name, v in values.items():
        if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)) \
                or not np.isfinite(v) or v <= 0:
            raise FEAError(f"{name} must be a positive number, got {v!r}")


@dataclass(frozen=True)
class Bar:
    """Box bar along local +x: x in [0, length], ``width`` along y, ``height`` along z, centred on
    the x axis. Fixed face x = 0, interface x = length, reference point (length, 0, 0)."""

    length: float
    width: float
    height: float

    def __post_init__(self):
        _positive(length=self.length, width=self.width, height=self.height)

    def default_size(self) -> float:
        return min(self.width, self.height) / 4.0

    def section(self):
        """The beam section (:func:`pkmstiff.links.sections.rectangle`)."""
        from .sections import rectangle

        return rectangle(self.width, self.height)

    def _build(self, gmsh):
        gmsh.model.occ.addBox(0.0, -self.width / 2, -self.height / 2, self.length, self.width,
                              self.height)
        return "x=0", f"x={float(self.length)!r}", (float(self.length), 0.0, 0.0)

    def describe(self) -> str:
        return f"bar {self.length:g} x {self.width:g} x {self.height:g}"


@dataclass(frozen=True)
class Cylinder:
    """Solid cylinder along local +x: x in [0, length], ``diameter``. Fixed face x = 0, interface
    x = length, reference point (length, 0, 0)."""

    length: float
    diameter: float

    def __post_init__(self):
        _positive(length=self.length, diameter=self.diameter)

    def default_size(self) -> float:
        return self.diameter / 3.0

    def section(self):
        from .sections import circle

        return circle(self.diameter)

    def _build(self, gmsh):
        gmsh.model.occ.addCylinder(0.0, 0.0, 0.0, self.length, 0.0, 0.0, self.diameter / 2)
        return "x=0", f"x={float(self.length)!r}", (float(self.length), 0.0, 0.0)

    def describe(self) -> str:
        return f"cylinder {self.length:g} x d {self.diameter:g}"


@dataclass(frozen=True)
class Tube:
    """Circular tube along local +x: x in [0, length], ``outer`` and ``inner`` diameters
    (0 < inner < outer). Fixed face x = 0 (an annulus), interface x = length, reference point
    (length, 0, 0) -- the centre of the annulus, not a material point."""

    length: float
    outer: float
    inner: float

    def __post_init__(self):
        _positive(length=self.length, outer=self.outer, inner=self.inner)
        if not self.inner < self.outer:
            raise FEAError(f"tube inner diameter {self.inner:g} must be less than the outer "
                           f"diameter {self.outer:g}")

    def default_size(self) -> float:
        return min(self.outer - self.inner, self.outer / 3.0)

    def section(self):
        from .sections import tube

        return tube(self.outer, self.inner)

    def _build(self, gmsh):
        occ = gmsh.model.occ
        a = occ.addCylinder(0.0, 0.0, 0.0, self.length, 0.0, 0.0, self.outer / 2)
        b = occ.addCylinder(0.0, 0.0, 0.0, self.length, 0.0, 0.0, self.inner / 2)
        occ.cut([(3, a)], [(3, b)])
        return "x=0", f"x={float(self.length)!r}", (float(self.length), 0.0, 0.0)

    def describe(self) -> str:
        return f"tube {self.length:g} x d {self.outer:g}/{self.inner:g}"


@dataclass(frozen=True)
class LBracket:
    """L-shaped bracket: a first arm along +x, then a second arm along +z, both of rectangular
    section ``width`` (along y) x ``thickness`` (in the x-z plane of the bracket).

    The centre line runs from the fixed face's centre (0, 0, 0) along x to the corner
    (length, 0, 0), then along z to the interface face's centre (length, 0, height)::

        arm 1: x in [0, length + t/2],        y in [-w/2, w/2], z in [-t/2, t/2]
        arm 2: x in [length - t/2, length + t/2], y in [-w/2, w/2], z in [-t/2, height]

    Fixed face x = 0, interface z = height, reference point (length, 0, height). The compliance is
    expressed with the link frame's axes (x along the first arm, z along the second), at the
    reference point -- the frame of a spring reached from the root by the translation
    (length, 0, height) without rotation. For a spring frame turned by R (3x3, its axes in link
    axes), use ``B.T @ C @ B`` with B = blockdiag(R, R).
    """

    length: float
    height: float
    width: float
    thickness: float

    def __post_init__(self):
        _positive(length=self.length, height=self.height, width=self.width,
                  thickness=self.thickness)
        if not (self.thickness / 2 < self.length and self.thickness / 2 < self.height):
            raise FEAError("L-bracket arms must be longer than half the thickness "
                           f"(length {self.length:g}, height {self.height:g}, thickness "
                           f"{self.thickness:g})")

    def default_size(self) -> float:
        return min(self.width, self.thickness) / 4.0

    def section(self):
        """Section of the first arm (width along y, thickness along z)."""
        from .sections import rectangle

        return rectangle(self.width, self.thickness)

    def _build(self, gmsh):
        occ = gmsh.model.occ
        w, t, a, b = self.width, self.thickness, self.length, self.height
        arm1 = occ.addBox(0.0, -w / 2, -t / 2, a + t / 2, w, t)
        arm2 = occ.addBox(a - t / 2, -w / 2, -t / 2, t, w, b + t / 2)
        occ.fuse([(3, arm1)], [(3, arm2)])
        return "x=0", f"z={float(b)!r}", (float(a), 0.0, float(b))

    def describe(self) -> str:
        return (f"L-bracket {self.length:g} + {self.height:g}, section {self.width:g} x "
                f"{self.thickness:g}")


@dataclass(frozen=True)
class MeshFile:
    """A mesh or CAD file that gmsh reads, with the two interface regions.

    path : ``.msh`` (a tetrahedral volume mesh, used as it is: linear or quadratic tetrahedra),
        CAD (``.step``/``.stp``, ``.iges``/``.igs``, ``.brep``, ``.geo``: meshed with the requested
        size) or a closed triangulated surface (``.stl``, ``.ply2``: split into faces at sharp
        edges, remeshed, and the volume inside it meshed).
    fixed, interface : how to find the clamped face and the face of the reference body, each
        either the name of a physical surface group of the file, or a plane ``"x=VALUE"``,
        ``"y=VALUE"``, ``"z=VALUE"`` (VALUE a number, ``min`` or ``max`` of the mesh's
        coordinates): the boundary triangles whose three corners lie on that plane (to within
        1e-5 of the mesh's diagonal).
    reference : optional (3,) reference point, in the file's coordinates; default the area
        centroid of the interface triangles.
    """

    path: Union[str, os.PathLike]
    fixed: str
    interface: str
    reference: Optional[Sequence[float]] = None

    def __post_init__(self):
        for name in ("fixed", "interface"):
            v = getattr(self, name)
            if not isinstance(v, str) or not v.strip():
                raise FEAError(f"{name} region must be a physical group name or a plane such as "
                               f"'x=0', got {v!r}")
        if self.reference is not None:
            r = np.asarray(self.reference, dtype=float)
            if r.shape != (3,) or not np.all(np.isfinite(r)):
                raise FEAError(f"reference point must be 3 finite numbers, got {self.reference!r}")

    def describe(self) -> str:
        return f"mesh {os.fspath(self.path)}"


PARAMETRIC = (Bar, Cylinder, Tube, LBracket)
SURFACE_FORMATS = (".stl", ".ply2")
VOLUME_FORMATS = (".msh", ".vtk", ".mesh", ".unv", ".med", ".inp", ".bdf")


# -- results --------------------------------------------------------------------------------------

@dataclass
class LinkFEAResult:
    """Result of :func:`link_compliance_fea`.

    compliance : (6, 6) symmetric positive definite compliance at the reference point, link frame
        axes, order tx ty tz rx ry rz (length/force, 1/force, rad/(force length)).
    stiffness : (6, 6) its inverse.
    asymmetry : ``||C - C^T||_F / ||C||_F`` of the computed compliance before symmetrizing (round
        off only, since the rigid elimination keeps the system symmetric).
    reference : (3,) the reference point in the geometry's coordinates.
    mesh : of the finest mesh, {"nodes": finite-element nodes (vertices, plus edge mid-nodes for
        order 2), "elements": tetrahedra, "size": mesh size h (the target size; for a ``.msh``
        file's own mesh, the edge of the regular tetrahedron of the mean element volume),
        "order": 1 or 2, "dofs": displacement DOFs (3 per node), "curved": whether the P2
        elements follow curved faces (isoparametric)}.
    convergence : one entry per mesh of the refinement study, coarsest first: {"size", "nodes",
        "elements", "compliance" (6x6 list), "change": max relative change of the significant
        terms from the previous mesh (None for the first)}.
    change : the last "change" (None without refinement).
    timings : seconds {"mesh", "assemble", "solve", "total"} summed over all meshes.
    fields : with ``keep_fields=True``, data of the finest mesh for checks: "points" (3, n)
        vertex coordinates, "displacement" (6, 3, n) vertex displacements for the unit loads Fx..Mz,
        "fixed" and "interface" (vertex indices), "reaction" (6, 6): column j the resultant
        wrench (force, moment about the reference point) that the fixed face exerts on the link
        under load j.
    """

    compliance: np.ndarray
    stiffness: np.ndarray
    asymmetry: float
    reference: np.ndarray
    mesh: dict
    convergence: list
    change: Optional[float]
    timings: dict
    geometry: str = ""
    E: float = float("nan")
    nu: float = float("nan")
    fields: Optional[dict] = field(default=None, repr=False)

    def to_dict(self) -> dict:
        """JSON-ready document: compliance, stiffness, mesh, plus asymmetry, reference, material,
        geometry, refinement (the convergence list) and timings. A robot file reads its
        ``stiffness`` (or ``compliance``) through ``springs: NAME: {file: PATH}``."""
        return {
            "compliance": self.compliance.tolist(),
            "stiffness": self.stiffness.tolist(),
            "mesh": dict(self.mesh),
            "asymmetry": float(self.asymmetry),
            "reference": self.reference.tolist(),
            "geometry": self.geometry,
            "material": {"E": float(self.E), "nu": float(self.nu)},
            "frame": "link frame axes at the reference point; order tx ty tz rx ry rz",
            "refinement": [dict(c) for c in self.convergence],
            "timings": dict(self.timings),
        }


# -- helpers --------------------------------------------------------------------------------------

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


def significant_terms(C, threshold: float = 1e-2) -> np.ndarray:
    """Mask (6, 6) of the terms of a compliance that count in a convergence check: those whose
    correlation ``|C_ij| / sqrt(C_ii C_jj)`` is at least ``threshold`` (the diagonal always).
    Unit-free, so translational, rotational and coupling terms are compared alike; terms that
    vanish by symmetry (mesh noise, correlation ~1e-5) are left out."""
    C = np.asarray(C, dtype=float)
    d = np.sqrt(np.abs(np.diag(C)))
    rho = np.abs(C) / np.outer(d, d)
    mask = rho >= threshold
    np.fill_diagonal(mask, True)
    return mask


def _max_relative_change(before, after) -> float:
    mask = significant_terms(after)
    return float(np.max(np.abs(after[mask] - before[mask]) / np.abs(after[mask])))


_PLANE = re.compile(r"^\s*([xyzXYZ])\s*=\s*"
                    r"(min|max|[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*$")


def _check_material(E, nu):
    if isinstance(E, bool) or not isinstance(E, (int, float, np.floating, np.integer)) \
            or not np.isfinite(E) or E <= 0:
        raise FEAError(f"Young's modulus E must be a positive number, got {E!r}")
    if isinstance(nu, bool) or not isinstance(nu, (int, float, np.floating, np.integer)) \
            or not np.isfinite(nu) or not -1.0 < nu < 0.5:
        raise FEAError(f"Poisson's ratio nu must lie in (-1, 0.5), got {nu!r}")


# -- gmsh: build or read, mesh, extract -----------------------------------------------------------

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


def _mesh_options(gmsh, size: float, order: int):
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
    untangled by gmsh's high-order optimizer where a curved element came out inverted."""
    try:
        gmsh.model.mesh.generate(3)
        if order == 2:
            gmsh.model.mesh.setOrder(2)
            quality = getattr(gmsh.model.mesh, "getElementQualities", None)
            for method in ("HighOrder", "HighOrderElastic"):
                tags, _ = gmsh.model.mesh.getElementsByType(11)
                if not tags.size:
                    break
                if quality is None:  # older gmsh: optimize once, _solve checks the Jacobians
                    gmsh.model.mesh.optimize(method)
                    break
                if quality(tags, "minSJ").min() > 0:
                    break  # every curved element valid (minimum scaled Jacobian > 0)
                gmsh.model.mesh.optimize(method)
    except Exception as exc:
        raise MeshFileError(f"meshing {what} failed: {exc}") from None


def _load_file(gmsh, geom: MeshFile, size: Optional[float], order: int, scale: float = 1.0):
    """Read the file into the current model and make sure it holds a volume mesh.
    Returns the mesh size used (None when the file's own mesh is used)."""
    path = Path(os.fspath(geom.path))
    if not path.is_file():
        raise MeshFileError(f"mesh file {str(path)!r} does not exist")
    ext = path.suffix.lower()
    try:
        if ext in (".step", ".stp", ".iges", ".igs", ".brep"):
            gmsh.model.occ.importShapes(str(path))
            gmsh.model.occ.synchronize()
        else:
            gmsh.merge(str(path))
    except Exception as exc:
        raise MeshFileError(f"cannot read {str(path)!r}: {exc}") from None

    has_tets = any(t in (4, 11) for t in gmsh.model.mesh.getElementTypes(3))
    if has_tets and ext not in SURFACE_FORMATS:
        return None  # use the file's mesh as it is
    if gmsh.model.getEntities(3) and ext not in SURFACE_FORMATS and ext not in VOLUME_FORMATS:
        size = size if size is not None else _default_size_from_bbox(gmsh) / scale
        _mesh_options(gmsh, size, order)
        _generate(gmsh, size, order, repr(str(path)))
        return size
    if ext in SURFACE_FORMATS and gmsh.model.getEntities(2):
        size = size if size is not None else _default_size_from_bbox(gmsh) / scale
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
        return size
    other = [gmsh.model.mesh.getElementProperties(t)[0] for t in gmsh.model.mesh.getElementTypes(3)]
    if other:
        raise MeshFileError(f"{str(path)!r} has volume elements of type {', '.join(other)}; only "
                            "tetrahedra (4 or 10 nodes) are supported")
    raise MeshFileError(f"{str(path)!r} has no volume: no 3D elements or solids (a surface mesh "
                        "can be given as .stl)")


def _default_size_from_bbox(gmsh) -> float:
    x0, y0, z0, x1, y1, z1 = gmsh.model.getBoundingBox(-1, -1)
    ext = np.array([x1 - x0, y1 - y0, z1 - z0])
    ext = ext[ext > 0]
    if not ext.size:
        raise MeshFileError("the geometry is empty")
    return float(ext.min() / 4.0)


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


def _extract(gmsh):
    """Tetrahedra of the current model: vertex coordinates (nv, 3), connectivity (ne, 4) in
    vertex indices, mid-edge node coordinates (ne, 6, 3) for quadratic tetrahedra (None for linear)
    in the order of LOCAL_EDGES, and the map gmsh node tag -> vertex index."""
    tags, coords, _ = gmsh.model.mesh.getNodes()
    coords = coords.reshape(-1, 3)
    tag_index = np.full(int(tags.max()) + 1 if tags.size else 1, -1, dtype=np.int64)
    tag_index[tags.astype(np.int64)] = np.arange(tags.size)
    blocks, mids, pairs = [], [], None
    for etype in (4, 11):
        _, enodes = gmsh.model.mesh.getElementsByType(etype)
        if not enodes.size:
            continue
        nn = 4 if etype == 4 else 10
        enodes = enodes.reshape(-1, nn).astype(np.int64)
        blocks.append(enodes[:, :4])
        if etype == 11:
            local = np.asarray(gmsh.model.mesh.getElementProperties(11)[4]).reshape(-1, 3)
            verts = local[:4]
            pairs = []
            for k in range(4, 10):
                for a in range(4):
                    for b in range(a + 1, 4):
                        if np.allclose((verts[a] + verts[b]) / 2, local[k]):
                            pairs.append((a, b, k))
            where = {(a, b): k for a, b, k in pairs}
            mids.append(coords[tag_index[enodes[:, [where[e] for e in LOCAL_EDGES]]]])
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


def _boundary_facets(t):
    """Boundary triangles (k, 3) of a tetrahedral connectivity (ne, 4) (sorted vertex triples)."""
    faces = np.vstack([t[:, [1, 2, 3]], t[:, [0, 2, 3]], t[:, [0, 1, 3]], t[:, [0, 1, 2]]])
    faces = np.sort(faces, axis=1)
    uniq, counts = np.unique(faces, axis=0, return_counts=True)
    return uniq[counts == 1]


def _facets_by_plane(selector, points, boundary, role):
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


def _area_centroid(points, tri):
    a, b, c = points[tri[:, 0]], points[tri[:, 1]], points[tri[:, 2]]
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    return (area[:, None] * (a + b + c) / 3).sum(axis=0) / area.sum()


# -- the finite-element solve ---------------------------------------------------------------------

def _edge_keys(pairs, nv):
    p = np.sort(pairs, axis=-1).astype(np.int64)
    return p[..., 0] * nv + p[..., 1]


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


def _solve(points, t, mid, fixed_tri, iface_tri, reference, E, nu, order,
           keep_fields):
    """One linear-elastic solve. Returns compliance (6, 6), asymmetry, mesh counts, timings and
    fields."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components, reverse_cuthill_mckee
    from scipy.sparse.linalg import splu
    from skfem import Basis, ElementTetP1, ElementTetP2, MeshTet1, MeshTet2

    t0 = time.perf_counter()
    nv = points.shape[0]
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

    mesh1 = MeshTet1(np.ascontiguousarray(points.T), np.ascontiguousarray(t.T))
    curved = False
    mesh = mesh1
    if order == 2:
        elem, intorder = ElementTetP2(), 2  # exact for grad.grad of P2 on affine tetrahedra
        if mid is not None:
            edge_pairs = np.array(LOCAL_EDGES)
            straight = 0.5 * (points[t[:, edge_pairs[:, 0]]] + points[t[:, edge_pairs[:, 1]]])
            scale = float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))
            if np.abs(mid - straight).max() > 1e-9 * scale:
                curved, intorder = True, 4
                mesh2 = MeshTet2.from_mesh(mesh1)
                # P2 edge nodes are numbered nv + edge index, located at the edge midpoints
                ekeys = _edge_keys(mesh1.edges.T, nv)
                order_e = np.argsort(ekeys)
                k = _edge_keys(t[:, edge_pairs], nv).ravel()
                pos = order_e[np.searchsorted(ekeys, k, sorter=order_e)]
                doflocs = mesh2.doflocs.copy()
                doflocs[:, nv + pos] = mid.reshape(-1, 3).T
                mesh = MeshTet2(doflocs, mesh2.t)
    else:
        elem, intorder = ElementTetP1(), 0
    basis = Basis(mesh, elem, intorder=intorder)
    if curved:
        det = mesh._mapping().detDF(basis.quadrature[0])  # (nel, nq)
        if np.any(det.min(axis=1) * det.max(axis=1) <= 0):
            raise FEAError("the curved quadratic mesh has inverted elements; try a smaller mesh "
                           "size")
    lam, mu = E * nu / ((1 + nu) * (1 - 2 * nu)), E / (2 * (1 + nu))
    K = _assemble_elasticity(basis, lam, mu)
    t1 = time.perf_counter()

    ndof = K.shape[0]
    nnodes = ndof // 3

    def face_nodes(tri, verts):
        """FE nodes of a face: its vertices, plus the mid-nodes of its edges (P2)."""
        nodes = [basis.nodal_dofs[0, verts]]
        if order == 2:
            ekeys = _edge_keys(mesh1.edges.T, nv)
            order_e = np.argsort(ekeys)
            fe = np.stack([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [0, 2]]], axis=1)
            k = np.unique(_edge_keys(fe, nv).ravel())
            nodes.append(basis.edge_dofs[0, order_e[np.searchsorted(ekeys, k, sorter=order_e)]])
        return np.concatenate(nodes)

    fnodes = face_nodes(fixed_tri, fixed_v)
    inodes = face_nodes(iface_tri, iface_v)
    fdofs = (3 * fnodes[:, None] + np.arange(3)).ravel()
    idofs = 3 * inodes[:, None] + np.arange(3)  # (m, 3)
    R = rigid_body_matrix(basis.doflocs[:, inodes].T, reference)  # (m, 3, 6)

    is_free = np.ones(ndof, dtype=bool)
    is_free[fdofs] = False
    is_free[idofs.ravel()] = False
    free = np.flatnonzero(is_free)
    nf = free.size
    # T (ndof, nf + 6): identity on the free DOFs, rigid-body rows on the interface, zero rows
    # on the fixed face; the unknowns are (free DOFs, U, Theta)
    rows_i = np.repeat(idofs.ravel(), 6)
    cols_i = np.tile(np.arange(6), idofs.size) + nf
    Tm = sp.coo_matrix((np.concatenate([np.ones(nf), R.reshape(-1)]),
                        (np.concatenate([free, rows_i]), np.concatenate([np.arange(nf), cols_i]))),
                       shape=(ndof, nf + 6)).tocsr()
    Kr = (Tm.T @ K @ Tm).tocsc()
    B = np.zeros((nf + 6, 6))
    B[nf:, :] = np.eye(6)
    # sparse LU (SuperLU) of the SPD reduced system in reverse Cuthill-McKee order: a narrow
    # band for slender links, and faster than SuperLU's own orderings on these meshes
    perm = reverse_cuthill_mckee(Kr.tocsr(), symmetric_mode=True)
    Kp = Kr[perm][:, perm].tocsc()
    try:
        lu = splu(Kp, permc_spec="NATURAL", diag_pivot_thresh=0.0,
                  options={"SymmetricMode": True})
        X = np.empty_like(B)
        X[perm] = lu.solve(B[perm])
    except RuntimeError as exc:
        raise SingularFEAError(f"the FEA system is singular ({exc}): is the link fixed?") from None
    resid = np.linalg.norm(Kr @ X - B) / np.linalg.norm(B)
    Craw = X[nf:, :]
    if not np.all(np.isfinite(Craw)) or resid > 1e-6:
        raise SingularFEAError(f"the FEA system is singular or ill-conditioned (relative residual "
                               f"{resid:.2g}): is the link fixed?")
    t2 = time.perf_counter()

    asym = float(np.linalg.norm(Craw - Craw.T) / np.linalg.norm(Craw))
    C = 0.5 * (Craw + Craw.T)
    # positive definite, judged unit-free on the correlation matrix D^-1/2 C D^-1/2
    d = np.diag(C)
    w = np.linalg.eigvalsh(C / np.sqrt(np.outer(np.abs(d), np.abs(d)))) if np.all(d > 0) else [-1]
    if np.min(w) <= 1e-12:
        raise SingularFEAError(f"the FEA compliance is not positive definite (smallest eigenvalue "
                               f"of its correlation matrix {np.min(w):.3g}): is the link fixed?")
    info = {"nodes": int(nnodes), "elements": int(t.shape[0]), "order": int(order),
            "dofs": int(ndof), "curved": bool(curved)}
    fields = None
    if keep_fields:
        U = Tm @ X  # (ndof, 6) all displacements for the six unit loads
        vdofs = 3 * basis.nodal_dofs[0]
        disp = np.stack([U[vdofs + c, :].T for c in range(3)], axis=1)  # (6, 3, nv)
        # reactions of the supports on the link: (K U) at the fixed DOFs (no external load there)
        reac = (K @ U)[fdofs].reshape(-1, 3, 6)
        arm = basis.doflocs[:, fnodes].T - np.asarray(reference)
        W = np.zeros((6, 6))
        W[:3] = reac.sum(axis=0)
        W[3:] = np.cross(arm[:, :, None], reac, axis=1).sum(axis=0)
        fields = {"points": points.T.copy(), "displacement": disp, "fixed": fixed_v,
                  "interface": iface_v, "reaction": W}
    return C, asym, info, {"assemble": t1 - t0, "solve": t2 - t1}, fields


def _equivalent_size(points, t):
    """Edge of the regular tetrahedron whose volume is the mesh's mean element volume (a size
    measure of a given mesh that halves exactly when every element is split into 8)."""
    a, b, c, d = (points[t[:, k]] for k in range(4))
    v = np.abs(np.einsum("ij,ij->i", b - a, np.cross(c - a, d - a))).mean() / 6
    return float((6 * np.sqrt(2) * v) ** (1 / 3))


def _run_once(geometry, E, nu, size, order, keep_fields, refine_level=0, scale=1.0):
    """Mesh (or read) the geometry once and solve."""
    t0 = time.perf_counter()
    with _Gmsh() as gmsh:
        if isinstance(geometry, MeshFile):
            used = _load_file(gmsh, geometry, size, order, scale)
            fixed_sel, iface_sel, reference = geometry.fixed, geometry.interface, geometry.reference
        else:
            fixed_sel, iface_sel, reference = geometry._build(gmsh)
            gmsh.model.occ.synchronize()
            used = size
            _mesh_options(gmsh, size, order)
            _generate(gmsh, size, order, geometry.describe())
        points, t, mid, vindex = _extract(gmsh)
        boundary = _boundary_facets(t)
        fixed_tri = _select(gmsh, fixed_sel, points, boundary, vindex, "fixed")
        iface_tri = _select(gmsh, iface_sel, points, boundary, vindex, "interface")
    if used is None:  # a mesh file used as it is: refine by splitting
        for _ in range(refine_level):
            points, t, mid, (fixed_tri, iface_tri) = _split(points, t, mid, [fixed_tri, iface_tri])
    if order == 1:
        mid = None
    ref = _area_centroid(points, iface_tri) if reference is None else np.asarray(reference, float)
    t1 = time.perf_counter()
    C, asym, info, times, fields = _solve(points, t, mid, fixed_tri, iface_tri, ref,
                                          float(E), float(nu), order, keep_fields)
    info["size"] = float(used) if used is not None else _equivalent_size(points, t)
    times = {"mesh": t1 - t0, **times}
    return C, asym, info, times, fields, ref


def link_compliance_fea(geometry, E: float, nu: float, *, mesh_size: Optional[float] = None,
                        order: int = 2, refine: int = 0, refine_factor: float = 2.0,
                        keep_fields: bool = False) -> LinkFEAResult:
    """6x6 compliance of a link by FEA with a rigid reference body at its interface.

    Parameters
    ----------
    geometry : Bar, Cylinder, Tube, LBracket or MeshFile.
    E : Young's modulus (force / length^2 in the geometry's length unit, e.g. MPa for mm).
    nu : Poisson's ratio, -1 < nu < 0.5.
    mesh_size : target tetrahedron size h (length unit). Default (about 1% accuracy for slender
        links, see docs/fea.md): a quarter of the smaller side of a bar or bracket section, a
        third of a cylinder's diameter, min(outer - inner, outer / 3) for a tube, a quarter of
        the smallest bounding-box side of a CAD or STL model. A ``.msh`` file's own mesh is used
        as it is (``mesh_size`` is ignored for it).
    order : 2 (quadratic tetrahedra, isoparametric on curved faces; default) or 1 (linear: far
        too stiff in bending unless very fine, for comparison only).
    refine : number of refinements of a mesh-size convergence study: the FEA runs at sizes
        h, h/f, ..., h/f^refine (f = ``refine_factor``; a ``.msh`` mesh is split uniformly, f = 2);
        the result is that of the finest mesh, ``convergence`` lists all.
    keep_fields : also return vertex displacements and fixed-face reactions (``fields``).

    Returns
    -------
    LinkFEAResult, compliance (6, 6) at the reference point in link-frame axes (see module doc).

    Raises
    ------
    FEADependencyError, FEAError (bad material or options), MeshFileError,
    InterfaceNotFoundError, SingularFEAError.
    """
    _check_material(E, nu)
    if order not in (1, 2) or isinstance(order, bool):
        raise FEAError(f"element order must be 1 or 2, got {order!r}")
    if isinstance(refine, bool) or not isinstance(refine, (int, np.integer)) or refine < 0:
        raise FEAError(f"refine must be a non-negative integer, got {refine!r}")
    _positive(refine_factor=refine_factor)
    if refine and refine_factor <= 1:
        raise FEAError(f"refine_factor must be greater than 1, got {refine_factor!r}")
    if mesh_size is not None:
        _positive(mesh_size=mesh_size)
    if not isinstance(geometry, PARAMETRIC + (MeshFile,)):
        raise FEAError(f"unknown geometry {geometry!r}; expected Bar, Cylinder, Tube, LBracket "
                       "or MeshFile")
    _require()
    h0 = mesh_size
    if h0 is None and not isinstance(geometry, MeshFile):
        h0 = geometry.default_size()
    start = time.perf_counter()
    timings = {"mesh": 0.0, "assemble": 0.0, "solve": 0.0}
    convergence, previous = [], None
    for level in range(int(refine) + 1):
        if isinstance(geometry, MeshFile) and h0 is None:
            size = None
        else:
            size = h0 / refine_factor**level if h0 is not None else None
        last = level == refine
        C, asym, info, times, fields, ref = _run_once(geometry, E, nu, size, order,
                                                      keep_fields and last, level,
                                                      refine_factor**level)
        for k in timings:
            timings[k] += times[k]
        change = None if previous is None else _max_relative_change(previous, C)
        convergence.append({"size": info["size"], "nodes": info["nodes"],
                            "elements": info["elements"], "compliance": C.tolist(),
                            "change": change})
        previous = C
    timings["total"] = time.perf_counter() - start
    K = np.linalg.inv(C)
    return LinkFEAResult(compliance=C, stiffness=0.5 * (K + K.T), asymmetry=asym,
                         reference=np.asarray(ref, dtype=float), mesh=info,
                         convergence=convergence, change=convergence[-1]["change"],
                         timings=timings, geometry=geometry.describe(), E=float(E), nu=float(nu),
                         fields=fields)
