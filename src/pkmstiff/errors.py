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
    "PkmstiffWarning",
    "RobotFileWarning",
    "ChainRigidityError",
    "PreloadError",
    "ConvergenceError",
    "UnreachablePoseError",
    "SingularStiffnessError",
    "InstabilityError",
    "MissingDependencyError",
    "MeasurementError",
    "FEAError",
    "FEADependencyError",
    "MeshFileError",
    "InterfaceNotFoundError",
    "SingularFEAError",
    "SweepError",
    "StudyFileError",
    "ParameterPathError",
    "NothingReachableError",
    "DaskUnavailableError",
    "WorkersUnavailableError",
    "SweepInterrupted",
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


class PkmstiffWarning(UserWarning):
    """A result is computed, but something in the input looks wrong and may make it so; the
    command line prints it as ``pkmstiff: warning: ...``."""


class RobotFileWarning(PkmstiffWarning):
    """A robot file that is read but looks inconsistent (e.g. a beam spring that is not at the tip
    of the translation it belongs to); the message names the file, chain, element and key."""

    def __init__(self, message: str, *, file=None, chain=None, element=None, key=None):
        self.reason, self.file, self.chain, self.element, self.key = (message, file, chain,
                                                                      element, key)
        where = _location(file, chain, element, key)
        super().__init__(f"{where}: {message}" if where else message)


class ChainRigidityError(ModelError):
    """A chain whose virtual springs and passive joints do not span all six twist directions.

    Such a chain would be infinitely stiff along the missing directions; the VJM model of the chain
    is incomplete (a spring is missing). ``missing`` holds the missing twist directions, shape (k, 6).
    """

    def __init__(self, message: str, *, missing=None, **where):
        self.missing = missing
        super().__init__(message, **where)


class PreloadError(ModelError):
    """Preloads (``preload:`` of springs and actuators) that cannot be in equilibrium together at
    the asked pose: no state of self-stress of the structure carries them (two opposed legs pulled
    with different forces)."""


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


class InstabilityError(ConvergenceError):
    """The loaded equilibrium lost stability (buckling, snap-through) during load stepping.

    Attributes: ``step`` (1-based load step), ``load_factor``, ``eigenvalue`` (the eigenvalue that
    failed: the smallest of the symmetric part of the scaled tangent stiffness, or, where
    ``chain`` names a chain that buckles inside, the smallest of that chain's energy Hessian with
    its tool point held), ``direction`` (the platform's weakest twist direction), ``curve`` (the
    force-deflection curve up to and including the unstable step), ``indices``, ``chain`` (None
    when the platform's tangent stiffness failed).
    """

    def __init__(self, message, *, step, load_factor, eigenvalue, direction, curve, indices,
                 chain=None):
        self.step, self.load_factor = step, load_factor
        self.eigenvalue, self.direction, self.curve = eigenvalue, direction, curve
        super().__init__(message, indices=indices, chain=chain)


# -- optional dependencies ----------------------------------------------------------------------------
class MissingDependencyError(PkmstiffError, ImportError):
    """An optional dependency is not installed (matplotlib for plots, scikit-fem and gmsh for the
    FEA, dask.distributed for distributed sweeps, numba for the compiled kernels).

    ``extra`` names the pkmstiff extra that installs it (``pip install 'pkmstiff[extra]'``),
    ``package`` the missing package."""

    def __init__(self, message: str, *, extra: str | None = None, package: str | None = None):
        self.extra, self.package = extra, package
        super().__init__(message)


# -- identification -------------------------------------------------------------------------------------
class MeasurementError(ModelError):
    """Measurement data that cannot be used: a malformed measurements file or CSV, too few or
    degenerate data, shapes that do not fit. ``file`` and ``key`` tell where."""


# -- link FEA -------------------------------------------------------------------------------------------
class FEAError(ModelError):
    """An FEA input that cannot be analysed (bad geometry, material, mesh, options)."""


class FEADependencyError(FEAError, MissingDependencyError):
    """scikit-fem or gmsh is not installed (``pip install pkmstiff[fea]``)."""

    def __init__(self, message: str, *, extra: str | None = "fea", package: str | None = None,
                 **where):
        FEAError.__init__(self, message, **where)  # (reaches MissingDependencyError.__init__)
        self.extra, self.package = extra, package


class MeshFileError(FEAError):
    """A mesh or CAD file that does not exist, cannot be read, or holds no volume."""


class InterfaceNotFoundError(FEAError):
    """The fixed or interface region named by the user is not in the mesh."""


class SingularFEAError(FEAError, ArithmeticError):
    """The FEA system is singular: (part of) the link is not attached to its fixed face."""


# -- design studies (sweeps) ----------------------------------------------------------------------------
class SweepError(PkmstiffError):
    """A design study that cannot be run (base class of the errors of :mod:`pkmstiff.sweep`)."""


class StudyFileError(SweepError, ValueError):
    """A study file that cannot be read or does not follow the ``pkmstiff-study/1`` format.

    Attributes ``file`` and ``key`` (e.g. ``"variables[1].values"``) locate the problem."""

    def __init__(self, message: str, *, file=None, key=None):
        self.reason = message
        self.file = None if file is None else str(file)
        self.key = key
        where = ": ".join(str(w) for w in (self.file, key) if w)
        super().__init__(f"{where}: {message}" if where else message)


class ParameterPathError(StudyFileError):
    """A design variable's parameter path that does not lead to a value of the robot file.

    ``path`` holds the path as written."""

    def __init__(self, message: str, *, path=None, **where):
        self.path = path
        super().__init__(message, **where)


class NothingReachableError(SweepError):
    """No (variant, point) pair of the study has a reachable, non-singular posture.

    ``result`` holds the (useless but complete) :class:`StudyResult`."""

    def __init__(self, message: str, *, result=None):
        self.result = result
        super().__init__(message)


class DaskUnavailableError(SweepError, MissingDependencyError):
    """A scheduler or workers were asked for, but ``dask.distributed`` is not installed."""

    def __init__(self, message: str, *, extra: str | None = "dask",
                 package: str | None = "dask.distributed"):
        MissingDependencyError.__init__(self, message, extra=extra, package=package)


class WorkersUnavailableError(SweepError):
    """No Dask worker came up within the run's ``worker_timeout``: a local cluster whose worker
    processes failed to start, or a scheduler that no worker joined. The message names the
    scheduler (or the local cluster), the timeout and what to check."""


class SweepInterrupted(KeyboardInterrupt):
    """The run was interrupted (Ctrl-C); ``result`` holds the tasks finished so far, the other points
    have status 1 (not evaluated). A KeyboardInterrupt, not a PkmstiffError: Ctrl-C stays Ctrl-C."""

    def __init__(self, result):
        self.result = result
        super().__init__("study interrupted")
