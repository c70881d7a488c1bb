"""The size and cost model of a link FEA: counts, memory and time of one mesh, before it is made.

The sparse direct solve's memory grows about as h^-5 (DOFs as h^-3, the band of the ordered system
as h^-2), so every FEA is sized first: from the geometry before meshing
(:func:`_estimate_geometry`), from the real counts after meshing (:func:`_estimate_counts`), from
the real envelope of the ordered system before factorizing (:func:`_costs`).
:class:`FEAEstimate` holds one estimate; the ``_plan_*`` functions give one per mesh of a
refinement study. Arithmetic only (numpy-free).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

from ..._util.checks import format_bytes

__all__ = ["FEAEstimate"]

# -- the calibrated model -------------------------------------------------------------------------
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
    """An estimated number of bytes for a message (:func:`~pkmstiff._util.checks.format_bytes`),
    "over 1e291 GB" for an absurd one."""
    if not math.isfinite(b) or b >= 1e300:
        return "over 1e291 GB"
    return format_bytes(b)


def _seconds(s: float) -> str:
    """An estimated duration for a message: seconds, minutes, hours or "years"."""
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
    """Memory and time of a mesh of known counts: ``nnz`` stiffness entries, ``factor`` entries
    of one triangular factor (its envelope)."""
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


def _plan_geometry(measures, h0, order, refine, factor):
    """Estimates of the meshes of a study at sizes h0 / factor^k, k = 0..refine, from the
    geometry's (volume, surface, longest extent, thinnest wall)."""
    return [_estimate_geometry(measures, _level_size(h0, factor, k), order)
            for k in range(refine + 1)]


def _plan_counts(nv, nt, nbf, order, h, lmax, refine):
    """Estimates of a mesh file's mesh and of its ``refine`` 1:8 splits."""
    plan = []
    for k in range(refine + 1):
        plan.append(_estimate_counts(nv, nt, nbf, order, h / 2**k, lmax, h / 2**k))
        nv, nt, nbf = _split_counts(nv, nt, nbf)
    return plan

