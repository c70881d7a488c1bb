"""The :class:`Robot`: a :class:`~pkmstiff.model.RobotModel` with the pipeline as methods.

It sits above the algorithms, as Pinocchio's RobotWrapper sits above its algorithms: the methods are
thin conveniences over the free functions :func:`pkmstiff.posture.solve_posture`,
:func:`pkmstiff.stiffness.manipulator_stiffness` and :func:`pkmstiff.loaded.solve_loaded`, which take
any RobotModel.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass

from .compensation import compensate
from .direct import solve_direct
from .errors import InputError
from .loaded import solve_loaded
from .model import RobotModel
from .posture import solve_posture
from .stiffness import manipulator_stiffness

__all__ = ["Robot"]


@dataclass(frozen=True, eq=False)
class Robot(RobotModel):
    """A manipulator: one or more chains ending at one common tool point (a serial arm is one chain).

    Use :func:`pkmstiff.load` to read one from a ``pkmstiff/1`` file, or build chains with
    :class:`~pkmstiff.ChainBuilder`. The data attributes are those of
    :class:`~pkmstiff.model.RobotModel`:

    Attributes
    ----------
    name : str
    chains : tuple of Chain
    units : dict, e.g. ``{"length": "mm", "force": "N"}`` (informative)
    source : str or None, the file it was read from
    """

    # -- pipeline conveniences --------------------------------------------------------------------
    def posture(self, position=None, rotation=None, *, actuated=None, **options):
        """The posture at a platform pose (inverse kinematics: see
        :func:`pkmstiff.posture.solve_posture`) or, with ``actuated=q`` (..., n_actuated), at
        actuated joint values (forward kinematics of a serial robot, direct kinematics of a
        parallel one: see :func:`pkmstiff.direct.solve_direct`)."""
        if actuated is None:
            if position is None:
                raise InputError("posture() needs a platform pose (position, rotation) or the "
                                 "actuated joint values (actuated=q)", argument="position")
            return solve_posture(self, position, rotation, **_options(solve_posture, options))
        if position is not None or rotation is not None:
            raise InputError("give either a platform pose (position, rotation) or the actuated "
                             "joint values (actuated=q), not both", argument="actuated")
        return solve_direct(self, actuated, **_options(solve_direct, options))

    def stiffness(self, posture, **options):
        """Unloaded Cartesian stiffness: see :func:`pkmstiff.stiffness.manipulator_stiffness`."""
        return manipulator_stiffness(self, posture, **_options(manipulator_stiffness, options))

    def loaded(self, posture, *, displacement=None, wrench=None, gravity=None, **options):
        """Loaded equilibrium and loaded stiffness, under a prescribed displacement, an external
        wrench and/or gravity (the weights of the masses): see
        :func:`pkmstiff.loaded.solve_loaded`."""
        return solve_loaded(self, posture, displacement=displacement, wrench=wrench,
                            gravity=gravity, **_options(solve_loaded, options))

    def compensate(self, position, rotation=None, *, wrench=None, gravity=None, **options):
        """The actuator inputs whose loaded equilibrium (under ``wrench`` and/or ``gravity``) puts
        the tool at the target poses: see :func:`pkmstiff.compensation.compensate`."""
        return compensate(self, position, rotation, wrench=wrench, gravity=gravity,
                          **_options(compensate, options))


def _options(function, options) -> dict:
    """``options`` if each is a keyword-only option of ``function``, else an InputError naming the
    unknown one and listing the options (rather than Python's TypeError)."""
    if not options:  # the common call: nothing to check (and inspect.signature costs ~10 us)
        return options
    allowed = [p.name for p in inspect.signature(function).parameters.values()
               if p.kind is inspect.Parameter.KEYWORD_ONLY]
    unknown = [k for k in options if k not in allowed]
    if unknown:
        raise InputError(f"{function.__name__}() has no option {unknown[0]!r}; its options are "
                         f"{', '.join(allowed)}", argument=unknown[0])
    return options
