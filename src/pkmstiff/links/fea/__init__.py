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

Modules
-------
geometry (the parametric solids and mesh files), options (argument checks), estimate (the size
and cost model), guard (the memory limit and progress of one FEA), mesh (gmsh: build or read, mesh,
extract), tetra (tetrahedral meshes as numpy arrays: boundary, 1:8 split), interfaces (the fixed
and interface regions), assembly (scikit-fem basis and elasticity matrix), condensation (the rigid
reference body), solve (one solve: six unit loads -> compliance), result (LinkFEAResult,
convergence), compliance (link_compliance_fea, estimate_fea: the steps in order).

The heavy dependencies (scikit-fem, gmsh) are optional: ``pip install pkmstiff[fea]``. They are
imported only when an FEA is run.
"""

from __future__ import annotations

from ...errors import (FEADependencyError, FEAError, InterfaceNotFoundError, MeshFileError,
                       SingularFEAError)
from .compliance import estimate_fea, link_compliance_fea
from .condensation import rigid_body_matrix
from .estimate import FEAEstimate
from .geometry import Bar, Cylinder, LBracket, MeshFile, Tube
from .guard import available_memory
from .result import LinkFEAResult, significant_terms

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
