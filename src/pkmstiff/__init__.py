"""pkmstiff: stiffness analysis of parallel and serial manipulators by the virtual joint method.

Quick start::

    import pkmstiff
    robot = pkmstiff.load("examples/orthoglide_3puu.yaml")
    posture = robot.posture([0.0, 0.0, 0.0])          # inverse kinematics, rotation vector default 0
    result = robot.stiffness(posture)                  # bordered system of eq. (9), summed over chains
    result.stiffness, result.compliance                # (6, 6) each, world frame at the tool point

Every function is batched: pass positions of shape (..., 3) to get results of shape (..., 6, 6).
The hot paths run on compiled kernels when numba is installed (``pip install 'pkmstiff[fast]'``),
else on numpy; see :func:`set_backend`.
"""

from .errors import (
    ChainRigidityError,
    ConvergenceError,
    InputError,
    ModelError,
    NumericalError,
    PkmstiffError,
    ResourceLimitError,
    RobotFileError,
    SingularStiffnessError,
    UnreachablePoseError,
)
from ._backends import backend, get_backend, set_backend
from .model import Chain, ChainBuilder
from .robot import Robot
from .robotfile import load, robot_from_dict

__version__ = "0.1.0"

__all__ = [
    "load",
    "robot_from_dict",
    "Robot",
    "Chain",
    "ChainBuilder",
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
    "set_backend",
    "get_backend",
    "backend",
]
