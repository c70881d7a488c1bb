"""The report's numbers at the characteristic points: unloaded stiffness and compliance, and the
loaded mode (wrench or deflection, loaded compliance, stability), point by point, from
:meth:`Robot.stiffness` and :meth:`Robot.loaded`."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import InstabilityError, PkmstiffError, SingularStiffnessError
from .loads import LoadCase
from .points import DEFAULT_DISPLACEMENT

__all__ = ["PointAnalysis", "RobotAnalysis", "analyze_points"]


@dataclass
class PointAnalysis:
    """The report's results at one characteristic point for one robot.

    ``position`` (3,) and ``rotation`` (3,) the platform pose (length unit; rotation vector, rad;
    world frame); ``compliance`` (6, 6) or None (unreachable or singular); ``loaded_*`` None when
    the loaded mode was not computed or failed (``loaded_error`` then says why):
    ``loaded_wrench`` (6,) the external wrench at the equilibrium (besides the weights under
    gravity), ``loaded_displacement`` (6,) the platform's twist from the unloaded pose (its
    deflection under a wrench or gravity), ``loaded_compliance`` (6, 6); ``out_of_limits`` True
    where the inverse kinematics reached the point with a joint outside its limits (not
    reachable then)."""

    label: str
    position: np.ndarray
    reachable: bool = False
    rank: int | None = None
    stiffness: np.ndarray | None = None
    compliance: np.ndarray | None = None
    error: str | None = None
    loaded_wrench: np.ndarray | None = None
    loaded_compliance: np.ndarray | None = None
    loaded_stable: bool | None = None
    loaded_iterations: int | None = None
    loaded_error: str | None = None
    out_of_limits: bool = False
    rotation: np.ndarray = field(default_factory=lambda: np.zeros(3))
    loaded_displacement: np.ndarray | None = None

    @property
    def ok(self) -> bool:
        return self.compliance is not None


@dataclass
class RobotAnalysis:
    """One robot's :class:`PointAnalysis` list (``points``), the loaded mode's ``displacement``
    ((6,) or None; the prescribed one), its ``load`` (:class:`~pkmstiff.report.loads.LoadCase`,
    or None without a loaded mode; from ``displacement`` when not given), the workspace maps the
    report computed for it (``maps["plane"]``) and the points' orientation ``rotation`` (3,)."""

    robot: object
    points: list
    displacement: np.ndarray | None
    maps: dict = field(default_factory=dict)
    load: LoadCase | None = None
    rotation: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        if self.load is None and self.displacement is not None:
            self.load = LoadCase(np.asarray(self.displacement, dtype=float))


def analyze_points(robot, points, displacement=DEFAULT_DISPLACEMENT, *, load=None, rotation=None,
                   loaded_options=None) -> list:
    """Unloaded (and, with a load, loaded) results at every point: PointAnalysis list.

    ``points`` [(label, (3,))]; ``rotation`` (3,) the platform orientation at every point
    (default 0); ``load`` a :class:`~pkmstiff.report.loads.LoadCase` (default: the prescribed
    ``displacement``, none when it is None). Each point is computed on its own so that a failure
    (unreachable, singular, loaded equilibrium not found or unstable along the load path) is
    reported at that point and does not stop the others."""
    if load is None and displacement is not None:
        load = LoadCase(np.asarray(displacement, dtype=float))
    rot = np.zeros(3) if rotation is None else np.asarray(rotation, dtype=float)
    out = []
    for label, pos in points:
        pa = PointAnalysis(label, np.asarray(pos, dtype=float), rotation=rot)
        out.append(pa)
        posture = _unloaded_at(robot, pa)
        if posture is None or load is None:
            continue
        _loaded_at(robot, posture, pa, load, loaded_options)
    return out


def _unloaded_at(robot, pa: PointAnalysis):
    """Fill ``pa``'s unloaded results; the posture, or None when the point failed (``pa.error``
    says why: inverse kinematics, unreachable, stiffness, singular)."""
    try:
        posture = robot.posture(pa.position, pa.rotation, on_unreachable="mark")
    except PkmstiffError as exc:
        pa.error = f"inverse kinematics failed: {exc}"
        return None
    pa.reachable = bool(np.all(posture.reachable))
    if not pa.reachable:
        pa.out_of_limits = bool(posture.out_of_limits.any())
        pa.error = (f"out of the joint limits: {posture.limit_violation.describe(0)}"
                    if pa.out_of_limits else "unreachable")
        return None
    try:
        res = robot.stiffness(posture)
    except PkmstiffError as exc:
        pa.error = str(exc)
        return None
    pa.rank = int(res.rank)
    pa.stiffness = np.array(res.stiffness)
    if bool(res.singular):
        pa.error = f"singular posture (rank {pa.rank})"
        return None
    pa.compliance = np.array(res.compliance)
    return posture


def _loaded_at(robot, posture, pa: PointAnalysis, load: LoadCase, loaded_options) -> None:
    """Fill ``pa``'s loaded-mode results at ``posture`` (or ``pa.loaded_error``)."""
    try:
        ld = load.solve(robot, posture, loaded_options)
        pa.loaded_wrench = np.array(ld.wrench)
        pa.loaded_displacement = np.array(ld.displacement)
        pa.loaded_stable = bool(ld.stable)
        pa.loaded_iterations = int(ld.iterations)
        pa.loaded_compliance = np.array(ld.compliance)
    except SingularStiffnessError as exc:
        pa.loaded_error = f"loaded stiffness singular: {exc}"
    except InstabilityError as exc:
        pa.loaded_error = f"unstable under the load: {exc}"
    except PkmstiffError as exc:
        pa.loaded_error = f"loaded equilibrium not found: {exc}"
