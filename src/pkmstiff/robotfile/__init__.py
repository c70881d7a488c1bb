"""Reader and validator of robot description files, format ``pkmstiff/1`` (YAML).

The format is documented in ``docs/robot-file.md``. Files are read with a safe YAML loader: nothing in
a file is executed. Every problem is reported as a :class:`RobotFileError` naming the file, the chain,
the element index (0-based, as in the ``elements:`` list) and the key.

Hostile or broken files are refused before they can cost much time or memory: a file is read in
bounded chunks up to :data:`MAX_FILE_BYTES` (devices such as ``/dev/zero`` are refused), lists and
mappings may nest at most :data:`MAX_DEPTH` levels (checked while composing, before any recursion
gets deep), YAML aliases may add at most :data:`MAX_ALIAS_EXPANSION` values to the document (an
"alias bomb" is refused as it is composed), a chain may have at most :data:`MAX_CHAIN_VARIABLES`
variables and all chains' model matrices at most :data:`MAX_MODEL_BYTES`. Error messages echo a
user's value through :func:`~pkmstiff._util.checks.short_repr`, so they stay short whatever the value.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .._util.checks import short_repr
from .._util.yamlio import (MAX_ALIAS_EXPANSION, MAX_DEPTH, MAX_FILE_BYTES, read_text, read_yaml)
from ..errors import RobotFileError
from ..model import PointMass
from ..robot import Robot
from .chains import _chain, _chain_size, _check_structure, _model_bytes, point_mass
from .springs import _materials, _springs
from .values import _Where, _got, _known_keys, _mapping, _name, parse_transform

__all__ = ["load", "robot_from_dict", "read_robot_dict", "read_yaml", "read_text", "parse_transform",
           "FORMAT", "MAX_FILE_BYTES", "MAX_DEPTH", "MAX_ALIAS_EXPANSION", "MAX_CHAIN_VARIABLES",
           "MAX_MODEL_BYTES"]

FORMAT = "pkmstiff/1"

#: the most variables (joint and spring coordinates) of one chain: a chain's model matrices grow
#: with the square of this (a 6-dof spring element adds 6)
MAX_CHAIN_VARIABLES = 1000
#: the most memory that all chains' dense model matrices may take together (estimated before building)
MAX_MODEL_BYTES = 2**30

TOP_KEYS = {"format", "name", "description", "units", "materials", "springs", "chains", "payload"}


def _check_sizes(chains_data, source):
    """Refuse chains whose model would not fit before building any (a short file can describe a
    chain of 10^5 springs, whose dense matrices would take 10^11 bytes)."""
    total, largest = 0, None
    for i, c in enumerate(chains_data):
        if not isinstance(c, dict) or not isinstance(c.get("elements"), list):
            continue
        ops, n_vars, n_theta = _chain_size(c["elements"])
        name = c.get("name") if isinstance(c.get("name"), str) and c.get("name") else f"chains[{i}]"
        if n_vars > MAX_CHAIN_VARIABLES:
            raise _Where(source, chain=_name(name), key="elements").error(
                f"the chain would have {n_vars:,} variables (joint and spring coordinates; a 6-dof "
                f"spring adds 6), more than the limit of {MAX_CHAIN_VARIABLES:,}: its model "
                "matrices grow with the square of that number")
        size = _model_bytes(ops, n_vars, n_theta)
        total += size
        if largest is None or size > largest[0]:
            largest = (size, name, n_vars)
    if total > MAX_MODEL_BYTES:
        raise _Where(source, key="chains").error(
            f"the chains' model matrices would take about {total / 2**30:.1f} GiB, more than the "
            f"limit of {MAX_MODEL_BYTES / 2**30:.0f} GiB ({len(chains_data):,} chains; the largest, "
            f"{short_repr(largest[1], 60)}, has {largest[2]:,} variables)")



def robot_from_dict(data, source=None) -> Robot:
    """Build a :class:`Robot` from the parsed contents of a ``pkmstiff/1`` file."""
    where = _Where(source)
    data = _mapping(data, where, "the robot file")
    _known_keys(data, TOP_KEYS, where, "the robot file")
    if "format" not in data:
        raise where.at(key="format").error(f"missing; a robot file starts with 'format: {FORMAT}'")
    fmt = data["format"]
    if fmt != FORMAT:
        raise where.at(key="format").error(f"expected format: {FORMAT}, got {_got(fmt)} "
                                           "(this version of pkmstiff reads only that format)")
    name = data.get("name", Path(source).stem if source else "robot")
    if not isinstance(name, str):
        raise where.at(key="name").error(f"name must be a string, got {_got(name)}")
    units = data.get("units", {"length": "mm", "force": "N"})
    units = _mapping(units, where.at(key="units"), "units")
    _known_keys(units, {"length", "force", "mass"}, where.at(key="units"), "units")
    if not all(isinstance(v, str) for v in units.values()):
        raise where.at(key="units").error("units are names like {length: mm, force: N, mass: kg}")
    # "mass" only where the file gives it, so that files without masses read as before
    units = {"length": units.get("length", "mm"), "force": units.get("force", "N"),
             **({"mass": units["mass"]} if "mass" in units else {})}
    payload = None
    if data.get("payload") is not None:
        m, com, label = point_mass(data["payload"], where.at(key="payload"), "payload")
        payload = PointMass(label or "payload", m, -1, tuple(com.tolist()), -1)
    materials = _materials(data.get("materials", {}) or {}, where)
    springs, links = _springs(data.get("springs", {}) or {}, materials, where)
    chains_data = data.get("chains")
    if not isinstance(chains_data, list) or not chains_data:
        raise where.at(key="chains").error("the robot file needs a non-empty list of chains")
    _check_sizes(chains_data, source)
    chains, first = [], {}
    # numpy only warns on overflow; extreme values are reported as errors, the warnings are noise
    with np.errstate(all="ignore"):
        for i, c in enumerate(chains_data):
            chain = _chain(c, springs, _Where(source, chain=f"chains[{i}]"), links)
            j = first.setdefault(chain.name, i)
            if j != i:
                raise _Where(source, chain=_name(chain.name), key="name").error(
                    f"chain names must be unique; chains[{j}] and chains[{i}] are both named "
                    f"{short_repr(chain.name, 60)}")
            chains.append(chain)
        robot = Robot(name=name, chains=tuple(chains), units=units, source=source, payload=payload)
        length_scale = robot.length_scale  # a property over all chains: once, not once per chain
        for chain in chains:
            _check_structure(chain, length_scale, _Where(source, chain=_name(chain.name)))
    return robot


def read_robot_dict(path) -> dict:
    """The parsed contents of a robot file (a dict, aliases shared), for editing before
    :func:`robot_from_dict` (identification, sweeps)."""
    data = read_yaml(path)
    if data is None:
        raise RobotFileError(f"the file is empty; a robot file starts with 'format: {FORMAT}'",
                             file=str(path))
    if not isinstance(data, dict):
        raise RobotFileError(f"a robot file is a YAML mapping starting with 'format: {FORMAT}'",
                             file=str(path))
    return data


def load(path) -> Robot:
    """Read a robot file (format ``pkmstiff/1``) and return the :class:`Robot`.

    Raises
    ------
    RobotFileError
        If the file cannot be read or does not describe a valid robot; the message names the
        file, chain, element index and key. Files larger than :data:`MAX_FILE_BYTES`, nested
        deeper than :data:`MAX_DEPTH` or whose aliases expand beyond :data:`MAX_ALIAS_EXPANSION`
        are refused with such an error too.
    """
    data = read_yaml(path)
    if data is None:
        raise RobotFileError(f"the file is empty; a robot file starts with 'format: {FORMAT}'",
                             file=str(path))
    return robot_from_dict(data, source=str(path))
