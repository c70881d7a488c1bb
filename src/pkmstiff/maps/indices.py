"""The catalogue of what a map holds, and the index values computed from C and K.

:data:`INDEX_INFO` is the package's one index table (name: group, unit template, meaning): a design
study (:mod:`pkmstiff.sweep`) offers its "unloaded" and "wrench" indices, with these units and
meanings. :data:`VECTOR_INFO` and :data:`MATRICES` list the per-point vectors and 6x6 matrices a map
can keep; :func:`index_names` says which a map with given options keeps, and
:func:`_unloaded_indices` computes the unloaded indices from compliance and stiffness matrices.
"""

from __future__ import annotations

import numpy as np

from .. import _backends
from ..errors import PkmstiffError

__all__ = ["INDEX_INFO", "OPTIONAL_INDICES", "VECTOR_INFO", "MATRICES", "index_unit"]

#: 6x6 matrices a map can keep per point (``matrices=`` of :func:`stiffness_map`)
MATRICES = ("compliance", "stiffness", "loaded_compliance", "loaded_stiffness")

# name: (group, unit template, description). Groups: "unloaded" (valid where evaluated, reachable,
# not singular), "wrench" (the same, and needs a wrench), "loaded" (also a stable loaded equilibrium).
# Unit templates use {L} (length), {F} (force). This is the package's one index table: a design
# study (pkmstiff.sweep) offers its "unloaded" and "wrench" indices, with these units and meanings.
INDEX_INFO = {
    "c_tx": ("unloaded", "{L}/{F}", "translational compliance along x: C[0,0]"),
    "c_ty": ("unloaded", "{L}/{F}", "translational compliance along y: C[1,1]"),
    "c_tz": ("unloaded", "{L}/{F}", "translational compliance along z: C[2,2]"),
    "c_rx": ("unloaded", "rad/({F} {L})", "rotational compliance about x: C[3,3]"),
    "c_ry": ("unloaded", "rad/({F} {L})", "rotational compliance about y: C[4,4]"),
    "c_rz": ("unloaded", "rad/({F} {L})", "rotational compliance about z: C[5,5]"),
    "c_tran_max": ("unloaded", "{L}/{F}",
                   "largest eigenvalue of the translational compliance block C[:3,:3]: the largest "
                   "deflection per unit force (moments zero), along c_tran_max_dir"),
    "c_rot_max": ("unloaded", "rad/({F} {L})",
                  "largest eigenvalue of the rotational compliance block C[3:,3:]"),
    "k_tran_min": ("unloaded", "{F}/{L}",
                   "smallest eigenvalue of the translational stiffness block K[:3,:3] (rotations "
                   "held fixed)"),
    "k_tran_cond": ("unloaded", "1",
                    "condition number of K[:3,:3]: largest over smallest eigenvalue"),
    "k_rot_min": ("unloaded", "{F} {L}/rad",
                  "smallest eigenvalue of the rotational stiffness block K[3:,3:] (translations "
                  "held fixed)"),
    "defl_tx": ("wrench", "{L}", "linear deflection C w: translation along x, deflection[:, 0]"),
    "defl_ty": ("wrench", "{L}", "linear deflection C w: translation along y, deflection[:, 1]"),
    "defl_tz": ("wrench", "{L}", "linear deflection C w: translation along z, deflection[:, 2]"),
    "defl_rx": ("wrench", "rad", "linear deflection C w: rotation about x, deflection[:, 3]"),
    "defl_ry": ("wrench", "rad", "linear deflection C w: rotation about y, deflection[:, 4]"),
    "defl_rz": ("wrench", "rad", "linear deflection C w: rotation about z, deflection[:, 5]"),
    "defl_t": ("wrench", "{L}", "translational deflection |(C w)[:3]| under the wrench w"),
    "defl_r": ("wrench", "rad", "rotational deflection |(C w)[3:]| under the wrench w"),
    "loaded_defl_t": ("loaded", "{L}",
                      "translational displacement at the loaded equilibrium under w"),
    "loaded_defl_r": ("loaded", "rad", "rotation angle at the loaded equilibrium under w"),
    "loaded_c_tx": ("loaded", "{L}/{F}", "loaded compliance (K^F)^-1 [0,0]"),
    "loaded_c_ty": ("loaded", "{L}/{F}", "loaded compliance (K^F)^-1 [1,1]"),
    "loaded_c_tz": ("loaded", "{L}/{F}", "loaded compliance (K^F)^-1 [2,2]"),
    "loaded_c_rx": ("loaded", "rad/({F} {L})", "loaded compliance (K^F)^-1 [3,3]"),
    "loaded_c_ry": ("loaded", "rad/({F} {L})", "loaded compliance (K^F)^-1 [4,4]"),
    "loaded_c_rz": ("loaded", "rad/({F} {L})", "loaded compliance (K^F)^-1 [5,5]"),
    "loaded_min_eig": ("loaded", "{F}/{L}",
                       "smallest eigenvalue of the symmetric part of the scaled loaded stiffness "
                       "(stability margin; rotations weighed by the robot length scale)"),
}

#: indices of :data:`INDEX_INFO` that a map computes only when asked for
#: (``stiffness_map(..., extra_indices=...)``); a design study asks for them by name. The ``defl_*``
#: components repeat the vector ``deflection``, which a map with a wrench always keeps.
OPTIONAL_INDICES = ("k_rot_min", "defl_tx", "defl_ty", "defl_tz", "defl_rx", "defl_ry", "defl_rz")

#: per-point vectors: name -> (group, component suffixes, unit templates per component)
VECTOR_INFO = {
    "c_tran_max_dir": ("unloaded", ("x", "y", "z"), ("1",) * 3),
    "deflection": ("wrench", ("tx", "ty", "tz", "rx", "ry", "rz"), ("{L}",) * 3 + ("rad",) * 3),
    "loaded_displacement": ("loaded", ("tx", "ty", "tz", "rx", "ry", "rz"),
                            ("{L}",) * 3 + ("rad",) * 3),
}

#: the mask group (see :meth:`StiffnessMap._group_mask`) where each kept matrix is defined
_MATRIX_GROUP = {"compliance": "unloaded", "stiffness": "reachable",
                 "loaded_compliance": "loaded", "loaded_stiffness": "loaded_converged"}


def index_unit(name: str, units: dict) -> str:
    """Unit of index ``name`` (:data:`INDEX_INFO`) for the robot units ``units``, e.g. ``"mm/N"``
    for ``{"length": "mm", "force": "N"}`` (a missing unit reads ``length`` or ``force``)."""
    if name not in INDEX_INFO:
        raise PkmstiffError(f"unknown index {name!r}")
    return INDEX_INFO[name][1].format(L=units.get("length", "length"),
                                      F=units.get("force", "force"))


def _check_extra_indices(extra, wrench) -> tuple:
    """``extra_indices`` of :func:`stiffness_map` as a tuple without repeats; an index that is not
    optional (:data:`OPTIONAL_INDICES`), or that needs a wrench without one, is refused."""
    extra = tuple(dict.fromkeys(extra or ()))
    for k in extra:
        if k not in OPTIONAL_INDICES:
            raise PkmstiffError(f"{k!r} is not an index computed on request; choose from "
                                f"{', '.join(OPTIONAL_INDICES)} (the others are always computed)")
        if INDEX_INFO[k][0] == "wrench" and wrench is None:
            raise PkmstiffError(f"index {k!r} needs a wrench")
    return extra


def index_names(wrench, loaded, extra=()):
    """Names of the indices and vectors a map with these options keeps, in table order: those of
    the groups the options enable, less the optional indices not in ``extra``."""
    def enabled(g):
        return (g == "unloaded" or (g == "wrench" and wrench is not None)
                or (g == "loaded" and loaded))

    names = [k for k, (g, _, _) in INDEX_INFO.items()
             if enabled(g) and (k not in OPTIONAL_INDICES or k in extra)]
    vectors = [k for k, (g, _, _) in VECTOR_INFO.items() if enabled(g)]
    return names, vectors


# == index values ==================================================================================
def _top_eigvector(vec):
    """The unit eigenvector (n, 3) of the largest eigenvalue from the eigenvectors (n, 3, 3)
    (columns, ascending eigenvalues), its largest component made positive."""
    vec = vec[:, :, -1]
    k = np.argmax(np.abs(vec), axis=1)
    sign = np.where(vec[np.arange(len(vec)), k] < 0, -1.0, 1.0)
    return vec * sign[:, None]


def _symmetric(A):
    """The symmetric part of (n, 3, 3) matrices."""
    return 0.5 * (A + np.swapaxes(A, 1, 2))


def _unloaded_indices(C, K, names):
    """Index values from compliance C and stiffness K (n, 6, 6) at regular postures: the indices of
    group "unloaded" (the optional ones only if in ``names``), and the direction of ``c_tran_max``
    (n, 3).

    Eigenvalues and vectors by the backend's ``eigh_3x3`` (the one a map is pinned to): LAPACK on
    numpy (``numpy.linalg.eigvalsh``'s values, ``eigh``'s vectors: the bits of earlier
    versions), the Jacobi kernel on numba (several times faster: benchmarks/README.md); the two
    agree to round-off (a few ulps of the largest eigenvalue), not bit for bit."""
    eigh = _backends.current(len(C)).eigh_3x3
    out = {}
    for i, name in enumerate(("c_tx", "c_ty", "c_tz", "c_rx", "c_ry", "c_rz")):
        out[name] = C[:, i, i]
    ct, vec = eigh(C[:, :3, :3], vectors=True)
    out["c_tran_max"] = ct[:, -1]
    direction = _top_eigvector(vec)
    out["c_rot_max"] = eigh(C[:, 3:, 3:])[0][:, -1]
    kw = eigh(_symmetric(K[:, :3, :3]))[0]
    out["k_tran_min"] = kw[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        out["k_tran_cond"] = np.where(kw[:, 0] > 0, kw[:, -1] / kw[:, 0], np.inf)
    if "k_rot_min" in names:
        out["k_rot_min"] = eigh(_symmetric(K[:, 3:, 3:]))[0][:, 0]
    return out, direction
