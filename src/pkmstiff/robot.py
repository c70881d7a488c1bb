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
from .loaded.assembly import elastic_assembly
from .model import RobotModel
from .posture import solve_posture
from .preload import assemble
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
        parallel one: see :func:`pkmstiff.direct.solve_direct`). A robot with preloaded springs
        gets the assembled equilibrium at the pose (:func:`pkmstiff.preload.assemble`; option
        ``on_unstable``: ``"raise"`` (default) or ``"mark"``). With joint values, a parallel
        robot whose chains do not close rigidly (an overconstrained robot not exactly to size) is
        assembled elastically (:func:`pkmstiff.loaded.assembly.elastic_assembly`; option
        ``assembly``: ``"auto"`` (default: where the rigid model does not close), ``"rigid"``
        (never: the direct kinematics' error) or ``"elastic"`` (always))."""
        on_unstable = options.pop("on_unstable", "raise")
        if actuated is None:
            if position is None:
                raise InputError("posture() needs a platform pose (position, rotation) or the "
                                 "actuated joint values (actuated=q)", argument="position")
            posture = solve_posture(self, position, rotation, **_options(solve_posture, options))
            return assemble(self, posture, on_unstable=on_unstable) if self.has_preloads \
                else posture
        if position is not None or rotation is not None:
            raise InputError("give either a platform pose (position, rotation) or the actuated "
                             "joint values (actuated=q), not both", argument="actuated")
        assembly = options.pop("assembly", "auto")
        if assembly not in ("auto", "rigid", "elastic"):
            raise InputError(f"assembly must be 'auto', 'rigid' or 'elastic', got {assembly!r}",
                             argument="assembly")
        if assembly == "rigid" or len(self.chains) == 1:
            return solve_direct(self, actuated, **_options(solve_direct, options))
        rigid = solve_direct(self, actuated, **_options(solve_direct,
                                                        {**options, "on_unreachable": "mark"}))
        return _assembled(self, rigid, assembly, on_unstable,
                          lambda: solve_direct(self, actuated, **_options(solve_direct, options)),
                          options.get("on_unreachable", "raise"))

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


def _assembled(robot, rigid, assembly, on_unstable, raise_rigid, on_unreachable):
    """The postures of ``rigid`` (the direct kinematics, rows that do not close marked) with the
    rows whose chains miss by less than ASSEMBLY_TOL assembled elastically (``assembly``
    ``"auto"``: only those; ``"elastic"``: every closing row too, which then gets no internal
    force); other unreachable rows raise the direct kinematics' error (``raise_rigid``) unless
    ``on_unreachable`` is ``"mark"``."""
    import numpy as np

    from .loaded.assembly import ASSEMBLY_TOL

    gap = np.max(rigid.residual, axis=1)
    near = ~rigid.reachable & ~rigid.out_of_limits & (gap <= ASSEMBLY_TOL * robot.length_scale)
    if on_unreachable == "raise" and (~rigid.reachable & ~near).any():
        raise_rigid()
    rows = np.flatnonzero(near | (rigid.reachable if assembly == "elastic" else False))
    if not rows.size:
        return rigid
    part = elastic_assembly(robot, rigid.select(rows), on_unstable=on_unstable)
    position, rotation = rigid.position.copy(), rigid.rotation.copy()
    position[rows], rotation[rows] = part.position, part.rotation
    variables = [v.copy() for v in rigid.variables]
    internal = [np.zeros((len(rigid), 6)) for _ in robot.chains]
    for v, w, pv, pw in zip(variables, internal, part.variables, part.internal):
        v[rows], w[rows] = pv, pw
    reachable = rigid.reachable.copy()
    reachable[rows] = True
    import dataclasses

    return dataclasses.replace(rigid, position=position, rotation=rotation,
                               variables=tuple(variables), reachable=reachable,
                               internal=tuple(internal))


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
