"""The result of a link FEA and the measure of a refinement study's convergence."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional

import numpy as np

__all__ = ["LinkFEAResult", "significant_terms"]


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
    """The largest relative change of the significant terms of ``after`` from ``before`` (6, 6)."""
    mask = significant_terms(after)
    return float(np.max(np.abs(after[mask] - before[mask]) / np.abs(after[mask])))
