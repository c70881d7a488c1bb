"""Exception types of pkmstiff.

Every error the library raises on bad input or on a failed computation is one of these, so that a
caller (and the command-line tool) can catch :class:`PkmstiffError` and print a message that a user
can act on. Messages name the place of the problem: file, chain, element index and key for model
errors; chain, posture index and residual for numerical failures.
"""

from __future__ import annotations

__all__ = [
    "PkmstiffError",
    "InputError",
    "ResourceLimitError",
    "NumericalError",
    "ModelError",
    "RobotFileError",
    "ChainRigidityError",
    "ConvergenceError",
    "UnreachablePoseError",
    "SingularStiffnessError",
]


class PkmstiffError(Exception):
    """Base class of every error raised by pkmstiff."""


def _location(file=None, chain=None, element=None, key=None) -> str:
    parts = []
    if file is not None:
        parts.append(str(file))
    if chain is not None:
        parts.append(f"chain {chain!r}")
    if element is not None:
        parts.append(f"element {element}")
    if key is not None:
        parts.append(f"key {key!r}")
    return ", ".join(parts)


class InputError(PkmstiffError, ValueError):
    """An invalid argument to a library function or command: a wrong shape, type or range.

    Subclasses :class:`ValueError` too, so that code written as ``except ValueError`` keeps
    catching it. The message names the argument (and, for batches, the row) and says what would be
    accepted. ``argument`` holds the argument's name, ``rows`` the offending flat batch rows where
    relevant.
    """

    def __init__(self, message: str, *, argument=None, rows=None):
        self.argument = argument
        self.rows = rows
        super().__init__(message)


class ResourceLimitError(InputError):
    """Work that would not fit: its estimated memory, disk or size exceeds what is available or
    allowed. The message gives the estimate and how to make the work smaller; ``estimate`` holds the
    estimated number of bytes (or of items, as the message says)."""

    def __init__(self, message: str, *, estimate=None, **kw):
        self.estimate = estimate
        super().__init__(message, **kw)


class NumericalError(PkmstiffError, ArithmeticError):
    """A computation that lost its accuracy: overflow, underflow into NaN, or a result whose scaled
    conditioning leaves no significant digit (for example a stiffness matrix that comes out
    indefinite). Raised rather than returning a number that no spring system can have.
    ``indices`` holds the failing postures of a batch (flat indices) where relevant."""

    def __init__(self, message: str, *, indices=None, chain=None, file=None):
        self.indices = indices
        self.chain = chain
        self.file = file
        super().__init__(f"{file}, {message}" if file is not None else message)
        self.reason = message


def names_robot_file(function):
    """Decorator of the algorithms taking ``robot`` first: a :class:`NumericalError` raised inside
    (where only the chain is known) gets the robot's file (``robot.source``) named in front."""
    import functools

    @functools.wraps(function)
    def wrapper(robot, *args, **kwargs):
        try:
            return function(robot, *args, **kwargs)
        except NumericalError as exc:
            source = getattr(robot, "source", None)
            if source is None or exc.file is not None:
                raise
            raise NumericalError(exc.reason, indices=exc.indices, chain=exc.chain,
                                 file=source) from None

    return wrapper


class ModelError(PkmstiffError, ValueError):
    """An inconsistent or invalid robot description.

    Parameters
    ----------
    message : str
        What is wrong and, where possible, what would be right.
    file, chain, element, key : optional
        Where the problem is: the robot file, the chain name, the element index (0-based, as in the
        file's ``elements:`` list) and the offending key.
    """

    def __init__(self, message: str, *, file=None, chain=None, element=None, key=None):
        self.reason = message
        self.file = file
        self.chain = chain
        self.element = element
        self.key = key
        where = _location(file, chain, element, key)
        super().__init__(f"{where}: {message}" if where else message)


class RobotFileError(ModelError):
    """A robot file that cannot be read or does not follow the ``pkmstiff/1`` format."""


class ChainRigidityError(ModelError):
    """A chain whose virtual springs and passive joints do not span all six twist directions.

    Such a chain would be infinitely stiff along the missing directions; the VJM model of the chain
    is incomplete (a spring is missing). ``missing`` holds the missing twist directions, shape (k, 6).
    """

    def __init__(self, message: str, *, missing=None, **where):
        self.missing = missing
        super().__init__(message, **where)


class ConvergenceError(PkmstiffError, RuntimeError):
    """An iterative solver stopped without reaching its tolerance.

    Attributes ``iterations`` and ``residual`` tell what was reached; ``indices`` the failing
    postures of a batch (flat indices) where relevant.
    """

    def __init__(self, message: str, *, iterations=None, residual=None, indices=None, chain=None):
        self.iterations = iterations
        self.residual = residual
        self.indices = indices
        self.chain = chain
        super().__init__(message)


class UnreachablePoseError(ConvergenceError):
    """The inverse kinematics of a chain found no exact solution for a requested platform pose."""


class SingularStiffnessError(PkmstiffError, ArithmeticError):
    """The manipulator stiffness matrix is singular (a manipulator singularity).

    Attributes ``rank`` (per failing posture), ``directions`` (unconstrained twist directions, a list
    of (k, 6) arrays) and ``indices`` (flat posture indices).
    """

    def __init__(self, message: str, *, rank=None, directions=None, indices=None):
        self.rank = rank
        self.directions = directions
        self.indices = indices
        super().__init__(message)
