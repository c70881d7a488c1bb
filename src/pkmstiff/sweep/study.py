"""The study: the :class:`Study` it describes and the reader of the ``pkmstiff-study/1`` file
(:func:`load_study`, :func:`study_from_dict`; the format is documented in ``docs/sweep.md``).

Every error names the study file and the key (:class:`~pkmstiff.errors.StudyFileError`,
:class:`~pkmstiff.errors.ParameterPathError` for a parameter path); files are read with the strict
YAML loader :func:`pkmstiff._util.yamlio.read_yaml` (repeated keys are errors).
"""

from __future__ import annotations

import difflib
import itertools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import maps
from .._util.yamlio import read_yaml
from ..errors import StudyFileError
from .evaluate import DEFAULT_INDICES, DEFAULT_WRENCH_INDICES, INDICES
from .fields import known_keys, number, numberish, vector
from .memory import check_memory
from .points import read_points
from .variants import (TOLERANCES, DesignVariable, check_path, tolerance_tokens, variant_data,
                       variant_robot)

__all__ = ["FORMAT", "TOP_KEYS", "VARIABLE_KEYS", "COMBINE", "Study", "study_from_dict",
           "load_study"]

FORMAT = "pkmstiff-study/1"
TOP_KEYS = {"format", "name", "description", "robot", "variables", "combine", "points",
            "rotation", "wrench", "indices", "chunk", "tolerances"}
TOLERANCE_KEYS = {"translation", "rotation", "seeds"}
#: the most seeds of a tolerance study (each one a robot per design variant)
MAX_SEEDS = 100000
VARIABLE_KEYS = {"name", "path", "values"}
COMBINE = ("product", "zip")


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
        The design variables, and last, for a tolerance study (``tolerances``), the variable
        ``seed``: each design variant is evaluated once per seed, with the geometric errors
        drawn from it (:func:`pkmstiff.robotdict.perturb_geometry`).
    combine : ``"product"`` (full factorial, first variable slowest) or ``"zip"``; the seeds
        always vary fastest, over every design variant
    points : ndarray (P, 3)
        Tool points, world frame, robot length unit.
    rotation : ndarray (P, 3)
        Platform orientation per point, rotation vector in rad (world frame).
    wrench : ndarray (6,) or None
        External wrench (force, moment) at the tool point, world frame, for the ``defl_*`` indices.
    indices : tuple of str
        Names from :data:`~pkmstiff.sweep.INDICES`.
    chunk : int or None
        Points per task from the study file (None: :data:`~pkmstiff.sweep.DEFAULT_CHUNK`).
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

    def _design_and_seeds(self):
        seeds = [v for v in self.variables if v.tokens and v.tokens[0][0] == TOLERANCES]
        return [v for v in self.variables if v not in seeds], seeds

    def variants(self) -> list:
        """The variants in order: a list of tuples, one value per variable (the seed last, varying
        fastest, in a tolerance study)."""
        design, seeds = self._design_and_seeds()
        values = [v.values for v in design]
        base = [()] if not values else (list(zip(*values)) if self.combine == "zip"
                                        else list(itertools.product(*values)))
        if not seeds:
            return base
        return [b + (s,) for b in base for s in seeds[0].values]

    @property
    def n_variants(self) -> int:
        design, seeds = self._design_and_seeds()
        n = 1 if not design else (min(len(v.values) for v in design) if self.combine == "zip"
                                  else math.prod(len(v.values) for v in design))
        return n * (len(seeds[0].values) if seeds else 1)

    def _assignments(self, variant):
        return ([(var.tokens, value) for var, value in zip(self.variables, variant)],
                [{"file": self.source, "key": f"variables ({var.name})"}
                 for var in self.variables])

    def robot_dict(self, variant) -> dict:
        """A deep copy of the base robot file's contents with ``variant`` (one value per variable)
        applied (and, in a tolerance study, the seed's geometric errors). YAML aliases stay shared
        in the copy, except where the errors give each chain its own."""
        return variant_data(self.robot_data, *self._assignments(variant))

    def robot(self, variant):
        """The :class:`~pkmstiff.robot.Robot` of one variant."""
        return variant_robot(self.robot_data, self.robot_source, *self._assignments(variant))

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


# -- the file reader ----------------------------------------------------------------------------------
def load_study(path) -> Study:
    """Read a study file (format ``pkmstiff-study/1``, see ``docs/sweep.md``)."""
    path = Path(path)
    data = read_yaml(path, "study file", StudyFileError)
    if data is None:
        raise StudyFileError(f"the file is empty; a study file starts with 'format: {FORMAT}'",
                             file=str(path))
    return study_from_dict(data, source=str(path))


def study_from_dict(data, source=None, *, base_dir=None) -> Study:
    """Build a :class:`Study` from the parsed contents of a study file.

    ``base_dir`` is the folder relative paths (robot, points file) refer to: default the study file's
    folder, or the current folder without ``source``. Reads the base robot file and checks every
    parameter path against it; raises :class:`StudyFileError` / :class:`ParameterPathError`."""
    file = source
    base = Path(base_dir) if base_dir is not None else (Path(source).parent if source else Path.cwd())
    _check_format(data, file)
    robot_path, robot_data = _read_robot(data.get("robot"), base, file)
    name = data.get("name", Path(source).stem if source else "study")
    if not isinstance(name, str):
        raise StudyFileError(f"name must be a string, got {name!r}", file=file, key="name")
    variables = _read_variables(data.get("variables", []), robot_data, file)
    combine = _read_combine(data.get("combine", "product"), variables, file)
    if data.get("tolerances") is not None:
        seeds = _read_tolerances(data["tolerances"], file)
        if any(v.name == seeds.name for v in variables):
            raise StudyFileError(f"a design variable is named {seeds.name!r}, the name of the "
                                 "tolerance study's seeds; rename it", file=file, key="variables")
        variables.append(seeds)
    points, rotations = _read_poses(data, base, file)
    wrench = None
    if data.get("wrench") is not None:
        wrench = vector(data["wrench"], 6, file, "wrench")
    indices = _read_indices(data.get("indices"), wrench, file)
    chunk = data.get("chunk")
    if chunk is not None:
        chunk = number(chunk, file, "chunk", positive=True, integer=True)
    return Study(name=name, robot_data=robot_data, robot_source=str(robot_path),
                 variables=tuple(variables), combine=combine, points=points, rotation=rotations,
                 wrench=wrench, indices=tuple(indices), chunk=chunk,
                 source=None if source is None else str(source),
                 description=data.get("description"))


def _read_tolerances(raw, file) -> DesignVariable:
    """The ``tolerances`` mapping as the seed variable (:func:`tolerance_tokens`)."""
    key = "tolerances"
    if not isinstance(raw, dict):
        raise StudyFileError(f"tolerances must be a mapping with translation, rotation and "
                             f"seeds, got {raw!r}", file=file, key=key)
    known_keys(raw, TOLERANCE_KEYS, file, key, "tolerances")
    t = number(raw.get("translation", 0.0), file, f"{key}.translation")
    r = number(raw.get("rotation", 0.0), file, f"{key}.rotation")
    if t < 0 or r < 0 or (t == 0 and r == 0):
        raise StudyFileError(f"tolerances: translation and rotation are tolerances >= 0, not "
                             f"both zero; got {t!r} and {r!r}", file=file, key=key)
    if "seeds" not in raw:
        raise StudyFileError("tolerances needs seeds: a number N (seeds 0 .. N-1) or a list of "
                             "seeds", file=file, key=f"{key}.seeds")
    spec = raw["seeds"]
    if isinstance(spec, list):
        seeds = [number(s, file, f"{key}.seeds", integer=True) for s in spec]
        if not seeds or min(seeds) < 0 or len(set(seeds)) != len(seeds):
            raise StudyFileError("tolerances.seeds: a non-empty list of distinct integers >= 0",
                                 file=file, key=f"{key}.seeds")
    else:
        n = number(spec, file, f"{key}.seeds", positive=True, integer=True)
        if n > MAX_SEEDS:
            raise StudyFileError(f"tolerances.seeds: at most {MAX_SEEDS}, got {n}", file=file,
                                 key=f"{key}.seeds")
        seeds = list(range(int(n)))
    return DesignVariable(name="seed", paths=(key,), values=tuple(int(s) for s in seeds),
                          tokens=tolerance_tokens(t, r))


def _check_format(data, file) -> None:
    """A mapping of known keys whose ``format`` is :data:`FORMAT` (a robot file given as a study
    is told apart)."""
    if not isinstance(data, dict):
        raise StudyFileError(f"a study file is a mapping (key: value), got {type(data).__name__}",
                             file=file)
    known_keys(data, TOP_KEYS, file, None, "the study file")
    if data.get("format") != FORMAT:
        if "format" not in data:
            raise StudyFileError(f"missing; a study file starts with 'format: {FORMAT}'", file=file,
                                 key="format")
        hint = " (this is a robot file; a study names one under 'robot:')" \
            if data.get("format") == "pkmstiff/1" else ""
        raise StudyFileError(f"expected format: {FORMAT}, got {data['format']!r}{hint}", file=file,
                             key="format")


def _read_robot(robot_name, base: Path, file) -> tuple:
    """``(path, parsed contents)`` of the base robot file named by the study's ``robot`` key
    (relative to ``base``); read, not yet built."""
    if not isinstance(robot_name, str) or not robot_name:
        raise StudyFileError("the path of the base robot file (relative to the study file) is "
                             f"required, got {robot_name!r}", file=file, key="robot")
    robot_path = Path(robot_name) if Path(robot_name).is_absolute() else base / robot_name

    study = file

    def robot_error(message, file=None):  # read_yaml's error(message, file=robot file)
        return StudyFileError(f"{message} ({file})", file=study, key="robot")

    robot_data = read_yaml(robot_path, "robot file", robot_error)
    if not isinstance(robot_data, dict):
        raise StudyFileError(f"the robot file {str(robot_path)!r} does not hold a mapping",
                             file=file, key="robot")
    return robot_path, robot_data


def _read_variables(raw, robot_data, file) -> list:
    """The :class:`DesignVariable` list of the ``variables`` key, each path checked against the
    base robot file's contents; names unique."""
    if raw is None:
        raw = []
    if not isinstance(raw, list):
        raise StudyFileError("variables is a list of {name, path, values} mappings", file=file,
                             key="variables")
    variables, names = [], set()
    for i, v in enumerate(raw):
        var = _read_variable(v, f"variables[{i}]", robot_data, file)
        if var.name in names:
            raise StudyFileError(f"two variables are named {var.name!r}", file=file,
                                 key=f"variables[{i}].name")
        names.add(var.name)
        variables.append(var)
    return variables


def _read_variable(v, key: str, robot_data, file) -> DesignVariable:
    """One ``{name, path, values}`` mapping (at ``key``) as a :class:`DesignVariable`."""
    if not isinstance(v, dict):
        raise StudyFileError("a variable is a mapping {name: ..., path: ..., values: [...]}",
                             file=file, key=key)
    known_keys(v, VARIABLE_KEYS, file, key, "a variable")
    for k in ("path", "values"):
        if k not in v:
            raise StudyFileError(f"a variable needs path and values; missing {k}", file=file,
                                 key=key)
    paths = v["path"] if isinstance(v["path"], list) else [v["path"]]
    if not paths or not all(isinstance(p, str) for p in paths):
        raise StudyFileError(f"path is a parameter path (string) or a list of them, got "
                             f"{v['path']!r}", file=file, key=f"{key}.path")
    tokens = tuple(check_path(robot_data, p, {"file": file, "key": f"{key}.path"}) for p in paths)
    vname = v.get("name", paths[0])
    if not isinstance(vname, str) or not vname:
        raise StudyFileError(f"name must be a non-empty string, got {vname!r}", file=file,
                             key=f"{key}.name")
    return DesignVariable(vname, tuple(paths), _read_values(v["values"], file, f"{key}.values"),
                          tokens)


def _read_values(spec, file, key) -> tuple:
    """A variable's values: a non-empty list, or {linspace: [start, stop, num]} / {geomspace: ...}."""
    if isinstance(spec, list):
        if not spec:
            raise StudyFileError("values must not be empty", file=file, key=key)
        return tuple(numberish(v) for v in spec)
    if isinstance(spec, dict) and len(spec) == 1 and next(iter(spec)) in ("linspace", "geomspace"):
        (kind, args), = spec.items()
        k = f"{key}.{kind}"
        if not isinstance(args, list) or len(args) != 3:
            raise StudyFileError(f"{kind} is [start, stop, num], got {args!r}", file=file, key=k)
        start, stop = number(args[0], file, f"{k}[0]"), number(args[1], file, f"{k}[1]")
        num = number(args[2], file, f"{k}[2]", positive=True, integer=True)
        check_memory(num * 40, f"{num:,} values of a design variable", file, f"{k}[2]")
        if kind == "geomspace" and (start <= 0 or stop <= 0):
            raise StudyFileError("geomspace needs positive start and stop", file=file, key=k)
        fn = np.linspace if kind == "linspace" else np.geomspace
        return tuple(float(v) for v in fn(start, stop, num))
    raise StudyFileError("values is a list (e.g. [12.0, 15.6, 20.0]) or {linspace: [start, stop, "
                         f"num]}} or {{geomspace: [start, stop, num]}}, got {spec!r}",
                         file=file, key=key)


def _read_combine(combine, variables, file) -> str:
    """The ``combine`` key: ``product`` or ``zip`` (zip: every variable with as many values)."""
    if combine not in COMBINE:
        raise StudyFileError(f"combine is one of {', '.join(COMBINE)}, got {combine!r}", file=file,
                             key="combine")
    if combine == "zip" and len({len(v.values) for v in variables}) > 1:
        raise StudyFileError("combine: zip needs the same number of values for every variable, got "
                             + ", ".join(f"{v.name}: {len(v.values)}" for v in variables),
                             file=file, key="combine")
    return combine


def _read_poses(data, base: Path, file) -> tuple:
    """Points (P, 3) and rotations (P, 3) (contiguous float) of the ``points`` and ``rotation``
    keys: rotations from a 6-column points file, else ``rotation`` at every point, else zero."""
    if "points" not in data:
        raise StudyFileError("the workspace points are required, e.g. {box: [-100, 100, -100, "
                             "100, -100, 100], n: 5}", file=file, key="points")
    points, rotations = read_points(data["points"], base, file)
    if "rotation" in data and data["rotation"] is not None:
        if rotations is not None:
            raise StudyFileError("the points file gives a rotation per point (6 columns); remove "
                                 "the rotation key", file=file, key="rotation")
        rotations = np.broadcast_to(vector(data["rotation"], 3, file, "rotation"), points.shape)
    if rotations is None:
        rotations = np.zeros_like(points)
    return points, np.ascontiguousarray(rotations, dtype=float)


def _read_indices(indices, wrench, file) -> list:
    """The ``indices`` key (default :data:`DEFAULT_INDICES`, with a wrench also
    :data:`DEFAULT_WRENCH_INDICES`): known names, listed once, ``defl_*`` only with a wrench."""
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
    return indices
