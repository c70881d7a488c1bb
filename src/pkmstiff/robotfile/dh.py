"""The ``dh`` element of a robot file: a Denavit-Hartenberg table expanded into
:class:`~pkmstiff.model.ChainBuilder` calls.

Each row ``i`` is the transform from frame ``i-1`` to frame ``i``:

- ``standard`` (distal, Denavit-Hartenberg 1955; Spong): ``Rz(theta) Tz(d) Tx(a) Rx(alpha)``;
- ``modified`` (proximal, Craig 1986): ``Rx(alpha) Tx(a) Rz(theta) Tz(d)``.

The joint variable q of a ``revolute`` row adds to theta, that of a ``prismatic`` row to d;
``offset`` is a constant added to it too, so a revolute row turns by ``theta + offset + q`` and a
prismatic one moves by ``d + offset + q``.
"""

from __future__ import annotations

import math

import numpy as np

from .._numerics import RANK_TOL
from ..transforms import elementary
from .values import _check_length, _Where, _got, _known_keys, _mapping, _number

DH_KEYS = {"convention", "rows"}
ROW_KEYS = {"a", "alpha", "d", "theta", "joint", "stiffness", "offset", "limits", "passive",
            "initial", "name"}
CONVENTIONS = ("standard", "modified")
JOINTS = ("revolute", "prismatic")
_TX, _TZ, _RX, _RZ = 0, 2, 3, 5
#: the most variables of a chain (:data:`pkmstiff.robotfile.MAX_CHAIN_VARIABLES`, not imported:
#: that package imports this module)
_MAX_COLUMNS = 1000
#: the largest ratio of a prismatic row's ``initial`` to the table's size (its translations,
#: at least 1 length unit) that the chain's structure check can judge. The check decides the
#: rank of the Jacobian of the springs and passive joints, rotations weighed by the robot's
#: length scale L (at least that size), with the relative tolerance RANK_TOL: a spring's scaled
#: twists have singular values about 1, an upstream joint's column grows with its lever, about
#: |initial| / L, and at most sqrt(_MAX_COLUMNS) columns add up in the largest singular value;
#: so beyond 1 / (RANK_TOL sqrt(_MAX_COLUMNS)) ~ 3.2e7 the springs' directions can fall under
#: the tolerance and the chain would be called rigid (a ChainRigidityError naming no row)
MAX_INITIAL_RATIO = 1.0 / (RANK_TOL * math.sqrt(_MAX_COLUMNS))


def _row(builder, row, convention: str, i: int, where: _Where):
    """Add row ``i`` (a mapping) of a DH table to ``builder``."""
    row = _mapping(row, where, f"dh row {i}")
    _known_keys(row, ROW_KEYS, where, f"dh row {i}")
    joint = row.get("joint", "revolute")
    if joint not in JOINTS:
        raise where.at(key=f"{where.key}.joint").error(
            f"joint must be one of {', '.join(JOINTS)}, got {_got(joint)}")
    revolute = joint == "revolute"

    def num(key, angle, default=0.0, positive=False):
        w = where.at(key=f"{where.key}.{key}")
        value = _number(row.get(key, default), w, angle=angle, positive=positive)
        return value if angle or key == "stiffness" else _check_length(value, w, key)

    a, d = num("a", False), num("d", False)
    alpha, theta = num("alpha", True), num("theta", True)
    offset = num("offset", revolute)
    if revolute:
        theta += offset
    else:
        d += offset
    passive = row.get("passive", False)
    if not isinstance(passive, bool):
        raise where.at(key=f"{where.key}.passive").error(f"passive must be true or false, got "
                                                         f"{_got(passive)}")
    if not passive and "stiffness" not in row:
        raise where.at(key=f"{where.key}.stiffness").error(
            f"dh row {i} ({joint}) needs a stiffness (force*length/rad or force/length), or "
            "passive: true")
    if passive and "stiffness" in row:
        raise where.at(key=f"{where.key}.stiffness").error(
            f"dh row {i} is passive: a passive joint has no stiffness")
    limits = _limits(row.get("limits"), where.at(key=f"{where.key}.limits"), revolute)
    q0 = num("initial", revolute)
    name = row.get("name", f"joint {i + 1}")
    if not isinstance(name, str):
        raise where.at(key=f"{where.key}.name").error(f"name must be a string, got {_got(name)}")
    axis = "rz" if revolute else "tz"
    if convention == "modified":
        builder.fixed(elementary(_RX, alpha) @ elementary(_TX, a) @ elementary(_RZ, theta)
                      @ elementary(_TZ, d))
    else:
        builder.fixed(elementary(_RZ, theta) @ elementary(_TZ, d))
    if passive:
        builder.passive([axis], initial=[q0], name=name,
                        limits=None if limits is None else [limits])
    else:
        builder.actuator(axis, num("stiffness", False, positive=True), initial=q0, name=name,
                         limits=limits)
    if convention == "standard":
        builder.fixed(elementary(_TX, a) @ elementary(_RX, alpha))
    return math.hypot(a, d), None if revolute else q0


def _limits(value, where: _Where, angle: bool):
    if value is None:
        return None
    if not isinstance(value, list) or len(value) != 2:
        raise where.error(f"limits must be [lower, upper], got {_got(value)}")
    lo, hi = (bound if v is None else _number(v, where, angle=angle)  # null: no bound there
              for v, bound in zip(value, (-np.inf, np.inf)))
    if not lo <= hi:
        raise where.error(f"limits: the lower bound {lo:g} is above the upper bound {hi:g}")
    return lo, hi


def dh_element(builder, value, where: _Where):
    """Expand ``dh: {convention: standard | modified, rows: [...]}`` into ``builder``, row by row
    (each an actuated joint with its stiffness, or a passive one). ``where`` is the element's
    place (key ``dh``); errors name the row as ``dh.rows[i].KEY``."""
    value = _mapping(value, where, "dh")
    _known_keys(value, DH_KEYS, where, "dh element")
    convention = value.get("convention")
    if convention not in CONVENTIONS:
        raise where.at(key="dh.convention").error(
            f"convention must be one of {', '.join(CONVENTIONS)} (standard: Rz(theta) Tz(d) Tx(a) "
            "Rx(alpha); modified, Craig's: Rx(alpha) Tx(a) Rz(theta) Tz(d)), got "
            f"{_got(convention)}")
    rows = value.get("rows")
    if not isinstance(rows, list) or not rows:
        raise where.at(key="dh.rows").error(f"rows must be a non-empty list of rows "
                                            f"{{a, alpha, d, theta, joint, stiffness}}, got "
                                            f"{_got(rows)}")
    sizes, initials = [], []
    for i, row in enumerate(rows):
        size, q0 = _row(builder, row, convention, i, where.at(key=f"dh.rows[{i}]"))
        sizes.append(size)
        initials.append(q0)
    _check_initials(initials, sum(sizes), where)


def _check_initials(initials, size: float, where: _Where) -> None:
    """Refuse a prismatic row whose ``initial`` is more than :data:`MAX_INITIAL_RATIO` times the
    table's size (``size``, its rows' translations; at least 1 length unit), naming the row."""
    scale = max(1.0, size)
    for i, q0 in enumerate(initials):
        if q0 is not None and abs(q0) > MAX_INITIAL_RATIO * scale:
            raise where.at(key=f"dh.rows[{i}].initial").error(
                f"the prismatic joint of dh row {i} starts at initial = {q0:.6g}, "
                f"{abs(q0) / scale:.3g} times the table's size ({scale:.6g}, its a and d, at "
                f"least 1 length unit), beyond the {MAX_INITIAL_RATIO:.3g} at which the chain's "
                "structure check can still tell its springs' directions from round-off (rank "
                f"tolerance {RANK_TOL:g}): check the value and the length unit")


def element_size(value) -> tuple:
    """(ops, variables, spring variables) a ``dh`` element adds at most, from its raw data."""
    rows = value.get("rows") if isinstance(value, dict) else None
    n = len(rows) if isinstance(rows, list) else 0
    return n, 2 * n, n
