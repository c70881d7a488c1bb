"""The link FEA itself: :func:`link_compliance_fea` (a refinement study of meshes, each meshed,
checked and solved) and :func:`estimate_fea` (its predicted size, without meshing).

The steps of one mesh: gmsh builds or reads and meshes the geometry (:mod:`.mesh`), the regions
are found (:mod:`.interfaces`), a mesh file used as it is gets split for refinement
(:mod:`.tetra`), and the solve condenses the system onto the rigid reference body (:mod:`.solve`).
The guard (:mod:`.guard`) checks the sizes between the steps and writes the progress.
"""

from __future__ import annotations

import math
import time
from typing import Optional

import numpy as np

from ..._util.optional import require
from ...errors import FEADependencyError
from .estimate import _level_size, _plan_geometry
from .geometry import MeshFile, measures
from .guard import _Guard
from .interfaces import _select
from .mesh import _extract, _Gmsh, _load_file, _make_mesh
from .options import check_material, check_options, parse_memory
from .result import LinkFEAResult, _max_relative_change
from .solve import _solve
from .tetra import _area_centroid, _boundary_facets, _equivalent_size, _split

__all__ = ["link_compliance_fea", "estimate_fea"]


def _require():
    """Import scikit-fem and gmsh (:func:`pkmstiff._util.optional.require`), or raise one
    FEADependencyError naming every missing one (and, for a gmsh whose shared system libraries
    are missing, gmsh's OSError)."""
    missing = []
    for module, package in (("skfem", "scikit-fem"), ("gmsh", "gmsh")):
        try:
            require(module, "fea", "the link FEA", package=package, error=FEADependencyError)
        except FEADependencyError:
            missing.append(package)
        except OSError as exc:  # the wheel's shared libraries (libGLU, libXft, ...) are missing
            missing.append(f"{package} ({exc}; see docs/fea.md for the system libraries)")
    if missing:
        raise FEADependencyError(
            f"FEA needs {' and '.join(missing)}: install pkmstiff[fea] "
            "(pip install 'pkmstiff[fea]')", package=", ".join(m.split(" ")[0] for m in missing))


class _Stop(Exception):
    """Internal: stop reading a file once its estimate is known (estimate_fea)."""


def estimate_fea(geometry, *, mesh_size: Optional[float] = None, order: int = 2, refine: int = 0,
                 refine_factor: float = 2.0) -> list:
    """Predicted size, memory and time of :func:`link_compliance_fea` with the same arguments,
    without meshing: one :class:`~.estimate.FEAEstimate` per mesh of the refinement study,
    coarsest first (the finest is the largest).

    For the parametric solids the estimate is arithmetic on the geometry (no dependencies needed).
    A CAD or surface file is read into gmsh (not meshed) for its volume and area; a ``.msh`` file
    used as it is gives its real counts. See docs/fea.md for the model and its calibration.
    """
    h0, _ = check_options(geometry, order, refine, refine_factor, mesh_size)
    if not isinstance(geometry, MeshFile):
        return _plan_geometry(measures(geometry), h0, order, int(refine), refine_factor)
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


def _run_once(geometry, E, nu, size, order, keep_fields, refine_level=0, scale=1.0, guard=None):
    """Mesh (or read) the geometry once and solve; ``guard`` (:class:`~.guard._Guard`) checks the
    sizes and reports progress. Returns ``(C, asymmetry, mesh info, timings, fields,
    reference)``."""
    if guard is None:
        guard = _Guard(geometry, order, refine_level, 2.0, size, None, None)
        guard.level = refine_level
    t0 = time.perf_counter()
    with _Gmsh() as gmsh:
        used, fixed_sel, iface_sel, reference = _make_mesh(gmsh, geometry, size, order, scale,
                                                           guard)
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
    LinkFEAResult, compliance (6, 6) at the reference point in link-frame axes (see
    :mod:`pkmstiff.links.fea`).

    Raises
    ------
    FEADependencyError, FEAError (bad material or options), MeshFileError,
    InterfaceNotFoundError, SingularFEAError; ResourceLimitError (``pkmstiff.errors``) when the
    estimate exceeds the memory limit, or when memory runs out all the same (with what was
    reached); InputError for a bad ``max_memory`` or ``progress``.
    """
    check_material(E, nu)
    h0, refine = check_options(geometry, order, refine, refine_factor, mesh_size)
    limit = None if max_memory is None else parse_memory(max_memory)
    guard = _Guard(geometry, order, refine, refine_factor, h0, limit, progress)
    if not isinstance(geometry, MeshFile):
        guard.measures = measures(geometry)
        guard.check_plan(_plan_geometry(guard.measures, h0, order, refine, refine_factor))
    _require()
    start = time.perf_counter()
    timings = {"mesh": 0.0, "assemble": 0.0, "solve": 0.0}
    try:
        C, asym, info, fields, ref, convergence = _study(geometry, E, nu, h0, order, refine,
                                                         refine_factor, keep_fields, guard,
                                                         timings)
    finally:
        guard.close()
    timings["total"] = time.perf_counter() - start
    K = np.linalg.inv(C)
    return LinkFEAResult(compliance=C, stiffness=0.5 * (K + K.T), asymmetry=asym,
                         reference=np.asarray(ref, dtype=float), mesh=info,
                         convergence=convergence, change=convergence[-1]["change"],
                         timings=timings, geometry=geometry.describe(), E=float(E), nu=float(nu),
                         fields=fields)


def _study(geometry, E, nu, h0, order, refine, refine_factor, keep_fields, guard, timings):
    """The meshes of the refinement study, coarsest first, each run by :func:`_run_once` (fields
    kept of the finest only); ``timings`` gets each mesh's added. Returns the finest mesh's
    ``(C, asymmetry, mesh info, fields, reference)`` and the convergence list."""
    convergence, previous = [], None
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
    return C, asym, info, fields, ref, convergence
