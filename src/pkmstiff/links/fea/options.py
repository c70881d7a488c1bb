"""The checks of a link FEA's arguments: material, mesh options and the memory limit.

Bad material or mesh options are :class:`~pkmstiff.errors.FEAError` (a model error, as a bad
geometry is); a bad ``max_memory`` is an :class:`~pkmstiff.errors.InputError`. The coercion itself
is :mod:`pkmstiff._util.checks`'; these add the FEA's wording.
"""

from __future__ import annotations

import re

from ..._util.checks import finite_float, positive_float, positive_int, short_repr
from ...errors import FEAError, InputError
from .geometry import PARAMETRIC, MeshFile, positive

__all__ = ["MAX_REFINE", "check_material", "check_options", "parse_memory"]

#: the most refinements of a convergence study (each multiplies the DOFs by ~f^3)
MAX_REFINE = 20


def check_material(E, nu):
    """FEAError unless E > 0 (finite) and -1 < nu < 0.5."""
    try:
        positive_float(E, "E")
    except InputError:
        raise FEAError(f"Young's modulus E must be a positive number, got {short_repr(E)}") \
            from None
    try:
        ratio = finite_float(nu, "nu")
    except InputError:
        ratio = None
    if ratio is None or not -1.0 < ratio < 0.5:
        raise FEAError(f"Poisson's ratio nu must lie in (-1, 0.5), got {short_repr(nu)}")


def check_options(geometry, order, refine, refine_factor, mesh_size):
    """Validate the mesh options; returns ``(h0, refine)``: the first mesh size (None: from a
    file's extent, or a mesh file used as it is) and the number of refinements as an int."""
    if order not in (1, 2) or isinstance(order, bool):
        raise FEAError(f"element order must be 1 or 2, got {short_repr(order)}")
    try:
        positive_int(refine, "refine", minimum=0, maximum=MAX_REFINE)
    except InputError:
        raise FEAError(f"refine must be a non-negative integer, at most {MAX_REFINE}, got "
                       f"{short_repr(refine)}") from None
    positive(refine_factor=refine_factor)
    if refine and refine_factor <= 1:
        raise FEAError(f"refine_factor must be greater than 1, got {refine_factor!r}")
    if mesh_size is not None:
        positive(mesh_size=mesh_size)
    if not isinstance(geometry, PARAMETRIC + (MeshFile,)):
        raise FEAError(f"unknown geometry {short_repr(geometry)}; expected Bar, Cylinder, Tube, "
                       "LBracket or MeshFile")
    h0 = mesh_size
    if h0 is None and not isinstance(geometry, MeshFile):
        h0 = geometry.default_size()
    return h0, int(refine)


_MEMORY_UNITS = {"": None, "b": 1, "k": 1e3, "kb": 1e3, "m": 1e6, "mb": 1e6, "g": 1e9, "gb": 1e9,
                 "t": 1e12, "tb": 1e12, "kib": 2.0**10, "mib": 2.0**20, "gib": 2.0**30,
                 "tib": 2.0**40}


def parse_memory(value, name="max_memory") -> float:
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
    try:
        return positive_float(value, name)
    except InputError:
        raise InputError(f"{name} must be a positive number of bytes or a size such as 8G, got "
                         f"{short_repr(value)}", argument=name) from None
