"""Point sets: where a map is evaluated (grids, scattered points), and THE one points-file reader.

:func:`box_grid` and :func:`plane_grid` build regular grids (sizes checked before anything is
allocated), :func:`parse_plane` is the grammar of a plane (``"z=0"``), :func:`load_points` reads a
points file (``.npy``, ``.yaml``/``.yml`` or a text table) for every command and module that takes
one (maps, design studies, the report's characteristic points), and :func:`as_point_set` turns what
a caller gives into a :class:`PointSet`.

Positions are in the world frame, in the robot's length unit; rotations are rotation vectors in rad.
"""

from __future__ import annotations

import math
import numbers
import re
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._util.checks import available_memory, finite_array, finite_float, format_bytes, short_repr
from .._util.numbers import ANGLE, FLOAT, MAX_NUMBER_TEXT, scalar
from .._util.yamlio import read_yaml
from ..errors import InputError, PkmstiffError, ResourceLimitError

__all__ = ["PointSet", "box_grid", "plane_grid", "parse_plane", "load_points", "as_point_set",
           "load_trajectory", "MAX_POINTS", "WRENCH_COLUMNS"]

_AXES = "xyz"
_ROTATION_NAMES = ("rx", "ry", "rz")
#: a trajectory's optional columns of a wrench per row (force, moment at the tool; world frame)
WRENCH_COLUMNS = ("fx", "fy", "fz", "mx", "my", "mz")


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
    labels : tuple of str (N,) or None
        Point labels, from ``load_points(..., labels=True)`` only (``"Q0"``, ``"Q1"``, ... for the
        points the file does not label).
    """

    points: np.ndarray
    shape: tuple
    kind: str = "points"
    axes: tuple = ()
    axis_names: tuple = ()
    plane: tuple | None = None
    rotation: np.ndarray | None = None
    labels: tuple | None = None

    def __len__(self) -> int:
        return len(self.points)


#: the most points a map may have: its largest arrays, (N, 6, 6) float64 matrices, must have a
#: byte size that numpy can index (``np.intp``); memory and disk limits come far earlier
MAX_POINTS = np.iinfo(np.intp).max // (36 * 8)

#: bytes per point that building a point set allocates: the (N, 3) float64 positions
_POINT_BYTES = 24


# == grids =========================================================================================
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


def check_point_count(counts, what: str,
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
    check_point_count(counts, "a box grid")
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
    check_point_count(counts, "a plane grid")
    axes = tuple(_axis(lo, hi, k) for (lo, hi), k in zip(bounds, counts))
    pts = np.empty(tuple(counts) + (3,))  # filled by broadcasting: no meshgrid temporaries
    pts[..., _AXES.index(inplane[0])] = axes[0][:, None]
    pts[..., _AXES.index(inplane[1])] = axes[1][None, :]
    pts[..., _AXES.index(axis)] = value
    return PointSet(pts.reshape(-1, 3), tuple(counts), "plane", axes, tuple(inplane), (axis, value))


# == the points-file reader ========================================================================
#: suffixes (any case) read as YAML and as ``.npy``; every other suffix is a text table
_YAML_SUFFIXES = (".yaml", ".yml")
#: spellings of non-finite numbers that ``numpy.loadtxt`` reads (refused later, with the point)
_NON_FINITE = ("nan", "inf", "infinity")
#: the header name of a column of text labels
_LABEL = "label"


def load_points(path, *, labels: bool = False, error=None, max_bytes: int | None = None,
                purpose: str | None = None, other_columns: bool = True) -> PointSet:
    """Read points from a file: the one points-file reader of pkmstiff.

    Formats, by suffix (any case):

    * ``.npy``: an array (N, 3) of x y z, or (N, 6) of x y z rx ry rz (no pickles).
    * ``.yaml`` / ``.yml`` (read by :func:`pkmstiff._util.yamlio.read_yaml`: repeated keys, deep
      nesting and alias bombs are errors): a list of points, or a mapping ``{points: [...]}``. A
      point is ``[x, y, z]``, ``[x, y, z, rx, ry, rz]``, with ``labels=True`` also ``[LABEL, x, y,
      z]`` (LABEL a string that is not a number), or a mapping ``{x: , y: , z: }`` with optional
      ``rx, ry, rz`` (all three or none) and ``label``. Numbers as
      :mod:`pkmstiff._util.numbers` reads them (``7e4`` is a number; rotations may be written
      ``'5deg'`` or ``'0.1rad'``).
    * anything else is a text table: fields separated by commas or semicolons (a line holding one
      of them), else by spaces or tabs (the separator may differ between lines); ``#`` starts a
      comment; blank lines are skipped. A first line with no number in it is a header naming the
      columns (``x, y, z`` required, ``rx, ry, rz`` optional, ``label`` a column of text labels,
      other columns ignored but numeric; a unit in brackets such as ``x [mm]`` is allowed, so a map
      CSV written by :meth:`StiffnessMap.to_csv` is a valid points file). Without a header the
      lines are 3 numbers (x y z) or 6 (x y z rx ry rz), with ``labels=True`` optionally after a
      label (``LABEL X Y Z``: a line of 4 or 7 fields starts with its label). A number is a
      decimal literal (:data:`pkmstiff._util.numbers.FLOAT`); ``nan`` and ``inf`` are read and
      refused as not finite.

    Positions are in the robot's length unit (world frame), rotations rotation vectors in rad.

    Parameters
    ----------
    path : str or Path
    labels : bool
        Return the points' labels as :attr:`PointSet.labels` (from a label column or a leading
        label field; ``"Q<i>"``, i the 0-based point index, for the points without one).
        Without it a header's ``label`` column is ignored and a leading label is an error.
    error : callable(message) -> Exception, optional
        Builds the exception raised for a file that cannot be read or holds no valid points (the
        message names the file, and the line, column or point); default
        ``InputError(message, argument="points", rows=...)``. E.g. a study passes
        ``lambda m: StudyFileError(m, file=study, key="points.file")``. An ``.npy`` too large for
        the memory available is always a :class:`~pkmstiff.errors.ResourceLimitError`.
    max_bytes : int, optional
        Refuse a larger file before reading it (e.g. 1 MiB for a report's few points).
    purpose : str, optional
        What the points are for, in the message of ``max_bytes``: "... is too large for
        {purpose} (at most ... bytes)".
    other_columns : bool
        Whether a header may name columns other than x y z rx ry rz and label (ignored; a map
        CSV has them). With False (a study's points file) such a column is an error naming it,
        so that rotations under other names (``roll pitch yaw``) are never dropped unseen. A
        header naming some but not all of rx, ry, rz is an error either way.

    Returns
    -------
    PointSet of kind ``"points"``, shape (N,), ``rotation`` (N, 3) when the file has rotations.

    Errors name the file: a missing file, a directory or a device (``/dev/zero``), a file larger
    than ``max_bytes``, a value that is not a number (with its line, column and what was found),
    a line with the wrong number of columns, NaN or inf (with the point's index), no points.
    """
    path = Path(path)
    fail = _error_factory(error)
    _check_file(path, fail, max_bytes, purpose)
    suffix = path.suffix.lower()
    if suffix == ".npy":
        data, names, texts = _npy_table(path, fail), None, None
    elif suffix in _YAML_SUFFIXES:
        data, names, texts = _yaml_table(path, fail, labels)
    else:
        try:
            data, names, texts = _text_table(path, fail, labels)
        except OSError as exc:
            raise fail(f"{path}: cannot read points file: {exc.strerror or exc}") from None
    pts, rot = _columns(path, data, names, fail, other_columns)
    for what, a in (("positions", pts), ("rotations", rot)):
        if a is not None and not np.isfinite(a).all():
            row = int(np.flatnonzero(~np.isfinite(a).all(axis=1))[0])
            raise fail(f"{path}: {what} must be finite numbers; NaN or inf at point {row} "
                       "(0-based, in file order)", rows=[row])
    if labels:
        texts = tuple(t if t is not None else f"Q{i}"
                      for i, t in enumerate(texts if texts is not None else [None] * len(pts)))
    return PointSet(np.ascontiguousarray(pts), (len(pts),), "points",
                    rotation=None if rot is None else np.ascontiguousarray(rot),
                    labels=texts if labels else None)


def load_trajectory(path, *, error=None):
    """Target poses along a path and, optionally, a wrench per row: a points file
    (:func:`load_points`) whose text table may also have the header columns ``fx fy fz mx my mz``
    (all six or none; force unit, and force times length for the moments).

    Returns
    -------
    (PointSet, wrench (N, 6) or None)
    """
    path = Path(path)
    points = load_points(path, error=error)
    fail = _error_factory(error)
    if path.suffix.lower() == ".npy" or path.suffix.lower() in _YAML_SUFFIXES:
        return points, None
    data, names, _ = _text_table(path, fail, False)
    if names is None:
        return points, None
    some = [n for n in WRENCH_COLUMNS if n in names]
    if not some:
        return points, None
    if len(some) < len(WRENCH_COLUMNS):
        raise fail(f"{path}: the header names {', '.join(some)} but not all of "
                   f"{', '.join(WRENCH_COLUMNS)}: a wrench per row needs all six columns")
    wrench = np.asarray(data, dtype=float)[:, [names.index(n) for n in WRENCH_COLUMNS]]
    if not np.isfinite(wrench).all():
        row = int(np.flatnonzero(~np.isfinite(wrench).all(axis=1))[0])
        raise fail(f"{path}: the wrench columns must be finite numbers; NaN or inf at row {row} "
                   "(0-based, in file order)", rows=[row])
    return points, np.ascontiguousarray(wrench)


def _error_factory(error):
    """``fail(message, rows=None) -> exception`` for :func:`load_points`' ``error`` argument."""
    if error is None:
        return lambda message, rows=None: InputError(message, argument="points", rows=rows)
    return lambda message, rows=None: error(message)


def _check_file(path: Path, fail, max_bytes, purpose) -> None:
    """Refuse a missing file, a directory, a device or pipe, and a file over ``max_bytes``."""
    if not path.exists():
        raise fail(f"{path}: cannot read points file: not found")
    if path.is_dir():
        raise fail(f"{path}: cannot read points file: it is a directory, not a points file")
    if not path.is_file():
        raise fail(f"{path}: cannot read points file: not a regular file (a device or pipe); "
                   "give a points file")
    if max_bytes is not None:
        size = path.stat().st_size
        if size > max_bytes:
            target = f" for {purpose}" if purpose else ""
            raise fail(f"{path}: a points file of {size:,} bytes is too large{target} (at most "
                       f"{max_bytes:,} bytes)")


def _npy_table(path: Path, fail) -> np.ndarray:
    """The array of an ``.npy`` points file as float64, refused with a ResourceLimitError when it
    would not fit in the memory available (checked on the memory-mapped file first)."""
    try:
        data = np.load(path, allow_pickle=False, mmap_mode="r")
        need, free = data.size * 8, available_memory()
        if free is not None and need > free:
            raise ResourceLimitError(f"{path}: {data.shape} points need {format_bytes(need)} "
                                     f"of memory ({format_bytes(free)} available)",
                                     estimate=need, argument="points")
        data = np.array(data, dtype=float)
    except PkmstiffError:
        raise
    except (ValueError, TypeError, OSError) as exc:
        raise fail(f"{path}: cannot read points file: "
                   f"{getattr(exc, 'strerror', None) or exc}") from None
    if data.ndim == 1 and data.size in (3, 6):
        data = data[None]
    return data


def _columns(path: Path, data, names, fail, other_columns=True):
    """Positions (N, 3) and rotations (N, 3) or None from a table: by the header's names, or the
    3 or 6 columns of a table without one."""
    data = np.asarray(data, dtype=float)
    if names is not None:
        missing = [a for a in _AXES if a not in names]
        if missing:
            raise fail(f"{path}: the header names no column {', '.join(missing)} "
                       f"(columns: {short_repr(', '.join(names), 200)})")
        some = [a for a in _ROTATION_NAMES if a in names]
        if some and len(some) < len(_ROTATION_NAMES):
            raise fail(f"{path}: the header names {', '.join(some)} but not all of "
                       f"{', '.join(_ROTATION_NAMES)}: a rotation vector needs all three columns")
        known = set(_AXES) | set(_ROTATION_NAMES) | {_LABEL}
        unknown = [n for n in names if n not in known]
        if unknown and not other_columns:
            allowed = ", ".join(tuple(_AXES) + _ROTATION_NAMES)
            raise fail(f"{path}: the header names column {short_repr(unknown[0], 60)}, which is "
                       f"none of {allowed} (rotations are rx ry rz, a rotation vector in rad)")
        if data.size == 0:
            raise fail(f"{path}: no points in the file")
        pts = data[:, [names.index(a) for a in _AXES]]
        rot = (data[:, [names.index(a) for a in _ROTATION_NAMES]]
               if all(a in names for a in _ROTATION_NAMES) else None)
    else:
        if data.ndim != 2 or data.shape[1] not in (3, 6):
            raise fail(f"{path}: expected 3 columns (x y z) or 6 (x y z rx ry rz) without "
                       f"a header, got shape {data.shape}")
        pts, rot = data[:, :3], (data[:, 3:] if data.shape[1] == 6 else None)
    if len(pts) == 0:
        raise fail(f"{path}: no points in the file")
    return pts, rot


# -- text tables -----------------------------------------------------------------------------------
def _is_number(text: str) -> bool:
    """``text`` is a decimal number literal (:data:`pkmstiff._util.numbers.FLOAT`) or a spelling
    of NaN or infinity (``nan``, ``-inf``, ``Infinity``: numbers that are refused later as not
    finite, with the point's index)."""
    t = text.strip()
    if len(t) > MAX_NUMBER_TEXT:
        return False
    if FLOAT.match(t):
        return True
    if t[:1] in ("+", "-"):
        t = t[1:]
    return t.lower() in _NON_FINITE


def _tokens(text: str) -> list:
    """The fields of one line (comment removed): split at commas and semicolons if it has any,
    else at runs of spaces and tabs."""
    text = text.strip()
    if "," in text or ";" in text:
        return [t.strip() for t in re.split(r"[,;]", text)]
    return text.split()


def _text_table(path: Path, fail, labels: bool):
    """The numbers of a text points file: (data (N, k), column names or None, labels or None).

    Fast path (no labels asked for): ``numpy.loadtxt`` with the first data line's separator. When
    it fails (or labels are asked for), the file is read line by line (:func:`_parse_lines`),
    which reads lines with other separators and names the first bad line (1-based, counting
    comments and blank lines), its column (1-based, and its header name) and what was found
    there, instead of numpy's message.
    """
    header_line, first = None, None
    with open(path, encoding="utf-8", errors="replace") as fh:
        for lineno, line in enumerate(fh, 1):
            if line.strip() and not line.lstrip().startswith("#"):
                header_line, first = lineno, line.split("#", 1)[0]
                break
    if first is None:
        raise fail(f"{path}: no points in the file")
    tokens = _tokens(first)
    names = None
    if not any(_is_number(t) for t in tokens):    # a header; a mix of names and numbers is a
        names = [t.split("[")[0].strip().lower() for t in tokens]   # data line with a bad value
    skip = header_line if names is not None else header_line - 1
    if not labels and (names is None or _LABEL not in names):
        delim = next((d for d in (",", ";", "\t") if d in first), None)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # "input contained no data": reported later
                data = np.loadtxt(path, delimiter=delim, comments="#", skiprows=skip, ndmin=2,
                                  encoding="utf-8")
            return data, names, None
        except (ValueError, UnicodeDecodeError):
            pass                                          # read line by line: below
    data, texts = _parse_lines(path, fail, skip, names, len(tokens), labels)
    return data, names, texts


def _parse_lines(path: Path, fail, skip: int, names, width: int, labels: bool):
    """Read a text table line by line after ``skip`` lines: (data (N, k), labels (N,) or None).

    ``names`` are the header's column names (None without a header: then every line has
    ``width`` fields, or with ``labels`` 3 or 6 numbers optionally after a label). The column
    named ``label`` holds text; every other field must be a number (:func:`_is_number`).
    """
    label_col = names.index(_LABEL) if names is not None and _LABEL in names else None
    rows, texts, numbers_per_row = [], [], None
    with open(path, encoding="utf-8", errors="replace") as fh:
        for lineno, line in enumerate(fh, 1):
            if lineno <= skip:
                continue
            fields = _tokens(line.split("#", 1)[0])
            if not fields or fields == [""]:
                continue
            label = None
            if names is None and labels:
                numbers_per_row = _label_form(path, fail, lineno, line, fields, numbers_per_row)
                if len(fields) == numbers_per_row + 1:
                    label, fields = fields[0], fields[1:]
            elif len(fields) != width:
                raise fail(f"{path}, line {lineno}: cannot read the points: expected "
                           f"{width} columns, found {len(fields)} in "
                           f"{short_repr(line.strip(), 80)}", rows=[lineno])
            values = []
            for col, t in enumerate(fields, 1):
                if col - 1 == label_col:
                    label, t = t, "nan"             # the label column's values are not used
                elif not _is_number(t):
                    name = f" ({names[col - 1]})" if names else ""
                    raise fail(f"{path}, line {lineno}, column {col}{name}: cannot read "
                               f"{short_repr(t, 40)} as a number", rows=[lineno])
                values.append(float(t))
            rows.append(values)
            texts.append(label or None)                   # an empty label: none
    if not rows:
        raise fail(f"{path}: no points in the file")
    return np.array(rows, dtype=float), (tuple(texts) if labels else None)


def _label_form(path: Path, fail, lineno: int, line: str, fields, numbers_per_row):
    """The numbers per point (3 or 6) of a table without header read with labels: set by the first
    line (3 or 4 fields: x y z; 6 or 7: with rx ry rz); a line that does not fit is an error."""
    if numbers_per_row is None and len(fields) in (3, 4, 6, 7):
        return 3 if len(fields) <= 4 else 6
    if numbers_per_row is not None and len(fields) in (numbers_per_row, numbers_per_row + 1):
        return numbers_per_row
    forms = ("'X Y Z' or 'LABEL X Y Z'" if numbers_per_row in (None, 3) else
             "'X Y Z RX RY RZ' or 'LABEL X Y Z RX RY RZ'")
    raise fail(f"{path}, line {lineno}: expected {forms}, found {len(fields)} fields in "
               f"{short_repr(line.strip(), 80)}", rows=[lineno])


# -- YAML point files ------------------------------------------------------------------------------
def _yaml_table(path: Path, fail, labels: bool):
    """The points of a YAML points file: (data (N, 3 or 6), None, labels (N,) or None)."""
    def error(message, file=None):
        return fail(f"{path}: {message}")

    doc = read_yaml(path, "points file", error)
    items = doc
    if isinstance(doc, dict):
        unknown = [k for k in doc if k != "points"]
        if unknown or "points" not in doc:
            raise fail(f"{path}: a points file is a list of points or a mapping {{points: [...]}}; "
                       f"found the keys {short_repr(list(doc), 120)}")
        items = doc["points"]
    if not isinstance(items, list) or not items:
        raise fail(f"{path}: no points in the file (a list of points [x, y, z] or {{x: , y: , "
                   f"z: }}, got {short_repr(items, 80)})")
    rows, texts = [], []
    for i, item in enumerate(items):
        values, label = _yaml_point(path, fail, i, item, labels)
        if rows and len(values) != len(rows[0]):
            raise fail(f"{path}: points[{i}]: {len(values)} numbers where points[0] has "
                       f"{len(rows[0])}: rotations rx, ry, rz are given for every point or none")
        rows.append(values)
        texts.append(label)
    return np.array(rows, dtype=float), None, (tuple(texts) if labels else None)


def _yaml_point(path: Path, fail, i: int, item, labels: bool):
    """One point of a YAML points file: (3 or 6 floats, label or None)."""
    key = f"points[{i}]"
    label = None
    if isinstance(item, dict):
        unknown = [k for k in item if k not in (*_AXES, *_ROTATION_NAMES, _LABEL)]
        missing = [a for a in _AXES if a not in item]
        if unknown or missing:
            raise fail(f"{path}: {key}: a point mapping has the keys x, y, z (required), rx, ry, "
                       f"rz and label; " + (f"unknown {short_repr(unknown, 80)}" if unknown else
                                            f"missing {', '.join(missing)}"))
        given = [a for a in _ROTATION_NAMES if a in item]
        if given and len(given) != 3:
            raise fail(f"{path}: {key}: give all of rx, ry, rz or none of them")
        label = item.get(_LABEL)
        keys = list(_AXES) + given
        values = [_yaml_number(path, fail, f"{key}.{k}", item[k], k in _ROTATION_NAMES)
                  for k in keys]
    elif isinstance(item, list):
        if labels and len(item) in (4, 7) and isinstance(item[0], str) \
                and scalar(item[0]) is None:
            label, item = item[0], item[1:]
        if len(item) not in (3, 6):
            raise fail(f"{path}: {key}: a point is [x, y, z] or [x, y, z, rx, ry, rz]"
                       + (" (optionally after a label)" if labels else "")
                       + f", got {short_repr(item, 80)}")
        values = [_yaml_number(path, fail, f"{key}[{j}]", v, j >= 3) for j, v in enumerate(item)]
    else:
        raise fail(f"{path}: {key}: a point is [x, y, z] or a mapping {{x: , y: , z: }}, got "
                   f"{short_repr(item, 80)}")
    if label is not None and not isinstance(label, str):
        label = str(label)
    return values, label or None


def _yaml_number(path: Path, fail, key: str, value, angle: bool) -> float:
    """A number of a YAML points file (:func:`pkmstiff._util.numbers.scalar`; angle strings such
    as ``'5deg'`` only for rotations, returned in rad)."""
    v = scalar(value)
    if v is None or (not angle and isinstance(value, str) and ANGLE.match(value)):
        raise fail(f"{path}: {key}: cannot read {short_repr(value, 40)} as a number")
    return v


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
