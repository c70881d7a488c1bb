"""The geometries a link FEA analyses: parametric solids and mesh or CAD files.

Each parametric solid (:class:`Bar`, :class:`Cylinder`, :class:`Tube`, :class:`LBracket`) runs
along local +x from its fixed face at x = 0 and builds itself in gmsh (``_build``), returning the
fixed and interface selectors and the reference point; :func:`measures` gives its volume, surface,
longest extent and thinnest wall for the size estimate before meshing. A :class:`MeshFile` names a
file gmsh reads and the two interface regions in it.

Lengths are in the geometry's unit (e.g. mm). No dependency beyond numpy: gmsh is only passed in.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Optional, Sequence, Union

from ..._util.checks import finite_array, positive_float, short_repr
from ...errors import FEAError, InputError

__all__ = ["Bar", "Cylinder", "Tube", "LBracket", "MeshFile", "PARAMETRIC", "measures"]


def positive(**values):
    """Each ``name=value`` a positive finite real number (not a bool), else an FEAError
    ``"<name> must be a positive number, got <value>"``."""
    for name, v in values.items():
        try:
            positive_float(v, name)
        except InputError:
            raise FEAError(f"{name} must be a positive number, got {short_repr(v)}") from None


@dataclass(frozen=True)
class Bar:
    """Box bar along local +x: x in [0, length], ``width`` along y, ``height`` along z, centred on
    the x axis. Fixed face x = 0, interface x = length, reference point (length, 0, 0)."""

    length: float
    width: float
    height: float

    def __post_init__(self):
        positive(length=self.length, width=self.width, height=self.height)

    def default_size(self) -> float:
        return min(self.width, self.height) / 4.0

    def section(self):
        """The beam section (:func:`pkmstiff.links.sections.rectangle`)."""
        from ..sections import rectangle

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
        positive(length=self.length, diameter=self.diameter)

    def default_size(self) -> float:
        return self.diameter / 3.0

    def section(self):
        from ..sections import circle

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
        positive(length=self.length, outer=self.outer, inner=self.inner)
        if not self.inner < self.outer:
            raise FEAError(f"tube inner diameter {self.inner:g} must be less than the outer "
                           f"diameter {self.outer:g}")

    def default_size(self) -> float:
        return min(self.outer - self.inner, self.outer / 3.0)

    def section(self):
        from ..sections import tube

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
        positive(length=self.length, height=self.height, width=self.width,
                 thickness=self.thickness)
        if not (self.thickness / 2 < self.length and self.thickness / 2 < self.height):
            raise FEAError("L-bracket arms must be longer than half the thickness "
                           f"(length {self.length:g}, height {self.height:g}, thickness "
                           f"{self.thickness:g})")

    def default_size(self) -> float:
        return min(self.width, self.thickness) / 4.0

    def section(self):
        """Section of the first arm (width along y, thickness along z)."""
        from ..sections import rectangle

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
                               f"'x=0', got {short_repr(v)}")
        if self.reference is not None:
            try:
                r = finite_array(self.reference, "reference")
            except InputError:
                r = None
            if r is None or r.shape != (3,):
                raise FEAError("reference point must be 3 finite numbers, got "
                               f"{short_repr(self.reference)}")

    def describe(self) -> str:
        return f"mesh {os.fspath(self.path)}"


PARAMETRIC = (Bar, Cylinder, Tube, LBracket)


def measures(geometry):
    """(volume, surface, longest extent, thinnest wall) of a parametric solid (length^3,
    length^2, length, length)."""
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
