"""Design studies: stiffness indices over design variants x workspace points, optionally on Dask.

A *study* (YAML, format ``pkmstiff-study/1``, documented in ``docs/sweep.md``) names a base robot
file, design variables (parameter paths into the robot file's contents, each with a list of values),
how to combine them (full factorial grid or ``zip``), a set of workspace points, an optional platform
rotation and wrench, and the stiffness indices to keep. :func:`run_study` evaluates every
(variant, chunk of points) task -- each builds the robot from the modified file contents and
evaluates a stiffness map (:func:`pkmstiff.maps.stiffness_map`: inverse kinematics and the unloaded
stiffness) on the chunk -- in-process by default, or on a ``dask.distributed`` cluster::

    from pkmstiff.sweep import load_study, run_study
    study = load_study("examples/study_leg_diameter.yaml")
    result = run_study(study)                    # in-process, no Dask needed
    result = run_study(study, workers=4)         # a LocalCluster with 4 worker processes
    result = run_study(study, scheduler="tcp://10.0.0.1:8786")   # an existing Dask scheduler
    result.values                                # (n_variants, n_points, n_indices)
    result.save_npz("results.npz"); print(result.summary_table())

Determinism: the tasks, their chunks of points and their order are a function of the study and
``chunk`` only, each task is a pure function of its inputs, and results are put back by task index;
so the same study gives bit-for-bit identical results in-process and on any number of worker
processes (with the same numpy/scipy builds and CPU type, see ``docs/sweep.md``).

Index names, units, meanings and status codes are those of :mod:`pkmstiff.maps`
(:data:`pkmstiff.maps.INDEX_INFO`, :data:`pkmstiff.maps.STATUS`); this module only selects which of
them a study offers (:data:`INDICES`) and what a study keeps by default (:data:`DEFAULT_INDICES`).

Dask is optional (``pip install 'pkmstiff[dask]'``) and imported only when a scheduler or workers are
asked for. The core needs numpy, scipy and pyyaml only.

The package, one job per module: :mod:`.study` (the :class:`Study` and the ``pkmstiff-study/1``
reader), :mod:`.fields` (a study file's numbers, vectors and keys), :mod:`.points` (the ``points:``
key: box grid, points file, list), :mod:`.variants` (design variables and a variant's robot-file
contents, edited with :mod:`pkmstiff.robotdict`), :mod:`.memory` (memory checks before allocating),
:mod:`.evaluate` (the indices and one task's evaluation), :mod:`.run` (:func:`run_study`, in-process),
:mod:`.cluster` (the Dask runner) and :mod:`.results` (:class:`StudyResult` and its writers).
"""

from __future__ import annotations

from ..errors import (DaskUnavailableError, ModelError, NothingReachableError,  # noqa: F401
                      ParameterPathError, PkmstiffError, ResourceLimitError, StudyFileError,
                      SweepError, SweepInterrupted, WorkersUnavailableError)
from ..maps import NOT_EVALUATED, OK, OUT_OF_LIMITS, SINGULAR, UNREACHABLE  # noqa: F401
from ..robotdict import format_path, parse_path  # noqa: F401
from .evaluate import (_ROBOTS, DEFAULT_INDICES, DEFAULT_WRENCH_INDICES, INDICES,  # noqa: F401
                       STATUS, evaluate_points, evaluate_task)
from .points import POINTS_KEYS, box_grid  # noqa: F401
from .results import StudyResult
from .run import DEFAULT_CHUNK, MAX_WORKERS_PER_CORE, run_study  # noqa: F401
from .study import (COMBINE, FORMAT, TOP_KEYS, VARIABLE_KEYS, Study, load_study,  # noqa: F401
                    study_from_dict)
from .variants import DesignVariable, set_parameter

__all__ = [
    "FORMAT",
    "INDICES",
    "DEFAULT_INDICES",
    "DEFAULT_CHUNK",
    "STATUS",
    "SweepError",
    "StudyFileError",
    "ParameterPathError",
    "NothingReachableError",
    "DaskUnavailableError",
    "WorkersUnavailableError",
    "SweepInterrupted",
    "DesignVariable",
    "Study",
    "StudyResult",
    "load_study",
    "study_from_dict",
    "parse_path",
    "set_parameter",
    "box_grid",
    "evaluate_points",
    "evaluate_task",
    "run_study",
]
