"""A study's workspace points: the ``points:`` key (a box grid, a points file or a list) read into
tool-point positions (P, 3) and, from a 6-column file, rotations (P, 3).

The grid is :func:`pkmstiff.maps.box_grid` (one grid for maps and studies) and the points file is
read by :func:`pkmstiff.maps.load_points` (one points-file reader); errors are
:class:`~pkmstiff.errors.StudyFileError` naming the study file and the key.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .. import maps
from ..errors import ResourceLimitError, StudyFileError
from .fields import known_keys, number, vector
from .memory import check_memory

__all__ = ["POINTS_KEYS", "box_grid", "read_points"]

POINTS_KEYS = {"box", "n", "file", "list"}


def box_grid(box, n) -> np.ndarray:
    """Points of a study's ``points: box:`` grid, shape (nx * ny * nz, 3), x varying slowest and z
    fastest: :func:`pkmstiff.maps.box_grid` with one point on every axis with x0 == x1.

    box : (x0, x1, y0, y1, z0, z1) in the robot length unit; an axis with x0 == x1 gets one value
    (whatever its n), the others n values, end points included.
    n : int or (nx, ny, nz), values per axis."""
    box = np.asarray(box, dtype=float).reshape(3, 2)
    n = np.broadcast_to(np.asarray(n), (3,))
    counts = [1 if lo == hi else k for (lo, hi), k in zip(box, n)]
    return maps.box_grid(*box.ravel(), counts).points


def read_points(spec, base: Path, file):
    """``(points (P, 3), rotations (P, 3) or None)`` of a study's ``points:`` value; ``base`` is the
    folder a relative ``file:`` is in, ``file`` the study file (for errors)."""
    key = "points"
    if not isinstance(spec, dict):
        raise StudyFileError("points is {box: [x0, x1, y0, y1, z0, z1], n: N}, {file: PATH} or "
                             f"{{list: [[x, y, z], ...]}}, got {spec!r}", file=file, key=key)
    known_keys(spec, POINTS_KEYS, file, key, "points")
    kinds = [k for k in ("box", "file", "list") if k in spec]
    if len(kinds) != 1:
        raise StudyFileError("points needs exactly one of box, file or list", file=file, key=key)
    kind = kinds[0]
    if kind != "box" and "n" in spec:
        raise StudyFileError("n goes with box only", file=file, key=f"{key}.n")
    if kind == "box":
        return _box_points(spec, file, key), None
    if kind == "list":
        return _list_points(spec["list"], file, f"{key}.list"), None
    return _file_points(spec["file"], base, file, f"{key}.file")


def _box_points(spec, file, key) -> np.ndarray:
    """The grid of ``{box: [x0, x1, y0, y1, z0, z1], n: N or [nx, ny, nz]}``, its size checked
    against :data:`pkmstiff.maps.MAX_POINTS` and the memory available first."""
    box = vector(spec["box"], 6, file, f"{key}.box")
    if np.any(box[1::2] < box[0::2]):
        raise StudyFileError(f"box is [x0, x1, y0, y1, z0, z1] with x0 <= x1 etc., got "
                             f"{box.tolist()}", file=file, key=f"{key}.box")
    if "n" not in spec:
        raise StudyFileError("a box needs n: values per axis (one number or [nx, ny, nz])",
                             file=file, key=f"{key}.n")
    n = spec["n"]
    n = [n] * 3 if not isinstance(n, list) else n
    if len(n) != 3:
        raise StudyFileError(f"n is one number or [nx, ny, nz], got {spec['n']!r}", file=file,
                             key=f"{key}.n")
    n = [number(v, file, f"{key}.n", positive=True, integer=True) for v in n]
    counts = [1 if lo == hi else k for lo, hi, k in zip(box[0::2], box[1::2], n)]
    total = math.prod(counts)
    if total > maps.MAX_POINTS:
        raise ResourceLimitError(f"{file}: {key}.n: a box grid of "
                                 f"{' x '.join(map(str, counts))} points is more than a study "
                                 "can hold; use fewer points per axis", estimate=total)
    # positions, rotations and their contiguous copy: 3 x 24 B per point while reading
    check_memory(total * 72, f"a box grid of {' x '.join(f'{c:,}' for c in counts)} = "
                 f"{total:,} points", file, f"{key}.n")
    return box_grid(box, n)


def _list_points(rows, file, key) -> np.ndarray:
    """The points of ``{list: [[x, y, z], ...]}``."""
    if not isinstance(rows, list) or not rows:
        raise StudyFileError("list is a non-empty list of [x, y, z] points", file=file, key=key)
    return np.array([vector(r, 3, file, f"{key}[{i}]") for i, r in enumerate(rows)])


def _file_points(name, base: Path, file, key):
    """Positions (P, 3) and rotations (P, 3) or None of ``{file: PATH}``, PATH relative to ``base``:
    read by :func:`pkmstiff.maps.load_points` (``.npy``, ``.yaml``/``.yml`` or a text table of
    3 columns x y z or 6 x y z rx ry rz, an optional header naming them), every error a
    :class:`StudyFileError` naming the study file and the key."""
    if not isinstance(name, str):
        raise StudyFileError(f"file is a path (string), got {name!r}", file=file, key=key)
    path = Path(name) if Path(name).is_absolute() else base / name
    found = maps.load_points(path, error=lambda message: StudyFileError(message, file=file, key=key),
                             other_columns=False)
    return found.points, found.rotation

