"""pkmstiff: stiffness analysis of parallel and serial manipulators by the virtual joint method.

Quick start::

    import pkmstiff
    robot = pkmstiff.load("examples/orthoglide_3puu.yaml")
    posture = robot.posture([0.0, 0.0, 0.0])          # inverse kinematics, rotation vector default 0
    result = robot.stiffness(posture)                  # bordered system of eq. (9), summed over chains
    result.stiffness, result.compliance                # (6, 6) each, world frame at the tool point

Every function is batched: pass positions of shape (..., 3) to get results of shape (..., 6, 6).
The hot paths run on numba's compiled kernels (numba is a dependency; the ``fast`` extra remains as
an alias) or on numpy, the reference (:func:`set_backend`, ``PKMSTIFF_BACKEND``). The kernels are
compiled once per machine and cached on disk; until they are, small work (a single posture, a CLI
``analyze``) runs on numpy without waiting, and big work prints one line and waits for the
compilation (``pkmstiff compile`` or :func:`compile_kernels` does it ahead).
``import pkmstiff`` imports neither numba nor scipy.
"""

from .errors import (
    ChainRigidityError,
    ConvergenceError,
    InputError,
    ModelError,
    NumericalError,
    PkmstiffError,
    PkmstiffWarning,
    PreloadError,
    ResourceLimitError,
    RobotFileError,
    RobotFileWarning,
    SingularStiffnessError,
    UnreachablePoseError,
)
from ._backends import backend, get_backend, set_backend
from ._util.parallel import get_workers, set_workers, workers
from .model import Chain, ChainBuilder
from .robot import Robot
from .robotfile import load, robot_from_dict
from .robotfile.urdf_robot import from_urdf

__version__ = "0.1.0"

# a small robot (the 3-PUU Orthoglide of examples/) whose calls reach every compiled kernel
_WARM_UP_CHAIN = [
    {"actuator": "tx", "stiffness": 7907.66, "initial": -168.89},
    {"fixed": [{"rz": "180deg"}, {"tx": 166.789}]}, {"spring": "foot"},
    {"fixed": [{"rz": "180deg"}, {"tz": -80.0}]}, {"passive": ["ry", "rz"]},
    {"fixed": {"tx": 310.25}}, {"spring": "leg"}, {"passive": ["rz", "ry"]},
    {"fixed": {"tx": 25.4316}},
]
_WARM_UP_ROBOT = {
    "format": "pkmstiff/1", "name": "warm-up 3-PUU", "units": {"length": "mm", "force": "N"},
    "materials": {"aluminium": {"E": 70000, "G": 26000}},
    "springs": {
        "foot": {"beam": {"length": 166.789, "material": "aluminium",
                          "section": {"rectangle": {"width": 14.0294, "height": 46.973}}}},
        "leg": {"beam": {"length": 310.25, "material": "aluminium",
                         "section": {"circle": {"diameter": 15.911}}}}},
    "chains": [
        {"name": "x", "base": {"tz": 80.0}, "elements": _WARM_UP_CHAIN},
        {"name": "y", "base": [{"rz": "90deg"}, {"rx": "90deg"}, {"tz": 80.0}],
         "elements": _WARM_UP_CHAIN, "tool": [{"rx": "-90deg"}, {"rz": "-90deg"}]},
        {"name": "z", "base": [{"rx": "-90deg"}, {"rz": "-90deg"}, {"tz": 80.0}],
         "elements": _WARM_UP_CHAIN, "tool": [{"rz": "90deg"}, {"rx": "90deg"}]}],
}


# ... and its 3-PRPaR twin, whose parallelograms make the springs posture-dependent: the unloaded
# stiffness of such robots runs on the per-chain kernels, not the lockstep one
_WARM_UP_PARALLELOGRAM = {
    **_WARM_UP_ROBOT, "name": "warm-up 3-PRPaR",
    "springs": {**_WARM_UP_ROBOT["springs"],
                "bar": {"beam": {"length": 310.25, "material": "aluminium",
                                 "section": {"circle": {"diameter": 11.2508}}}}},
    "chains": [{**c, "elements": _WARM_UP_CHAIN[:4] + [
        {"passive": "ry"}, {"parallelogram": {"axis": "rz", "length": 310.25, "width": 199.256,
                                              "bar": "bar"}},
        {"passive": "ry"}, {"fixed": {"tx": 25.4316}}]} for c in _WARM_UP_ROBOT["chains"]],
}


# ... and the 3-PUU with its legs in 4 segments: chains long enough for the sweep kernels of the
# loaded mode (_backends/_nb_sweep.py)
_WARM_UP_LINKS = {
    **_WARM_UP_ROBOT, "name": "warm-up 3-PUU, legs in segments",
    "chains": [{**c, "elements": _WARM_UP_CHAIN[:5] + [{"link": {"spring": "leg", "segments": 4}}]
                + _WARM_UP_CHAIN[7:]} for c in _WARM_UP_ROBOT["chains"]],
}


def _warm_up():
    """Every public hot path on the numba backend, for one posture and for a batch, unloaded and
    loaded (prescribed displacement and wrench), for a robot with constant springs and one with
    posture-dependent springs: each compiled kernel is called once."""
    import numpy as np

    from . import _backends

    robot = robot_from_dict(_WARM_UP_ROBOT, source="<pkmstiff warm-up>")
    twin = robot_from_dict(_WARM_UP_PARALLELOGRAM, source="<pkmstiff warm-up>")
    links = robot_from_dict(_WARM_UP_LINKS, source="<pkmstiff warm-up>")
    grid = np.linspace(-20.0, 20.0, 7)
    batch = np.stack(np.meshgrid(grid, grid, grid, indexing="ij"), axis=-1).reshape(-1, 3)
    with backend("numba"):
        for points in (np.zeros(3), batch):
            posture = robot.posture(points)
            robot.stiffness(posture)
            robot.loaded(posture, displacement=[0.05, 0.05, 0.05, 0.0, 0.0, 0.0])
            robot.loaded(posture, wrench=[10.0, 10.0, 10.0, 0.0, 0.0, 0.0])
            twin.stiffness(twin.posture(points))
            long_posture = links.posture(points)
            links.loaded(long_posture, displacement=[0.05, 0.05, 0.05, 0.0, 0.0, 0.0])
            links.loaded(long_posture, wrench=[10.0, 10.0, 10.0, 0.0, 0.0, 0.0])
        robot.posture(np.zeros((8, 3)), rotation_form="rotvec")   # a small batch, per posture
        _backends.current(1).eigh_3x3(np.eye(3)[None], vectors=True)   # the maps' indices


def compile_kernels() -> dict:
    """Compile numba's kernels now (or load them from numba's disk cache, where they are), so that
    no later call waits for them: ``pkmstiff compile`` on the command line. Prints one line on
    stderr before a compilation (~2 min on a 2-core machine; once per machine and numba version,
    cached on disk by numba).

    Returns ``{"seconds": wall time, "compiled": names of the kernels that were not in the cache,
    "not_reached": kernels the warm-up did not call (empty), "cache": numba's cache folder}``.
    Raises MissingDependencyError where numba cannot be imported."""
    from . import _backends

    return _backends.compile_all(_warm_up)

__all__ = [
    "load",
    "robot_from_dict",
    "from_urdf",
    "Robot",
    "Chain",
    "ChainBuilder",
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
    "set_backend",
    "get_backend",
    "backend",
    "set_workers",
    "get_workers",
    "workers",
    "compile_kernels",
]
