"""Running a study: :func:`run_study` cuts it into tasks (variant x chunk of points), evaluates
them in-process or on Dask (:mod:`.cluster`) and puts the results back by task index.

Determinism: the tasks, their chunks of points and their order are a function of the study and
``chunk`` only, each task is a pure function of its inputs (:func:`~.evaluate.evaluate_task`), and
results are put back by task index; so the same study gives bit-for-bit identical results
in-process (on any number of threads, ``n_jobs``) and on any number of worker processes (with the
same numpy/scipy builds and CPU type).
"""

from __future__ import annotations

import collections
import math
import os
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .. import _backends
from ..errors import (ModelError, NothingReachableError, ResourceLimitError, RobotFileError,
                      StudyFileError, SweepError, SweepInterrupted)
from ..maps import NOT_EVALUATED, OK, OUT_OF_LIMITS, SINGULAR, UNREACHABLE
from .cluster import run_dask
from .evaluate import evaluate_task
from .memory import check_size
from .results import StudyResult
from .study import Study, load_study
from .variants import label

__all__ = ["DEFAULT_CHUNK", "MAX_WORKERS_PER_CORE", "run_study"]

#: points per task unless the study or the caller says otherwise (a task's stiffness map is
#: evaluated in batches of :data:`pkmstiff.maps.DEFAULT_CHUNK` points)
DEFAULT_CHUNK = 1024
#: most local worker processes per core that ``workers=N`` starts (more only add overhead)
MAX_WORKERS_PER_CORE = 4
#: the backend functions a task calls (the backend choice of a run weighs their work)
TASK_FUNCTIONS = ("inverse_kinematics", "stiffness_chunk", "robot_inverse_kinematics",
                  "robot_stiffness")


def run_study(study, *, scheduler=None, workers=None, chunk=None, progress=None, check=True,
              connect_timeout=10.0, worker_timeout=60.0, report=None, n_jobs=None) -> StudyResult:
    """Evaluate a study: every variant at every point.

    Parameters
    ----------
    study : Study or path of a study file
    scheduler : None, ``"tcp://host:port"`` or a ``dask.distributed.Client``
        None (default, with ``workers`` None): in-process, the tasks evaluated by ``n_jobs``
        threads (no Dask needed). An address: connect a Client to that running Dask scheduler.
        A Client: use it.
    workers : int, optional
        Start a ``LocalCluster`` with that many worker processes (one thread each) for this run and
        close it afterwards. Not together with ``scheduler``.
    chunk : int, optional
        Points per task; default the study's ``chunk`` or :data:`DEFAULT_CHUNK`. Tasks are
        (variant, consecutive chunk of points), V * ceil(P / chunk) of them.
    progress : callable(done, total), optional
        Called after each finished task.
    check : bool
        Build every variant's robot here first (reports a bad value before any work is sent out).
    connect_timeout : float
        Seconds to wait for a scheduler given by address.
    worker_timeout : float or None
        Seconds to wait for Dask workers: for the worker processes of ``workers=N`` to start, and
        for at least one worker to join a scheduler that has none. Past it,
        :class:`WorkersUnavailableError`. None waits without a bound.
    report : callable(message), optional
        Called with a one-line message at each stage of a Dask run (starting the local cluster,
        connecting, waiting for workers), e.g. :func:`pkmstiff._util.progress.status`.
    n_jobs : int, optional
        In-process runs: tasks evaluated at once, by threads of this process (the kernels release
        the GIL); default :func:`pkmstiff.get_workers` (every core it may use, unless set). The
        results do not depend on it; tasks finish and ``progress`` is called in task order.
        Not with ``scheduler`` or ``workers`` (Dask's workers are the parallelism there).

    Returns
    -------
    StudyResult with values (V, P, k) and status (V, P).

    Raises
    ------
    StudyFileError, ParameterPathError : a bad study or a variant that is not a valid robot.
    NothingReachableError : no (variant, point) pair is reachable and non-singular.
    DaskUnavailableError : a scheduler or workers without dask.distributed installed.
    WorkersUnavailableError : no Dask worker came up within ``worker_timeout``.
    ResourceLimitError : the results would not fit in memory, or more worker processes than
        :data:`MAX_WORKERS_PER_CORE` per core.
    SweepInterrupted : Ctrl-C; its ``result`` holds what was finished (status 1 elsewhere).
    """
    if not isinstance(study, Study):
        study = load_study(study)
    chunk = _check_options(study, scheduler, workers, chunk, worker_timeout)
    n_jobs = _check_jobs(n_jobs, scheduler, workers)
    check_size(study, chunk)
    variants, assignments, tasks = _tasks(study, chunk)
    if check:
        _check_variants(study, variants)
    V, P, k = len(variants), study.n_points, len(study.indices)
    values = np.full((V, P, k), np.nan)
    status = np.full((V, P), NOT_EVALUATED, dtype=np.int8)
    t0 = time.perf_counter()
    where = "in-process"
    limits = _has_joint_limits(study, variants)

    def store(i, out):
        v, sl = tasks[i]
        values[v, sl], status[v, sl] = out

    def result():
        return StudyResult(study, variants, values, status, chunk, where, time.perf_counter() - t0,
                           limits or bool(np.any(status == OUT_OF_LIMITS)), backend)

    # one backend for the whole run, decided here and passed to every task (in-process threads
    # and Dask's workers alike): the same study gives the same bits wherever its tasks run
    backend = _backends.decide(V * P * _n_chains(study, variants), TASK_FUNCTIONS)

    def args(i):
        v, sl = tasks[i]
        return (study.robot_data, study.robot_source, assignments[v], study.points[sl],
                study.rotation[sl], study.wrench, study.indices, backend)

    try:
        if scheduler is None and workers is None:
            _run_in_process(tasks, args, store, progress, n_jobs)
        else:
            where = run_dask(tasks, args, store, progress, scheduler, workers, connect_timeout,
                             worker_timeout, report)
    except KeyboardInterrupt:
        raise SweepInterrupted(result()) from None
    res = result()
    _check_reachable(res)
    return res


def _check_options(study, scheduler, workers, chunk, worker_timeout) -> int:
    """The points per task of a run (``chunk``, else the study's, else :data:`DEFAULT_CHUNK`),
    after checking the run's options: a :class:`SweepError` for a bad value, a
    :class:`ResourceLimitError` for more than :data:`MAX_WORKERS_PER_CORE` workers per core."""
    if scheduler is not None and workers is not None:
        raise SweepError("give either a scheduler address or a number of workers, not both")
    if chunk is None:
        chunk = study.chunk or DEFAULT_CHUNK
    if isinstance(chunk, bool) or not isinstance(chunk, (int, np.integer)) or chunk < 1:
        raise SweepError(f"chunk must be a positive integer, got {chunk!r}")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, (int, np.integer))
                                or workers < 1):
        raise SweepError(f"workers must be a positive integer, got {workers!r}")
    if workers is not None:
        cores = os.cpu_count() or 1
        if workers > MAX_WORKERS_PER_CORE * cores:
            raise ResourceLimitError(
                f"{workers} worker processes on {cores} core(s): at most "
                f"{MAX_WORKERS_PER_CORE * cores} ({MAX_WORKERS_PER_CORE} per core; each process "
                "holds its own interpreter, numpy and robot, and one per core is the efficient "
                "layout); use --workers "
                f"{cores} or a cluster (--scheduler)", estimate=workers)
    if worker_timeout is not None:
        if isinstance(worker_timeout, bool) or not isinstance(worker_timeout, (int, float)) \
                or not worker_timeout > 0 or not math.isfinite(worker_timeout):
            raise SweepError(f"worker_timeout must be a positive number of seconds or None, got "
                             f"{worker_timeout!r}")
    return int(chunk)


def _tasks(study: Study, chunk: int):
    """(variant index, chunk slice) pairs in order, and the assignments of each variant."""
    variants = study.variants()
    P = study.n_points
    slices = [slice(s, min(P, s + chunk)) for s in range(0, P, chunk)]
    assignments = [tuple((var.tokens, value) for var, value in zip(study.variables, variant))
                   for variant in variants]
    tasks = [(v, sl) for v in range(len(variants)) for sl in slices]
    return variants, assignments, tasks


def _check_variants(study: Study, variants) -> None:
    """Build every variant's robot once, here, so that a bad value is reported before any work."""
    for i, variant in enumerate(variants):
        try:
            study.robot(variant)
        except (RobotFileError, ModelError) as exc:
            what = ", ".join(f"{v.name} = {label(x)}" for v, x in zip(study.variables, variant))
            raise StudyFileError(f"variant {i} ({what}) does not give a valid robot: {exc}",
                                 file=study.source, key="variables") from None


def _check_jobs(n_jobs, scheduler, workers) -> int:
    """The threads of an in-process run: ``n_jobs`` checked (a :class:`SweepError`), default every
    core this process may use."""
    if n_jobs is None:
        from .._util.parallel import get_workers

        return get_workers()
    if isinstance(n_jobs, bool) or not isinstance(n_jobs, (int, np.integer)) or n_jobs < 1:
        raise SweepError(f"n_jobs must be a positive integer, got {n_jobs!r}")
    if scheduler is not None or workers is not None:
        raise SweepError("n_jobs is for in-process runs; with a scheduler or Dask workers, the "
                         "workers are the parallelism")
    return int(n_jobs)


def _n_chains(study, variants) -> int:
    """Chains of the study's robot (the same for every variant: the variables change springs and
    dimensions, not the structure)."""
    try:
        return max(1, len(study.robot(variants[0]).chains)) if variants else 1
    except Exception:  # noqa: BLE001 - a bad variant is reported by the tasks themselves
        return 1


def _has_joint_limits(study, variants) -> bool:
    """Whether the study's robot (its first variant's) has joint limits: then the summary counts
    out-of-limits points apart (a variant that adds limits shows by its status-6 points)."""
    try:
        return bool(variants) and bool(study.robot(variants[0]).has_joint_limits)
    except (ModelError, StudyFileError):  # a bad variant: reported by the check or its tasks
        return False


def _run_in_process(tasks, args, store, progress, n_jobs: int = 1) -> None:
    """Evaluate the tasks in this process (no Dask): in order on this thread, or by ``n_jobs``
    threads with at most ``n_jobs + 1`` tasks in flight, stored and reported in task order (a
    Ctrl-C keeps the tasks finished before the first unfinished one)."""
    n = len(tasks)
    if n_jobs <= 1 or n <= 1:
        for i in range(n):
            store(i, evaluate_task(*args(i)))
            if progress is not None:
                progress(i + 1, n)
        return
    pool = ThreadPoolExecutor(min(n_jobs, n), thread_name_prefix="pkmstiff-sweep")
    pending = collections.deque()
    following = iter(range(n))

    def submit():
        i = next(following, None)
        if i is not None:
            pending.append((i, pool.submit(evaluate_task, *args(i))))

    try:
        for _ in range(min(n_jobs, n) + 1):
            submit()
        while pending:
            i, future = pending[0]
            out = future.result()
            pending.popleft()
            submit()
            store(i, out)
            if progress is not None:
                progress(i + 1, n)
    finally:
        for _, future in pending:
            future.cancel()
        pool.shutdown(wait=True, cancel_futures=True)  # no task outlives the run


def _check_reachable(res: StudyResult) -> None:
    """A :class:`NothingReachableError` (holding ``res``) when no (variant, point) pair is
    reachable with a regular stiffness (within the joint limits)."""
    status, study = res.status, res.study
    if np.any(status == OK):
        return
    limits = bool(np.any(status == OUT_OF_LIMITS))
    if not limits:   # as before joint limits existed
        bad = "unreachable" if not np.any(status == SINGULAR) else "unreachable or singular"
    else:            # each kind that occurs, the out-of-limits pairs named apart
        kinds = [name for code, name in ((UNREACHABLE, "unreachable"),
                                         (OUT_OF_LIMITS, "out of the joint limits"),
                                         (SINGULAR, "singular")) if np.any(status == code)]
        bad = ", ".join(kinds[:-1]) + (" or " if len(kinds) > 1 else "") + kinds[-1]
    p = study.points[0]
    against = "workspace, joint limits" if limits else "workspace"
    raise NothingReachableError(
        f"no point of any variant is reachable with a regular stiffness: all {status.size} "
        f"(variant, point) pairs are {bad} (e.g. point ({', '.join(f'{c:g}' for c in p)}) with "
        f"rotation ({', '.join(f'{c:g}' for c in study.rotation[0])})); check the points box or "
        f"file against the robot's {against} and length unit ({study.units()['length']})",
        result=res)
