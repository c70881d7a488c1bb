"""The robots of an identification: each one's parsed robot dict, its file, its measurements and
its name in the fit (:func:`identify` with ``robot, measurements`` or with ``targets=``)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..errors import MeasurementError, ModelError
from .readers import read_measurements

__all__ = ["Target", "FitRobot", "robots_to_fit", "for_robot"]


@dataclass(frozen=True)
class Target:
    """One robot of a fit of several robots (:func:`identify` ``targets=``).

    robot : a robot file's path, its parsed dict or a Robot read from a file (as for identify).
    measurements : its measurements (objects, a measurements file's path or its parsed contents).
    name : how parameters refer to it (``Parameter.robots``, ``"NAME:path"``); default the file's
        stem, else the dict's ``name``, else ``robot i``.
    """

    robot: object
    measurements: object
    name: str | None = None


@dataclass
class FitRobot:
    """A robot of a fit, read: its name, parsed dict (not modified), file (None for a dict) and
    measurement objects."""

    name: str
    data: dict
    source: str | None
    measurements: list


def read_robot(robot):
    """(parsed dict, source file or None) of a robot file's path, its dict or a Robot from a file."""
    from ..robot import Robot

    if isinstance(robot, Robot):
        if not robot.source:
            raise ModelError("identify needs the robot file (or its parsed dict) to change its "
                             "numbers; this Robot was not read from a file")
        robot = robot.source
    if isinstance(robot, (str, Path)):
        from ..robotfile import read_robot_dict

        return read_robot_dict(robot), str(robot)
    if isinstance(robot, dict):
        return robot, None
    raise ModelError(f"identify expects a robot file path, its parsed dict or a Robot read from "
                     f"a file, got {type(robot).__name__}")


def for_robot(exc, name):
    """The same error (ModelError or MeasurementError) with its message naming the robot."""
    if type(exc) not in (ModelError, MeasurementError):
        return exc
    return type(exc)(f"robot {name!r}: {exc.reason}", file=exc.file, chain=exc.chain,
                     element=exc.element, key=exc.key)


def default_name(robot, i) -> str:
    """A robot's name in a fit when none is given: its file's stem, its dict's name or robot i."""
    source = getattr(robot, "source", None) if not isinstance(robot, (str, Path, dict)) else robot
    if isinstance(source, (str, Path)):
        return Path(source).stem
    if isinstance(robot, dict) and isinstance(robot.get("name"), str) and robot["name"]:
        return robot["name"]
    return f"robot {i}"


def robots_to_fit(robot, measurements, targets) -> list:
    """The :class:`FitRobot` list of :func:`identify`'s ``robot`` and ``measurements`` (one
    robot) or its ``targets`` (several)."""
    if targets is not None:
        if robot is not None or measurements is not None:
            raise ModelError("give either robot and measurements or targets, not both")
        return _robots(targets)
    if robot is None or measurements is None:
        raise ModelError("identify needs a robot and its measurements (or targets)")
    data, source = read_robot(robot)
    return [FitRobot(default_name(robot, 0), data, source, read_measurements(measurements))]


def _robots(targets) -> list:
    """The robots of ``identify(targets=...)``, read, named and checked."""
    given = _given(targets)
    names = _names(given)
    out = []
    for name, (_, robot, meas) in zip(names, given):
        try:
            data, source = read_robot(robot)
            ms = read_measurements(meas)
        except (ModelError, MeasurementError) as exc:
            raise for_robot(exc, name) from None
        out.append(FitRobot(name, data, source, ms))
    return out


def _given(targets) -> list:
    """(name or None, robot, measurements) of each target as given (a list or a dict of pairs,
    :class:`Target` or ``{robot, measurements, name}``)."""
    if isinstance(targets, dict):
        items = [(name, v) for name, v in targets.items()]
    elif isinstance(targets, (list, tuple)):
        items = [(None, v) for v in targets]
    else:
        raise ModelError(f"targets is a list of (robot, measurements) pairs or a dict {{name: "
                         f"(robot, measurements)}}, got {type(targets).__name__}")
    if not items:
        raise ModelError("targets is empty: give at least one (robot, measurements) pair")
    given = []
    for i, (name, t) in enumerate(items):
        where = f"targets[{name!r}]" if name is not None else f"targets[{i}]"
        if isinstance(t, Target):
            robot, meas, name = t.robot, t.measurements, t.name if name is None else name
        elif isinstance(t, dict) and "robot" in t and "measurements" in t:
            extra = set(t) - {"robot", "measurements", "name"}
            if extra:
                raise ModelError(f"{where}: unknown keys {sorted(extra)}; a target has robot, "
                                 "measurements and name", key=where)
            robot, meas, name = t["robot"], t["measurements"], t.get("name", name)
        elif isinstance(t, (list, tuple)) and len(t) == 2:
            robot, meas = t
        else:
            got = (f"a {type(t).__name__} of {len(t)} items" if isinstance(t, (list, tuple))
                   else type(t).__name__)
            raise ModelError(f"{where}: a target is a (robot, measurements) pair, a Target or "
                             f"{{robot, measurements, name}}, got {got}", key=where)
        given.append((name, robot, meas))
    return given


def _names(given) -> list:
    """The robots' names: as given (checked, unique) or their default names (made unique by
    `` #i`` where repeated)."""
    names, defaults = [], []
    for i, (name, robot, _) in enumerate(given):
        if name is not None:
            if not isinstance(name, str) or not name.strip():
                raise ModelError(f"targets[{i}]: a robot's name is a non-empty string, got "
                                 f"{name!r}")
            names.append(name)
            defaults.append(False)
            continue
        names.append(default_name(robot, i))
        defaults.append(True)
    given_names = [n for n, d in zip(names, defaults) if not d]
    for name in given_names:
        if given_names.count(name) > 1:
            raise ModelError(f"two robots are both named {name!r}: give each its own name",
                             key=name)
    repeated = {name for name in names if names.count(name) > 1}
    return [f"{name} #{i}" if d and name in repeated else name  # default names made unique
            for i, (name, d) in enumerate(zip(names, defaults))]
