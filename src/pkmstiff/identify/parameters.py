"""The parameters of an identification: how they are given (:class:`Parameter`, path strings,
dicts), where each one's number sits in each robot's dict (its places, with factors), its bounds,
its start value, and the coordinates the optimizer works in (log p, or p scaled by a typical
magnitude)."""

from __future__ import annotations

import dataclasses
import difflib
import math
import re
from dataclasses import dataclass

import numpy as np

from .._util.numbers import scalar
from ..errors import ModelError
from ..robotdict import parse_path
from .places import describe, format_tokens, locate
from .targets import for_robot

__all__ = ["Parameter", "as_parameter", "Setup", "setup", "start_values", "Coordinates"]


@dataclass(frozen=True)
class Parameter:
    """A parameter to identify.

    paths : the places in the robot dict that take its value: a tuple of path strings (several
        paths tie values that are not already shared by a YAML alias; see the docs), or, in a fit of
        several robots, a dict ``{robot name: paths}`` giving each robot its own paths. A path may
        be a pair ``(path, factor)``: the number there is ``factor * value`` (e.g. a bar diameter
        that is a fixed fraction of another robot's limb diameter); default factor 1. In a fit of
        several robots a path string ``"NAME:path"`` is that robot's path.
    name : str, for reports (default: the paths joined by commas).
    lower, upper : bounds in the parameter's own units (default: (0, inf) in log mode, unbounded
        in linear mode).
    log : fit log(p) (p stays positive) or p itself; None takes :func:`identify`'s ``log``.
    initial : starting value (default: the value in the file, at the first path of the first robot
        it applies to, divided by its factor).
    scale : typical magnitude of a linear parameter (the optimizer's unit step); default |initial|,
        or for an initial 0 sqrt(|M_ii M_jj|) of an off-diagonal matrix entry M_ij, else 1.
    robots : in a fit of several robots (:func:`identify` ``targets=``), the names of the robots
        whose files hold the (plain) paths; None: every robot. Not with a ``paths`` dict or
        ``"NAME:path"`` strings, which name their robots themselves.
    """

    paths: tuple
    name: str | None = None
    lower: float | None = None
    upper: float | None = None
    log: bool | None = None
    initial: float | None = None
    scale: float | None = None
    robots: tuple | None = None

    @property
    def label(self) -> str:
        if self.name:
            return self.name
        if isinstance(self.paths, dict):
            return ",".join(f"{robot}:{_entry_text(e)}" for robot, entries in self.paths.items()
                            for e in entries)
        return ",".join(_entry_text(e) for e in self.paths)


# -- how parameters are given ---------------------------------------------------------------------
def _entry_text(entry) -> str:
    """A path entry as text: the path, or ``factor*path``."""
    if isinstance(entry, str):
        return entry
    path, factor = _entry(entry)
    return path if factor == 1.0 else f"{factor:g}*{path}"


def _entry(entry) -> tuple:
    """(path, factor) of a path entry: a path string, a (path, factor) pair or {path, factor}."""
    if isinstance(entry, str):
        return entry, 1.0
    if isinstance(entry, dict) and set(entry) <= {"path", "factor"} and "path" in entry:
        path, factor = entry["path"], entry.get("factor", 1.0)
    elif isinstance(entry, (list, tuple)) and len(entry) == 2 and isinstance(entry[0], str):
        path, factor = entry
    else:
        raise ModelError(f"a parameter path is a string, a (path, factor) pair or "
                         f"{{path, factor}}, got {entry!r}")
    f = scalar(factor)
    if f is None or f == 0 or not math.isfinite(f):
        raise ModelError(f"the factor of {path!r} must be a finite non-zero number, got {factor!r}",
                         key=path)
    return path, f


def _entries(paths) -> tuple:
    """Path entries as given (a string, or a list of strings / pairs) as a tuple."""
    if isinstance(paths, str) or (isinstance(paths, (list, tuple)) and len(paths) == 2
                                  and isinstance(paths[0], str)
                                  and not isinstance(paths[1], str)):
        return (paths if isinstance(paths, str) else tuple(paths),)
    if isinstance(paths, dict) and "path" in paths:
        return (paths,)
    try:
        return tuple(tuple(e) if isinstance(e, list) else e for e in paths)
    except TypeError:
        raise ModelError(f"a parameter's paths are a path string or a list of paths, got "
                         f"{paths!r}") from None


def _normal_paths(paths):
    """A Parameter's ``paths`` normalised: a tuple of entries, or a dict robot -> tuple."""
    if isinstance(paths, dict) and "path" not in paths:
        if not paths:
            raise ModelError("a parameter's paths dict {robot: paths} is empty")
        return {str(robot): _entries(p) for robot, p in paths.items()}
    return _entries(paths)


def _robot_names(robots):
    return None if robots is None else ((robots,) if isinstance(robots, str) else tuple(robots))


def as_parameter(spec) -> Parameter:
    """The :class:`Parameter` of a spec: a Parameter, a path string (commas tie paths), a dict
    ``{path or paths, name, lower, upper or bounds, log, initial, scale, robots}`` or a list of
    paths (tied)."""
    if isinstance(spec, Parameter):
        return Parameter(_normal_paths(spec.paths), spec.name, spec.lower, spec.upper, spec.log,
                         spec.initial, spec.scale, _robot_names(spec.robots))
    if isinstance(spec, str):
        parts = tuple(p.strip() for p in spec.split(",")) if "," in spec else (spec,)
        return Parameter(parts, name=spec if "," in spec else None)
    if isinstance(spec, dict):
        unknown = set(spec) - {"path", "paths", "name", "lower", "upper", "log", "initial", "bounds",
                               "scale", "robots"}
        if unknown:
            raise ModelError(f"unknown parameter keys {sorted(unknown)}; allowed: path or paths, "
                             "name, lower, upper (or bounds: [lo, hi]), log, initial, scale, robots")
        paths = spec.get("paths", spec.get("path"))
        if paths is None:
            raise ModelError(f"parameter {spec!r} needs a path")
        lo, hi = spec.get("bounds", (spec.get("lower"), spec.get("upper")))
        return Parameter(_normal_paths(paths), spec.get("name"), lo, hi, spec.get("log"),
                         spec.get("initial"), spec.get("scale"), _robot_names(spec.get("robots")))
    if isinstance(spec, (list, tuple)) and spec and all(isinstance(p, str) for p in spec):
        return Parameter(tuple(spec))
    raise ModelError(f"a parameter is a path string, a list of paths (tied), a dict or a "
                     f"Parameter, got {spec!r}")


# -- where each parameter goes --------------------------------------------------------------------
def _places(par, robots, prefixed) -> list:
    """Per robot, the (path, factor) places of a parameter (an empty list where it does not
    apply). ``prefixed``: paths ``"NAME:path"`` name their robot (a fit given ``targets``)."""
    names = [r.name for r in robots]
    out = [[] for _ in robots]

    def index(name):
        if name in names:
            return names.index(name)
        lower = {n.lower(): n for n in names}
        close = difflib.get_close_matches(str(name).lower(), list(lower), n=1)
        hint = f"; did you mean {lower[close[0]]!r}?" if close else ""
        raise ModelError(f"parameter {par.label!r}: {name!r} is not a robot of this fit "
                         f"(robots: {', '.join(names)}){hint}", key=str(name))

    if isinstance(par.paths, dict):
        if par.robots is not None:
            raise ModelError(f"parameter {par.label!r}: its paths {{robot: paths}} name the robots; "
                             "give no robots as well", key=par.label)
        for name, entries in par.paths.items():
            out[index(name)].extend(_entry(e) for e in entries)
        return out
    entries = [_entry(e) for e in par.paths]
    if prefixed:
        split = []
        for path, factor in entries:
            robot = next((n for n in sorted(names, key=len, reverse=True)
                          if path.startswith(n + ":")), None)
            if robot is None and ":" in re.split(r"[.\[]", path, maxsplit=1)[0]:
                index(path.split(":", 1)[0])
            split.append((robot, path[len(robot) + 1:].strip() if robot else path, factor))
        if any(r is not None for r, _, _ in split):
            if not all(r is not None for r, _, _ in split):
                raise ModelError(f"parameter {par.label!r}: either every path names its robot "
                                 "('NAME:path') or none does", key=par.label)
            if par.robots is not None:
                raise ModelError(f"parameter {par.label!r}: its 'NAME:path' paths name the robots; "
                                 "give no robots as well", key=par.label)
            for robot, path, factor in split:
                out[names.index(robot)].append((path, factor))
            return out
    if par.robots is None:
        which = range(len(robots))
    else:
        if not par.robots:
            raise ModelError(f"parameter {par.label!r} applies to no robot (robots is empty)",
                             key=par.label)
        which = [index(r) for r in par.robots]
    for k in which:
        out[k].extend(entries)
    return out


@dataclass
class Setup:
    """The parameters of a fit, normalised and placed.

    params : list of :class:`Parameter` (bounds given to :func:`identify` applied).
    places : ``places[i][k]``, the (path, factor) places of parameter i in robot k.
    paths_of, factors_of : per parameter, its paths as reported (``"robot:path"`` in a fit of
        several robots) and their factors.
    starts : per parameter, the start value given to :func:`identify` (``initial``) or None.
    """

    params: list
    places: list
    paths_of: list
    factors_of: list
    starts: list


def setup(parameters, robots, bounds, initial, *, prefixed: bool) -> Setup:
    """The :class:`Setup` of :func:`identify`'s ``parameters``, ``bounds`` and ``initial`` for the
    fit's ``robots`` (``prefixed``: the fit was given ``targets``, so paths may name robots)."""
    if not parameters:
        raise ModelError("give at least one parameter to identify")
    params = [as_parameter(p) for p in parameters]
    labels = [p.label for p in params]
    if len(set(labels)) != len(labels):
        dup = sorted({x for x in labels if labels.count(x) > 1})
        raise ModelError(f"parameter listed twice: {', '.join(dup)}", key=dup[0])
    places = [_places(par, robots, prefixed) for par in params]
    for par, where in zip(params, places):
        if not any(where):
            raise ModelError(f"parameter {par.label!r} has no paths", key=par.label)
    if len(robots) > 1:
        paths_of = [tuple(f"{r.name}:{path}" for r, here in zip(robots, where) for path, _ in here)
                    for where in places]
    else:
        paths_of = [tuple(path for path, _ in where[0]) for where in places]
    factors_of = [tuple(f for here in where for _, f in here) for where in places]
    for i, b in enumerate(_per_parameter(bounds, "bounds", params, paths_of)):
        if b is not None:
            lo, hi = b
            params[i] = dataclasses.replace(params[i], lower=lo, upper=hi)
    starts = _per_parameter(initial, "initial", params, paths_of)
    return Setup(params, places, paths_of, factors_of, starts)


def _per_parameter(arg, what, params, paths_of) -> list:
    """Per parameter, the entry of ``arg`` for it (None where none): ``arg`` is None, a dict
    ``{name or path: entry}`` or a list with one entry per parameter."""
    if arg is None:
        return [None] * len(params)
    labels = [p.label for p in params]
    if isinstance(arg, dict):
        lookup = {}
        for k, v in arg.items():
            hits = [i for i, p in enumerate(params)
                    if k == p.label or k in paths_of[i]
                    or (not isinstance(p.paths, dict)
                        and k in [_entry(e)[0] for e in p.paths])]
            if not hits:
                raise ModelError(f"{what} given for {k!r}, which is not a parameter "
                                 f"(parameters: {', '.join(labels)})", key=k)
            lookup[hits[0]] = v
        return [lookup.get(i) for i in range(len(params))]
    arg = list(arg)
    if len(arg) != len(params):
        raise ModelError(f"{what}: expected {len(params)} entries (one per parameter), got "
                         f"{len(arg)}")
    return arg


# -- start values ---------------------------------------------------------------------------------
def start_values(setup: Setup, robots, several: bool):
    """(p0 (n,), first): each parameter's start (given, else the file's value at its first place
    divided by the factor) and its first place ``(robot, path, factor)``. Every place's value is
    checked to be a number (a spring's absent ``scale`` is 1)."""
    p0, first = [], []
    for i, par in enumerate(setup.params):
        vals = []
        for rb, here in zip(robots, setup.places[i]):
            for path, factor in here:
                vals.append(_file_value(rb, path, factor, par, several))
        k = next(k for k, here in enumerate(setup.places[i]) if here)
        first.append((robots[k], *setup.places[i][k][0]))
        start = setup.starts[i] if setup.starts[i] is not None else par.initial
        p0.append(float(start) if start is not None else vals[0])
    return np.array(p0, dtype=float), first


def _file_value(rb, path, factor, par, several) -> float:
    """The parameter value robot ``rb``'s file gives at ``path``: the number there / factor."""
    try:
        container, key = locate(rb.data, path, file=rb.source)
    except ModelError as exc:
        raise (for_robot(exc, rb.name) if several else exc) from None
    if isinstance(container, dict) and key not in container:
        return 1.0 / factor  # a spring without scale
    v = scalar(container[key])
    if v is None:
        raise ModelError(f"{f'robot {rb.name!r}: ' if several else ''}parameter "
                         f"{par.label!r}: the value at {path!r} is not a number but "
                         f"{describe(container[key])}", file=rb.source, key=path)
    return v / factor


# -- the optimizer's coordinates ------------------------------------------------------------------
def _bounds(par, p0, default_log):
    log = default_log if par.log is None else bool(par.log)
    lo = -math.inf if par.lower is None else float(par.lower)
    hi = math.inf if par.upper is None else float(par.upper)
    if lo >= hi:
        raise ModelError(f"parameter {par.label!r}: lower bound {lo} is not below upper bound {hi}")
    return log, lo, hi


def _typical(par, v0, path, factor, data, source) -> float:
    """The unit step of a linear parameter (see Parameter.scale); ``path`` (with ``factor``) is
    its first place, in ``data``."""
    if par.scale is not None:
        if not float(par.scale) > 0:
            raise ModelError(f"parameter {par.label!r}: scale must be positive, got {par.scale!r}")
        return float(par.scale)
    if v0 != 0:
        return abs(v0)
    tokens = parse_path(path)
    if len(tokens) >= 3 and all(isinstance(t, int) for t in tokens[-2:]):
        owner, key = locate(data, format_tokens(tokens[:-2]), file=source)
        M = owner[key]
        i, j = tokens[-2:]
        try:
            g = math.sqrt(abs(scalar(M[i][i]) * scalar(M[j][j])))
        except (TypeError, IndexError):
            g = 0.0
        if g > 0:
            return g / abs(factor)
    return 1.0


@dataclass(frozen=True, eq=False)
class Coordinates:
    """The optimizer's coordinates z (n,) of the parameters p (n,): ``p = p0 exp(z)`` for a
    log-parameter, ``p = p0 + lin_scale z`` for a linear one; z = 0 is the start.

    p0 : (n,) start values; logs : (n,) bool; lin_scale : (n,) unit steps of the linear ones;
    zlo, zhi : (n,) the bounds in z (-inf / inf where unbounded).
    """

    p0: np.ndarray
    logs: np.ndarray
    lin_scale: np.ndarray
    zlo: np.ndarray
    zhi: np.ndarray

    @classmethod
    def build(cls, params, p0, first, log) -> Coordinates:
        """The coordinates of ``params`` starting at ``p0`` (``first``: each one's first place
        ``(robot, path, factor)``; ``log``: :func:`identify`'s default mode), with the start
        checked against the bounds (and positive in log mode)."""
        logs, lows, highs = [], [], []
        for par, v0, (rb, path, _) in zip(params, p0, first):
            lg, lo, hi = _bounds(par, v0, log)
            if lg and v0 <= 0:
                raise ModelError(f"parameter {par.label!r} starts at {v0:g}, but a log-parameter "
                                 "must be positive; fit it with log=False (CLI --linear PATH)",
                                 file=rb.source, key=path)
            if not lo <= v0 <= hi:
                raise ModelError(f"parameter {par.label!r} starts at {v0:g}, outside its bounds "
                                 f"[{lo:g}, {hi:g}]", file=rb.source, key=path)
            logs.append(lg)
            lows.append(lo)
            highs.append(hi)
        logs = np.array(logs)
        lin_scale = np.array([_typical(par, v0, path, factor, rb.data, rb.source)
                              for par, v0, (rb, path, factor) in zip(params, p0, first)])
        with np.errstate(divide="ignore", invalid="ignore"):
            zlo = np.where(logs, np.log(np.maximum(lows, 0.0) / p0),
                           (np.array(lows) - p0) / lin_scale)
            zhi = np.where(logs, np.log(np.array(highs) / p0), (np.array(highs) - p0) / lin_scale)
        zlo = np.where(np.isnan(zlo), -np.inf, zlo)
        return cls(p0, logs, lin_scale, zlo, zhi)

    def to_p(self, z):
        """The parameters (n,) at coordinates z (n,)."""
        return np.where(self.logs, self.p0 * np.exp(np.where(self.logs, z, 0.0)),
                        self.p0 + self.lin_scale * z)

    def dp_dz(self, z):
        """dp/dz (n,) at z (the map is diagonal)."""
        return np.where(self.logs, self.to_p(z), self.lin_scale)

    def start(self):
        """z (n,) of the optimizer's start: 0, nudged inside bounds it sits on."""
        zlo, zhi = self.zlo, self.zhi
        z0 = np.zeros(len(self.p0))
        span = np.isfinite(zlo) & np.isfinite(zhi)
        nudge = 1e-10 * np.where(span, zhi - zlo, 1.0)
        return np.clip(z0, zlo + nudge, zhi - nudge)
