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

Sizes and memory
----------------
The sparse direct solve's memory grows about as h^-5 (DOFs as h^-3, the band of the ordered system
as h^-2), so every FEA is sized first (:func:`estimate_fea`): from the geometry before meshing, from
the real counts after meshing, from the real envelope of the ordered system before factorizing.
Work whose estimate exceeds the memory available (:func:`available_memory`) or ``max_memory`` is
refused with :class:`~pkmstiff.errors.ResourceLimitError`, giving the estimate and sizes that fit;
a MemoryError all the same becomes that error too, naming the stage reached. ``progress`` writes
status lines and a bar on stderr.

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

from .._util.checks import memory_room as available_memory  # (bytes, source); public here
from .._util.checks import short_repr
from .._util.progress import ProgressBar, status
from ..errors import (FEADependencyError, FEAError, InputError, InterfaceNotFoundError,  # noqa: F401
                      MeshFileError, ModelError, ResourceLimitError, SingularFEAError)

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
    "FEAEstimate",
    "link_compliance_fea",
    "estimate_fea",
    "available_memory",
    "rigid_body_matrix",
    "significant_terms",
]


# -- errors ---------------------------------------------------------------------------------------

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
#: the most refinements of a convergence study (each multiplies the DOFs by ~f^3)
MAX_REFINE = 20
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


# -- size estimate, memory limit and progress -----------------------------------------------------
#
# The direct solver's memory grows much faster than the mesh: the reverse Cuthill-McKee ordered
# system is factorized within its envelope, a band about as wide as the DOFs of one element layer
# across the link, so that halving the size multiplies the DOFs by ~8 and the factor's memory by
# ~32. Every FEA is therefore sized before it runs: from the geometry (volume V, surface S, longest
# extent, thinnest wall) before meshing, from the real node counts after meshing, and from the real
# envelope of the ordered matrix before factorizing; work that would not fit is refused
# (ResourceLimitError) with the estimate and how to coarsen it.
#
# Calibration (docs/fea.md, "Sizes, memory and limits"): 15 gmsh meshes of the parametric solids
# (cylinders, bars, tubes, L-brackets, a 40 x 20 x 20 block, a 100 x 100 x 5 plate; 3,600 to 79,000
# DOFs, P2 and P1), counted and measured (peak RSS per stage) on the 2-core development machine.
# Each constant is a least-squares fit, raised by the margin stated where the fit alone falls below
# a measured mesh, so that the estimate before meshing is at or above every measured mesh (DOFs
# 1.00-1.39 times, peak memory 1.07-1.92 times, over these and 12 held-out meshes): conservative,
# not absurd. The checks after meshing and before factorizing use the real counts and envelope.

#: FE nodes ~ a V / (h^2 min(h, t)) + b S / h^2 (t the thinnest wall: a wall thinner than h still
#: gets elements across it). Fit (P2: 5.90, 3.81; P1 vertices: 0.684, 0.870) within 0.87-1.20 of
#: the measured counts, raised by 1.15.
_NODE_FIT = {2: (6.8, 4.4), 1: (0.79, 1.0)}
#: tetrahedra, same form: fit (4.34, 0.95) within 0.82-1.27, raised by 1.2
_ELEMENT_FIT = (5.2, 1.15)
#: stiffness-matrix entries per DOF: measured 63-76 (P2), 34-36 (P1)
_NNZ_PER_DOF = {2: 80.0, 1: 40.0}
#: half-band (in DOFs) of the RCM-ordered system ~ 3 c h x (nodes per unit of the longest extent):
#: measured c = 0.45-0.65 for P2 (0.37-0.41 for the L-bracket, whose longest extent undercounts its
#: length), 1.12 for P1
_BAND_FIT = {2: 0.7, 1: 1.25}
#: SuperLU's L and U factors: bytes per envelope entry (fit 15.2)
_FACTOR_BYTES = 17.0
#: held during the factorization: K, T^T K T and its permuted copy (bytes per stiffness entry, fit
#: 90), and the basis per element (fit 2,000)
_HELD_BYTES_PER_NNZ = 90.0
_ELEMENT_BYTES = 2000.0
#: assembly: element matrices of one chunk (bytes per entry, fit 70 below a chunk, 50-60 above)
#: and the sum of the chunks' sparse matrices (bytes per stiffness entry)
_CHUNK_ENTRY_BYTES = 70.0
_ASSEMBLY_BYTES_PER_NNZ = 40.0
_ASSEMBLY_CHUNK = 8000
#: gmsh's mesh, the extracted arrays and scikit-fem's basis: bytes per tetrahedron (measured 3-7 k)
_MESH_BYTES = 8000.0
#: rough seconds on the 2-core machine: meshing and assembly per tetrahedron (P2 measured 72-140
#: and 130-314 us, P1 76 and 23 us), factorization flops (envelope^2 / DOFs) per second
#: (measured 0.6-1.6e9)
_MESH_SECONDS = {2: 150e-6, 1: 80e-6}
_ASSEMBLY_SECONDS = {2: 250e-6, 1: 25e-6}
_FLOPS = 1.2e9
#: "auto" progress shows stages when the whole FEA is expected to take longer than this
_AUTO_PROGRESS_SECONDS = 1.5


@dataclass(frozen=True)
class FEAEstimate:
    """Predicted size and cost of the FEA of one mesh (:func:`estimate_fea`).

    size : mesh size h (for a mesh file used as it is, the size equivalent to its mean element).
    elements, nodes, dofs : tetrahedra, finite-element nodes, displacement DOFs (3 per node).
    stiffness_entries : stored entries of the stiffness matrix.
    factor_entries : entries of one triangular factor of the reduced system in reverse
        Cuthill-McKee order (its envelope, which the LU factorization fills).
    memory_mesh, memory_assembly, memory_factor : peak bytes of meshing, of the assembly, and of the
        factorization (with the matrices it keeps alive); ``memory`` the largest: the FEA's peak on
        top of what the process held before it.
    seconds : rough wall time of meshing, assembly and solve on a 2-core machine.
    source : what the estimate is based on: ``"geometry"`` (before meshing: volume, surface, extent,
        mesh size), ``"mesh"`` (real node and element counts) or ``"matrix"`` (the real envelope).

    All counts are floats (an estimate, and finite but possibly huge for an absurd size).
    """

    size: Optional[float]
    elements: float
    nodes: float
    dofs: float
    stiffness_entries: float
    factor_entries: float
    memory_mesh: float
    memory_assembly: float
    memory_factor: float
    memory: float
    seconds: float
    source: str

    def describe(self) -> str:
        """``about N DOFs, X GB and ~T`` (for a message)."""
        if self.dofs >= 1e300:
            return "more than 1e300 DOFs"
        return (f"about {_count(self.dofs)} DOFs, {_bytes(self.memory)} and "
                f"~{_seconds(self.seconds)}")


def _count(x: float) -> str:
    """An estimated count for a message: two significant digits, thousands separated."""
    if not math.isfinite(x) or x >= 1e300:
        return "over 1e300"
    if x < 1e4:
        return f"{x:,.0f}"
    if x < 1e15:
        return f"{float(f'{x:.2g}'):,.0f}"
    return f"{x:.1e}"


def _bytes(b: float) -> str:
    if not math.isfinite(b) or b >= 1e300:
        return "over 1e291 GB"
    if b < 1e9:
        return f"{max(b, 1e6) / 1e6:.0f} MB"
    return f"{b / 1e9:.3g} GB"


def _seconds(s: float) -> str:
    if not math.isfinite(s) or s > 3600 * 24 * 365:
        return "years"
    if s < 100:
        return f"{s:.2g} s"
    if s < 7200:
        return f"{s / 60:.0f} min"
    return f"{s / 3600:.0f} h"


def _finite_or_huge(x: float) -> float:
    return float(x) if math.isfinite(x) and x < 1e300 else 1e300


def _estimate(elements, nodes, order, h, lmax, source, size) -> FEAEstimate:
    """Counts, memory and time of one mesh of ``elements`` tetrahedra and ``nodes`` FE nodes, mesh
    size ``h``, longest extent ``lmax`` (all floats; overflow-safe for absurd sizes)."""
    elements, nodes = _finite_or_huge(elements), _finite_or_huge(nodes)
    dofs = _finite_or_huge(3.0 * nodes)
    nnz = _finite_or_huge(_NNZ_PER_DOF[order] * dofs)
    band = min(dofs, _ratio(3.0 * _BAND_FIT[order] * nodes * h, lmax))
    factor = _finite_or_huge(dofs * band)
    return _costs(elements, nodes, dofs, nnz, factor, order, source, size)


def _costs(elements, nodes, dofs, nnz, factor, order, source, size) -> FEAEstimate:
    nb = 10 if order == 2 else 4
    chunk = min(elements, _ASSEMBLY_CHUNK) * (3 * nb) ** 2
    mesh = _MESH_BYTES * elements
    assembly = (_CHUNK_ENTRY_BYTES * chunk + _ELEMENT_BYTES * elements
                + _ASSEMBLY_BYTES_PER_NNZ * nnz)
    fact = _FACTOR_BYTES * factor + _HELD_BYTES_PER_NNZ * nnz + _ELEMENT_BYTES * elements
    seconds = ((_MESH_SECONDS[order] + _ASSEMBLY_SECONDS[order]) * elements
               + _finite_or_huge(factor * (factor / max(dofs, 1.0))) / _FLOPS)
    fl = _finite_or_huge
    return FEAEstimate(size=None if size is None else float(size), elements=fl(elements),
                       nodes=fl(nodes), dofs=fl(dofs), stiffness_entries=fl(nnz),
                       factor_entries=fl(factor), memory_mesh=fl(mesh),
                       memory_assembly=fl(assembly),
                       memory_factor=fl(fact), memory=fl(max(mesh, assembly, fact)),
                       seconds=fl(seconds), source=source)


def _estimate_geometry(measures, h, order) -> FEAEstimate:
    """Estimate before meshing from (volume, surface, longest extent, thinnest wall) at size h."""
    V, S, lmax, tmin = measures
    vol = _ratio(V, h * h * min(h, tmin))
    surf = _ratio(S, h * h)
    a, b = _NODE_FIT[order]
    ea, eb = _ELEMENT_FIT
    return _estimate(ea * vol + eb * surf, a * vol + b * surf, order, h, lmax, "geometry", h)


def _ratio(a, b):
    """a / b for the estimate, huge (not a ZeroDivisionError) when b underflowed to 0."""
    return _finite_or_huge(a / b) if b > 0 else 1e300


def _level_size(h0, factor, k):
    """The size of mesh k of a study, h0 / factor^k (0.0 where factor^k overflows)."""
    try:
        return h0 / factor**k
    except OverflowError:
        return 0.0


def _estimate_counts(nv, nt, nbf, order, h, lmax, size, source="mesh") -> FEAEstimate:
    """Estimate from a tetrahedral mesh's real counts: nv vertices, nt tetrahedra, nbf boundary
    triangles. P2 nodes are the vertices and the edges, E = nv + nt + nbf / 2 - 1 (Euler's formula
    of a solid without holes; off by one per handle)."""
    nodes = nv + (nv + nt + nbf / 2.0 - 1.0) if order == 2 else float(nv)
    return _estimate(float(nt), float(nodes), order, h, lmax, source, size)


def _split_counts(nv, nt, nbf):
    """Counts after one 1:8 split: the vertices are the old vertices and edge midpoints."""
    return nv + (nv + nt + nbf / 2.0 - 1.0), 8.0 * nt, 4.0 * nbf


def _measures(geometry):
    """(volume, surface, longest extent, thinnest wall) of a parametric solid."""
    pi = math.pi
    if isinstance(geometry, Bar):
        L, w, h = geometry.length, geometry.width, geometry.height
        return L * w * h, 2 * (w * h + L * w + L * h), max(L, w, h), min(w, h)
    if isinstance(geometry, Cylinder):
        L, r = geometry.length, geometry.diameter / 2
        return pi * r * r * L, 2 * pi * r * (r + L), max(L, 2 * r), 2 * r
    if isinstance(geometry, Tube):
        L, R, r = geometry.length, geometry.outer / 2, geometry.inner / 2
        return (pi * (R * R - r * r) * L, 2 * pi * (R * R - r * r) + 2 * pi * (R + r) * L,
                max(L, 2 * R), R - r)
    g = geometry  # LBracket: an L-shaped profile (area t (a + b), perimeter 2 (a + b + t)) x width
    a, b, w, t = g.length, g.height, g.width, g.thickness
    return (w * t * (a + b), 2 * t * (a + b) + 2 * (a + b + t) * w,
            max(a + t / 2, b + t / 2, w), min(w, t))


def _plan_geometry(measures, h0, order, refine, factor):
    return [_estimate_geometry(measures, _level_size(h0, factor, k), order)
            for k in range(refine + 1)]


def _plan_counts(nv, nt, nbf, order, h, lmax, refine):
    """Estimates of a mesh file's mesh and of its ``refine`` 1:8 splits."""
    plan = []
    for k in range(refine + 1):
        plan.append(_estimate_counts(nv, nt, nbf, order, h / 2**k, lmax, h / 2**k))
        nv, nt, nbf = _split_counts(nv, nt, nbf)
    return plan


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
    V = S = None
    try:
        vols = gmsh.model.occ.getEntities(3)
        if vols:
            V = sum(gmsh.model.occ.getMass(3, tag) for _, tag in vols)
            S = sum(gmsh.model.occ.getMass(2, tag) for _, tag in gmsh.model.occ.getEntities(2))
    except Exception:  # noqa: BLE001 - not an OpenCASCADE model: estimate from the triangles
        V = S = None
    if V is None:
        tri_types = [t for t in gmsh.model.mesh.getElementTypes(2) if t in (2, 9)]
        if tri_types:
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
    box = float(np.prod(ext)) if ext.size == 3 else 0.0
    if not V or not math.isfinite(V) or V <= 0:
        V = box
    if not S or not math.isfinite(S) or S <= 0:
        S = 2.0 * (ext[0] * ext[1] + ext[1] * ext[2] + ext[0] * ext[2]) if ext.size == 3 else 0.0
    return float(V), float(S), lmax, tmin


def estimate_fea(geometry, *, mesh_size: Optional[float] = None, order: int = 2, refine: int = 0,
                 refine_factor: float = 2.0) -> list:
    """Predicted size, memory and time of :func:`link_compliance_fea` with the same arguments,
    without meshing: one :class:`FEAEstimate` per mesh of the refinement study, coarsest first
    (the finest is the largest).

    For the parametric solids the estimate is arithmetic on the geometry (no dependencies needed).
    A CAD or surface file is read into gmsh (not meshed) for its volume and area; a ``.msh`` file
    used as it is gives its real counts. See docs/fea.md for the model and its calibration.
    """
    h0, _ = _check_options(geometry, order, refine, refine_factor, mesh_size)
    if not isinstance(geometry, MeshFile):
        return _plan_geometry(_measures(geometry), h0, order, int(refine), refine_factor)
    _require()
    plans = []

    def stop(plan):
        plans.append(plan)
        raise _Stop

    guard = _Guard(geometry, order, refine, refine_factor, h0, None, None)
    guard.check_plan = stop
    try:
        with _Gmsh() as gmsh:
            used = _load_file(gmsh, geometry, h0, order, 1.0, guard=guard)
            if used is None and not plans:
                points, t, _, _ = _extract(gmsh)
                guard.file_mesh(points, t, _boundary_facets(t).shape[0])
    except _Stop:
        pass
    return plans[0]


class _Stop(Exception):
    """Internal: stop reading a file once its estimate is known (estimate_fea)."""


_MEMORY_UNITS = {"": None, "b": 1, "k": 1e3, "kb": 1e3, "m": 1e6, "mb": 1e6, "g": 1e9, "gb": 1e9,
                 "t": 1e12, "tb": 1e12, "kib": 2.0**10, "mib": 2.0**20, "gib": 2.0**30,
                 "tib": 2.0**40}


def _parse_memory(value, name="max_memory") -> float:
    """A memory size in bytes: a positive number (bytes) or a text with a unit, "8G", "500 MB",
    "1.5GiB" (k, M, G, T are powers of 1000, KiB, MiB, GiB, TiB of 1024)."""
    if isinstance(value, str):
        m = re.match(r"^\s*(\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?\s*([a-zA-Z]*)\s*$", value)
        unit = m.group(2).lower() if m else None
        if not m or unit not in _MEMORY_UNITS or _MEMORY_UNITS[unit] is None:
            raise InputError(f"{name} must be a size with a unit such as 8G, 500M or 2.5GB, got "
                             f"{short_repr(value)}", argument=name)
        number = float(value.strip()[: len(value.strip()) - len(m.group(2))])
        value = number * _MEMORY_UNITS[unit]
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not math.isfinite(float(value)) or value <= 0:
        raise InputError(f"{name} must be a positive number of bytes or a size such as 8G, got "
                         f"{short_repr(value)}", argument=name)
    return float(value)


def _rss() -> float:
    """Resident memory of this process in bytes (0 where it cannot be read)."""
    try:
        import psutil

        return float(psutil.Process().memory_info().rss)
    except Exception:  # noqa: BLE001 - psutil missing or failing: /proc
        pass
    try:
        with open("/proc/self/statm") as fh:
            return float(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError, AttributeError):
        return 0.0


class _Guard:
    """The memory limit and the progress of one :func:`link_compliance_fea` call.

    Checks each estimate against the room left (``max_memory`` minus what the FEA already holds, or
    the memory available now), raises ResourceLimitError with suggestions, tracks the stage for an
    out-of-memory message, and writes the progress lines.
    """

    def __init__(self, geometry, order, refine, factor, h0, max_memory, progress):
        self.geometry, self.order, self.refine, self.factor = geometry, order, int(refine), factor
        self.h0 = h0
        self.max_memory = max_memory
        self.rss0 = _rss()
        self.t0 = time.perf_counter()
        self.plan = None
        self.measures = None      # (V, S, lmax, tmin) once known: suggestions of sizes
        self.counts = None        # (nv, nt, nbf, h, lmax) of a mesh file's mesh: fewer splits
        self.level = 0
        self.stage = "starting"
        self.estimate = None      # the current level's latest estimate
        if progress is None or progress is False:
            self.mode = None
        elif progress is True:
            self.mode = "on"
        elif isinstance(progress, str) and progress == "auto":
            self.mode = "auto"
        elif callable(progress):
            self.mode = "callback"
        else:
            raise InputError("progress must be None, True, 'auto' or a callable(done, total), "
                             f"got {short_repr(progress)}", argument="progress")
        self.progress = progress
        self.show = self.mode == "on"
        self.bar = None

    # -- the limit ------------------------------------------------------------------------------
    def room(self):
        """(bytes the FEA may still allocate, a phrase saying which limit)."""
        if self.max_memory is not None:
            held = max(_rss() - self.rss0, 0.0)
            return self.max_memory - held, f"the limit max_memory = {_bytes(self.max_memory)}"
        room, where = available_memory()
        return room, f"the {_bytes(room)} of {where}" if math.isfinite(room) else where

    def _where(self, level=None):
        level = self.level if level is None else level
        est = self.plan[level] if self.plan else None
        size = est.size if est is not None else None
        text = self.geometry.describe()
        if size is not None:
            text += f" at mesh size {size:.4g}"
        if self.refine:
            text += f" (mesh {level + 1} of {self.refine + 1})"
        return text

    def _refuse(self, est, need, room, where, when):
        raise ResourceLimitError(
            f"link FEA too large: {self._where(self._level_of(est))} needs {est.describe()} "
            f"({when}), more than {where}. {self._suggest(room, est)}",
            estimate=est.memory)

    def _level_of(self, est):
        if self.plan and est in self.plan:
            return self.plan.index(est)
        return self.level

    def check_plan(self, plan):
        """Before meshing: the finest mesh (the largest) must fit."""
        self.plan = plan
        finest = plan[-1]          # the smallest size: the largest estimate
        room, where = self.room()
        if finest.memory > room:
            self._refuse(finest, finest.memory, room, where, "estimate before meshing")
        self.expect(sum(e.seconds for e in plan))

    def geometry_read(self, measures, size):
        """A CAD or surface file read (before meshing it at ``size``): plan from its volume and
        area at the first mesh, then the meshing line."""
        if self.level == 0:
            self.measures, self.h0 = measures, size
            self.check_plan(_plan_geometry(measures, size, self.order, self.refine,
                                           self.factor))
        self.meshing(size)

    def meshing(self, size):
        est = self.plan[self.level] if self.plan else None
        self.stage = f"meshing {self._where()}"
        self.estimate = est
        about = f", about {_count(est.elements)} tetrahedra" if est is not None else ""
        self.status(f"meshing {self._where()}{about}")

    def file_mesh(self, points, t, nbf):
        """A mesh file used as it is (``nbf`` boundary triangles): plan from its counts (its 1:8
        splits for ``refine``)."""
        ext = points.max(axis=0) - points.min(axis=0)
        h = _equivalent_size(points, t)
        self.counts = (points.shape[0], t.shape[0], nbf, h, float(ext.max()))
        self.check_plan(_plan_counts(*self.counts[:3], self.order, h, self.counts[4],
                                     self.refine))

    def meshed(self, points, t, nbf, size, seconds):
        """After meshing (``nbf`` boundary triangles), with the real counts: check again before
        assembling."""
        ext = points.max(axis=0) - points.min(axis=0)
        h = size if size is not None else _equivalent_size(points, t)
        est = _estimate_counts(points.shape[0], t.shape[0], nbf, self.order, h,
                               float(ext.max()), size)
        self.estimate = est
        self.expect(est.seconds)
        self.status(f"meshed in {seconds:.1f} s: {t.shape[0]:,} tetrahedra, {points.shape[0]:,} "
                    f"vertices, {est.dofs:,.0f} DOFs")
        room, where = self.room()
        need = est.memory - est.memory_mesh   # the mesh is held already
        if need > room:
            self._refuse(est, need, room, where, "after meshing")
        self.stage = (f"assembling the stiffness matrix of {t.shape[0]:,} tetrahedra and "
                      f"{est.dofs:,.0f} DOFs ({self._where()})")

    def before_factor(self, n, nnz, envelope, elements):
        """Before the factorization, with the real envelope of the ordered system."""
        est = _costs(elements, n / 3.0, float(n), float(nnz), float(envelope), self.order,
                     "matrix", self.estimate.size if self.estimate else None)
        self.estimate = est
        self.stage = f"factorizing the {n:,}-DOF system ({self._where()})"
        need = _FACTOR_BYTES * envelope      # the matrices are held already
        self.expect(est.seconds)
        self.status(f"solving 6 load cases, {n:,} DOFs, ~{_seconds(envelope**2 / n / _FLOPS)}, "
                    f"~{_bytes(need)} for the factor")
        room, where = self.room()
        if need > room:
            self._refuse(est, need, room, where, "with the real envelope of the ordered system")

    def _suggest(self, room, est):
        """How to coarsen: fewer refinements and/or a larger size, each with its estimate."""
        tips = []
        # a correction when the real counts came out above the geometric model
        plan_est = self.plan[self._level_of(est)] if self.plan else None
        scale = max(1.0, est.memory / plan_est.memory) if plan_est is not None and \
            plan_est.memory > 0 else 1.0
        fits = lambda e: e.memory * scale <= room  # noqa: E731
        if self.measures is not None and self.h0 is not None:
            for r in range(min(self.refine, self._level_of(est)) - 1, -1, -1):
                e = _estimate_geometry(self.measures, _level_size(self.h0, self.factor, r),
                                       self.order)
                if fits(e):
                    tips.append(f"--refine {r} (refine={r}): {e.describe()}")
                    break
            # from h0 (or from a millionth of the extent: a finer mesh has over 10^18 elements)
            lmax = self.measures[2]
            for size in _nice_sizes(max(self.h0, 1e-6 * lmax), max(1000 * self.h0, lmax)):
                e = _estimate_geometry(self.measures, _level_size(size, self.factor, self.refine),
                                       self.order)
                if fits(e):
                    tips.insert(0, f"--size {size:g} (mesh_size={size:g}): {e.describe()}"
                                + (" at the finest mesh" if self.refine else ""))
                    break
        elif self.counts is not None:
            nv, nt, nbf, h, lmax = self.counts
            for r in range(min(self.refine, self._level_of(est)) - 1, -1, -1):
                e = _plan_counts(nv, nt, nbf, self.order, h, lmax, r)[-1]
                if fits(e):
                    tips.append(f"--refine {r} (refine={r}): {e.describe()}")
                    break
            tips.append("a coarser mesh in the file")
        text = "Coarsen it: " + "; or ".join(tips) + "." if tips else \
            "Use a coarser mesh or a machine with more memory."
        if self.max_memory is None:
            text += " (--max-memory / max_memory= sets the limit instead of the available memory.)"
        return text

    # -- out of memory ---------------------------------------------------------------------------
    def out_of_memory(self):
        """The ResourceLimitError for a MemoryError that happened all the same: the stage reached,
        the estimate, the memory left, and meshes estimated at most half as large."""
        est = self.estimate
        reached = f" (estimated {est.describe()})" if est is not None else ""
        room, where = self.room()
        tips = self._suggest(min(room, est.memory / 2), est) if est is not None else \
            "Use a coarser mesh."
        return ResourceLimitError(f"out of memory while {self.stage}{reached}; {where} now. "
                                  f"{tips}", estimate=None if est is None else est.memory)

    # -- progress --------------------------------------------------------------------------------
    def expect(self, seconds):
        if self.mode == "auto" and seconds > _AUTO_PROGRESS_SECONDS:
            self.show = True

    def status(self, text):
        if self.show:
            if self.bar is not None:
                self.bar.close()
            status(text)

    def level_done(self, done):
        """After mesh ``done`` of the study: the callback gets (meshes done, meshes); the bar
        shows the share of the estimated work done (the finest mesh costs most), so that its ETA
        is weighted."""
        total = self.refine + 1
        if self.mode == "callback":
            self.progress(done, total)
        elif self.show and total > 1:
            if self.bar is None:
                self.bar = ProgressBar(label="link-fea, % of the estimated work")
                self.bar.start = self.t0
            w = [e.seconds for e in self.plan] if self.plan and len(self.plan) == total \
                else [8.0**k for k in range(total)]
            pct = 100 if done >= total else int(round(100 * sum(w[:done]) / sum(w)))
            self.bar(min(max(pct, 0), 100), 100)

    def close(self):
        if self.bar is not None:
            self.bar.close()


def _nice_sizes(h0, upto):
    """Sizes above h0 from the series 1, 1.25, 1.5, 2, 2.5, 3, 4, 5, 6, 8 x 10^k, up to ``upto``
    (at most 10 decades)."""
    k = math.floor(math.log10(h0)) - 1
    out = []
    for _ in range(12):
        for m in (1, 1.25, 1.5, 2, 2.5, 3, 4, 5, 6, 8):
            s = float(f"{m * 10.0**k:.6g}")
            if h0 * (1 + 1e-9) < s <= upto:
                out.append(s)
        k += 1
    return out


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
    except MemoryError:
        raise
    except Exception as exc:
        if "bad_alloc" in str(exc) or "out of memory" in str(exc).lower():
            raise MemoryError(str(exc)) from None  # gmsh's C++ allocation failed
        raise MeshFileError(f"meshing {what} failed: {exc}") from None


def _load_file(gmsh, geom: MeshFile, size: Optional[float], order: int, scale: float = 1.0,
               guard=None):
    """Read the file into the current model and make sure it holds a volume mesh.
    Returns the mesh size used (None when the file's own mesh is used). With a ``guard``
    (:class:`_Guard`), a CAD or surface model is sized from its volume and area before meshing."""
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
        if guard is not None:
            guard.geometry_read(_file_measures(gmsh, path), size)
        _mesh_options(gmsh, size, order)
        _generate(gmsh, size, order, repr(str(path)))
        return size
    if ext in SURFACE_FORMATS and gmsh.model.getEntities(2):
        size = size if size is not None else _default_size_from_bbox(gmsh) / scale
        if guard is not None:
            guard.geometry_read(_file_measures(gmsh, path), size)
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


def _solve(points, t, mid, fixed_tri, iface_tri, reference, E, nu, order,
           keep_fields, guard=None):
    """One linear-elastic solve. Returns compliance (6, 6), asymmetry, mesh counts, timings and
    fields. With a ``guard`` (:class:`_Guard`) the factorization is sized from the real envelope
    of the ordered system first (and refused when it would not fit)."""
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
    if guard is not None:
        guard.before_factor(Kp.shape[0], K.nnz, _envelope(Kp), t.shape[0])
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


def _run_once(geometry, E, nu, size, order, keep_fields, refine_level=0, scale=1.0, guard=None):
    """Mesh (or read) the geometry once and solve; ``guard`` (:class:`_Guard`) checks the sizes
    and reports progress."""
    if guard is None:
        guard = _Guard(geometry, order, refine_level, 2.0, size, None, None)
        guard.level = refine_level
    t0 = time.perf_counter()
    with _Gmsh() as gmsh:
        if isinstance(geometry, MeshFile):
            guard.stage = f"reading {geometry.describe()}"
            used = _load_file(gmsh, geometry, size, order, scale, guard=guard)
            fixed_sel, iface_sel, reference = geometry.fixed, geometry.interface, geometry.reference
        else:
            fixed_sel, iface_sel, reference = geometry._build(gmsh)
            gmsh.model.occ.synchronize()
            used = size
            guard.meshing(size)
            _mesh_options(gmsh, size, order)
            _generate(gmsh, size, order, geometry.describe())
        points, t, mid, vindex = _extract(gmsh)
        boundary = _boundary_facets(t)
        if used is None and refine_level == 0:
            guard.file_mesh(points, t, boundary.shape[0])
        fixed_tri = _select(gmsh, fixed_sel, points, boundary, vindex, "fixed")
        iface_tri = _select(gmsh, iface_sel, points, boundary, vindex, "interface")
    nbf = boundary.shape[0]
    del boundary
    if used is None:  # a mesh file used as it is: refine by splitting
        for _ in range(refine_level):
            points, t, mid, (fixed_tri, iface_tri) = _split(points, t, mid, [fixed_tri, iface_tri])
            nbf *= 4
    if order == 1:
        mid = None
    ref = _area_centroid(points, iface_tri) if reference is None else np.asarray(reference, float)
    t1 = time.perf_counter()
    guard.meshed(points, t, nbf, used, t1 - t0)
    C, asym, info, times, fields = _solve(points, t, mid, fixed_tri, iface_tri, ref,
                                          float(E), float(nu), order, keep_fields, guard)
    info["size"] = float(used) if used is not None else _equivalent_size(points, t)
    times = {"mesh": t1 - t0, **times}
    return C, asym, info, times, fields, ref


def _check_options(geometry, order, refine, refine_factor, mesh_size):
    """Validate the mesh options; returns the first mesh size (None: from a file's extent, or a
    mesh file used as it is)."""
    if order not in (1, 2) or isinstance(order, bool):
        raise FEAError(f"element order must be 1 or 2, got {short_repr(order)}")
    if isinstance(refine, bool) or not isinstance(refine, (int, np.integer)) or refine < 0 \
            or refine > MAX_REFINE:
        raise FEAError(f"refine must be a non-negative integer, at most {MAX_REFINE}, got "
                       f"{short_repr(refine)}")
    _positive(refine_factor=refine_factor)
    if refine and refine_factor <= 1:
        raise FEAError(f"refine_factor must be greater than 1, got {refine_factor!r}")
    if mesh_size is not None:
        _positive(mesh_size=mesh_size)
    if not isinstance(geometry, PARAMETRIC + (MeshFile,)):
        raise FEAError(f"unknown geometry {short_repr(geometry)}; expected Bar, Cylinder, Tube, "
                       "LBracket or MeshFile")
    h0 = mesh_size
    if h0 is None and not isinstance(geometry, MeshFile):
        h0 = geometry.default_size()
    return h0, int(refine)


def link_compliance_fea(geometry, E: float, nu: float, *, mesh_size: Optional[float] = None,
                        order: int = 2, refine: int = 0, refine_factor: float = 2.0,
                        keep_fields: bool = False, max_memory=None,
                        progress=None) -> LinkFEAResult:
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
    max_memory : the most memory the FEA may use, in bytes or as a text such as ``"8G"``; default
        the memory available (:func:`available_memory`). The FEA is sized before meshing (from
        the geometry, :func:`estimate_fea`), after meshing (real counts) and before factorizing
        (the real envelope of the ordered system); work whose estimate exceeds the limit is
        refused with ResourceLimitError, saying how to coarsen it. A larger ``max_memory`` than
        the memory available overrides the check.
    progress : None (silent, default), True (status lines on stderr before meshing, after
        meshing and before each solve, and a progress bar over the meshes of a refinement
        study), ``"auto"`` (the same when the FEA is expected to take more than ~1.5 s; the
        command line's default) or a callable ``progress(done, total)`` called after each mesh
        of the study (``total = refine + 1``).

    Returns
    -------
    LinkFEAResult, compliance (6, 6) at the reference point in link-frame axes (see module doc).

    Raises
    ------
    FEADependencyError, FEAError (bad material or options), MeshFileError,
    InterfaceNotFoundError, SingularFEAError; ResourceLimitError (``pkmstiff.errors``) when the
    estimate exceeds the memory limit, or when memory runs out all the same (with what was
    reached); InputError for a bad ``max_memory`` or ``progress``.
    """
    _check_material(E, nu)
    h0, refine = _check_options(geometry, order, refine, refine_factor, mesh_size)
    limit = None if max_memory is None else _parse_memory(max_memory)
    guard = _Guard(geometry, order, refine, refine_factor, h0, limit, progress)
    if not isinstance(geometry, MeshFile):
        guard.measures = _measures(geometry)
        guard.check_plan(_plan_geometry(guard.measures, h0, order, refine, refine_factor))
    _require()
    start = time.perf_counter()
    timings = {"mesh": 0.0, "assemble": 0.0, "solve": 0.0}
    convergence, previous = [], None
    try:
        for level in range(refine + 1):
            if isinstance(geometry, MeshFile) and h0 is None:
                size = None
            else:
                size = _level_size(h0, refine_factor, level) if h0 is not None else None
            last = level == refine
            guard.level = level
            try:
                scale = refine_factor**level if level * math.log(refine_factor) < 700 \
                    else math.inf       # divides a file's default size (refused before if huge)
                C, asym, info, times, fields, ref = _run_once(geometry, E, nu, size, order,
                                                              keep_fields and last, level,
                                                              scale, guard)
            except MemoryError:
                raise guard.out_of_memory() from None
            for k in timings:
                timings[k] += times[k]
            change = None if previous is None else _max_relative_change(previous, C)
            convergence.append({"size": info["size"], "nodes": info["nodes"],
                                "elements": info["elements"], "compliance": C.tolist(),
                                "change": change})
            previous = C
            guard.level_done(level + 1)
    finally:
        guard.close()
    timings["total"] = time.perf_counter() - start
    K = np.linalg.inv(C)
    return LinkFEAResult(compliance=C, stiffness=0.5 * (K + K.T), asymmetry=asym,
                         reference=np.asarray(ref, dtype=float), mesh=info,
                         convergence=convergence, change=convergence[-1]["change"],
                         timings=timings, geometry=geometry.describe(), E=float(E), nu=float(nu),
                         fields=fields)
