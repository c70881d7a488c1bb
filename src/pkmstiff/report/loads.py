"""The report's loaded mode: which load (:class:`LoadCase`: a prescribed platform displacement, or
an external wrench and/or gravity), its check (:func:`load_case`), its solve at one posture and
its statement in the page (:func:`load_statement_html`).

Two problems of :meth:`Robot.loaded`:

* the dual problem, a prescribed displacement (the paper's Table 3), with or without gravity: the
  report shows the wrench that holds the platform there (besides the weights under gravity);
* the direct problem, a wrench (force at the tool point, moment; world frame) and/or gravity (the
  robot's weight: its ``mass`` elements, URDF inertials and ``payload``): the report shows the
  deflection of the platform, the twist (translation, rotation vector) from the unloaded pose.

Lengths in the robot's length unit, forces in its force unit, rotations in rad, gravity in force
unit per mass unit (``[0, 0, -9.81]`` N/kg), world frame."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._util.checks import finite_array
from ..errors import InputError
from .markup import _e, _units
from .points import DEFAULT_DISPLACEMENT

__all__ = ["LoadCase", "load_case", "DEFAULT", "DIRECT_STEPS"]

#: load steps of the direct problem unless the loaded options say otherwise (as ``pkmstiff
#: analyze --wrench``): the continuation follows the load path and tells where it turns unstable
DIRECT_STEPS = 5


class _Default:
    """The default of a report's ``displacement``: the paper's (0.5, 0.5, 0.5, 0, 0, 0) unless a
    wrench or gravity asks for the direct problem."""

    def __repr__(self) -> str:
        return "DEFAULT"


#: ``displacement=DEFAULT``: the paper's displacement when neither a wrench nor gravity is given
DEFAULT = _Default()


@dataclass(frozen=True, eq=False)
class LoadCase:
    """The load of the report's loaded mode.

    ``displacement`` (6,) prescribed platform displacement (dx, dy, dz, rx, ry, rz) or None;
    ``wrench`` (6,) external wrench (F, M) at the tool point or None; ``gravity`` (3,) or None.
    Exactly one problem: ``displacement`` (with or without gravity), or ``wrench`` and/or
    ``gravity`` (the direct problem; a missing wrench is zero)."""

    displacement: np.ndarray | None = None
    wrench: np.ndarray | None = None
    gravity: np.ndarray | None = None

    @property
    def direct(self) -> bool:
        """True for the direct problem (the load given, the deflection found)."""
        return self.displacement is None

    def solve(self, robot, posture, options=None):
        """:meth:`Robot.loaded` at ``posture`` under this load (``options``: its keyword
        arguments; the direct problem takes :data:`DIRECT_STEPS` load steps by default)."""
        options = dict(options or {})
        if self.direct:
            options.setdefault("steps", DIRECT_STEPS)
            wrench = np.zeros(6) if self.wrench is None else self.wrench
            return robot.loaded(posture, wrench=wrench, gravity=self.gravity, **options)
        return robot.loaded(posture, displacement=self.displacement, gravity=self.gravity,
                            **options)

    def title(self) -> str:
        """The load in a few words (HTML), as the compliance tables' loaded-mode row names it."""
        parts = []
        if self.displacement is not None:
            parts.append(f"&Delta;t = ({_e(_join(self.displacement))})")
        if self.wrench is not None:
            parts.append(f"W = ({_e(_join(self.wrench))})")
        if self.gravity is not None:
            parts.append(f"gravity ({_e(_join(self.gravity))})")
        return ", ".join(parts)


def _join(v) -> str:
    return ", ".join(f"{x + 0.0:g}" for x in v)


def _vector(value, n, name, what) -> np.ndarray:
    """``value`` as an (n,) array of finite numbers, else an InputError naming ``what``."""
    try:
        v = finite_array(value, name, last=(n,))
    except InputError:
        v = None
    if v is None or v.shape != (n,):
        raise InputError(f"the {name} must be {n} finite numbers ({what})", argument=name)
    return v


def load_case(displacement=DEFAULT, wrench=None, gravity=None) -> LoadCase | None:
    """The report's load from its arguments, or None (no loaded mode).

    ``displacement`` DEFAULT: the paper's :data:`~pkmstiff.report.DEFAULT_DISPLACEMENT` when
    neither ``wrench`` nor ``gravity`` is given, else none; None: no displacement (and no
    loaded mode without a wrench or gravity). A displacement and a wrench exclude each other
    (:class:`~pkmstiff.errors.InputError`): the one is the other's result; gravity goes with
    either."""
    if wrench is not None:
        wrench = _vector(wrench, 6, "wrench", "fx fy fz mx my mz")
    if gravity is not None:
        gravity = _vector(gravity, 3, "gravity", "gx gy gz, force unit per mass unit")
    if displacement is DEFAULT:
        displacement = DEFAULT_DISPLACEMENT if wrench is None and gravity is None else None
    if displacement is not None:
        displacement = _vector(displacement, 6, "displacement", "dx dy dz rx ry rz")
        if wrench is not None:
            raise InputError("the loaded mode takes a prescribed displacement or a wrench, not "
                             "both (the one is the other's result); gravity goes with either",
                             argument="wrench")
    if displacement is None and wrench is None and gravity is None:
        return None
    return LoadCase(displacement, wrench, gravity)


def load_statement_html(analyses) -> str:
    """The load of the loaded mode as a paragraph (id ``load``): the prescribed displacement, or
    the wrench, the gravity vector and the total mass it acts on (per robot), and what the tables
    show under it."""
    from ..gravity import total_mass

    load = analyses[0].load
    ra0 = analyses[0]
    L, F = _units(ra0.robot)
    parts = []
    if load.displacement is not None:
        d = load.displacement
        parts.append(f"prescribed platform displacement &Delta;t = ({_e(_join(d[:3]))}) {_e(L)}, "
                     f"rotation ({_e(_join(d[3:]))}) rad (world frame)")
    if load.wrench is not None:
        w = load.wrench
        parts.append(f"external wrench at the tool point F = ({_e(_join(w[:3]))}) {_e(F)}, "
                     f"M = ({_e(_join(w[3:]))}) {_e(F)}&middot;{_e(L)} (world frame)")
    if load.gravity is not None:
        masses = []
        for i, ra in enumerate(analyses):
            mu = ra.robot.units.get("mass", "kg")
            m = total_mass(ra.robot)
            tag = f"{'AB'[i]}: " if len(analyses) == 2 else ""
            masses.append(f"{tag}{m:.6g} {_e(mu)}" + (" (the robot file declares no masses: "
                                                      "gravity has no effect)" if m == 0 else ""))
        mu0 = ra0.robot.units.get("mass", "kg")
        parts.append(f"gravity g = ({_e(_join(load.gravity))}) {_e(F)}/{_e(mu0)} (world frame) on "
                     f"{'; '.join(masses)} of masses (links, <code>mass</code> elements, "
                     "payload)")
    if load.direct:
        shown = ("the loaded equilibrium under this load: the deflection of the platform (Table "
                 f"{len(analyses) + 1}), the loaded compliance and its stability")
    else:
        shown = ("the wrench that holds the platform at the displaced pose (Table "
                 f"{len(analyses) + 1}"
                 + ("; the external wrench besides the weights" if load.gravity is not None else "")
                 + "), the loaded compliance and its stability")
    return (f'<p id="load" class="load"><b>Load of the loaded mode:</b> {"; ".join(parts)}. '
            f"The loaded mode shows {shown}.</p>")
