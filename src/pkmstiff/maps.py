"""Workspace stiffness maps: the stiffness model evaluated at many platform poses, chunk by chunk.

A map is built in two steps: a *point set* (:func:`box_grid`, :func:`plane_grid`, :func:`load_points`,
or any ``(..., 3)`` array of tool-point positions), then :func:`stiffness_map`, which at every point

1. solves the inverse kinematics (:func:`pkmstiff.posture.solve_posture` with
   ``on_unreachable="mark"``): points no chain configuration reaches are marked *unreachable*;
2. computes the unloaded Cartesian stiffness K and compliance C = K^-1
   (:func:`pkmstiff.stiffness.manipulator_stiffness`): points where K is singular (rank < 6) are
   marked *singular*;
3. derives scalar indices (compliance along the axes, worst deflection direction, smallest
   translational stiffness eigenvalue and its condition number, ...), and, for a given external
   wrench, the linear deflection C w and optionally (``loaded=True``) the loaded equilibrium
   displacement (:func:`pkmstiff.loaded.solve_loaded`): points whose loaded equilibrium is unstable or
   was not found are marked too.

Nothing is dropped: the :class:`StiffnessMap` keeps one entry per input point, in input order, with
boolean masks and a status code per point. Index values of points where an index is not defined
are NaN *in the stored arrays only*; every statistic (:meth:`StiffnessMap.statistics`) is taken over
the valid points by mask, so invalid points never poison a min/mean/max.

Out of core: with ``out="map.npz"`` the results are streamed to the file chunk by chunk as they
are computed (memory: the chunk's working set and a few bytes per point of masks, whatever is
stored); the file equals what :meth:`StiffnessMap.save` writes for the in-memory map, and the map
returned reads it (read-only memory-mapped arrays; statistics, summaries, CSV export and saving
go through it block by block). :func:`load_map` with ``mmap=True`` reopens such a file the same way.

Frames and units: positions, twists and wrenches are in the world frame at the tool point, in the
robot file's units (``robot.units``, e.g. mm and N); rotations are rotation vectors in rad.
Index definitions and units: :data:`INDEX_INFO` and ``docs/maps.md``.
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
import mmap
import numbers
import os
import re
import secrets
import shutil
import struct
import sys
import time
import warnings
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ._util.checks import (available_memory, finite_array, finite_float, format_bytes, positive_int,
                      short_repr)
from ._util.progress import ProgressBar
from .errors import ConvergenceError, InputError, PkmstiffError, ResourceLimitError

__all__ = [
    "PointSet",
    "box_grid",
    "plane_grid",
    "parse_plane",
    "load_points",
    "as_point_set",
    "stiffness_map",
    "StiffnessMap",
    "IndexStatistics",
    "ProgressBar",
    "load_map",
    "index_ratio",
    "index_unit",
    "storage_per_point",
    "map_resources",
    "check_map_resources",
    "work_per_point",
    "MAX_POINTS",
    "INDEX_INFO",
    "OPTIONAL_INDICES",
    "STATUS",
    "MATRICES",
    "DEFAULT_CHUNK",
]

#: points evaluated at once by default (working memory about 7 kB per point for the 3-PUU)
DEFAULT_CHUNK = 1024

#: status codes of :attr:`StiffnessMap.status`, in order of precedence
OK, NOT_EVALUATED, UNREACHABLE, SINGULAR, UNSTABLE, LOADED_FAILED = range(6)
STATUS = {
    OK: "ok",
    NOT_EVALUATED: "not evaluated",
    UNREACHABLE: "unreachable",
    SINGULAR: "singular",
    UNSTABLE: "loaded unstable",
    LOADED_FAILED: "loaded failed",
}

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

_MATRIX_GROUP = {"compliance": "unloaded", "stiffness": "reachable",
                 "loaded_compliance": "loaded", "loaded_stiffness": "loaded_converged"}
_AXES = "xyz"
FORMAT = "pkmstiff-map/1"


# == point sets ====================================================================================
@dataclass(frozen=True, eq=False)
class PointSet:
    """Tool-point positions to evaluate, with their grid structure.

    Attributes
    ----------
    points : ndarray (N, 3)
        Positions in the world frame (robot length unit), float64. For a grid, in C order of
        ``shape`` (the last grid axis varies fastest): ``points.reshape(shape + (3,))``.
    shape : tuple
        Grid shape: (nx, ny, nz) for a box, (n1, n2) for a plane, (N,) (or the caller's batch shape)
        otherwise.
    kind : ``"box"``, ``"plane"`` or ``"points"``
    axes : tuple of ndarray
        The coordinate values along each grid axis (box: 3 arrays; plane: the 2 in-plane ones);
        empty for scattered points.
    axis_names : tuple of str
        World axes of the grid axes, e.g. ``("x", "y", "z")`` or ``("x", "y")`` for the plane z = c.
    plane : tuple (axis, value) or None
        The fixed coordinate of a plane grid, e.g. ``("z", 0.0)``.
    rotation : ndarray (N, 3) or None
        Per-point platform orientations (rotation vectors, rad, world frame), e.g. from a points
        file with rx, ry, rz columns.
    """

    points: np.ndarray
    shape: tuple
    kind: str = "points"
    axes: tuple = ()
    axis_names: tuple = ()
    plane: tuple | None = None
    rotation: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.points)


#: the most points a map may have: its largest arrays, (N, 6, 6) float64 matrices, must have a
#: byte size that numpy can index (``np.intp``); memory and disk limits come far earlier
MAX_POINTS = np.iinfo(np.intp).max // (36 * 8)

#: bytes per point that building a point set allocates: the (N, 3) float64 positions
_POINT_BYTES = 24


def _counts(n, k):
    """``n`` (one count or ``k`` of them) as a list of ``k`` positive Python ints (integral floats
    such as 21.0 are accepted; 2.5, bools, NaN and strings are not)."""
    if isinstance(n, np.ndarray) and n.ndim == 0:
        n = n.item()
    items = list(n) if isinstance(n, (list, tuple, np.ndarray)) else [n]
    if len(items) == 1:
        items = items * k
    counts = []
    for v in items:
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real):
            break
        if not isinstance(v, numbers.Integral) and (not math.isfinite(v) or v != int(v)):
            break
        if v < 1:
            break
        counts.append(int(v))
    if len(items) != k or len(counts) != k:
        raise InputError(f"n must be one positive integer or {k} of them, got {short_repr(n)}",
                         argument="n")
    return counts


def _check_point_count(counts, what: str,
                       how: str = "use fewer points per axis (n, pkmstiff map --n)") -> int:
    """The number of points of a grid with these counts per axis (exact), refused with a
    :class:`ResourceLimitError` when it exceeds :data:`MAX_POINTS` or when the positions alone
    (24 B per point) would not fit in the memory available, before anything is allocated."""
    n = math.prod(counts)
    dims = " x ".join(f"{c:,}" if c <= MAX_POINTS else short_repr(c, 40) for c in counts)
    if n > MAX_POINTS:
        raise ResourceLimitError(
            f"{what} of {dims} points exceeds the most a map can index "
            f"({MAX_POINTS:.3g} points); {how}", estimate=n, argument="n")
    need = n * _POINT_BYTES
    free = available_memory()
    if free is not None and need > free:
        raise ResourceLimitError(
            f"{what} of {dims} = {n:,} points needs {format_bytes(need)} of memory for the "
            f"positions alone ({format_bytes(free)} available); {how}", estimate=need,
            argument="n")
    return n


def _finite_range(lo, hi, what):
    lo, hi = finite_float(lo, f"{what} lower bound"), finite_float(hi, f"{what} upper bound")
    if hi < lo:
        raise InputError(f"{what} bounds must be increasing, got {lo} > {hi}", argument=what)
    return lo, hi


def _axis(lo, hi, n):
    return np.array([lo]) if n == 1 else np.linspace(lo, hi, n)


def box_grid(x0, x1, y0, y1, z0, z1, n) -> PointSet:
    """A regular grid filling the box [x0, x1] x [y0, y1] x [z0, z1] (robot length unit).

    ``n`` is the number of points per axis, one integer or (nx, ny, nz); an axis with one point sits
    at its lower bound. Points are in C order, x slowest: ``points.reshape(nx, ny, nz, 3)``.
    A grid whose positions would not fit in memory (24 B per point), or with more than
    :data:`MAX_POINTS` points, is refused with a :class:`~pkmstiff.errors.ResourceLimitError`
    before anything is allocated.
    """
    bounds = [_finite_range(a, b, ax) for (a, b), ax in zip(((x0, x1), (y0, y1), (z0, z1)), _AXES)]
    counts = _counts(n, 3)
    _check_point_count(counts, "a box grid")
    axes = tuple(_axis(lo, hi, k) for (lo, hi), k in zip(bounds, counts))
    pts = np.empty(tuple(counts) + (3,))  # filled by broadcasting: no meshgrid temporaries
    pts[..., 0] = axes[0][:, None, None]
    pts[..., 1] = axes[1][None, :, None]
    pts[..., 2] = axes[2][None, None, :]
    return PointSet(pts.reshape(-1, 3), tuple(counts), "box", axes, tuple(_AXES))


#: the accepted plane forms: one axis letter, '=', one finite decimal number (spaces allowed)
_PLANE = re.compile(r"^\s*([xyzXYZ])\s*=\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*$")
_PLANE_FORMS = "AXIS=VALUE with the axis x, y or z and a finite number, e.g. z=0, x=-12.5, y = 3e2"


def parse_plane(spec) -> tuple:
    """``"z=0"`` (or ``"x = -12.5"``, ``("y", 3.0)``) -> (axis name, value).

    The text form is strict: one axis letter x, y or z (either case), ``=``, and one finite
    decimal number; anything else (``=0``, ``z``, ``z=``, ``xy=1``, ``z=1=2``, ``z=nan``) is an
    :class:`~pkmstiff.errors.InputError` showing the accepted forms.
    """
    if isinstance(spec, (tuple, list)):
        if len(spec) != 2 or not isinstance(spec[0], str) or spec[0].lower() not in _AXES \
                or len(spec[0]) != 1:
            raise InputError(f"a plane is a pair (axis, value) with the axis 'x', 'y' or 'z', or "
                             f"the text {_PLANE_FORMS}; got {short_repr(spec)}", argument="plane")
        return spec[0].lower(), finite_float(spec[1], "the plane's coordinate")
    match = _PLANE.match(spec) if isinstance(spec, str) else None
    if match is None:
        raise InputError(f"a plane is given as {_PLANE_FORMS}; got {short_repr(spec)}",
                         argument="plane")
    value = float(match.group(2))
    if not math.isfinite(value):  # e.g. 1e999
        raise InputError(f"the plane's coordinate must be finite, got {short_repr(spec)}",
                         argument="plane")
    return match.group(1).lower(), value


def plane_grid(plane, extent, n) -> PointSet:
    """A regular grid on an axis-aligned plane.

    Parameters
    ----------
    plane : str or (axis, value)
        ``"z=0"``, ``"x=100"``, ...: the fixed world coordinate (robot length unit); see
        :func:`parse_plane` for the accepted forms.
    extent : (a0, a1, b0, b1) or a box (x0, x1, y0, y1, z0, z1)
        Bounds of the two in-plane axes in world-axis order (for ``z=c``: x then y; for ``y=c``: x
        then z; for ``x=c``: y then z). A box gives them from its two in-plane ranges.
    n : int or (n1, n2)
        Points per in-plane axis.

    Returns
    -------
    PointSet of kind ``"plane"``, shape (n1, n2), first in-plane axis slowest. A grid too large
    for the memory available is refused as in :func:`box_grid`.
    """
    axis, value = parse_plane(plane)
    inplane = [a for a in _AXES if a != axis]
    ext = finite_array(extent, "extent").ravel()
    if ext.size == 6:
        ext = np.concatenate([ext[2 * _AXES.index(a): 2 * _AXES.index(a) + 2] for a in inplane])
    if ext.size != 4:
        raise InputError("a plane's extent is 4 numbers (two in-plane ranges) or a box of 6, "
                         f"got {ext.size}", argument="extent")
    bounds = [_finite_range(ext[0], ext[1], inplane[0]), _finite_range(ext[2], ext[3], inplane[1])]
    counts = _counts(n, 2)
    _check_point_count(counts, "a plane grid")
    axes = tuple(_axis(lo, hi, k) for (lo, hi), k in zip(bounds, counts))
    pts = np.empty(tuple(counts) + (3,))  # filled by broadcasting: no meshgrid temporaries
    pts[..., _AXES.index(inplane[0])] = axes[0][:, None]
    pts[..., _AXES.index(inplane[1])] = axes[1][None, :]
    pts[..., _AXES.index(axis)] = value
    return PointSet(pts.reshape(-1, 3), tuple(counts), "plane", axes, tuple(inplane), (axis, value))


def _text_table(path: Path):
    """The numbers of a text points file: (data (N, k), column names or None).

    Fast path: ``numpy.loadtxt`` on the file. When it fails, the file is scanned line by line to
    name the first bad line (1-based, counting comments and blank lines), its column (1-based,
    and its header name) and what was found there, instead of numpy's message.
    """
    header_line, first, names, delim = None, None, None, None
    with open(path, encoding="utf-8", errors="replace") as fh:
        for lineno, line in enumerate(fh, 1):
            if line.strip() and not line.lstrip().startswith("#"):
                header_line, first = lineno, line
                break
    if first is None:
        raise InputError(f"{path}: no points in the file", argument="points")
    delim = next((d for d in (",", ";", "\t") if d in first), None)
    tokens = [t.strip() for t in (first.split(delim) if delim else first.split())]
    if not any(_is_number(t) for t in tokens):    # a header; a mix of names and numbers is a
        names = [t.split("[")[0].strip().lower() for t in tokens]   # data line with a bad value
    skip = header_line if names is not None else header_line - 1
    width = len(tokens)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "input contained no data": reported below
            data = np.loadtxt(path, delimiter=delim, comments="#", skiprows=skip, ndmin=2,
                              encoding="utf-8")
    except (ValueError, UnicodeDecodeError):
        _locate_bad_line(path, delim, skip, width, names)
        raise InputError(f"{path}: cannot read the points (a line that is not {width} "
                         "numbers)", argument="points") from None
    return data, names


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _locate_bad_line(path, delim, skip, width, names):
    """Raise an InputError naming the first line of ``path`` after ``skip`` lines that is not
    ``width`` numbers (returns if none is found)."""
    with open(path, encoding="utf-8", errors="replace") as fh:
        for lineno, line in enumerate(fh, 1):
            if lineno <= skip:
                continue
            text = line.split("#", 1)[0]
            if not text.strip():
                continue
            tokens = [t.strip() for t in (text.split(delim) if delim else text.split())]
            if len(tokens) != width:
                raise InputError(f"{path}, line {lineno}: cannot read the points: expected "
                                 f"{width} columns, found {len(tokens)} in "
                                 f"{short_repr(line.strip(), 80)}",
                                 argument="points", rows=[lineno])
            for col, t in enumerate(tokens, 1):
                if not _is_number(t):
                    name = f" ({names[col - 1]})" if names else ""
                    raise InputError(f"{path}, line {lineno}, column {col}{name}: cannot read "
                                     f"{short_repr(t, 40)} as a number", argument="points",
                                     rows=[lineno])


def load_points(path) -> PointSet:
    """Read points from a file: ``.npy`` (array (N, 3), or (N, 6) with rotation vectors rx ry rz),
    or text ``.csv`` / ``.txt`` / ``.dat`` (comma, semicolon, tab or space separated; lines starting
    with ``#`` are comments).

    A text file either has a header naming the columns (``x, y, z`` required, ``rx, ry, rz``
    optional, other columns ignored; a unit in brackets such as ``x [mm]`` is allowed, so a map CSV
    written by :meth:`StiffnessMap.to_csv` is a valid points file) or is all numbers with 3 columns
    (x y z) or 6 columns (x y z rx ry rz). Positions in the robot's length unit, rotations in rad.

    Errors are :class:`~pkmstiff.errors.InputError` naming the file: a missing file, a directory or
    a device (``/dev/zero``), a value that is not a number (with its line, column and what was
    found), a line with the wrong number of columns, NaN or inf, an ``.npy`` too large for memory.
    """
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: points file not found", argument="points")
    if path.is_dir():
        raise InputError(f"{path}: is a directory, not a points file", argument="points")
    if not path.is_file():
        raise InputError(f"{path}: not a regular file (a device or pipe); give a points file",
                         argument="points")
    suffix = path.suffix.lower()
    names = None
    try:
        if suffix == ".npy":
            data = np.load(path, allow_pickle=False, mmap_mode="r")
            need, free = data.size * 8, available_memory()
            if free is not None and need > free:
                raise ResourceLimitError(f"{path}: {data.shape} points need {format_bytes(need)} "
                                         f"of memory ({format_bytes(free)} available)",
                                         estimate=need, argument="points")
            data = np.array(data, dtype=float)
        else:
            data, names = _text_table(path)
    except PkmstiffError:
        raise
    except (ValueError, TypeError, OSError) as exc:
        raise InputError(f"{path}: cannot read points: {getattr(exc, 'strerror', None) or exc}",
                         argument="points") from None
    data = np.asarray(data, dtype=float)
    if data.ndim == 1 and data.size in (3, 6):
        data = data[None]
    if names is not None:
        missing = [a for a in _AXES if a not in names]
        if missing:
            raise InputError(f"{path}: the header names no column {', '.join(missing)} "
                             f"(columns: {short_repr(', '.join(names), 200)})", argument="points")
        if data.size == 0:
            raise InputError(f"{path}: no points in the file", argument="points")
        pts = data[:, [names.index(a) for a in _AXES]]
        rot = (data[:, [names.index(a) for a in ("rx", "ry", "rz")]]
               if all(a in names for a in ("rx", "ry", "rz")) else None)
    else:
        if data.ndim != 2 or data.shape[1] not in (3, 6):
            raise InputError(f"{path}: expected 3 columns (x y z) or 6 (x y z rx ry rz) without "
                             f"a header, got shape {data.shape}", argument="points")
        pts, rot = data[:, :3], (data[:, 3:] if data.shape[1] == 6 else None)
    if len(pts) == 0:
        raise InputError(f"{path}: no points in the file", argument="points")
    for what, a in (("positions", pts), ("rotations", rot)):
        if a is not None and not np.isfinite(a).all():
            row = int(np.flatnonzero(~np.isfinite(a).all(axis=1))[0])
            raise InputError(f"{path}: {what} must be finite numbers; NaN or inf at point {row} "
                             "(0-based, in file order)", argument="points", rows=[row])
    return PointSet(np.ascontiguousarray(pts), (len(pts),), "points",
                    rotation=None if rot is None else np.ascontiguousarray(rot))


def as_point_set(points) -> PointSet:
    """A PointSet from a PointSet, a path to a points file, or an array (..., 3) (the batch shape
    becomes the grid shape)."""
    if isinstance(points, PointSet):
        return points
    if isinstance(points, (str, Path)):
        return load_points(points)
    p = finite_array(points, "points", last=(3,))
    shape = p.shape[:-1] if p.ndim > 1 else (1,)
    return PointSet(np.ascontiguousarray(p.reshape(-1, 3)), tuple(shape), "points")


# == the map =======================================================================================
@dataclass(frozen=True)
class IndexStatistics:
    """min / mean / max of one index over the points where it is valid; ``count`` valid points,
    ``argmin`` / ``argmax`` flat point indices (-1 and NaN values when no point is valid)."""

    name: str
    unit: str
    count: int
    min: float
    mean: float
    max: float
    argmin: int
    argmax: int


@dataclass(frozen=True, eq=False)
class StiffnessMap:
    """A stiffness map: results at every point of a point set, in input order.

    Point axis first everywhere (N points, flat; :meth:`grid` reshapes to the grid ``shape``).

    Attributes
    ----------
    points : (N, 3) float64
        Tool points, world frame, robot length unit.
    rotation : (3,) or (N, 3) float64
        Platform orientation(s), rotation vectors in rad (world frame): one for all points or one
        per point.
    shape, kind, axes, axis_names, plane :
        Grid structure, as in :class:`PointSet`.
    evaluated : (N,) bool
        False for points not evaluated (an interrupted run).
    reachable : (N,) bool
        IK found an exact solution of every chain (False where not evaluated).
    singular : (N,) bool
        K has rank < 6 (manipulator singularity); the compliance and the indices are undefined.
    rank : (N,) int8
        Rank of K; -1 where not evaluated or unreachable.
    loaded_converged, stable : (N,) bool or None
        Loaded mode only: the loaded equilibrium was found / is stable (K^F positive definite and
        every chain internally stable).
    indices : dict {name: (N,) float}
        Scalar indices (:data:`INDEX_INFO`); NaN where the index is not defined (see
        :meth:`valid_mask`).
    vectors : dict {name: (N, 3) or (N, 6) float}
        ``c_tran_max_dir`` (unit vector, sign fixed so that its largest component is positive),
        ``deflection`` (C w: translation, rotation) and ``loaded_displacement`` (as
        :attr:`pkmstiff.loaded.LoadedResult.displacement`); NaN where undefined.
    matrices : dict {name: (N, 6, 6) float}
        The kept 6x6 matrices (:data:`MATRICES`): ``compliance`` (NaN at singular points),
        ``stiffness`` (also at singular points), ``loaded_compliance``, ``loaded_stiffness``;
        NaN where undefined.
    wrench : (6,) float64 or None
        The external wrench (force at the tool point, moment; world frame).
    loaded : bool
    robot_name, robot_source : str
    units : dict
        The robot's units, e.g. ``{"length": "mm", "force": "N"}``.
    elapsed : float
        Seconds of evaluation.
    interrupted : bool
        The run was stopped (KeyboardInterrupt) before every point was evaluated.
    options : dict
        Evaluation options (chunk, dtype, IK and loaded-mode options), for the record.
    """

    points: np.ndarray
    rotation: np.ndarray
    shape: tuple
    kind: str
    axes: tuple
    axis_names: tuple
    plane: tuple | None
    evaluated: np.ndarray
    reachable: np.ndarray
    singular: np.ndarray
    rank: np.ndarray
    indices: dict
    vectors: dict
    matrices: dict
    wrench: np.ndarray | None = None
    loaded: bool = False
    loaded_converged: np.ndarray | None = None
    stable: np.ndarray | None = None
    robot_name: str = ""
    robot_source: str | None = None
    units: dict = field(default_factory=lambda: {"length": "mm", "force": "N"})
    elapsed: float = 0.0
    interrupted: bool = False
    options: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.points)

    # -- masks --------------------------------------------------------------------------------------
    @property
    def valid(self) -> np.ndarray:
        """(N,) bool: evaluated, reachable and not singular (the unloaded indices are defined)."""
        return self.evaluated & self.reachable & ~self.singular

    @property
    def loaded_valid(self) -> np.ndarray:
        """(N,) bool: :attr:`valid` and a stable loaded equilibrium was found (loaded mode)."""
        if not self.loaded:
            return np.zeros(len(self), dtype=bool)
        return self.valid & self.loaded_converged & self.stable

    @property
    def status(self) -> np.ndarray:
        """(N,) uint8 status code per point (:data:`STATUS`): 0 ok, 1 not evaluated, 2 unreachable,
        3 singular, 4 loaded equilibrium unstable, 5 loaded equilibrium not found."""
        s = np.zeros(len(self), dtype=np.uint8)
        if self.loaded:
            s[~self.stable] = UNSTABLE
            s[~self.loaded_converged] = LOADED_FAILED
        s[self.singular] = SINGULAR
        s[~self.reachable] = UNREACHABLE
        s[~self.evaluated] = NOT_EVALUATED
        return s

    def counts(self) -> dict:
        """Number of points per status name (:data:`STATUS`)."""
        s = self.status
        return {name: int(np.sum(s == code)) for code, name in STATUS.items()}

    def _group_mask(self, group: str) -> np.ndarray:
        if group in ("unloaded", "wrench"):
            return self.valid
        if group == "loaded":
            return self.loaded_valid
        if group == "reachable":
            return self.evaluated & self.reachable
        if group == "loaded_converged":
            return self.valid & self.loaded_converged
        raise KeyError(group)

    def valid_mask(self, name: str) -> np.ndarray:
        """(N,) bool: where index (or vector, or matrix) ``name`` is defined and finite."""
        if name in self.indices:
            a, group = self.indices[name], INDEX_INFO[name][0]
        elif name in self.vectors:
            a, group = self.vectors[name], VECTOR_INFO[name][0]
        elif name in self.matrices:
            a, group = self.matrices[name], _MATRIX_GROUP[name]
        else:
            raise PkmstiffError(f"no index named {name!r} in this map; indices: "
                                f"{', '.join(self.indices)}")
        mask = self._group_mask(group)
        axes = tuple(range(1, a.ndim))
        for s in _blocks(len(a), _block_rows(a)):        # blockwise: a may be a file's mapping
            mask[s] &= np.isfinite(_rows(a, s)).all(axis=axes)
        return mask

    # -- access -------------------------------------------------------------------------------------
    def unit(self, name: str) -> str:
        """Unit of an index, e.g. ``"mm/N"``."""
        return index_unit(name, self.units)

    def index(self, name: str) -> np.ndarray:
        """(N,) values of an index (NaN where undefined)."""
        if name not in self.indices:
            raise PkmstiffError(f"no index named {name!r} in this map; indices: "
                                f"{', '.join(self.indices)}")
        return self.indices[name]

    def grid(self, name: str, masked: bool = True):
        """An index reshaped to the grid ``shape``; a masked array (invalid points masked) unless
        ``masked=False``."""
        values = self.index(name).reshape(self.shape)
        if not masked:
            return values
        return np.ma.MaskedArray(values, mask=~self.valid_mask(name).reshape(self.shape))

    def statistics(self, names=None) -> dict:
        """{name: :class:`IndexStatistics`} over the valid points of each index (float64 sums).

        Computed in blocks of 2^20 points (float64; 2^21 for float32), so that a map memory-mapped
        from a file is read piecewise; the mean is the sum of the blocks' float64 sums (for at most
        one block exactly ``values.mean()``)."""
        out = {}
        for name in (self.indices if names is None else names):
            v = self.index(name)
            group = self._group_mask(INDEX_INFO[name][0])
            count, total = 0, 0.0
            lo = hi = None                                 # (value, flat index)
            for s in _blocks(len(v), _block_rows(v)):
                block = _rows(v, s)
                idx = np.nonzero(group[s] & np.isfinite(block))[0]
                if not len(idx):
                    continue
                vals = block[idx].astype(np.float64)
                count, total = count + len(idx), total + vals.sum()
                i, j = int(np.argmin(vals)), int(np.argmax(vals))
                if lo is None or vals[i] < lo[0]:          # strict: the first minimum wins
                    lo = (float(vals[i]), s.start + int(idx[i]))
                if hi is None or vals[j] > hi[0]:
                    hi = (float(vals[j]), s.start + int(idx[j]))
            unit = self.unit(name)
            if not count:
                out[name] = IndexStatistics(name, unit, 0, math.nan, math.nan, math.nan, -1, -1)
                continue
            out[name] = IndexStatistics(name, unit, count, lo[0], float(total / count), hi[0],
                                        lo[1], hi[1])
        return out

    def nearest(self, point, valid_only: bool = True) -> int:
        """Flat index of the map point nearest to ``point`` (3,), among valid points by default."""
        p = np.asarray(point, dtype=float).reshape(3)
        d = np.empty(len(self))
        for s in _blocks(len(self), _block_rows(self.points)):
            d[s] = np.linalg.norm(_rows(self.points, s) - p, axis=1)
        if valid_only:
            if not self.valid.any():
                raise PkmstiffError("the map has no valid point")
            d = np.where(self.valid, d, np.inf)
        return int(np.argmin(d))

    # -- sub-maps -----------------------------------------------------------------------------------
    def subset(self, idx, *, shape=None, kind="points", axes=(), axis_names=(), plane=None):
        """A map of the points ``idx`` (flat indices or a boolean mask), unstructured by default."""
        idx = np.asarray(idx)
        if idx.dtype == bool:
            idx = np.nonzero(idx)[0]
        take = (lambda a: None if a is None else a[idx])
        rot = self.rotation if self.rotation.ndim == 1 else self.rotation[idx]
        return dataclasses.replace(
            self, points=self.points[idx], rotation=rot,
            shape=tuple(shape) if shape is not None else (len(idx),), kind=kind, axes=tuple(axes),
            axis_names=tuple(axis_names), plane=plane,
            evaluated=take(self.evaluated), reachable=take(self.reachable),
            singular=take(self.singular), rank=take(self.rank),
            loaded_converged=take(self.loaded_converged), stable=take(self.stable),
            indices={k: v[idx] for k, v in self.indices.items()},
            vectors={k: v[idx] for k, v in self.vectors.items()},
            matrices={k: v[idx] for k, v in self.matrices.items()})

    def slice_plane(self, plane=None) -> "StiffnessMap":
        """The plane layer of a box map nearest to ``plane`` (``"z=0"``; default: the middle layer
        normal to z), as a plane map; a plane map is returned as it is."""
        if self.kind == "plane" and plane is None:
            return self
        if self.kind != "box":
            raise PkmstiffError(f"a plane can be cut only from a box grid; this map is a {self.kind}")
        axis, value = parse_plane(plane) if plane is not None else ("z", None)
        k = _AXES.index(axis)
        coords = self.axes[k]
        layer = len(coords) // 2 if value is None else int(np.argmin(np.abs(coords - value)))
        flat = np.arange(len(self)).reshape(self.shape)
        idx = np.take(flat, layer, axis=k)
        keep = [i for i in range(3) if i != k]
        return self.subset(idx.ravel(), shape=idx.shape, kind="plane",
                           axes=[self.axes[i] for i in keep],
                           axis_names=[_AXES[i] for i in keep], plane=(axis, float(coords[layer])))

    # -- reports ------------------------------------------------------------------------------------
    def describe(self) -> str:
        """One line: the point set."""
        if self.kind == "box":
            rng = ", ".join(f"{a}: {ax[0]:g}..{ax[-1]:g}" for a, ax in zip(self.axis_names,
                                                                           self.axes))
            return f"{' x '.join(map(str, self.shape))} box grid ({rng}) {self.units['length']}"
        if self.kind == "plane":
            rng = ", ".join(f"{a}: {ax[0]:g}..{ax[-1]:g}" for a, ax in zip(self.axis_names,
                                                                           self.axes))
            return (f"{' x '.join(map(str, self.shape))} grid on the plane {self.plane[0]} = "
                    f"{self.plane[1]:g} ({rng}) {self.units['length']}")
        return f"{len(self)} points"

    def summary(self) -> str:
        """A text table: the point set, status counts, and min / mean / max of every index over its
        valid points."""
        lines = [f"{self.robot_name}: {self.describe()}, {self.elapsed:.3g} s"]
        if self.rotation.ndim == 1:
            lines[0] += f", rotation ({', '.join(f'{v:g}' for v in self.rotation)}) rad"
        if self.wrench is not None:
            L, F = self.units["length"], self.units["force"]
            lines.append(f"  wrench F = ({', '.join(f'{v:g}' for v in self.wrench[:3])}) {F}, "
                         f"M = ({', '.join(f'{v:g}' for v in self.wrench[3:])}) {F} {L}"
                         + (" (linear and loaded)" if self.loaded else " (linear)"))
        c = self.counts()
        parts = [f"{len(self)} points", f"{c['ok']} valid", f"{c['unreachable']} unreachable",
                 f"{c['singular']} singular"]
        if self.loaded:
            parts += [f"{c['loaded unstable']} loaded unstable",
                      f"{c['loaded failed']} loaded failed"]
        if c["not evaluated"]:
            parts.append(f"{c['not evaluated']} not evaluated (interrupted)")
        lines.append("  " + ", ".join(parts))
        stats = self.statistics()
        w = max([5] + [len(n) for n in stats])
        wu = max([4] + [len(s.unit) for s in stats.values()])
        lines.append(f"  {'index':{w}s}  {'unit':{wu}s}  {'valid':>8s}  {'min':>11s}  "
                     f"{'mean':>11s}  {'max':>11s}")
        for s in stats.values():
            lines.append(f"  {s.name:{w}s}  {s.unit:{wu}s}  {s.count:8d}  {s.min:11.4g}  "
                         f"{s.mean:11.4g}  {s.max:11.4g}")
        return "\n".join(lines)

    # -- files --------------------------------------------------------------------------------------
    def _meta(self) -> dict:
        return {
            "format": FORMAT,
            "robot": self.robot_name,
            "source": self.robot_source,
            "units": dict(self.units),
            "shape": list(self.shape),
            "kind": self.kind,
            "axes": [np.asarray(a).tolist() for a in self.axes],
            "axis_names": list(self.axis_names),
            "plane": None if self.plane is None else [self.plane[0], float(self.plane[1])],
            "rotation": self.rotation.tolist() if self.rotation.ndim == 1 else None,
            "wrench": None if self.wrench is None else self.wrench.tolist(),
            "loaded": bool(self.loaded),
            "elapsed": float(self.elapsed),
            "interrupted": bool(self.interrupted),
            "options": self.options,
            "indices": list(self.indices),
            "vectors": list(self.vectors),
            "matrices": list(self.matrices),
            "index_units": {k: self.unit(k) for k in self.indices},
        }

    def _arrays(self) -> dict:
        """The members of the ``.npz`` file, in their order."""
        arrays = {"points": self.points, "rotation": self.rotation, "evaluated": self.evaluated,
                  "reachable": self.reachable, "singular": self.singular, "rank": self.rank,
                  "meta": np.array(json.dumps(self._meta()))}
        if self.loaded:
            arrays["loaded_converged"] = self.loaded_converged
            arrays["stable"] = self.stable
        arrays.update({f"index/{k}": v for k, v in self.indices.items()})
        arrays.update({f"vector/{k}": v for k, v in self.vectors.items()})
        arrays.update({f"matrix/{k}": v for k, v in self.matrices.items()})
        return arrays

    def save(self, path) -> Path:
        """Write the map to a ``.npz`` file (numpy, no pickles, uncompressed): arrays ``points``,
        ``rotation``, the masks, ``rank``, ``index/<name>``, ``vector/<name>``, ``matrix/<name>``,
        and ``meta`` (a JSON string). Read it back with :func:`load_map`.

        A map whose arrays are memory-mapped from a file (a streamed map, ``load_map(...,
        mmap=True)``) is copied block by block, through a temporary file renamed onto ``path`` at
        the end, so that saving it (even onto the file it is mapped from) needs no more memory
        than a block."""
        path = Path(path)
        arrays = self._arrays()
        if any(isinstance(a, np.memmap) for a in arrays.values()):
            writer = _NpzWriter(path)
            try:
                for name, a in arrays.items():
                    writer.add(name, a)
                return writer.close()
            except BaseException:
                writer.abort()
                raise
        with open(path, "wb") as fh:
            np.savez(fh, **arrays)
        return path

    def _csv_columns(self, matrices: bool):
        """[(header, unit, getter(s, rows) -> column values, kind)] with kind 'f', 'i', 'p';
        ``rows(a)`` gives the rows ``s`` of array ``a`` (read once per block)."""
        L, F = self.units["length"], self.units["force"]
        cols = [("point", "", lambda s, rows: np.arange(s.start, s.stop), "i")]
        cols += [(a, L, (lambda s, rows, k=k: rows(self.points)[:, k]), "p")
                 for k, a in enumerate(_AXES)]
        if self.rotation.ndim == 2:
            cols += [(a, "rad", (lambda s, rows, k=k: rows(self.rotation)[:, k]), "p")
                     for k, a in enumerate(("rx", "ry", "rz"))]
        status = None

        def get_status(s, rows):
            nonlocal status
            if status is None:
                status = self.status
            return status[s]

        cols.append(("status", "", get_status, "i"))
        masks = ["evaluated", "reachable", "singular"] + (["loaded_converged", "stable"]
                                                          if self.loaded else [])
        cols += [(m, "", (lambda s, rows, m=m: getattr(self, m)[s]), "i") for m in masks]
        cols.append(("rank", "", lambda s, rows: self.rank[s], "i"))
        cols += [(k, self.unit(k), (lambda s, rows, k=k: rows(self.indices[k])), "f")
                 for k in self.indices]
        for k, v in self.vectors.items():
            _, comps, units = VECTOR_INFO[k]
            cols += [(f"{k}_{c}", u.format(L=L, F=F),
                      (lambda s, rows, k=k, j=j: rows(self.vectors[k])[:, j]), "f")
                     for j, (c, u) in enumerate(zip(comps, units))]
        if matrices:
            for k in self.matrices:
                cols += [(f"{k}_{i + 1}{j + 1}", "", (lambda s, rows, k=k, i=i, j=j:
                                                       rows(self.matrices[k])[:, i, j]), "f")
                         for i in range(6) for j in range(6)]
        return cols

    def to_csv(self, path, *, matrices: bool = False, block: int = 65536) -> Path:
        """Write one row per point to a CSV file.

        The first line is a comment ``# pkmstiff-map/1 {json metadata}`` (read CSVs with
        ``comment="#"``: ``pandas.read_csv(path, comment="#")``), the second the header, each column
        with its unit in brackets, e.g. ``c_tx [mm/N]``. Columns: ``point`` (flat index), ``x y z``
        (and ``rx ry rz`` for per-point rotations), ``status`` (code, :data:`STATUS`), the masks as
        0/1, ``rank``, the indices, the vectors' components, and, with ``matrices=True``, the kept
        6x6 matrices row by row (``compliance_11 ... compliance_66``). Undefined values are ``nan``.
        Floats are written with enough digits to read back exactly. Rows are written ``block`` at
        a time, reading each array's block once (from the file, for a memory-mapped map), so the
        memory needed does not grow with the number of points.
        """
        path = Path(path)
        cols = self._csv_columns(matrices)
        float32 = self.options.get("dtype") == "float32"
        ffmt = "%.9g" if float32 else "%.17g"
        fmts = {"i": "%d", "p": "%.17g", "f": ffmt}
        header = ",".join(f"{n} [{u}]" if u else n for n, u, _, _ in cols)
        meta = self._meta()
        meta["csv_matrices"] = bool(matrices)
        with open(path, "w", newline="") as fh:
            fh.write(f"# {FORMAT} {json.dumps(meta)}\n{header}\n")
            fmt = ",".join(fmts[k] for *_, k in cols)
            for s in _blocks(len(self), max(1, int(block))):
                cache = {}

                def rows(a, s=s, cache=cache):
                    if id(a) not in cache:
                        cache[id(a)] = _rows(a, s)
                    return cache[id(a)]

                data = np.column_stack([np.asarray(g(s, rows), dtype=np.float64)
                                        for _, _, g, _ in cols])
                np.savetxt(fh, data, fmt=fmt, delimiter=",")
        return path


def load_map(path, *, mmap: bool = False) -> StiffnessMap:
    """Read a map written by :meth:`StiffnessMap.save` or ``stiffness_map(..., out=path)``
    (``.npz``) or by :meth:`StiffnessMap.to_csv` (``.csv``; matrices only if it was written with
    ``matrices=True``).

    With ``mmap=True`` (``.npz`` only) the arrays with a point axis (points, per-point rotations,
    indices, vectors, matrices) are :class:`numpy.memmap` read-only views of the file instead of
    being read into memory; the masks and ``rank`` (a few bytes per point) are read. Statistics,
    summaries, CSV export and :meth:`StiffnessMap.save` then read the file in blocks, so a map far
    larger than the memory can be summarized and converted. The file must stay in place while the
    map is used (replacing it, e.g. by saving a map onto it, is safe: the old data stay mapped)."""
    path = Path(path)
    if not path.exists():
        raise PkmstiffError(f"{path}: map file not found")
    try:
        if path.suffix.lower() == ".npz":
            return _load_npz(path, mmap=mmap)
        if mmap:
            raise PkmstiffError(f"{path}: mmap=True needs a .npz map")
        return _load_csv(path)
    except PkmstiffError:
        raise
    except (ValueError, KeyError, OSError, json.JSONDecodeError, zipfile.BadZipFile) as exc:
        raise PkmstiffError(f"{path}: not a readable pkmstiff map: {exc}") from None


def _from_meta(meta, points, rotation, masks, rank, indices, vectors, matrices) -> StiffnessMap:
    if meta.get("format") != FORMAT:
        raise PkmstiffError(f"unknown map format {meta.get('format')!r} (expected {FORMAT})")
    loaded = bool(meta["loaded"])
    return StiffnessMap(
        points=points, rotation=rotation, shape=tuple(meta["shape"]), kind=meta["kind"],
        axes=tuple(np.array(a, dtype=float) for a in meta["axes"]),
        axis_names=tuple(meta["axis_names"]),
        plane=None if meta["plane"] is None else (meta["plane"][0], float(meta["plane"][1])),
        evaluated=masks["evaluated"], reachable=masks["reachable"], singular=masks["singular"],
        rank=rank, indices=indices, vectors=vectors, matrices=matrices,
        wrench=None if meta["wrench"] is None else np.array(meta["wrench"], dtype=float),
        loaded=loaded, loaded_converged=masks.get("loaded_converged"), stable=masks.get("stable"),
        robot_name=meta["robot"], robot_source=meta["source"], units=meta["units"],
        elapsed=meta["elapsed"], interrupted=meta["interrupted"], options=meta["options"])


def _load_npz(path, mmap: bool = False) -> StiffnessMap:
    if mmap:
        return _from_npz_arrays(_map_npz(path))
    with np.load(path, allow_pickle=False) as z:
        return _from_npz_arrays(z)


def _from_npz_arrays(z) -> StiffnessMap:
    """The map from the members of a ``.npz`` (an open NpzFile or a dict of arrays)."""
    meta = json.loads(str(z["meta"]))
    masks = {k: z[k] for k in ("evaluated", "reachable", "singular", "loaded_converged",
                               "stable") if k in z}
    return _from_meta(meta, z["points"], z["rotation"], masks, z["rank"],
                      {k: z[f"index/{k}"] for k in meta["indices"]},
                      {k: z[f"vector/{k}"] for k in meta["vectors"]},
                      {k: z[f"matrix/{k}"] for k in meta["matrices"]})


def _load_csv(path) -> StiffnessMap:
    with open(path) as fh:
        first = fh.readline()
        header = fh.readline()
        if not first.startswith(f"# {FORMAT} "):
            raise PkmstiffError(f"{path}: not a map CSV (no '# {FORMAT}' first line)")
        meta = json.loads(first[len(f"# {FORMAT} "):])
        names = [h.split(" [")[0] for h in header.strip().split(",")]
        data = np.loadtxt(fh, delimiter=",", ndmin=2)
    col = {n: data[:, i] for i, n in enumerate(names)}
    dtype = np.float32 if meta["options"].get("dtype") == "float32" else np.float64
    points = np.column_stack([col[a] for a in _AXES])
    rotation = (np.column_stack([col[a] for a in ("rx", "ry", "rz")]) if meta["rotation"] is None
                else np.array(meta["rotation"], dtype=float))
    masks = {m: col[m].astype(bool) for m in ("evaluated", "reachable", "singular",
                                              "loaded_converged", "stable") if m in col}
    indices = {k: col[k].astype(dtype) for k in meta["indices"]}
    vectors = {k: np.column_stack([col[f"{k}_{c}"] for c in VECTOR_INFO[k][1]]).astype(dtype)
               for k in meta["vectors"]}
    matrices = {}
    if meta.get("csv_matrices"):
        matrices = {k: np.stack([col[f"{k}_{i + 1}{j + 1}"] for i in range(6) for j in range(6)],
                                axis=1).reshape(-1, 6, 6).astype(dtype) for k in meta["matrices"]}
    return _from_meta(meta, points, rotation, masks, col["rank"].astype(np.int8), indices,
                      vectors, matrices)


def index_unit(name: str, units: dict) -> str:
    """Unit of index ``name`` (:data:`INDEX_INFO`) for the robot units ``units``, e.g. ``"mm/N"``
    for ``{"length": "mm", "force": "N"}`` (a missing unit reads ``length`` or ``force``)."""
    if name not in INDEX_INFO:
        raise PkmstiffError(f"unknown index {name!r}")
    return INDEX_INFO[name][1].format(L=units.get("length", "length"),
                                      F=units.get("force", "force"))


def index_ratio(a: StiffnessMap, b: StiffnessMap, name: str) -> np.ndarray:
    """(N,) ratio a / b of an index of two maps over the same points; NaN where either is invalid."""
    if a.points.shape != b.points.shape or not all(
            np.array_equal(_rows(a.points, s), _rows(b.points, s))
            for s in _blocks(len(a), _block_rows(a.points))):
        raise PkmstiffError("the two maps are not over the same points")
    ia, ib = a.index(name), b.index(name)
    valid = a.valid_mask(name) & b.valid_mask(name)
    out = np.full(len(a), np.nan)
    for s in _blocks(len(a), _block_rows(ia)):
        va, vb = _rows(ia, s).astype(np.float64), _rows(ib, s).astype(np.float64)
        m = valid[s] & (vb != 0)
        out[s][m] = va[m] / vb[m]
    return out


# == .npz files written and read block by block ====================================================
#: bytes per block when map arrays are read or written piecewise (statistics, CSV, saving a
#: file-backed map, the fill of an interrupted streamed run): 8 MiB, so 2^20 float64 index values
_BLOCK_BYTES = 1 << 23

_ZIP64_LIMIT = 0xFFFFFFFF
_LOCAL_HEADER = struct.Struct("<IHHHHHIIIHH")           # zip local file header, 30 bytes
_CENTRAL_HEADER = struct.Struct("<IHHHHHHIIIHHHHHII")   # zip central directory header, 46 bytes
_ALIGN = 64                                             # member data offsets in a written .npz


def _block_rows(a) -> int:
    """Rows of the (N, ...) array ``a`` in one block of about :data:`_BLOCK_BYTES`."""
    row = a.dtype.itemsize * (int(np.prod(a.shape[1:])) if a.ndim > 1 else 1)
    return max(1, _BLOCK_BYTES // max(1, row))


def _blocks(n: int, rows: int):
    """Consecutive slices of at most ``rows`` rows covering range(n)."""
    for start in range(0, n, rows):
        yield slice(start, min(n, start + rows))


def _file_backed(a) -> bool:
    """``a`` is a whole C-order array memory-mapped read-only from a file (not a view of one, nor a
    writable or copy-on-write mapping, whose pages must not be dropped)."""
    return (isinstance(a, np.memmap) and isinstance(a.base, mmap.mmap) and a.mode == "r"
            and a.flags.c_contiguous)


def _rows(a, s: slice):
    """``a[s]`` for a slice of rows, as a copy where ``a`` is memory-mapped from a file
    (:func:`load_map` with ``mmap=True``, a map streamed to disk): pages touched through a mapping
    stay resident in the process (and count in its RSS) while the mapping lives, so after copying
    the rows their pages (and the neighbours the kernel maps along on a fault) are released again
    (``madvise(MADV_DONTNEED)``: for a read-only file mapping, the data stay in the file and the
    page cache). Reading through the mapping, not the file's name, keeps this right when the file
    has been replaced since."""
    if not _file_backed(a) or a.ndim == 0 or not hasattr(mmap, "MADV_DONTNEED"):
        return a[s]
    view = a[s]
    out = np.array(view)
    mm = a.base
    base = np.frombuffer(mm, dtype=np.uint8, count=1).ctypes.data   # the mapping's address
    start = view.ctypes.data
    lo = max(base, start & ~0xFFFF)                      # whole 64 KiB fault-around windows
    hi = min(base + len(mm), (start + out.nbytes + 0xFFFF) & ~0xFFFF)
    if hi > lo:
        mm.madvise(mmap.MADV_DONTNEED, lo - base, hi - lo)
    return out


def _npy_header(dtype, shape) -> bytes:
    """The ``.npy`` header (format 1.0 as :func:`numpy.save` writes it) of a C-order array."""
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": np.lib.format.dtype_to_descr(dtype),
                                               "fortran_order": False, "shape": tuple(shape)})
    return buf.getvalue()


def _pwrite(fd: int, data, offset: int) -> None:
    """Write all of ``data`` at ``offset`` of the file ``fd``."""
    view = memoryview(data).cast("B")
    while len(view):
        if hasattr(os, "pwrite"):
            n = os.pwrite(fd, view, offset)
        else:                                            # Windows
            os.lseek(fd, offset, os.SEEK_SET)
            n = os.write(fd, view)
        view, offset = view[n:], offset + n


class _Member:
    """One array of an :class:`_NpzWriter`: where it lies in the file, and ``state`` = (rows
    written, CRC-32 of the member so far), replaced as one tuple so that an interrupt never leaves
    the two inconsistent."""

    __slots__ = ("name", "dtype", "shape", "rows", "row_bytes", "size", "header_offset",
                 "data_offset", "state")

    def __init__(self, name, dtype, shape, header_offset, data_offset, header):
        self.name, self.dtype, self.shape = name, dtype, shape
        self.rows = shape[0] if shape else 1
        self.row_bytes = dtype.itemsize * (int(np.prod(shape[1:])) if len(shape) > 1 else 1)
        self.size = len(header) + self.rows * self.row_bytes
        self.header_offset, self.data_offset = header_offset, data_offset
        self.state = (0, zlib.crc32(header))


class _NpzWriter:
    """An uncompressed zip64 ``.npz``, as :func:`numpy.savez` writes it, built in place.

    Every member is laid out when it is reserved (its size follows from dtype and shape), so the
    members' data can be written in any interleaving, each in row order: a streamed map appends each
    chunk's rows to every result array. :meth:`close` writes the CRCs and the central directory.
    The file is built under a temporary name next to ``path`` (``.NAME.XXXX.part``) and renamed onto
    ``path`` by :meth:`close`, so ``path`` only ever holds a complete file (an existing one stays
    until then, and maps memory-mapped from it stay readable); :meth:`abort` removes it. Member data
    start on 64-byte boundaries of the file (a padding extra field in the local header), so arrays
    memory-mapped from it are aligned.
    """

    def __init__(self, path):
        self.path = Path(path)
        if self.path.is_dir():
            raise PkmstiffError(f"cannot write map {self.path}: it is a directory")
        if self.path.exists() and not os.access(self.path, os.W_OK):
            raise PkmstiffError(f"cannot write map {self.path}: permission denied")
        self.tmp = self.path.with_name(f".{self.path.name}.{secrets.token_hex(4)}.part")
        try:
            self.fd = os.open(self.tmp, os.O_RDWR | os.O_CREAT | os.O_EXCL
                              | getattr(os, "O_BINARY", 0), 0o666)
        except OSError as exc:
            raise PkmstiffError(f"cannot write map {self.path}: {exc.strerror or exc}") from None
        self.members: dict[str, _Member] = {}
        self.end = 0
        t = time.localtime()
        self._dostime = (t.tm_hour << 11) | (t.tm_min << 5) | (t.tm_sec // 2)
        self._dosdate = ((t.tm_year - 1980) << 9) | (t.tm_mon << 5) | t.tm_mday

    def reserve(self, name: str, dtype, shape) -> _Member:
        """Lay out member ``name`` (``name.npy`` in the zip) of the given dtype and shape at the end
        of the file; writes its local header and ``.npy`` header."""
        dtype, shape = np.dtype(dtype), tuple(int(n) for n in shape)
        header = _npy_header(dtype, shape)
        fname = f"{name}.npy".encode("ascii")
        size = len(header) + (shape[0] if shape else 1) * dtype.itemsize * int(np.prod(shape[1:]))
        zip64 = struct.pack("<HHQQ", 0x0001, 16, size, size)
        before = self.end + _LOCAL_HEADER.size + len(fname) + len(zip64) + 4
        pad = (-before) % _ALIGN
        extra = zip64 + struct.pack("<HH", 0xA11E, pad) + b"\0" * pad   # alignment padding
        local = _LOCAL_HEADER.pack(0x04034B50, 45, 0, 0, self._dostime, self._dosdate, 0,
                                   _ZIP64_LIMIT, _ZIP64_LIMIT, len(fname), len(extra))
        data_start = self.end + len(local) + len(fname) + len(extra)
        _pwrite(self.fd, local + fname + extra + header, self.end)
        m = _Member(name, dtype, shape, self.end, data_start + len(header), header)
        self.members[name] = m
        self.end = data_start + m.size
        return m

    def append(self, m: _Member, block) -> None:
        """Write the next ``len(block)`` rows of member ``m`` (any array castable to its dtype with
        the member's row shape; a 0-d member takes its one value)."""
        rows, crc = m.state
        data = np.ascontiguousarray(block, dtype=m.dtype).reshape(-1)
        n = data.size * m.dtype.itemsize // m.row_bytes if m.row_bytes else 0
        if rows + n > m.rows:
            raise PkmstiffError(f"internal error: {m.name}: {rows + n} rows written of {m.rows}")
        buf = data.view(np.uint8)
        _pwrite(self.fd, buf, m.data_offset + rows * m.row_bytes)
        m.state = (rows + n, zlib.crc32(buf, crc))

    def fill(self, m: _Member, value) -> None:
        """Write ``value`` into the rows of member ``m`` not written yet."""
        todo = m.rows - m.state[0]
        if todo <= 0:
            return
        step = max(1, min(todo, _BLOCK_BYTES // max(1, m.row_bytes)))
        block = np.full((step,) + m.shape[1:], value, dtype=m.dtype)
        while todo > 0:
            k = min(step, todo)
            self.append(m, block[:k])
            todo -= k

    def add(self, name: str, a) -> _Member:
        """Reserve and write a whole array, block by block (read from its file if memory-mapped)."""
        a = np.asanyarray(a)
        m = self.reserve(name, a.dtype, a.shape)
        if a.ndim == 0:
            self.append(m, a)
        else:
            for s in _blocks(len(a), _block_rows(a)):
                self.append(m, _rows(a, s))
        return m

    def close(self) -> Path:
        """Write the CRCs and the central directory, and rename the file onto ``path``."""
        central = []
        for m in self.members.values():
            rows, crc = m.state
            if rows != m.rows:
                raise PkmstiffError(f"internal error: {m.name}: {rows} rows written of {m.rows}")
            _pwrite(self.fd, struct.pack("<I", crc), m.header_offset + 14)
            fname = f"{m.name}.npy".encode("ascii")
            extra = struct.pack("<HHQQQ", 0x0001, 24, m.size, m.size, m.header_offset)
            central.append(_CENTRAL_HEADER.pack(
                0x02014B50, (3 << 8) | 45, 45, 0, 0, self._dostime, self._dosdate, crc,
                _ZIP64_LIMIT, _ZIP64_LIMIT, len(fname), len(extra), 0, 0, 0, 0o600 << 16,
                _ZIP64_LIMIT) + fname + extra)
        directory = b"".join(central)
        n, at = len(central), self.end
        end64 = at + len(directory)
        tail = (struct.pack("<IQHHIIQQQQ", 0x06064B50, 44, (3 << 8) | 45, 45, 0, 0, n, n,
                            len(directory), at)
                + struct.pack("<IIQI", 0x07064B50, 0, end64, 1)
                + struct.pack("<IHHHHIIH", 0x06054B50, 0, 0, min(n, 0xFFFF), min(n, 0xFFFF),
                              min(len(directory), _ZIP64_LIMIT), min(at, _ZIP64_LIMIT), 0))
        _pwrite(self.fd, directory + tail, at)
        os.ftruncate(self.fd, end64 + len(tail))
        os.close(self.fd)
        self.fd = None
        os.replace(self.tmp, self.path)
        return self.path

    def abort(self) -> None:
        """Close and remove the temporary file (``path`` is left as it was)."""
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None
        try:
            os.unlink(self.tmp)
        except FileNotFoundError:
            pass


_SMALL_MEMBERS = ("evaluated", "reachable", "singular", "rank", "loaded_converged", "stable", "meta")


def _map_npz(path, skip=()) -> dict:
    """The arrays of an uncompressed ``.npz`` but those named in ``skip``: the masks, ``rank``,
    ``meta`` and a constant ``rotation`` (3,) read into memory, the others (points, per-point
    rotations, indices, vectors, matrices) memory-mapped read-only from the file."""
    path = Path(path)
    out = {}
    with zipfile.ZipFile(path) as zf, open(path, "rb") as fh:
        for info in zf.infolist():
            name = info.filename[:-4]
            if not info.filename.endswith(".npy") or name in skip:
                continue
            if info.compress_type != zipfile.ZIP_STORED:
                raise PkmstiffError(f"{path}: member {info.filename} is compressed; memory "
                                    "mapping needs an uncompressed .npz (as StiffnessMap.save and "
                                    "stiffness_map(out=...) write)")
            fh.seek(info.header_offset)
            fields = _LOCAL_HEADER.unpack(fh.read(_LOCAL_HEADER.size))
            fh.seek(info.header_offset + _LOCAL_HEADER.size + fields[-2] + fields[-1])
            version = np.lib.format.read_magic(fh)
            if version == (1, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
            elif version == (2, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
            else:
                raise PkmstiffError(f"{path}: member {info.filename}: unsupported .npy format "
                                    f"{version}")
            if dtype.hasobject:
                raise PkmstiffError(f"{path}: member {info.filename} holds Python objects")
            if (name in _SMALL_MEMBERS or (name == "rotation" and len(shape) < 2) or 0 in shape
                    or not shape):
                with zf.open(info) as member:
                    out[name] = np.lib.format.read_array(member, allow_pickle=False)
            else:
                out[name] = np.memmap(path, dtype=dtype, mode="r", offset=fh.tell(), shape=shape,
                                      order="F" if fortran else "C")
    return out


# == evaluation ====================================================================================
def _top_eigvector(A):
    """Unit eigenvector (n, 3) of the largest eigenvalue of symmetric (n, 3, 3) matrices, its
    largest component made positive."""
    vec = np.linalg.eigh(A)[1][:, :, -1]
    k = np.argmax(np.abs(vec), axis=1)
    sign = np.where(vec[np.arange(len(vec)), k] < 0, -1.0, 1.0)
    return vec * sign[:, None]


def _eigvalsh_sym(A):
    """Ascending eigenvalues (n, 3) of the symmetric part of (n, 3, 3) matrices."""
    return np.linalg.eigvalsh(0.5 * (A + np.swapaxes(A, 1, 2)))


def _unloaded_indices(C, K, names):
    """Index values from compliance C and stiffness K (n, 6, 6) at regular postures: the indices of
    group "unloaded" (the optional ones only if in ``names``), and the direction of ``c_tran_max``
    (n, 3).

    Eigenvalues are those of ``numpy.linalg.eigvalsh`` (``eigh`` agrees to round-off, not bit for
    bit): a design study's result files hold these bits."""
    out = {}
    for i, name in enumerate(("c_tx", "c_ty", "c_tz", "c_rx", "c_ry", "c_rz")):
        out[name] = C[:, i, i]
    out["c_tran_max"] = np.linalg.eigvalsh(C[:, :3, :3])[:, -1]
    direction = _top_eigvector(C[:, :3, :3])
    out["c_rot_max"] = np.linalg.eigvalsh(C[:, 3:, 3:])[:, -1]
    kw = _eigvalsh_sym(K[:, :3, :3])
    out["k_tran_min"] = kw[:, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        out["k_tran_cond"] = np.where(kw[:, 0] > 0, kw[:, -1] / kw[:, 0], np.inf)
    if "k_rot_min" in names:
        out["k_rot_min"] = _eigvalsh_sym(K[:, 3:, 3:])[:, 0]
    return out, direction


def _check_extra_indices(extra, wrench) -> tuple:
    extra = tuple(dict.fromkeys(extra or ()))
    for k in extra:
        if k not in OPTIONAL_INDICES:
            raise PkmstiffError(f"{k!r} is not an index computed on request; choose from "
                                f"{', '.join(OPTIONAL_INDICES)} (the others are always computed)")
        if INDEX_INFO[k][0] == "wrench" and wrench is None:
            raise PkmstiffError(f"index {k!r} needs a wrench")
    return extra


def _index_names(wrench, loaded, extra=()):
    """Names of the indices and vectors a map with these options keeps, in table order: those of
    the groups the options enable, less the optional indices not in ``extra``."""
    def enabled(g):
        return (g == "unloaded" or (g == "wrench" and wrench is not None)
                or (g == "loaded" and loaded))

    names = [k for k, (g, _, _) in INDEX_INFO.items()
             if enabled(g) and (k not in OPTIONAL_INDICES or k in extra)]
    vectors = [k for k, (g, _, _) in VECTOR_INFO.items() if enabled(g)]
    return names, vectors


def storage_per_point(*, wrench: bool = False, loaded: bool = False,
                      matrices=("compliance", "stiffness"), dtype="float64",
                      per_point_rotation: bool = False, extra_indices=()) -> int:
    """Bytes a :class:`StiffnessMap` keeps per point (points, masks, rank, indices, vectors and
    matrices), for the options of :func:`stiffness_map`; the evaluation itself needs in addition a
    working memory proportional to ``chunk`` (not to the number of points)."""
    item = np.dtype(dtype).itemsize
    names, vectors = _index_names(np.zeros(6) if (wrench or loaded) else None, loaded,
                                  tuple(extra_indices))
    n = 24 + (24 if per_point_rotation else 0) + 3 + 1 + (2 if loaded else 0)
    n += item * (len(names) + sum(len(VECTOR_INFO[k][1]) for k in vectors) + 36 * len(matrices))
    return int(n)


def work_per_point(robot=None, *, loaded: bool = False) -> int:
    """Working memory of a map's evaluation per point of a chunk, bytes (an upper estimate).

    ``1 kB x (8 + the robot's passive and spring variables)``, four times that in loaded mode:
    measured with ``tracemalloc`` (numpy backend, chunks of 64 and 256) the four shipped examples
    need 7.7-17 kB unloaded and 19-58 kB loaded per point (variables 24-54), the formula gives
    33-63 kB and 130-250 kB, so it bounds them with a margin of 2-8x for robots unlike those.
    Without a robot, 64 variables are assumed.
    """
    n_vars = 64 if robot is None else sum(int(c.n_vars) for c in robot.chains)
    return 1024 * (8 + n_vars) * (4 if loaded else 1)


def map_resources(n_points: int, *, robot=None, chunk: int = DEFAULT_CHUNK, wrench: bool = False,
                  loaded: bool = False, matrices=("compliance", "stiffness"), dtype="float64",
                  per_point_rotation: bool = False, extra_indices=(), out: bool = False,
                  points_allocated: bool = True, copies: int = 1) -> dict:
    """Memory and disk a :func:`stiffness_map` of ``n_points`` points needs, bytes.

    Returns ``{"memory": ..., "disk": ..., "results": ..., "work": ...}``: without ``out`` the
    memory is the kept results (``n_points * storage_per_point(...)``) plus the working memory of
    one chunk (:func:`work_per_point` x min(chunk, n_points)); with ``out`` (streamed) it is the
    chunk's work, the masks (4 B per point, 6 loaded), an 8 MiB block buffer and, if not yet
    allocated (``points_allocated=False``), the points (24 B per point, 48 with per-point
    rotations), and ``disk`` is the whole file (about ``n_points * storage_per_point(...)``).
    ``copies`` maps over the same points (``pkmstiff map --compare``) multiply the results, the
    masks and the disk, not the points.
    """
    n = int(n_points)
    per = storage_per_point(wrench=wrench, loaded=loaded, matrices=matrices, dtype=dtype,
                            per_point_rotation=per_point_rotation, extra_indices=extra_indices)
    point_bytes = 24 + (24 if per_point_rotation else 0)
    work = work_per_point(robot, loaded=loaded) * min(int(chunk), max(n, 1))
    results = n * per * copies
    if out:
        memory = work + n * (6 if loaded else 4) * copies + _BLOCK_BYTES
        if not points_allocated:
            memory += n * point_bytes
        disk = results + copies * (1 << 20)
    else:
        memory = work + results - n * point_bytes * (copies if points_allocated else copies - 1)
        disk = 0
    return {"memory": int(memory), "disk": int(disk), "results": int(results), "work": int(work)}


def check_map_resources(n_points: int, *, out=None, what: str = "the map", **options) -> dict:
    """:func:`map_resources`, refused with a :class:`~pkmstiff.errors.ResourceLimitError` when the
    memory exceeds what is available (:func:`pkmstiff._util.checks.available_memory`) or, with ``out``
    (a path), the file exceeds the free space of its directory, or the point count exceeds
    :data:`MAX_POINTS`. The message gives the estimates and how to make the map smaller."""
    n = int(n_points)
    if n > MAX_POINTS:
        raise ResourceLimitError(f"{what} has {n:.3g} points, more than a map can index "
                                 f"({MAX_POINTS:.3g}); use fewer points", estimate=n)
    need = map_resources(n, out=out is not None, **options)
    free = available_memory()
    if free is not None and need["memory"] > free:
        chunk = min(int(options.get("chunk", DEFAULT_CHUNK)), max(n, 1))
        how = ["use fewer points"]
        if out is None:
            how += ["stream it to disk (out='map.npz', pkmstiff map -o OUT.npz)",
                    "keep fewer matrices (matrices=(), --store indices)",
                    "store float32 (--float32)"]
        if need["work"] > free / 4:
            how.append("evaluate fewer points at once (chunk, --chunk)")
        kept = (f"results {format_bytes(need['results'])}" if out is None else
                f"positions and masks {format_bytes(need['memory'] - need['work'])}")
        raise ResourceLimitError(
            f"{what} of {n:,} points needs about {format_bytes(need['memory'])} of memory ({kept}, "
            f"working memory {format_bytes(need['work'])} for chunks of {chunk:,} points) and "
            f"{format_bytes(free)} is available: "
            + (how[0] if len(how) == 1 else ", ".join(how[:-1]) + " or " + how[-1]),
            estimate=need["memory"])
    if out is not None:
        folder = Path(out).parent
        try:
            disk_free = shutil.disk_usage(folder if str(folder) else ".").free
        except OSError:
            disk_free = None              # a missing folder is reported by the writer
        if disk_free is not None and need["disk"] > disk_free:
            raise ResourceLimitError(
                f"cannot write map {out}: {what} of {n:,} points needs {need['disk'] / 1e9:.3g} GB "
                f"and {folder.resolve()} has {disk_free / 1e9:.3g} GB free; use fewer points, "
                "keep fewer matrices "
                "(matrices=(), --store indices), store float32 (--float32), or write elsewhere",
                estimate=need["disk"])
    return need

def _loaded_batch(robot, posture, idx, wrench, options):
    """Loaded mode at the sub-posture idx; splits the batch on a convergence failure so that one
    hard point does not fail its neighbours. Returns {flat index: (converged, LoadedResult, row)}."""
    from .loaded import solve_loaded

    sub = posture.select(idx)
    try:
        res = solve_loaded(robot, sub, wrench=wrench, on_unstable="mark", **options)
    except (ConvergenceError, np.linalg.LinAlgError):
        if len(idx) == 1:
            return [(int(idx[0]), None, 0)]
        half = len(idx) // 2
        return (_loaded_batch(robot, posture, idx[:half], wrench, options)
                + _loaded_batch(robot, posture, idx[half:], wrench, options))
    return [(int(i), res, j) for j, i in enumerate(idx)]


def _loaded_compliance(res):
    """Compliance of a LoadedResult per posture: (n, 6, 6), NaN where K^F is singular."""
    from .errors import SingularStiffnessError

    try:
        return np.asarray(res.compliance).reshape(-1, 6, 6)
    except SingularStiffnessError as exc:
        bad = np.zeros(len(res.stiffness), dtype=bool)
        bad[np.asarray(exc.indices)] = True
        out = np.full((len(bad), 6, 6), np.nan)
        if (~bad).any():
            sub = dataclasses.replace(
                res, stiffness=res.stiffness[~bad], batch_shape=(int((~bad).sum()),),
                serial_compliance=None if res.serial_compliance is None
                else res.serial_compliance[~bad])
            out[~bad] = np.asarray(sub.compliance).reshape(-1, 6, 6)
        return out


def _evaluate_chunk(robot, pts, rot, wrench, loaded, ik_options, loaded_options, keep, extra=()):
    """Everything at the n points of one chunk, float64; values NaN where undefined."""
    from .posture import solve_posture
    from .stiffness import manipulator_stiffness

    n = len(pts)
    pad = np.repeat(np.arange(n), 2) if n == 1 else np.arange(n)
    posture = solve_posture(robot, pts[pad], rot[pad], rotation_form="rotvec", on_unreachable="mark",
                            **ik_options)
    reachable = np.array(posture.reachable[:n], dtype=bool)
    r = {"reachable": reachable, "singular": np.zeros(n, dtype=bool),
         "rank": np.full(n, -1, dtype=np.int8), "indices": {}, "vectors": {}, "matrices": {}}
    for name in keep:
        r["matrices"][name] = np.full((n, 6, 6), np.nan)
    ok = np.nonzero(reachable)[0]
    names, vectors = _index_names(wrench, loaded, extra)
    for k in names:
        r["indices"][k] = np.full(n, np.nan)
    for k in vectors:
        r["vectors"][k] = np.full((n, len(VECTOR_INFO[k][1])), np.nan)
    if len(ok) == 0:
        if loaded:
            r["loaded_converged"] = np.zeros(n, dtype=bool)
            r["stable"] = np.zeros(n, dtype=bool)
        return r
    sub = posture.select(ok)
    st = manipulator_stiffness(robot, sub, chunk=len(sub))
    m = len(ok)
    K = st.stiffness[:m]
    C = st.compliance_masked().filled(np.nan)[:m]
    singular = np.asarray(st.singular[:m], dtype=bool)
    r["singular"][ok] = singular
    r["rank"][ok] = st.rank[:m]
    if "stiffness" in keep:
        r["matrices"]["stiffness"][ok] = K
    reg = ok[~singular]
    if len(reg):
        Cr, Kr = C[~singular], K[~singular]
        if "compliance" in keep:
            r["matrices"]["compliance"][reg] = Cr
        vals, direction = _unloaded_indices(Cr, Kr, names)
        for k, v in vals.items():
            r["indices"][k][reg] = v
        r["vectors"]["c_tran_max_dir"][reg] = direction
        if wrench is not None:
            d = Cr @ wrench
            r["vectors"]["deflection"][reg] = d
            for j, c in enumerate(VECTOR_INFO["deflection"][1]):
                if f"defl_{c}" in r["indices"]:
                    r["indices"][f"defl_{c}"][reg] = d[:, j]
            r["indices"]["defl_t"][reg] = np.linalg.norm(d[:, :3], axis=1)
            r["indices"]["defl_r"][reg] = np.linalg.norm(d[:, 3:], axis=1)
    if loaded:
        conv = np.zeros(n, dtype=bool)
        stable = np.zeros(n, dtype=bool)
        if len(reg):
            parts = _loaded_batch(robot, posture, reg, wrench, loaded_options)
            groups = {}
            for i, res, j in parts:
                groups.setdefault(id(res), (res, []))[1].append((i, j))
            for res, members in groups.values():
                pi = np.array([i for i, _ in members])
                if res is None:
                    continue
                rows = np.array([j for _, j in members])
                conv[pi] = True
                stable[pi] = np.asarray(res.stable)[rows]
                disp = np.asarray(res.displacement)[rows]
                KL = np.asarray(res.stiffness)[rows]
                CL = _loaded_compliance(res)[rows]
                r["vectors"]["loaded_displacement"][pi] = disp
                r["indices"]["loaded_defl_t"][pi] = np.linalg.norm(disp[:, :3], axis=1)
                r["indices"]["loaded_defl_r"][pi] = np.linalg.norm(disp[:, 3:], axis=1)
                for q, name in enumerate(("tx", "ty", "tz", "rx", "ry", "rz")):
                    r["indices"][f"loaded_c_{name}"][pi] = CL[:, q, q]
                r["indices"]["loaded_min_eig"][pi] = np.asarray(res.min_eigenvalue)[rows]
                if "loaded_stiffness" in keep:
                    r["matrices"]["loaded_stiffness"][pi] = KL
                if "loaded_compliance" in keep:
                    r["matrices"]["loaded_compliance"][pi] = CL
        r["loaded_converged"] = conv
        r["stable"] = stable
    return r


class _InMemory:
    """The result arrays of :func:`stiffness_map` held in memory: {group: {name: (N, ...)}}, NaN
    until a chunk is put."""

    def __init__(self, n, layout, dtype):
        self.arrays = {group: {k: np.full((n,) + shape, np.nan, dtype=dtype)
                               for k, shape in members.items()}
                       for group, members in layout.items()}

    def put(self, s, r):
        for group, arrays in self.arrays.items():
            for k, a in arrays.items():
                a[s] = r[group][k]

    def discard(self, s):
        for arrays in self.arrays.values():
            for a in arrays.values():
                a[s] = np.nan

    def abort(self):
        pass


class _Streamed:
    """The result arrays of :func:`stiffness_map` streamed to an ``.npz`` file: each chunk's rows
    are appended to every result member as the chunk is done; :meth:`finish` fills the rows not
    evaluated with NaN, writes points, masks and meta, and returns the map memory-mapped from the
    file. Member order: points, rotation, the masks, rank, (loaded masks), index/, vector/, matrix/,
    meta (last: its size is known only at the end)."""

    _PREFIX = {"indices": "index", "vectors": "vector", "matrices": "matrix"}

    def __init__(self, path, fixed, layout, dtype):
        self.path = Path(path)
        self.writer = _NpzWriter(self.path)
        try:
            self.fixed = {k: self.writer.reserve(k, dt, shape) for k, (dt, shape) in fixed.items()}
            n = fixed["points"][1][0]
            self.members = {group: {k: self.writer.reserve(f"{self._PREFIX[group]}/{k}", dtype,
                                                           (n,) + shape)
                                    for k, shape in members.items()}
                            for group, members in layout.items()}
            self._streamed = [m for members in self.members.values() for m in members.values()]
            need = self.writer.end + (1 << 20)
            free = shutil.disk_usage(self.path.parent).free
            if need > free:
                raise ResourceLimitError(
                    f"cannot write map {self.path}: it needs {need / 1e9:.3g} GB and "
                    f"{self.path.parent.resolve()} has {free / 1e9:.3g} GB free; keep fewer "
                    "matrices (matrices=(), --store indices), store float32, or write elsewhere",
                    estimate=need)
        except BaseException:
            self.writer.abort()
            raise
        self._snapshot = (0, [m.state for m in self._streamed])

    def _io(self, action, *args):
        try:
            action(*args)
        except OSError as exc:
            raise PkmstiffError(f"cannot write map {self.path}: {exc.strerror or exc}") from None

    def put(self, s, r):
        self._snapshot = (s.start, [m.state for m in self._streamed])
        for group, members in self.members.items():
            for k, m in members.items():
                self._io(self.writer.append, m, r[group][k])

    def discard(self, s):
        """Forget rows from ``s.start`` on (the chunk in progress at an interrupt); they are
        overwritten by the fill of :meth:`finish`."""
        start, states = self._snapshot
        for m, state in zip(self._streamed, states):
            if m.state[0] > s.start:          # written past the chunk's start: back to before it
                assert start == s.start
                m.state = state

    def finish(self, shell: StiffnessMap) -> StiffnessMap:
        """Complete the file from ``shell`` (the map's masks, points and metadata; its index,
        vector and matrix values are not used) and return the map: ``shell`` with its points and
        results memory-mapped from the file (what ``load_map(path, mmap=True)`` gives, keeping the
        masks already in memory)."""
        try:
            for m in self._streamed:
                self._io(self.writer.fill, m, np.nan)
            arrays = shell._arrays()
            for k, m in self.fixed.items():
                a = arrays[k]
                for s in _blocks(len(a), _block_rows(a)):
                    self._io(self.writer.append, m, _rows(a, s))
            self._io(self.writer.add, "meta", arrays["meta"])
            self._io(self.writer.close)
        except BaseException:
            self.writer.abort()
            raise
        z = _map_npz(self.path, skip=_SMALL_MEMBERS)
        return dataclasses.replace(
            shell, points=z["points"], rotation=z["rotation"],
            **{group: {k: z[f"{self._PREFIX[group]}/{k}"] for k in members}
               for group, members in self.members.items()})

    def abort(self):
        self.writer.abort()


def stiffness_map(robot, points, *, rotation=None, wrench=None, loaded=False,
                  chunk: int = DEFAULT_CHUNK, progress=None, matrices=("compliance", "stiffness"),
                  dtype="float64", ik_options=None, loaded_options=None,
                  on_interrupt: str = "return", out=None, extra_indices=()) -> StiffnessMap:
    """Evaluate the stiffness model at every point of a point set.

    Parameters
    ----------
    robot : Robot
    points : PointSet, path of a points file, or array_like (..., 3)
        Tool-point positions, world frame, robot length unit (see :func:`box_grid`,
        :func:`plane_grid`, :func:`load_points`).
    rotation : array_like (3,) or (N, 3), optional
        Platform orientation, rotation vector(s) in rad, world frame; default the point set's
        per-point rotations, else zero.
    wrench : array_like (6,), optional
        External wrench on the platform (force at the tool point, moment; world frame, robot units):
        adds the linear deflection ``C w`` (vector ``deflection``, indices ``defl_t``, ``defl_r``).
    loaded : bool
        Also solve the loaded equilibrium under ``wrench`` (:func:`pkmstiff.loaded.solve_loaded`,
        ``on_unstable="mark"``): vector ``loaded_displacement`` and the ``loaded_*`` indices.
    chunk : int
        Points evaluated at once. Results do not depend on it for the unloaded quantities (bit for
        bit); working memory is about 7 kB per point of the chunk (3-PUU), plus what is kept.
    progress : None, True, or callable(done, total)
        Called after every chunk with the number of points done and the total; ``True`` shows a
        :class:`ProgressBar` on stderr. A callback may raise ``KeyboardInterrupt`` to stop.
    matrices : iterable of str
        6x6 matrices to keep per point (:data:`MATRICES`); ``()`` keeps only indices and vectors.
    dtype : ``"float64"`` or ``"float32"``
        Storage type of indices, vectors and matrices (points stay float64; computation is float64).
    ik_options : dict, optional
        Passed to :func:`pkmstiff.posture.solve_posture`: ``tol``, ``max_iter``, ``initial``
        (starting values per chain, (n_vars,) each: the same for every point).
    loaded_options : dict, optional
        Passed to :func:`pkmstiff.loaded.solve_loaded` (``steps`` (default 5), ``method``, ``tol``,
        ``max_iter``).
    on_interrupt : ``"return"`` (default) or ``"raise"``
        On KeyboardInterrupt (Ctrl-C, or raised by ``progress``): return the partial map (the chunk in
        progress and all later points marked not evaluated, ``interrupted`` True), or re-raise it
        after attaching the partial map as the exception's ``partial_map`` attribute.
    out : path of a ``.npz`` file, optional
        Stream the results to this file as the chunks are done instead of keeping them in memory
        (out-of-core): memory is then the chunk's working set plus about 8 B per point of masks
        (and the input points), whatever is stored. The file holds exactly the arrays
        ``StiffnessMap.save(out)`` of the in-memory map would (same values, bit for bit; ``meta``
        is the last member), is readable by :func:`load_map`, and is built under a temporary name
        next to ``out`` (``.NAME.XXXX.part``), renamed onto ``out`` only when complete, also after
        an interrupt (the points not evaluated are NaN in it). The directory must be writable and
        have room for the whole map (checked before computing). The returned map's points,
        indices, vectors and matrices are read-only :class:`numpy.memmap` views of ``out`` (as
        ``load_map(out, mmap=True)``); its statistics, summary, CSV export and ``save`` read the
        file in blocks.
    extra_indices : iterable of str
        Indices computed only on request (:data:`OPTIONAL_INDICES`): ``k_rot_min``, and, with a
        wrench, the components ``defl_tx`` ... ``defl_rz`` of the vector ``deflection``. Kept
        after the other indices of their group, in :data:`INDEX_INFO` order.

    Returns
    -------
    StiffnessMap
    """
    ps = as_point_set(points)
    N = len(ps)
    if rotation is not None:
        rot = np.asarray(rotation, dtype=float)
        if rot.shape == (3,):
            rot_all = np.broadcast_to(rot, (N, 3))
        elif rot.shape[-1:] == (3,) and rot.size == 3 * N:
            rot = rot_all = np.ascontiguousarray(rot.reshape(N, 3))
        else:
            raise InputError(f"rotation must have shape (3,) or ({N}, 3), got {rot.shape}",
                             argument="rotation")
    elif ps.rotation is not None:
        rot = rot_all = np.asarray(ps.rotation, dtype=float)
    else:
        rot = np.zeros(3)
        rot_all = np.broadcast_to(rot, (N, 3))
    if not np.isfinite(rot).all():
        raise InputError("rotation must be finite", argument="rotation")
    if wrench is not None:
        wrench = finite_array(wrench, "wrench").reshape(-1)
        if wrench.shape != (6,):
            raise InputError("wrench must be 6 finite numbers (FX FY FZ MX MY MZ)",
                             argument="wrench")
    if loaded and wrench is None:
        raise InputError("the loaded mode needs a wrench", argument="loaded")
    extra = _check_extra_indices(extra_indices, wrench)
    chunk = positive_int(chunk, "chunk")
    keep = tuple(dict.fromkeys(matrices or ()))
    for k in keep:
        if k not in MATRICES:
            raise InputError(f"unknown matrix {short_repr(k)}; choose from {', '.join(MATRICES)}",
                             argument="matrices")
        if k.startswith("loaded") and not loaded:
            raise InputError(f"matrix {k!r} needs loaded=True", argument="matrices")
    try:
        dtype_name = np.dtype(dtype).name
    except TypeError:
        dtype_name = None
    if dtype_name not in ("float64", "float32"):
        raise InputError(f"dtype must be float64 or float32, got {short_repr(dtype)}",
                         argument="dtype")
    if on_interrupt not in ("return", "raise"):
        raise InputError(f"on_interrupt must be 'return' or 'raise', got "
                         f"{short_repr(on_interrupt)}", argument="on_interrupt")
    ik_options = dict(ik_options or {})
    loaded_options = {"steps": 5, **(loaded_options or {})}
    if progress is True:
        progress = ProgressBar()
    dt = np.dtype(dtype_name)

    names, vectors = _index_names(wrench, loaded, extra)
    layout = {"indices": {k: () for k in names},
              "vectors": {k: (len(VECTOR_INFO[k][1]),) for k in vectors},
              "matrices": {k: (6, 6) for k in keep}}
    if out is not None:
        out = Path(out)
        if out.suffix.lower() != ".npz":
            raise InputError(f"out must be a .npz path (load_map reads .npz by its suffix), "
                             f"got {str(out)!r}", argument="out")
    # refuse what cannot fit before allocating anything (the points are the caller's already)
    check_map_resources(N, out=out, robot=robot, chunk=chunk, wrench=wrench is not None,
                        loaded=loaded, matrices=keep, dtype=dtype_name,
                        per_point_rotation=rot.ndim == 2, extra_indices=extra,
                        points_allocated=True)
    if out is not None:
        fixed = {"points": (np.float64, (N, 3)), "rotation": (np.float64, np.shape(rot)),
                 "evaluated": (bool, (N,)), "reachable": (bool, (N,)), "singular": (bool, (N,)),
                 "rank": (np.int8, (N,))}
        if loaded:
            fixed.update(loaded_converged=(bool, (N,)), stable=(bool, (N,)))
        results = _Streamed(out, fixed, layout, dt)        # fails here, before computing
    try:
        evaluated = np.zeros(N, dtype=bool)
        reach = np.zeros(N, dtype=bool)
        singular = np.zeros(N, dtype=bool)
        rank = np.full(N, -1, dtype=np.int8)
        conv = np.zeros(N, dtype=bool) if loaded else None
        stable = np.zeros(N, dtype=bool) if loaded else None
        if out is None:
            results = _InMemory(N, layout, dt)
    except MemoryError:
        if out is not None:
            results.abort()
        need = N * storage_per_point(wrench=wrench is not None, loaded=loaded, matrices=keep,
                                     dtype=dtype_name, per_point_rotation=rot.ndim == 2,
                                     extra_indices=extra)
        raise ResourceLimitError(
            f"not enough memory for a map of {N} points ({need / 1e9:.3g} GB of results); stream "
            "it to disk (out='map.npz', pkmstiff map -o), keep fewer matrices (matrices=(), or "
            "--store indices) and/or store float32", estimate=need) from None

    t0 = time.perf_counter()
    interrupted = None
    current = slice(0, 0)
    try:
        for start in range(0, N, chunk):
            current = slice(start, min(N, start + chunk))
            r = _evaluate_chunk(robot, ps.points[current], rot_all[current], wrench, loaded,
                                ik_options, loaded_options, keep, extra)
            results.put(current, r)
            reach[current] = r["reachable"]
            singular[current] = r["singular"]
            rank[current] = r["rank"]
            if loaded:
                conv[current] = r["loaded_converged"]
                stable[current] = r["stable"]
            evaluated[current] = True
            current_stop, current = current.stop, slice(0, 0)
            if progress is not None:
                progress(current_stop, N)
    except KeyboardInterrupt as exc:
        interrupted = exc
        if current.stop > current.start:                  # the chunk in progress: not evaluated
            reach[current] = singular[current] = evaluated[current] = False
            rank[current] = -1
            if loaded:
                conv[current] = stable[current] = False
            results.discard(current)
    except BaseException:
        results.abort()
        raise
    finally:
        if isinstance(progress, ProgressBar):
            progress.close()
    elapsed = time.perf_counter() - t0
    options = {"chunk": chunk, "dtype": dtype_name, "matrices": list(keep),
               "ik_options": {k: v for k, v in ik_options.items() if k != "initial"},
               "loaded_options": loaded_options if loaded else None}
    arrays = (results.arrays if out is None else   # a streamed map's values are in the file
              {group: dict.fromkeys(members) for group, members in layout.items()})
    result = StiffnessMap(
        points=ps.points, rotation=np.array(rot, dtype=float), shape=tuple(ps.shape),
        kind=ps.kind, axes=tuple(ps.axes), axis_names=tuple(ps.axis_names), plane=ps.plane,
        evaluated=evaluated, reachable=reach, singular=singular, rank=rank,
        indices=arrays["indices"], vectors=arrays["vectors"], matrices=arrays["matrices"],
        wrench=wrench, loaded=bool(loaded), loaded_converged=conv, stable=stable,
        robot_name=robot.name, robot_source=robot.source, units=dict(robot.units),
        elapsed=elapsed, interrupted=interrupted is not None, options=options)
    if out is not None:
        result = results.finish(result)
    if interrupted is not None:
        done = int(result.evaluated.sum())
        if on_interrupt == "raise":
            interrupted.partial_map = result
            raise interrupted
        warnings.warn(f"stiffness map interrupted: {done} of {N} points evaluated; the rest are "
                      "marked not evaluated", RuntimeWarning, stacklevel=2)
    return result
