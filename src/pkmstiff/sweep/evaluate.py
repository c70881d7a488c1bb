"""What a study computes: the indices it offers, and one task's evaluation (a variant's robot at a
chunk of points), a pure function of its inputs so that any worker gives the same bits.

Index names, units, meanings and status codes are those of :mod:`pkmstiff.maps`
(:data:`pkmstiff.maps.INDEX_INFO`, :data:`pkmstiff.maps.STATUS`); this module only selects which of
them a study offers (:data:`INDICES`) and what a study keeps by default (:data:`DEFAULT_INDICES`).
"""

from __future__ import annotations

import hashlib
import pickle
import threading

import numpy as np

from .. import maps
from ..errors import SweepError
from ..maps import NOT_EVALUATED, OK, OUT_OF_LIMITS, SINGULAR, UNREACHABLE
from .variants import variant_robot

__all__ = ["INDICES", "DEFAULT_INDICES", "DEFAULT_WRENCH_INDICES", "STATUS", "evaluate_points",
           "evaluate_task"]

#: status codes of ``StudyResult.status``: those of :data:`pkmstiff.maps.STATUS` that an unloaded
#: evaluation gives (6, out of limits, only for a robot with joint limits)
STATUS = {code: maps.STATUS[code]
          for code in (OK, NOT_EVALUATED, UNREACHABLE, SINGULAR, OUT_OF_LIMITS)}

#: the indices a study can ask for: the unloaded and linear-deflection indices of
#: :data:`pkmstiff.maps.INDEX_INFO` (not the loaded ones), in its order;
#: name -> (description, unit template, needs a wrench); units use {L} (length) and {F} (force)
INDICES = {name: (meaning, unit, group == "wrench")
           for name, (group, unit, meaning) in maps.INDEX_INFO.items()
           if group in ("unloaded", "wrench")}
#: what a study keeps without an ``indices`` key (part of the study format, so spelled out here
#: rather than derived from what a map computes by default)
DEFAULT_INDICES = ("c_tx", "c_ty", "c_tz", "c_rx", "c_ry", "c_rz",
                   "c_tran_max", "k_tran_min", "k_tran_cond")
#: what a study with a ``wrench`` keeps in addition
DEFAULT_WRENCH_INDICES = ("defl_t", "defl_r")


def evaluate_points(robot, points, rotation=None, wrench=None, indices=DEFAULT_INDICES, *,
                    workers=None):
    """Stiffness indices of one robot at a batch of tool poses: the columns ``indices`` of
    :func:`pkmstiff.maps.stiffness_map` (which computes the optional ones, ``k_rot_min`` and
    ``defl_tx`` ... ``defl_rz``, on request).

    Parameters
    ----------
    robot : Robot
    points : (n, 3) tool points, world frame, robot length unit.
    rotation : (n, 3) or (3,) platform rotation vectors (rad), default zero.
    wrench : (6,) external wrench (force, moment) at the tool point, world frame, or None (needed by
        the ``defl_*`` indices).
    indices : sequence of names from :data:`INDICES`.
    workers : int, optional
        Threads of the map (:func:`pkmstiff.maps.stiffness_map`); default every core. The values
        do not depend on it.

    Returns
    -------
    values : (n, len(indices)) float64, NaN where status is not 0.
    status : (n,) int8, 0 ok, 2 unreachable (IK found no exact solution), 3 singular stiffness,
        6 out of limits (IK reached the pose with a joint outside its ``limits``; robots with joint
        limits only).

    Raises :class:`SweepError` for a name not in :data:`INDICES` or a ``defl_*`` index without a
    wrench.
    """
    names = tuple(indices)
    for name in names:
        if name not in INDICES:
            raise SweepError(f"unknown index {name!r}; known: {', '.join(INDICES)}")
        if INDICES[name][2] and wrench is None:
            raise SweepError(f"index {name!r} needs a wrench")
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    if rotation is not None and np.shape(rotation) != (3,):
        rotation = np.broadcast_to(np.asarray(rotation, dtype=float), points.shape)
    m = maps.stiffness_map(robot, points, rotation=rotation, wrench=wrench, matrices=(),
                           on_interrupt="raise", workers=workers,
                           extra_indices=[k for k in names if k in maps.OPTIONAL_INDICES])
    values = np.full((len(points), len(names)), np.nan)
    for j, name in enumerate(names):
        values[:, j] = m.indices[name]
    return values, m.status.astype(np.int8)


def evaluate_task(robot_data, robot_source, assignments, points, rotation, wrench, indices,
                  backend=None):
    """One task of a sweep: build the variant's robot and evaluate a chunk of points.

    robot_data : dict, the base robot file's contents (not modified).
    robot_source : str, the robot file's path (error messages, relative ``file:`` springs).
    assignments : tuple of (tuple of parsed paths, value), one per design variable.
    points, rotation : (n, 3) each.  wrench : (6,) or None.  indices : tuple of str.
    backend : ``"numba"`` or ``"numpy"``, the run's backend (:func:`pkmstiff._backends.decide`),
    pinned for this task's thread; None: this process's choice.

    Returns ``(values (n, k) float64, status (n,) int8)`` as :func:`evaluate_points`. A pure function
    of its arguments: the same inputs give the same bits on any worker. One thread: the tasks are
    what runs in parallel (threads of :func:`~.run.run_study`, or Dask's workers)."""
    robot = _variant_robot(robot_data, robot_source, assignments)
    if backend is None:
        return evaluate_points(robot, points, rotation, wrench, indices, workers=1)
    from .. import _backends

    with _backends.pinned(backend):
        return evaluate_points(robot, points, rotation, wrench, indices, workers=1)


#: robots built by this process, keyed by a digest of (robot file contents, source, assignments):
#: the chunks of one variant that land on the same process build its robot once
_ROBOTS: dict = {}
_ROBOT_CACHE_SIZE = 8
_ROBOTS_LOCK = threading.Lock()   # tasks run on several threads of one process (run_study)


def _variant_robot(robot_data, robot_source, assignments):
    """The robot of one variant, from this process's cache of :data:`_ROBOT_CACHE_SIZE` robots."""
    key = hashlib.sha256(pickle.dumps((robot_data, robot_source, assignments), protocol=4)).hexdigest()
    with _ROBOTS_LOCK:
        robot = _ROBOTS.get(key)
    if robot is None:
        robot = variant_robot(robot_data, robot_source, assignments)
        with _ROBOTS_LOCK:
            robot = _ROBOTS.setdefault(key, robot)   # another thread's build wins, if first
            while len(_ROBOTS) > _ROBOT_CACHE_SIZE:
                _ROBOTS.pop(next(iter(_ROBOTS)))
    return robot
