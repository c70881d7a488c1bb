"""Design studies: stiffness indices over design variants x workspace points, optionally on Dask.

A *study* (YAML, format ``pkmstiff-study/1``, documented in ``docs/sweep.md``) names a base robot
file, design variables (parameter paths into the robot file's contents, each with a list of values),
how to combine them (full factorial grid or ``zip``), a set of workspace points, an optional platform
rotation and wrench, and the stiffness indices to keep. :func:`run_study` evaluates every
(variant, chunk of points) task -- each builds the robot from the modified file contents and
evaluates a stiffness map (:func:`pkmstiff.maps.stiffness_map`: inverse kinematics and the unloaded
stiffness) on the chunk -- in-process by default, or on a ``dask.distributed`` cluster::

    from pkmstiff.sweep import load_study, run_study
    study = load_study("examples/study_leg_diameter.yaml")
    result = run_study(study)                    # in-process, no Dask needed
    result = run_study(study, workers=4)         # a LocalCluster with 4 worker processes
    result = run_study(study, scheduler="tcp://10.0.0.1:8786")   # an existing Dask scheduler
    result.values                                # (n_variants, n_points, n_indices)
    result.save_npz("results.npz"); print(result.summary_table())

Determinism: the tasks, their chunks of points and their order are a function of the study and
``chunk`` only, each task is a pure function of its inputs, and results are put back by task index;
so the same study gives bit-for-bit identical results in-process and on any number of worker
processes (with the same numpy/scipy builds and CPU type, see ``docs/sweep.md``).

Index names, units, meanings and status codes are those of :mod:`pkmstiff.maps`
(:data:`pkmstiff.maps.INDEX_INFO`, :data:`pkmstiff.maps.STATUS`); this module only selects which of
them a study offers (:data:`INDICES`) and what a study keeps by default (:data:`DEFAULT_INDICES`).

Dask is optional (``pip install 'pkmstiff[dask]'``) and imported only when a scheduler or workers are
asked for. The core needs numpy, scipy and pyyaml only.
"""

from __future__ import annotations

import copy
import csv
import difflib
import itertools
import json
import math
import re
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import maps
from ._util.checks import available_memory, format_bytes
from .errors import (DaskUnavailableError, ModelError, NothingReachableError,  # noqa: F401
                     ParameterPathError, PkmstiffError, ResourceLimitError, StudyFileError, SweepError,
                     SweepInterrupted, WorkersUnavailableError)
from .maps import NOT_EVALUATED, OK, SINGULAR, UNREACHABLE
from .robotdict import format_path, parse_path

__all__ = [
    "FORMAT",
    "INDICES",
    "DEFAULT_INDICES",
    "DEFAULT_CHUNK",
    "STATUS",
    "SweepError",
    "StudyFileError",
    "ParameterPathError",
    "NothingReachableError",
    "DaskUnavailableError",
    "SweepInterrupted",
    "DesignVariable",
    "Study",
    "StudyResult",
    "load_study",
    "study_from_dict",
    "parse_path",
    "set_parameter",
    "evaluate_points",
    "evaluate_task",
    "run_study",
]

FORMAT = "pkmstiff-study/1"
TOP_KEYS = {"format", "name", "description", "robot", "variables", "combine", "points",
            "rotation", "wrench", "indices", "chunk"}
VARIABLE_KEYS = {"name", "path", "values"}
POINTS_KEYS = {"box", "n", "file", "list"}
COMBINE = ("product", "zip")
#: points per task unless the study or the caller says otherwise (a task's stiffness map is
#: evaluated in batches of :data:`pkmstiff.maps.DEFAULT_CHUNK` points)
DEFAULT_CHUNK = 1024

#: most local worker processes per core that ``workers=N`` starts (more only add overhead)
MAX_WORKERS_PER_CORE = 4
#: status codes of ``StudyResult.status``: those of :data:`pkmstiff.maps.STATUS` that an unloaded
#: evaluation gives
STATUS = {code: maps.STATUS[code] for code in (OK, NOT_EVALUATED, UNREACHABLE, SINGULAR)}

#: the indices a study can ask for: the unloaded and linear-deflection indices of
#: :data:`pkmstiff.maps.INDEX_INFO` (not the loaded ones), in its order;
#: name -> (description, unit template, needs a wrench); units use {L} (length) and {F} (force)
INDICES = {name: (meaning, unit, group == "wrench")
           for name, (group, unit, meaning) in maps.INDEX_INFO.items()
           if group in ("unloaded", "wrench")}
#: what a study keeps without an ``indices`` key (part of the study format, so spelled out here
#: rather than derived from what a map computes by default)
DEFAULT_INDICES = ("c_tx", "c_ty", "c_tz", "c_rx", "c_ry", "c_rz",
                   "c_tran_max", "k_tran_min", "k_tran_cond")
DEFAULT_WRENCH_INDICES = ("defl_t", "defl_r")

_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_FLOAT = re.compile(rf"^\s*{_NUMBER}\s*$")  # YAML 1.1 reads 7e4 and 2.1e5 as strings


# -- errors -------------------------------------------------------------------------------------------
# -- parameter paths ----------------------------------------------------------------------------------
def _walk(data, tokens, path: str, where: dict):
    """The container holding the last token of ``tokens`` (every earlier step must exist)."""
    node = data
    for i, t in enumerate(tokens[:-1]):
        node = _step(node, t, tokens[:i], path, where, last=False)
    last = tokens[-1]
    if isinstance(last, int):
        _step(node, last, tokens[:-1], path, where, last=False)
    elif not isinstance(node, dict):
        raise ParameterPathError(
            f"parameter path {path!r}: {format_path(tokens[:-1]) or 'the robot file'} is a "
            f"{type(node).__name__}, not a mapping, so it has no key {last!r}", path=path, **where)
    return node


def _step(node, t, before, path, where, last):
    at = format_path(before) or "the robot file"
    if isinstance(t, int):
        if not isinstance(node, list):
            raise ParameterPathError(f"parameter path {path!r}: {at} is a "
                                     f"{type(node).__name__}, not a list, so [{t}] does not apply",
                                     path=path, **where)
        if not -len(node) <= t < len(node):
            raise ParameterPathError(f"parameter path {path!r}: {at} has {len(node)} items, "
                                     f"no [{t}]", path=path, **where)
        return node[t]
    if not isinstance(node, dict):
        raise ParameterPathError(f"parameter path {path!r}: {at} is a {type(node).__name__}, "
                                 f"not a mapping, so it has no key {t!r}", path=path, **where)
    if t not in node:
        keys = sorted(str(k) for k in node)
        close = difflib.get_close_matches(t, keys, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise ParameterPathError(f"parameter path {path!r}: {at} has no key {t!r}{hint}; its keys: "
                                 f"{', '.join(keys) or '(none)'}", path=path, **where)
    return node[t]


def set_parameter(data, path, value, *, where=None):
    """Set the value at a parameter path of a parsed robot file, in place.

    ``path`` is a string or the tuple of :func:`parse_path`. Every step but the last must exist; the
    last may be a new key of a mapping (e.g. an optional ``model`` of a beam), which the robot reader
    then validates. Objects shared by YAML aliases (``&chain`` ... ``*chain``) are shared in ``data``
    too, so one assignment changes every chain that aliases them.

    Raises :class:`ParameterPathError` naming the path."""
    where = where or {}
    tokens = parse_path(path) if isinstance(path, str) else tuple(path)
    text = path if isinstance(path, str) else format_path(tokens)
    parent = _walk(data, tokens, text, where)
    parent[tokens[-1]] = value
    return data


def _check_path(data, path: str, where: dict):
    """Resolve every step of ``path`` but the last, which may be new in a mapping."""
    try:
        tokens = parse_path(path)
    except ValueError as exc:
        raise ParameterPathError(str(exc), path=path, **where) from None
    _walk(data, tokens, path, where)
    return tokens


# -- the study ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class DesignVariable:
    """One design variable: its name, the parameter path(s) it sets (all to the same value) and its
    values (any YAML value; numbers as float)."""

    name: str
    paths: tuple          # tuple of str
    values: tuple
    tokens: tuple = ()    # parsed paths, one tuple per path

    @property
    def numeric(self) -> bool:
        return all(_is_number(v) for v in self.values)


@dataclass(frozen=True, eq=False)
class Study:
    """A parsed design study (see :func:`load_study`).

    Attributes
    ----------
    name : str
    robot_data : dict
        The base robot file's parsed contents (never modified; variants are deep copies).
    robot_source : str
        Path of the base robot file (for error messages and its own relative paths).
    variables : tuple of DesignVariable
    combine : ``"product"`` (full factorial, first variable slowest) or ``"zip"``
    points : ndarray (P, 3)
        Tool points, world frame, robot length unit.
    rotation : ndarray (P, 3)
        Platform orientation per point, rotation vector in rad (world frame).
    wrench : ndarray (6,) or None
        External wrench (force, moment) at the tool point, world frame, for the ``defl_*`` indices.
    indices : tuple of str
        Names from :data:`INDICES`.
    chunk : int or None
        Points per task from the study file (None: :data:`DEFAULT_CHUNK`).
    source : str or None
        The study file.
    """

    name: str
    robot_data: dict
    robot_source: str
    variables: tuple
    combine: str
    points: np.ndarray
    rotation: np.ndarray
    wrench: np.ndarray | None
    indices: tuple
    chunk: int | None = None
    source: str | None = None
    description: str | None = None

    @property
    def n_points(self) -> int:
        return len(self.points)

    def variants(self) -> list:
        """The variants in order: a list of tuples, one value per variable."""
        values = [v.values for v in self.variables]
        if not values:
            return [()]
        if self.combine == "zip":
            return list(zip(*values))
        return list(itertools.product(*values))

    @property
    def n_variants(self) -> int:
        if not self.variables:
            return 1
        if self.combine == "zip":
            return min(len(v.values) for v in self.variables)
        return math.prod(len(v.values) for v in self.variables)

    def robot_dict(self, variant) -> dict:
        """A deep copy of the base robot file's contents with ``variant`` (one value per variable)
        applied. YAML aliases stay shared in the copy."""
        data = copy.deepcopy(self.robot_data)
        for var, value in zip(self.variables, variant):
            for tokens, path in zip(var.tokens, var.paths):
                set_parameter(data, tokens, copy.deepcopy(value),
                              where={"file": self.source, "key": f"variables ({var.name})"})
        return data

    def robot(self, variant):
        """The :class:`~pkmstiff.model.Robot` of one variant."""
        from .robotfile import robot_from_dict

        return robot_from_dict(self.robot_dict(variant), self.robot_source)

    def units(self) -> dict:
        """Units of the base robot file, e.g. ``{"length": "mm", "force": "N"}``."""
        units = self.robot_data.get("units") or {}
        return {"length": units.get("length", "mm"), "force": units.get("force", "N")}

    def index_units(self) -> tuple:
        u = self.units()
        return tuple(maps.index_unit(i, u) for i in self.indices)

    def to_dict(self) -> dict:
        """A JSON-able description of the study (for provenance in the results)."""
        return {"format": FORMAT, "name": self.name, "source": self.source,
                "robot": self.robot_source, "combine": self.combine,
                "variables": [{"name": v.name, "path": list(v.paths), "values": list(v.values)}
                              for v in self.variables],
                "n_points": self.n_points, "indices": list(self.indices),
                "wrench": None if self.wrench is None else self.wrench.tolist(),
                "chunk": self.chunk}


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _numberish(v):
    """YAML 1.1 reads 7e4 as a string: turn number-looking strings into floats, ints into floats."""
    if isinstance(v, str) and _FLOAT.match(v):
        return float(v)
    if _is_number(v):
        return float(v)
    return v


def _number(v, file, key, *, positive=False, integer=False):
    v = _numberish(v)
    if not _is_number(v) or not math.isfinite(v):
        raise StudyFileError(f"expected a finite number, got {v!r}", file=file, key=key)
    if integer and v != int(v):
        raise StudyFileError(f"expected an integer, got {v!r}", file=file, key=key)
    if positive and v <= 0:
        raise StudyFileError(f"must be positive, got {v!r}", file=file, key=key)
    return int(v) if integer else float(v)


def _vector(v, n, file, key):
    if not isinstance(v, list) or len(v) != n:
        raise StudyFileError(f"expected a list of {n} numbers, got {v!r}", file=file, key=key)
    return np.array([_number(x, file, f"{key}[{i}]") for i, x in enumerate(v)])


def _known_keys(data, allowed, file, key, what):
    unknown = [str(k) for k in data if k not in allowed]
    if unknown:
        k = unknown[0]
        close = difflib.get_close_matches(k, sorted(allowed), n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        raise StudyFileError(f"unknown key {k!r}{hint} in {what}; allowed keys: "
                             f"{', '.join(sorted(allowed))}", file=file,
                             key=f"{key}.{k}" if key else k)


def _read_yaml(path: Path, what: str, error):
    from .robotfile import read_yaml  # the safe loader that also rejects repeated keys

    return read_yaml(path, what, error)


def _values(spec, file, key) -> tuple:
    """A variable's values: a non-empty list, or {linspace: [start, stop, num]} / {geomspace: ...}."""
    if isinstance(spec, list):
        if not spec:
            raise StudyFileError("values must not be empty", file=file, key=key)
        return tuple(_numberish(v) for v in spec)
    if isinstance(spec, dict) and len(spec) == 1 and next(iter(spec)) in ("linspace", "geomspace"):
        (kind, args), = spec.items()
        k = f"{key}.{kind}"
        if not isinstance(args, list) or len(args) != 3:
            raise StudyFileError(f"{kind} is [start, stop, num], got {args!r}", file=file, key=k)
        start, stop = _number(args[0], file, f"{k}[0]"), _number(args[1], file, f"{k}[1]")
        num = _number(args[2], file, f"{k}[2]", positive=True, integer=True)
        _check_memory(num * 40, f"{num:,} values of a design variable", file, f"{k}[2]")
        if kind == "geomspace" and (start <= 0 or stop <= 0):
            raise StudyFileError("geomspace needs positive start and stop", file=file, key=k)
        fn = np.linspace if kind == "linspace" else np.geomspace
        return tuple(float(v) for v in fn(start, stop, num))
    raise StudyFileError("values is a list (e.g. [12.0, 15.6, 20.0]) or {linspace: [start, stop, "
                         f"num]}} or {{geomspace: [start, stop, num]}}, got {spec!r}",
                         file=file, key=key)


def _check_memory(need: int, what: str, file, key) -> None:
    """Refuse (ResourceLimitError naming the file and key) what would not fit in memory."""
    free = available_memory()
    if free is not None and need > free:
        where = ": ".join(str(w) for w in (file, key) if w)
        raise ResourceLimitError(f"{where}: {what} need {format_bytes(need)} of memory and "
                                 f"{format_bytes(free)} is available; make the study smaller",
                                 estimate=need)


def _check_size(study, chunk: int) -> None:
    """Refuse a run whose result arrays and task list would not fit in memory, before either is
    allocated: values (V, P, k) float64, status (V, P) int8, and about 200 B per task (its slice
    and bookkeeping; a Dask future costs more on the scheduler)."""
    V, P, k = study.n_variants, study.n_points, len(study.indices)
    tasks = V * -(-P // chunk)
    need = V * P * (8 * k + 1) + 200 * tasks
    free = available_memory()
    if free is not None and need > free:
        raise ResourceLimitError(
            f"{study.source or 'the study'}: {V:,} variant(s) x {P:,} point(s) x {k} indices need "
            f"about {format_bytes(need)} of memory for the results ({tasks:,} tasks of {chunk:,} "
            f"points) and {format_bytes(free)} is available; use fewer variants, points or "
            "indices", estimate=need)


def _read_points_file(path: Path, file, key):
    """Points from .npy or a text table (comma or whitespace separated, '#' comments, optional
    header line): 3 columns (x y z) or 6 (x y z rx ry rz)."""
    try:
        if path.suffix == ".npy":
            arr = np.load(path, allow_pickle=False)
        else:
            text = path.read_text(encoding="utf-8")
            lines = [ln.split("#", 1)[0].strip() for ln in text.splitlines()]
            lines = [ln for ln in lines if ln]
            rows = [re.split(r"[,;\s]+", ln) for ln in lines]
            if rows and not all(_FLOAT.match(t) for t in rows[0]):
                rows = rows[1:]  # a header line
            bad = [i for i, r in enumerate(rows) if not all(_FLOAT.match(t) for t in r)]
            if bad:
                raise StudyFileError(f"points file {str(path)!r}: data row {bad[0] + 1} is not all "
                                     "numbers", file=file, key=key)
            if len({len(r) for r in rows}) > 1:
                raise StudyFileError(f"points file {str(path)!r}: rows have different numbers of "
                                     "columns", file=file, key=key)
            arr = np.array([[float(t) for t in r] for r in rows], dtype=float)
    except OSError as exc:
        raise StudyFileError(f"cannot read points file {str(path)!r}: {exc.strerror or exc}",
                             file=file, key=key) from None
    except ValueError as exc:
        raise StudyFileError(f"cannot read points file {str(path)!r}: {exc}", file=file,
                             key=key) from None
    arr = np.asarray(arr, dtype=float)
    if arr.ndim != 2 or arr.shape[1] not in (3, 6) or len(arr) == 0:
        raise StudyFileError(f"points file {str(path)!r} must hold a table of 3 columns (x y z) or "
                             f"6 (x y z rx ry rz), got shape {arr.shape}", file=file, key=key)
    if not np.isfinite(arr).all():
        raise StudyFileError(f"points file {str(path)!r} holds non-finite numbers", file=file, key=key)
    return arr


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


def _points(spec, base: Path, file):
    key = "points"
    if not isinstance(spec, dict):
        raise StudyFileError("points is {box: [x0, x1, y0, y1, z0, z1], n: N}, {file: PATH} or "
                             f"{{list: [[x, y, z], ...]}}, got {spec!r}", file=file, key=key)
    _known_keys(spec, POINTS_KEYS, file, key, "points")
    kinds = [k for k in ("box", "file", "list") if k in spec]
    if len(kinds) != 1:
        raise StudyFileError("points needs exactly one of box, file or list", file=file, key=key)
    kind = kinds[0]
    if kind != "box" and "n" in spec:
        raise StudyFileError("n goes with box only", file=file, key=f"{key}.n")
    if kind == "box":
        box = _vector(spec["box"], 6, file, f"{key}.box")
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
        n = [_number(v, file, f"{key}.n", positive=True, integer=True) for v in n]
        counts = [1 if lo == hi else k for lo, hi, k in zip(box[0::2], box[1::2], n)]
        total = math.prod(counts)
        if total > maps.MAX_POINTS:
            raise ResourceLimitError(f"{file}: {key}.n: a box grid of "
                                     f"{' x '.join(map(str, counts))} points is more than a study "
                                     "can hold; use fewer points per axis", estimate=total)
        # positions, rotations and their contiguous copy: 3 x 24 B per point while reading
        _check_memory(total * 72, f"a box grid of {' x '.join(f'{c:,}' for c in counts)} = "
                      f"{total:,} points", file, f"{key}.n")
        return box_grid(box, n), None
    if kind == "list":
        rows = spec["list"]
        if not isinstance(rows, list) or not rows:
            raise StudyFileError("list is a non-empty list of [x, y, z] points", file=file,
                                 key=f"{key}.list")
        return np.array([_vector(r, 3, file, f"{key}.list[{i}]") for i, r in enumerate(rows)]), None
    name = spec["file"]
    if not isinstance(name, str):
        raise StudyFileError(f"file is a path (string), got {name!r}", file=file, key=f"{key}.file")
    path = Path(name) if Path(name).is_absolute() else base / name
    arr = _read_points_file(path, file, f"{key}.file")
    return arr[:, :3].copy(), (arr[:, 3:].copy() if arr.shape[1] == 6 else None)


def study_from_dict(data, source=None, *, base_dir=None) -> Study:
    """Build a :class:`Study` from the parsed contents of a study file.

    ``base_dir`` is the folder relative paths (robot, points file) refer to: default the study file's
    folder, or the current folder without ``source``. Reads the base robot file and checks every
    parameter path against it; raises :class:`StudyFileError` / :class:`ParameterPathError`."""
    file = source
    base = Path(base_dir) if base_dir is not None else (Path(source).parent if source else Path.cwd())
    if not isinstance(data, dict):
        raise StudyFileError(f"a study file is a mapping (key: value), got {type(data).__name__}",
                             file=file)
    _known_keys(data, TOP_KEYS, file, None, "the study file")
    if data.get("format") != FORMAT:
        if "format" not in data:
            raise StudyFileError(f"missing; a study file starts with 'format: {FORMAT}'", file=file,
                                 key="format")
        hint = " (this is a robot file; a study names one under 'robot:')" \
            if data.get("format") == "pkmstiff/1" else ""
        raise StudyFileError(f"expected format: {FORMAT}, got {data['format']!r}{hint}", file=file,
                             key="format")
    # robot
    robot_name = data.get("robot")
    if not isinstance(robot_name, str) or not robot_name:
        raise StudyFileError("the path of the base robot file (relative to the study file) is "
                             f"required, got {robot_name!r}", file=file, key="robot")
    robot_path = Path(robot_name) if Path(robot_name).is_absolute() else base / robot_name
    def robot_error(message, file=None):
        return StudyFileError(f"{message} ({file})", file=source, key="robot")

    robot_data = _read_yaml(robot_path, "robot file", robot_error)
    if not isinstance(robot_data, dict):
        raise StudyFileError(f"the robot file {str(robot_path)!r} does not hold a mapping",
                             file=file, key="robot")
    name = data.get("name", Path(source).stem if source else "study")
    if not isinstance(name, str):
        raise StudyFileError(f"name must be a string, got {name!r}", file=file, key="name")
    description = data.get("description")
    # variables
    raw = data.get("variables", [])
    if raw is None:
        raw = []
    if not isinstance(raw, list):
        raise StudyFileError("variables is a list of {name, path, values} mappings", file=file,
                             key="variables")
    variables, names = [], set()
    for i, v in enumerate(raw):
        key = f"variables[{i}]"
        if not isinstance(v, dict):
            raise StudyFileError("a variable is a mapping {name: ..., path: ..., values: [...]}",
                                 file=file, key=key)
        _known_keys(v, VARIABLE_KEYS, file, key, "a variable")
        for k in ("path", "values"):
            if k not in v:
                raise StudyFileError(f"a variable needs path and values; missing {k}", file=file,
                                     key=key)
        paths = v["path"] if isinstance(v["path"], list) else [v["path"]]
        if not paths or not all(isinstance(p, str) for p in paths):
            raise StudyFileError(f"path is a parameter path (string) or a list of them, got "
                                 f"{v['path']!r}", file=file, key=f"{key}.path")
        tokens = tuple(_check_path(robot_data, p, {"file": file, "key": f"{key}.path"})
                       for p in paths)
        vname = v.get("name", paths[0])
        if not isinstance(vname, str) or not vname:
            raise StudyFileError(f"name must be a non-empty string, got {vname!r}", file=file,
                                 key=f"{key}.name")
        if vname in names:
            raise StudyFileError(f"two variables are named {vname!r}", file=file, key=f"{key}.name")
        names.add(vname)
        variables.append(DesignVariable(vname, tuple(paths), _values(v["values"], file,
                                                                     f"{key}.values"), tokens))
    combine = data.get("combine", "product")
    if combine not in COMBINE:
        raise StudyFileError(f"combine is one of {', '.join(COMBINE)}, got {combine!r}", file=file,
                             key="combine")
    if combine == "zip" and len({len(v.values) for v in variables}) > 1:
        raise StudyFileError("combine: zip needs the same number of values for every variable, got "
                             + ", ".join(f"{v.name}: {len(v.values)}" for v in variables),
                             file=file, key="combine")
    # points, rotation, wrench
    if "points" not in data:
        raise StudyFileError("the workspace points are required, e.g. {box: [-100, 100, -100, "
                             "100, -100, 100], n: 5}", file=file, key="points")
    points, rotations = _points(data["points"], base, file)
    if "rotation" in data and data["rotation"] is not None:
        if rotations is not None:
            raise StudyFileError("the points file gives a rotation per point (6 columns); remove "
                                 "the rotation key", file=file, key="rotation")
        rotations = np.broadcast_to(_vector(data["rotation"], 3, file, "rotation"), points.shape)
    if rotations is None:
        rotations = np.zeros_like(points)
    rotations = np.ascontiguousarray(rotations, dtype=float)
    wrench = None
    if data.get("wrench") is not None:
        wrench = _vector(data["wrench"], 6, file, "wrench")
    # indices
    indices = data.get("indices")
    if indices is None:
        indices = list(DEFAULT_INDICES) + (list(DEFAULT_WRENCH_INDICES) if wrench is not None else [])
    if not isinstance(indices, list) or not indices or not all(isinstance(s, str) for s in indices):
        raise StudyFileError(f"indices is a non-empty list of names: {', '.join(INDICES)}",
                             file=file, key="indices")
    for j, s in enumerate(indices):
        if s not in INDICES:
            close = difflib.get_close_matches(s, list(INDICES), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise StudyFileError(f"unknown index {s!r}{hint}; known: {', '.join(INDICES)}",
                                 file=file, key=f"indices[{j}]")
        if INDICES[s][2] and wrench is None:
            raise StudyFileError(f"index {s!r} needs a wrench: add wrench: [Fx, Fy, Fz, Mx, My, Mz]",
                                 file=file, key=f"indices[{j}]")
    if len(set(indices)) != len(indices):
        raise StudyFileError("indices are listed twice", file=file, key="indices")
    chunk = data.get("chunk")
    if chunk is not None:
        chunk = _number(chunk, file, "chunk", positive=True, integer=True)
    return Study(name=name, robot_data=robot_data, robot_source=str(robot_path),
                 variables=tuple(variables), combine=combine, points=points, rotation=rotations,
                 wrench=wrench, indices=tuple(indices), chunk=chunk,
                 source=None if source is None else str(source), description=description)


def load_study(path) -> Study:
    """Read a study file (format ``pkmstiff-study/1``, see ``docs/sweep.md``)."""
    path = Path(path)
    data = _read_yaml(path, "study file", StudyFileError)
    if data is None:
        raise StudyFileError(f"the file is empty; a study file starts with 'format: {FORMAT}'",
                             file=str(path))
    return study_from_dict(data, source=str(path))


# -- evaluation ---------------------------------------------------------------------------------------
def evaluate_points(robot, points, rotation=None, wrench=None, indices=DEFAULT_INDICES):
    """Stiffness indices of one robot at a batch of tool poses: the columns ``indices`` of
    :func:`pkmstiff.maps.stiffness_map` (which computes the optional ones, ``k_rot_min`` and
    ``defl_tx`` ... ``defl_rz``, on request).

    Parameters
    ----------
    robot : Robot
    points : (n, 3) tool points, world frame, robot length unit.
    rotation : (n, 3) or (3,) platform rotation vectors (rad), default zero.
    wrench : (6,) external wrench (force, moment) at the tool point, world frame, or None (needed by
        the ``defl_*`` indices).
    indices : sequence of names from :data:`INDICES`.

    Returns
    -------
    values : (n, len(indices)) float64, NaN where status is not 0.
    status : (n,) int8, 0 ok, 2 unreachable (IK found no exact solution), 3 singular stiffness.

    Raises :class:`SweepError` for a name not in :data:`INDICES` or a ``defl_*`` index without a
    wrench.
    """
    names = tuple(indices)
    for name in names:
        if name not in INDICES:
            raise SweepError(f"unknown index {name!r}; known: {', '.join(INDICES)}")
        if INDICES[name][2] and wrench is None:
            raise SweepError(f"index {name!r} needs a wrench")
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    if rotation is not None and np.shape(rotation) != (3,):
        rotation = np.broadcast_to(np.asarray(rotation, dtype=float), points.shape)
    m = maps.stiffness_map(robot, points, rotation=rotation, wrench=wrench, matrices=(),
                           on_interrupt="raise",
                           extra_indices=[k for k in names if k in maps.OPTIONAL_INDICES])
    values = np.full((len(points), len(names)), np.nan)
    for j, name in enumerate(names):
        values[:, j] = m.indices[name]
    return values, m.status.astype(np.int8)


def evaluate_task(robot_data, robot_source, assignments, points, rotation, wrench, indices):
    """One task of a sweep: build the variant's robot and evaluate a chunk of points.

    robot_data : dict, the base robot file's contents (not modified).
    robot_source : str, the robot file's path (error messages, relative ``file:`` springs).
    assignments : tuple of (tuple of parsed paths, value), one per design variable.
    points, rotation : (n, 3) each.  wrench : (6,) or None.  indices : tuple of str.

    Returns ``(values (n, k) float64, status (n,) int8)`` as :func:`evaluate_points`. A pure function
    of its arguments: the same inputs give the same bits on any worker."""
    robot = _variant_robot(robot_data, robot_source, assignments)
    return evaluate_points(robot, points, rotation, wrench, indices)


#: robots built by this process, keyed by a digest of (robot file contents, source, assignments):
#: the chunks of one variant that land on the same process build its robot once
_ROBOTS: dict = {}
_ROBOT_CACHE_SIZE = 8


def _variant_robot(robot_data, robot_source, assignments):
    import hashlib
    import pickle

    from .robotfile import robot_from_dict

    key = hashlib.sha256(pickle.dumps((robot_data, robot_source, assignments), protocol=4)).hexdigest()
    robot = _ROBOTS.get(key)
    if robot is None:
        data = copy.deepcopy(robot_data)
        for paths, value in assignments:
            for tokens in paths:
                set_parameter(data, tokens, copy.deepcopy(value))
        robot = robot_from_dict(data, robot_source)
        while len(_ROBOTS) >= _ROBOT_CACHE_SIZE:
            _ROBOTS.pop(next(iter(_ROBOTS)))
        _ROBOTS[key] = robot
    return robot


# -- results ------------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class StudyResult:
    """Results of :func:`run_study`.

    Attributes
    ----------
    study : Study
    variants : list of tuples, one value per variable (V variants)
    values : ndarray (V, P, k) float64
        Index values per variant, point and index (units :attr:`units`); NaN where status != 0.
    status : ndarray (V, P) int8
        0 ok, 1 not evaluated (interrupted run), 2 unreachable, 3 singular stiffness
        (:data:`STATUS`, the codes of :mod:`pkmstiff.maps`).
    chunk : int, points per task used
    scheduler : str, where it ran (``"in-process"``, ``"local-cluster (N workers)"`` or the address)
    elapsed : float, seconds
    """

    study: Study
    variants: list
    values: np.ndarray
    status: np.ndarray
    chunk: int
    scheduler: str
    elapsed: float

    @property
    def indices(self) -> tuple:
        return self.study.indices

    @property
    def units(self) -> tuple:
        return self.study.index_units()

    @property
    def points(self) -> np.ndarray:
        return self.study.points

    @property
    def valid(self) -> np.ndarray:
        """(V, P) bool: reachable and non-singular."""
        return self.status == OK

    def variant_table(self) -> np.ndarray:
        """(V, n_variables) float: the variants' values (NaN for non-numeric values)."""
        nv = len(self.study.variables)
        table = np.full((len(self.variants), nv), np.nan)
        for i, var in enumerate(self.variants):
            for j, v in enumerate(var):
                if _is_number(v):
                    table[i, j] = v
        return table

    def variant_labels(self) -> np.ndarray:
        """(V, n_variables) str: the variants' values as text."""
        return np.array([[_label(v) for v in var] for var in self.variants], dtype=str).reshape(
            len(self.variants), len(self.study.variables))

    def summary(self) -> dict:
        """Per-variant statistics over the valid points.

        Returns a dict of arrays: ``min``, ``mean``, ``max`` (V, k) (NaN for a variant without a valid
        point), ``reachable_fraction``, ``valid_fraction`` (V,) over the evaluated points, and
        ``n_valid``, ``n_unreachable``, ``n_singular``, ``n_evaluated`` (V,) int."""
        valid = self.valid
        n_valid = valid.sum(axis=1)
        evaluated = (self.status != NOT_EVALUATED).sum(axis=1)
        V, _, k = self.values.shape
        mn, mean, mx = (np.full((V, k), np.nan) for _ in range(3))
        for i in range(V):
            if n_valid[i]:
                sel = self.values[i][valid[i]]
                mn[i], mean[i], mx[i] = sel.min(axis=0), sel.mean(axis=0), sel.max(axis=0)
        n_unreach = (self.status == UNREACHABLE).sum(axis=1)
        denom = np.maximum(evaluated, 1)
        return {"min": mn, "mean": mean, "max": mx,
                "reachable_fraction": np.where(evaluated > 0, (evaluated - n_unreach) / denom, np.nan),
                "valid_fraction": np.where(evaluated > 0, n_valid / denom, np.nan),
                "n_valid": n_valid, "n_unreachable": n_unreach,
                "n_singular": (self.status == SINGULAR).sum(axis=1), "n_evaluated": evaluated}

    def summary_table(self) -> str:
        """The per-variant summary as a text table (one row per variant and index)."""
        s = self.summary()
        names = [v.name for v in self.study.variables]
        labels = self.variant_labels()
        w = [max(len(n), *(len(lbl) for lbl in labels[:, j])) for j, n in enumerate(names)]
        iw = max(len("index"), *(len(i) for i in self.indices))
        uw = max(len("unit"), *(len(u) for u in self.units))
        head = (f"{'variant':>7}  " + "  ".join(f"{n:>{w[j]}}" for j, n in enumerate(names))
                + f"  {'reachable':>9}  {'valid':>6}  {'index':<{iw}}  {'min':>11}  {'mean':>11}  "
                  f"{'max':>11}  {'unit':<{uw}}")
        lines = [head, "-" * len(head)]
        for i in range(len(self.variants)):
            vals = "  ".join(f"{labels[i, j]:>{w[j]}}" for j in range(len(names)))
            frac = (f"{100 * s['reachable_fraction'][i]:8.1f}%  {100 * s['valid_fraction'][i]:5.1f}%"
                    if s["n_evaluated"][i] else f"{'-':>9}  {'-':>6}")
            for j, (name, unit) in enumerate(zip(self.indices, self.units)):
                stats = "  ".join(f"{x:11.4g}" if np.isfinite(x) else f"{'-':>11}"
                                  for x in (s["min"][i, j], s["mean"][i, j], s["max"][i, j]))
                if j == 0:
                    lines.append(f"{i:>7}  {vals}  {frac}  {name:<{iw}}  {stats}  {unit:<{uw}}")
                else:
                    lines.append(f"{'':>7}  {' ' * len(vals)}  {'':>9}  {'':>6}  {name:<{iw}}  "
                                 f"{stats}  {unit:<{uw}}")
        return "\n".join(lines)

    def to_json(self) -> dict:
        """A JSON-able summary (no per-point values): study, variants, per-variant statistics."""
        s = self.summary()

        def num(x):
            return float(x) if np.isfinite(x) else None

        return {
            "study": self.study.name,
            "source": self.study.source,
            "robot": self.study.robot_source,
            "scheduler": self.scheduler,
            "chunk": int(self.chunk),
            "elapsed_s": float(self.elapsed),
            "n_points": int(self.study.n_points),
            "variables": [v.name for v in self.study.variables],
            "indices": list(self.indices),
            "units": list(self.units),
            "variants": [
                {"index": i,
                 "values": {v.name: _jsonable(x) for v, x in zip(self.study.variables, var)},
                 "n_evaluated": int(s["n_evaluated"][i]),
                 "n_valid": int(s["n_valid"][i]),
                 "n_unreachable": int(s["n_unreachable"][i]),
                 "n_singular": int(s["n_singular"][i]),
                 "reachable_fraction": num(s["reachable_fraction"][i]),
                 "valid_fraction": num(s["valid_fraction"][i]),
                 "stats": {name: {"min": num(s["min"][i, j]), "mean": num(s["mean"][i, j]),
                                  "max": num(s["max"][i, j])}
                           for j, name in enumerate(self.indices)}}
                for i, var in enumerate(self.variants)],
        }

    def save_npz(self, path) -> None:
        """Write the results to an ``.npz`` file (no pickled objects; keys in ``docs/sweep.md``)."""
        from . import __version__

        s = self.summary()
        study = self.study
        arrays = {
            "values": self.values, "status": self.status,
            "points": study.points, "rotation": study.rotation,
            "indices": np.array(self.indices, dtype=str), "units": np.array(self.units, dtype=str),
            "variables": np.array([v.name for v in study.variables], dtype=str),
            "paths": np.array([" ".join(v.paths) for v in study.variables], dtype=str),
            "variants": self.variant_table(), "variant_labels": self.variant_labels(),
            "wrench": np.full(6, np.nan) if study.wrench is None else study.wrench,
            "summary_min": s["min"], "summary_mean": s["mean"], "summary_max": s["max"],
            "reachable_fraction": s["reachable_fraction"], "valid_fraction": s["valid_fraction"],
            "study_json": np.array(json.dumps(_jsonable(study.to_dict()))),
            "versions": np.array(json.dumps(_versions() | {"pkmstiff": __version__})),
        }
        try:
            with open(path, "wb") as fh:
                np.savez(fh, **arrays)
        except OSError as exc:
            raise SweepError(f"cannot write {path}: {exc.strerror or exc}") from None

    def save_csv(self, path) -> None:
        """Write one row per (variant, point): variant, variables, point, x, y, z, status, indices
        (empty where status is not ok). Floats are written with ``repr`` (round-trip exact)."""
        study = self.study
        header = (["variant"] + [v.name for v in study.variables] + ["point", "x", "y", "z",
                                                                     "rx", "ry", "rz", "status"]
                  + list(self.indices))
        labels = self.variant_labels()
        try:
            with open(path, "w", newline="", encoding="utf-8") as fh:
                w = csv.writer(fh)
                w.writerow(header)
                P = study.n_points
                pts = [[repr(float(c)) for c in np.concatenate([p, r])]
                       for p, r in zip(study.points, study.rotation)]
                for i in range(len(self.variants)):
                    lab = list(labels[i])
                    for p in range(P):
                        st = int(self.status[i, p])
                        vals = ([repr(float(x)) for x in self.values[i, p]] if st == OK
                                else [""] * len(self.indices))
                        w.writerow([i] + lab + [p] + pts[p] + [STATUS[st]] + vals)
        except OSError as exc:
            raise SweepError(f"cannot write {path}: {exc.strerror or exc}") from None


def _label(v) -> str:
    if _is_number(v):
        return f"{v:.10g}"
    if isinstance(v, str):
        return v
    return json.dumps(_jsonable(v), separators=(",", ":"))


def _jsonable(v):
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, (np.generic,)):
        return v.item()
    return v


def _versions() -> dict:
    import platform

    import scipy

    return {"numpy": np.__version__, "scipy": scipy.__version__, "python": platform.python_version(),
            "machine": platform.machine()}


# -- running ------------------------------------------------------------------------------------------
def _tasks(study: Study, chunk: int):
    """(variant index, chunk slice) pairs in order, and the assignments of each variant."""
    variants = study.variants()
    P = study.n_points
    slices = [slice(s, min(P, s + chunk)) for s in range(0, P, chunk)]
    assignments = [tuple((var.tokens, value) for var, value in zip(study.variables, variant))
                   for variant in variants]
    tasks = [(v, sl) for v in range(len(variants)) for sl in slices]
    return variants, assignments, tasks


def _check_variants(study: Study, variants) -> None:
    """Build every variant's robot once, here, so that a bad value is reported before any work."""
    from .errors import RobotFileError

    for i, variant in enumerate(variants):
        try:
            study.robot(variant)
        except (RobotFileError, ModelError) as exc:
            what = ", ".join(f"{v.name} = {_label(x)}" for v, x in zip(study.variables, variant))
            raise StudyFileError(f"variant {i} ({what}) does not give a valid robot: {exc}",
                                 file=study.source, key="variables") from None


def _dask():
    try:
        import distributed  # noqa: F401
        from dask import distributed as dd
    except ImportError:
        raise DaskUnavailableError(
            "running on Dask (scheduler or workers) needs dask.distributed: install pkmstiff[dask] "
            "(pip install 'pkmstiff[dask]')") from None
    return dd


def _worker_versions():
    """Run on each worker: the versions that decide the results' bits."""
    from . import __version__

    return _versions() | {"pkmstiff": __version__}


def _check_workers(client) -> None:
    from . import __version__

    try:
        seen = client.run(_worker_versions)
    except Exception as exc:  # e.g. pkmstiff not importable on a worker
        raise SweepError(f"the Dask workers cannot run pkmstiff ({type(exc).__name__}: {exc}); "
                         "install the same pkmstiff on every worker") from None
    here = _versions() | {"pkmstiff": __version__}
    for worker, theirs in seen.items():
        if theirs.get("pkmstiff") != here["pkmstiff"]:
            raise SweepError(f"Dask worker {worker} runs pkmstiff {theirs.get('pkmstiff')}, this "
                             f"client {here['pkmstiff']}: install the same version everywhere")
        diff = [k for k in ("numpy", "scipy", "machine") if theirs.get(k) != here[k]]
        if diff:
            import warnings

            warnings.warn(f"Dask worker {worker} differs from this client in "
                          + ", ".join(f"{k} ({theirs.get(k)} vs {here[k]})" for k in diff)
                          + ": results may differ from an in-process run in the last bits",
                          stacklevel=3)


def run_study(study, *, scheduler=None, workers=None, chunk=None, progress=None, check=True,
              connect_timeout=10.0, worker_timeout=60.0, report=None) -> StudyResult:
    """Evaluate a study: every variant at every point.

    Parameters
    ----------
    study : Study or path of a study file
    scheduler : None, ``"tcp://host:port"`` or a ``dask.distributed.Client``
        None (default, with ``workers`` None): in-process, a plain loop over the tasks (no Dask
        needed). An address: connect a Client to that running Dask scheduler. A Client: use it.
    workers : int, optional
        Start a ``LocalCluster`` with that many worker processes (one thread each) for this run and
        close it afterwards. Not together with ``scheduler``.
    chunk : int, optional
        Points per task; default the study's ``chunk`` or :data:`DEFAULT_CHUNK`. Tasks are
        (variant, consecutive chunk of points), V * ceil(P / chunk) of them.
    progress : callable(done, total), optional
        Called after each finished task.
    check : bool
        Build every variant's robot here first (reports a bad value before any work is sent out).
    connect_timeout : float
        Seconds to wait for a scheduler given by address.
    worker_timeout : float or None
        Seconds to wait for Dask workers: for the worker processes of ``workers=N`` to start, and
        for at least one worker to join a scheduler that has none. Past it,
        :class:`WorkersUnavailableError`. None waits without a bound.
    report : callable(message), optional
        Called with a one-line message at each stage of a Dask run (starting the local cluster,
        connecting, waiting for workers), e.g. :func:`pkmstiff._util.progress.status`.

    Returns
    -------
    StudyResult with values (V, P, k) and status (V, P).

    Raises
    ------
    StudyFileError, ParameterPathError : a bad study or a variant that is not a valid robot.
    NothingReachableError : no (variant, point) pair is reachable and non-singular.
    DaskUnavailableError : a scheduler or workers without dask.distributed installed.
    WorkersUnavailableError : no Dask worker came up within ``worker_timeout``.
    ResourceLimitError : the results would not fit in memory, or more worker processes than
        :data:`MAX_WORKERS_PER_CORE` per core.
    SweepInterrupted : Ctrl-C; its ``result`` holds what was finished (status 1 elsewhere).
    """
    import time

    if not isinstance(study, Study):
        study = load_study(study)
    if scheduler is not None and workers is not None:
        raise SweepError("give either a scheduler address or a number of workers, not both")
    if chunk is None:
        chunk = study.chunk or DEFAULT_CHUNK
    if isinstance(chunk, bool) or not isinstance(chunk, (int, np.integer)) or chunk < 1:
        raise SweepError(f"chunk must be a positive integer, got {chunk!r}")
    chunk = int(chunk)
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, (int, np.integer))
                                or workers < 1):
        raise SweepError(f"workers must be a positive integer, got {workers!r}")
    if workers is not None:
        import os

        cores = os.cpu_count() or 1
        if workers > MAX_WORKERS_PER_CORE * cores:
            raise ResourceLimitError(
                f"{workers} worker processes on {cores} core(s): at most "
                f"{MAX_WORKERS_PER_CORE * cores} ({MAX_WORKERS_PER_CORE} per core; each process "
                "holds its own interpreter, numpy and robot, and one per core is the efficient "
                "layout); use --workers "
                f"{cores} or a cluster (--scheduler)", estimate=workers)
    if worker_timeout is not None:
        if isinstance(worker_timeout, bool) or not isinstance(worker_timeout, (int, float)) \
                or not worker_timeout > 0 or not math.isfinite(worker_timeout):
            raise SweepError(f"worker_timeout must be a positive number of seconds or None, got "
                             f"{worker_timeout!r}")
    _check_size(study, chunk)
    variants, assignments, tasks = _tasks(study, chunk)
    if check:
        _check_variants(study, variants)
    V, P, k = len(variants), study.n_points, len(study.indices)
    values = np.full((V, P, k), np.nan)
    status = np.full((V, P), NOT_EVALUATED, dtype=np.int8)
    t0 = time.perf_counter()
    where = "in-process"

    def store(i, out):
        v, sl = tasks[i]
        values[v, sl], status[v, sl] = out

    def result():
        return StudyResult(study, variants, values, status, chunk, where, time.perf_counter() - t0)

    def args(i):
        v, sl = tasks[i]
        return (study.robot_data, study.robot_source, assignments[v], study.points[sl],
                study.rotation[sl], study.wrench, study.indices)

    try:
        if scheduler is None and workers is None:
            for i in range(len(tasks)):
                store(i, evaluate_task(*args(i)))
                if progress is not None:
                    progress(i + 1, len(tasks))
        else:
            where = _run_dask(tasks, args, store, progress, scheduler, workers, connect_timeout,
                              worker_timeout, report)
    except KeyboardInterrupt:
        raise SweepInterrupted(result()) from None
    res = result()
    if not np.any(status == OK):
        bad = "unreachable" if not np.any(status == SINGULAR) else "unreachable or singular"
        p = study.points[0]
        raise NothingReachableError(
            f"no point of any variant is reachable with a regular stiffness: all {V * P} "
            f"(variant, point) pairs are {bad} (e.g. point ({', '.join(f'{c:g}' for c in p)}) with "
            f"rotation ({', '.join(f'{c:g}' for c in study.rotation[0])})); check the points box or "
            f"file against the robot's workspace and length unit ({study.units()['length']})",
            result=res)
    return res


def _kill_stuck_workers(before) -> None:
    """Kill the Dask worker processes this process started since ``before`` (a set of
    ``multiprocessing.active_children()``) that are still alive after a failed cluster start:
    one hanging in its start-up would otherwise keep this process from exiting until it ends."""
    import multiprocessing
    import time

    # Dask may still be starting (or restarting) a process while its failure is raised: look for
    # half a second after the last one found, at most 5 s
    deadline, calm = time.monotonic() + 5.0, None
    while time.monotonic() < deadline:
        alive = [p for p in multiprocessing.active_children()
                 if p not in before and p.name.startswith("Dask Worker process")]
        for proc in alive:
            try:
                proc.kill()
                proc.join(1)
            except Exception:  # noqa: BLE001 - best effort
                pass
        now = time.monotonic()
        if alive:
            calm = None
        elif calm is None:
            calm = now
        elif now - calm > 0.5:
            break
        time.sleep(0.05)


def _wait_for_workers(client, where, timeout, say) -> None:
    """Return once the scheduler has a worker; a :class:`WorkersUnavailableError` naming the
    scheduler and the timeout when none joins within ``timeout`` seconds (None: no bound)."""
    try:
        have = len(client.scheduler_info().get("workers", {}))
    except Exception:  # noqa: BLE001 - an old scheduler: let wait_for_workers tell
        have = 0
    if have:
        return
    say(f"waiting for a Dask worker to join the scheduler at {where}"
        + ("" if timeout is None else f" (up to {timeout:g} s)"))
    try:
        client.wait_for_workers(1, timeout=timeout)
    except (TimeoutError, OSError):
        raise WorkersUnavailableError(
            f"no Dask worker joined the scheduler at {where} within {timeout:g} s; start workers "
            f"for it (dask worker {where} --nthreads 1), check that they can reach it, or wait "
            "longer (--worker-timeout SECONDS)") from None


def _run_dask(tasks, args, store, progress, scheduler, workers, connect_timeout,
              worker_timeout=None, report=None) -> str:
    dd = _dask()
    cluster = None
    own_client = False
    bound = "" if worker_timeout is None else f" (up to {worker_timeout:g} s)"

    def say(message):
        if report is not None:
            report(f"sweep: {message}")

    if workers is not None:
        say(f"starting a local Dask cluster of {int(workers)} worker process(es){bound}")
        # no dashboard; the scheduler's small HTTP server (health, metrics) on a free local port.
        # death_timeout bounds each worker's start (a process that hangs while starting would
        # otherwise be waited for without end) and its wait for the scheduler.
        import multiprocessing

        before = set(multiprocessing.active_children())
        try:
            cluster = dd.LocalCluster(n_workers=int(workers), processes=True, threads_per_worker=1,
                                      dashboard_address=None,
                                      scheduler_kwargs={"dashboard_address": "127.0.0.1:0",
                                                        "dashboard": False},
                                      **({} if worker_timeout is None
                                         else {"death_timeout": worker_timeout}))
        except Exception as exc:  # noqa: BLE001 - Dask raises RuntimeError, TimeoutError, OSError
            _kill_stuck_workers(before)
            timed_out = isinstance(exc, TimeoutError) or "Status.starting" in str(exc)
            detail = "still starting" if timed_out else f"{type(exc).__name__}: {exc}"
            raise WorkersUnavailableError(
                f"the local Dask cluster of {int(workers)} worker process(es) did not start"
                f"{' within ' + format(worker_timeout, 'g') + ' s' if worker_timeout else ''} "
                f"({detail}); the worker processes failed to start: check that "
                "'python -c \"import pkmstiff\"' works in a fresh process with this environment "
                "(PYTHONPATH, PYTHONHOME, the virtual environment), or run in-process without "
                "--workers") from None
        client = dd.Client(cluster)
        own_client = True
        where = f"local-cluster ({int(workers)} worker processes)"
    elif isinstance(scheduler, str):
        if not re.match(r"^[a-z][a-z0-9+]*://", scheduler):
            raise SweepError(f"a scheduler address looks like tcp://host:8786, got {scheduler!r}")
        say(f"connecting to the Dask scheduler at {scheduler} (up to {connect_timeout:g} s)")
        try:
            client = dd.Client(scheduler, timeout=connect_timeout)
        except (OSError, TimeoutError) as exc:
            raise SweepError(f"cannot connect to the Dask scheduler at {scheduler}: {exc}") from None
        own_client = True
        where = scheduler
    elif isinstance(scheduler, dd.Client):
        client = scheduler
        where = str(client.scheduler.address)
    else:
        raise SweepError(f"scheduler is an address like tcp://host:8786 or a dask.distributed.Client, "
                         f"got {scheduler!r}")
    try:
        _wait_for_workers(client, where, worker_timeout, say)
    except BaseException:
        if own_client:
            client.close()
        if cluster is not None:
            cluster.close()
        raise
    futures = []
    try:
        _check_workers(client)
        run = uuid.uuid4().hex[:12]
        futures = [client.submit(evaluate_task, *args(i), key=f"pkmstiff-sweep-{run}-{i}",
                                 pure=False) for i in range(len(tasks))]
        index = {f.key: i for i, f in enumerate(futures)}
        done = 0
        for fut in dd.as_completed(futures):
            store(index[fut.key], fut.result())
            fut.release()
            done += 1
            if progress is not None:
                progress(done, len(tasks))
    finally:
        if futures:
            try:
                client.cancel([f for f in futures if not f.done()])
            except Exception:  # noqa: BLE001 - best effort while shutting down
                pass
        if own_client:
            client.close()
        if cluster is not None:
            cluster.close()
    return where
