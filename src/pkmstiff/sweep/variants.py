"""Design variables and their variants' robot-file contents.

A :class:`DesignVariable` sets one value at one or more parameter paths of the base robot file's
parsed contents (the grammar and the editor are :mod:`pkmstiff.robotdict`'s: negative list indices
count from the end, the last key may be new in a mapping). :func:`variant_data` is the one place a
variant's contents are made: a deep copy of the base with every assignment applied, so that YAML
aliases stay shared in the copy.
"""

from __future__ import annotations

import copy
import json
from dataclasses import dataclass

from .._util.jsonconv import jsonable
from ..errors import ParameterPathError
from ..robotdict import assign, format_path, locate, parse_path
from .fields import is_number

__all__ = ["DesignVariable", "set_parameter", "check_path", "variant_data", "label",
           "TOLERANCES", "tolerance_tokens", "variant_robot"]

#: the first token of the study's ``tolerances`` variable (its values are the seeds): not a
#: parameter path, but the geometric errors :func:`variant_data` applies last
TOLERANCES = "<tolerances>"


def tolerance_tokens(translation: float, rotation: float) -> tuple:
    """The ``tokens`` of the study's seed variable: errors uniform in +-``translation`` (length
    unit) and +-``rotation`` (rad) on every ``fixed`` transform
    (:func:`pkmstiff.robotdict.perturb_geometry`), drawn from the seed."""
    return ((TOLERANCES, float(translation), float(rotation)),)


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
        return all(is_number(v) for v in self.values)


def _path_error(text: str, where: dict):
    """The error builder of :mod:`pkmstiff.robotdict` for a study's path ``text``."""
    return lambda message: ParameterPathError(message, path=text, **where)


def set_parameter(data, path, value, *, where=None):
    """Set the value at a parameter path of a parsed robot file, in place, and return ``data``.

    ``path`` is a string or the tuple of :func:`parse_path`. Every step but the last must exist; the
    last may be a new key of a mapping (e.g. an optional ``model`` of a beam), which the robot reader
    then validates; negative list indices count from the end (:func:`pkmstiff.robotdict.assign`).
    Objects shared by YAML aliases (``&chain`` ... ``*chain``) are shared in ``data`` too, so one
    assignment changes every chain that aliases them.

    Raises :class:`ParameterPathError` naming the path (``where``: the ``file`` and ``key`` of the
    study that gave it)."""
    text = path.strip() if isinstance(path, str) else format_path(tuple(path))
    assign(data, path, value, error=_path_error(text, where or {}))
    return data


def check_path(data, path: str, where: dict) -> tuple:
    """The tokens of a study's parameter path ``path``, after resolving every step but the last
    (which may be new in a mapping) in ``data``; a :class:`ParameterPathError` naming the path and
    ``where`` (file, key) for a malformed path or a step that does not exist."""
    try:
        tokens = parse_path(path)
    except ValueError as exc:
        raise ParameterPathError(str(exc), path=path, **where) from None
    locate(data, path, create=True, error=_path_error(path.strip(), where))
    return tokens


def variant_data(robot_data, assignments, wheres=None) -> dict:
    """A deep copy of ``robot_data`` with ``assignments`` applied: a sequence of (tuple of parsed
    paths, value), one per design variable; each value is copied too, so variants share nothing
    with the base or with each other. ``wheres`` (one ``{file, key}`` dict per assignment) locate a
    failing path in the study."""
    data = copy.deepcopy(robot_data)
    tolerances = None
    for i, (paths, value) in enumerate(assignments):
        where = None if wheres is None else wheres[i]
        for tokens in paths:
            if tokens and tokens[0] == TOLERANCES:
                tolerances = (tokens[1], tokens[2], int(value))
                continue
            set_parameter(data, tokens, copy.deepcopy(value), where=where)
    if tolerances is not None:   # after the design values: the same errors for every design
        from ..robotdict import perturb_geometry

        t, r, seed = tolerances
        data = perturb_geometry(data, translation=t, rotation=r, seed=seed)
    return data


def variant_robot(robot_data, robot_source, assignments, wheres=None):
    """The robot of one variant (:func:`variant_data`, then the robot reader). A variant with
    geometric errors does not warn that its beam springs now sit a tolerance away from their
    beams' ends (expected: the springs keep the nominal beams' stiffness)."""
    import warnings

    from ..errors import RobotFileWarning
    from ..robotfile import robot_from_dict

    data = variant_data(robot_data, assignments, wheres)
    with warnings.catch_warnings():
        if any(tokens and tokens[0] == TOLERANCES for paths, _ in assignments for tokens in paths):
            warnings.filterwarnings("ignore", message=r".* is a beam of length",
                                    category=RobotFileWarning)
        return robot_from_dict(data, robot_source)


def label(v) -> str:
    """A variant value as text: numbers with 10 significant digits, strings as they are, anything
    else as compact JSON."""
    if is_number(v):
        return f"{v:.10g}"
    if isinstance(v, str):
        return v
    return json.dumps(jsonable(v), separators=(",", ":"))
