"""The map run: :func:`stiffness_map` checks its options, refuses what would not fit, allocates
(in memory or a streamed file), evaluates chunk by chunk (the inverse kinematics by
:func:`~.continuation.solve_chunk`, the rest by :func:`_evaluate_chunk`), on ``workers`` threads,
and assembles the :class:`StiffnessMap`, also when interrupted.

Workers: the chunks are evaluated by a thread pool (the compiled kernels and numpy's linear
algebra release the GIL), at most ``workers + 1`` chunks at a time, and their results are put in
chunk order by the calling thread (the streamed ``.npz`` writer appends them; progress and Ctrl-C
as on one worker). A point's result depends neither on its chunk nor on the thread that computed
it, so any number of workers gives the same bits.
"""

from __future__ import annotations

import collections
import time
import warnings
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import _backends
from .._util import parallel
from .._util.checks import finite_array, positive_int, short_repr
from .._util.parallel import default_workers
from .._util.progress import ProgressBar
from ..errors import InputError, ResourceLimitError
from .continuation import Layout, line_length, solve_chunk
from .evaluate import _evaluate_chunk
from .indices import MATRICES, VECTOR_INFO, _check_extra_indices, index_names
from .points import as_point_set
from .resources import DEFAULT_CHUNK, check_map_resources, storage_per_point
from .result import StiffnessMap
from .storage import _InMemory, _Streamed

__all__ = ["stiffness_map", "default_workers"]

#: maps of fewer points are evaluated on one thread whatever ``workers`` says (they take well under
#: a second; a pool would only add its start and hand-offs)
PARALLEL_MIN_POINTS = 4096


def stiffness_map(robot, points, *, rotation=None, wrench=None, loaded=False,
                  chunk: int = DEFAULT_CHUNK, progress=None, matrices=("compliance", "stiffness"),
                  dtype="float64", ik_options=None, loaded_options=None,
                  on_interrupt: str = "return", out=None, extra_indices=(), workers=None,
                  continuation: bool = True) -> StiffnessMap:
    """Evaluate the stiffness model at every point of a point set.

    Parameters
    ----------
    robot : Robot
    points : PointSet, path of a points file, or array_like (..., 3)
        Tool-point positions, world frame, robot length unit (see :func:`box_grid`,
        :func:`plane_grid`, :func:`load_points`).
    rotation : array_like (3,) or (N, 3), optional
        Platform orientation, rotation vector(s) in rad, world frame; default the point set's
        per-point rotations, else zero.
    wrench : array_like (6,), optional
        External wrench on the platform (force at the tool point, moment; world frame, robot units):
        adds the linear deflection ``C w`` (vector ``deflection``, indices ``defl_t``, ``defl_r``).
    loaded : bool
        Also solve the loaded equilibrium under ``wrench`` (:func:`pkmstiff.loaded.solve_loaded`,
        ``on_unstable="mark"``): vector ``loaded_displacement`` and the ``loaded_*`` indices.
    chunk : int
        Points evaluated at once. Results do not depend on it for the unloaded quantities (bit for
        bit); working memory is about 7 kB per point of the chunk (3-PUU), plus what is kept.
    progress : None, True, or callable(done, total)
        Called after every chunk with the number of points done and the total; ``True`` shows a
        :class:`ProgressBar` on stderr. A callback may raise ``KeyboardInterrupt`` to stop.
    matrices : iterable of str
        6x6 matrices to keep per point (:data:`MATRICES`); ``()`` keeps only indices and vectors.
    dtype : ``"float64"`` or ``"float32"``
        Storage type of indices, vectors and matrices (points stay float64; computation is float64).
    ik_options : dict, optional
        Passed to :func:`pkmstiff.posture.solve_posture`: ``tol``, ``max_iter``, ``initial``
        (starting values per chain, (n_vars,) each: the same for every point).
    loaded_options : dict, optional
        Passed to :func:`pkmstiff.loaded.solve_loaded` (``steps`` (default 5), ``method``, ``tol``,
        ``max_iter``, ``gravity``: the weights of the robot's masses, with the wrench or alone).
    on_interrupt : ``"return"`` (default) or ``"raise"``
        On KeyboardInterrupt (Ctrl-C, or raised by ``progress``): return the partial map (the chunk in
        progress and all later points marked not evaluated, ``interrupted`` True), or re-raise it
        after attaching the partial map as the exception's ``partial_map`` attribute.
    out : path of a ``.npz`` file, optional
        Stream the results to this file as the chunks are done instead of keeping them in memory
        (out-of-core): memory is then the chunk's working set plus about 8 B per point of masks
        (and the input points), whatever is stored. The file holds exactly the arrays
        ``StiffnessMap.save(out)`` of the in-memory map would (same values, bit for bit; ``meta``
        is the last member), is readable by :func:`load_map`, and is built under a temporary name
        next to ``out`` (``.NAME.XXXX.part``), renamed onto ``out`` only when complete, also after
        an interrupt (the points not evaluated are NaN in it). The directory must be writable and
        have room for the whole map (checked before computing). The returned map's points,
        indices, vectors and matrices are read-only :class:`numpy.memmap` views of ``out`` (as
        ``load_map(out, mmap=True)``); its statistics, summary, CSV export and ``save`` read the
        file in blocks.
    extra_indices : iterable of str
        Indices computed only on request (:data:`OPTIONAL_INDICES`): ``k_rot_min``, and, with a
        wrench, the components ``defl_tx`` ... ``defl_rz`` of the vector ``deflection``. Kept
        after the other indices of their group, in :data:`INDEX_INFO` order.
    workers : int, optional
        Threads evaluating chunks at once; default :func:`pkmstiff.get_workers` (every core this
        process may use, unless :func:`pkmstiff.set_workers` or ``PKMSTIFF_WORKERS`` say
        otherwise). Each chunk's kernels run on its own thread. Results are the same bits for
        any number; memory grows to ``workers + 1`` chunks' working sets. Maps of fewer than
        :data:`PARALLEL_MIN_POINTS` points run on one thread.
    continuation : bool
        Solve the inverse kinematics by grid continuation (default): along each line of the point
        set (the fastest grid axis; a list of points is one line) every fourth point is solved
        from the elements' starting values as before, the others from the interpolation of
        those solutions, checked to be on the same branch and solved again from the starting
        values where not (``docs/maps.md``, "Continuation"). Values differ from
        ``continuation=False`` (every point from the starting values) by the IK tolerance; both
        are independent of ``chunk`` and ``workers``.

    Returns
    -------
    StiffnessMap
    """
    ps = as_point_set(points)
    N = len(ps)
    rot, rot_all = _rotations(rotation, ps, N)
    opts = _check_options(wrench, loaded, extra_indices, chunk, matrices, dtype, on_interrupt,
                          ik_options, loaded_options, out, workers, continuation)
    if progress is True:
        progress = ProgressBar()
    # refuse what cannot fit before allocating anything (the points are the caller's already)
    check_map_resources(N, out=opts.out, robot=robot, chunk=opts.chunk,
                        wrench=opts.wrench is not None, loaded=opts.loaded, matrices=opts.keep,
                        dtype=opts.dtype, per_point_rotation=rot.ndim == 2,
                        extra_indices=opts.extra, points_allocated=True,
                        workers=_threads(opts, N))
    masks, results = _allocate(N, opts, rot, robot.has_joint_limits)
    t0 = time.perf_counter()
    # one backend for the whole map, chosen for its total work (_backends.workload)
    with _backends.workload(N * len(robot.chains), ("inverse_kinematics", "stiffness_chunk")
                            + (("newton_equilibrium", "loaded_stiffness") if opts.loaded else ())):
        interrupted = _evaluate_all(robot, ps, rot_all, rot.ndim == 2, opts, masks, results,
                                    progress)
    elapsed = time.perf_counter() - t0
    result = _assemble(robot, ps, rot, opts, masks, results, elapsed, interrupted is not None)
    if interrupted is not None:
        done = int(result.evaluated.sum())
        if on_interrupt == "raise":
            interrupted.partial_map = result
            raise interrupted
        warnings.warn(f"stiffness map interrupted: {done} of {N} points evaluated; the rest are "
                      "marked not evaluated", RuntimeWarning, stacklevel=2)
    return result


@dataclass(frozen=True)
class _Options:
    """The checked options of one :func:`stiffness_map` run (see its parameters)."""

    wrench: np.ndarray | None      # (6,) or None
    loaded: bool
    extra: tuple                   # optional indices asked for
    chunk: int
    keep: tuple                    # matrices kept
    dtype: str                     # "float64" or "float32"
    ik_options: dict
    loaded_options: dict
    out: Path | None               # the streamed .npz, or None (in memory)
    workers: int                   # threads evaluating chunks
    continuation: bool             # IK by grid continuation

    def layout(self) -> dict:
        """{group: {name: trailing shape}} of the result arrays a map with these options keeps."""
        names, vectors = index_names(self.wrench, self.loaded, self.extra)
        return {"indices": {k: () for k in names},
                "vectors": {k: (len(VECTOR_INFO[k][1]),) for k in vectors},
                "matrices": {k: (6, 6) for k in self.keep}}

    def record(self) -> dict:
        """The options as :attr:`StiffnessMap.options` records them."""
        return {"chunk": self.chunk, "dtype": self.dtype, "matrices": list(self.keep),
                "ik_options": {k: v for k, v in self.ik_options.items() if k != "initial"},
                "loaded_options": self.loaded_options if self.loaded else None}


def _rotations(rotation, ps, N: int):
    """(rotation as kept by the map: (3,) or (N, 3); the same broadcast to (N, 3)), rad: the
    ``rotation`` argument, else the point set's per-point rotations, else zero."""
    if rotation is not None:
        rot = np.asarray(rotation, dtype=float)
        if rot.shape == (3,):
            rot_all = np.broadcast_to(rot, (N, 3))
        elif rot.shape[-1:] == (3,) and rot.size == 3 * N:
            rot = rot_all = np.ascontiguousarray(rot.reshape(N, 3))
        else:
            raise InputError(f"rotation must have shape (3,) or ({N}, 3), got {rot.shape}",
                             argument="rotation")
    elif ps.rotation is not None:
        rot = rot_all = np.asarray(ps.rotation, dtype=float)
    else:
        rot = np.zeros(3)
        rot_all = np.broadcast_to(rot, (N, 3))
    if not np.isfinite(rot).all():
        raise InputError("rotation must be finite", argument="rotation")
    return rot, rot_all


def _check_options(wrench, loaded, extra_indices, chunk, matrices, dtype, on_interrupt,
                   ik_options, loaded_options, out, workers=None, continuation=True) -> _Options:
    """The arguments of :func:`stiffness_map` but the robot, points, rotation and progress,
    checked (an :class:`InputError` naming the argument) and normalised."""
    if wrench is not None:
        wrench = finite_array(wrench, "wrench").reshape(-1)
        if wrench.shape != (6,):
            raise InputError("wrench must be 6 finite numbers (FX FY FZ MX MY MZ)",
                             argument="wrench")
    if loaded and wrench is None and (loaded_options or {}).get("gravity") is None:
        raise InputError("the loaded mode needs a wrench, or gravity in loaded_options",
                         argument="loaded")
    extra = _check_extra_indices(extra_indices, wrench)
    chunk = positive_int(chunk, "chunk")
    keep = tuple(dict.fromkeys(matrices or ()))
    for k in keep:
        if k not in MATRICES:
            raise InputError(f"unknown matrix {short_repr(k)}; choose from {', '.join(MATRICES)}",
                             argument="matrices")
        if k.startswith("loaded") and not loaded:
            raise InputError(f"matrix {k!r} needs loaded=True", argument="matrices")
    try:
        dtype_name = np.dtype(dtype).name
    except TypeError:
        dtype_name = None
    if dtype_name not in ("float64", "float32"):
        raise InputError(f"dtype must be float64 or float32, got {short_repr(dtype)}",
                         argument="dtype")
    if on_interrupt not in ("return", "raise"):
        raise InputError(f"on_interrupt must be 'return' or 'raise', got "
                         f"{short_repr(on_interrupt)}", argument="on_interrupt")
    if out is not None:
        out = Path(out)
        if out.suffix.lower() != ".npz":
            raise InputError(f"out must be a .npz path (load_map reads .npz by its suffix), "
                             f"got {str(out)!r}", argument="out")
    workers = parallel.get_workers() if workers is None else positive_int(workers, "workers")
    if not isinstance(continuation, (bool, np.bool_)):
        raise InputError(f"continuation must be True or False, got {short_repr(continuation)}",
                         argument="continuation")
    return _Options(wrench=wrench, loaded=bool(loaded), extra=extra, chunk=chunk, keep=keep,
                    dtype=dtype_name, ik_options=dict(ik_options or {}),
                    loaded_options={"steps": 5, **(loaded_options or {})}, out=out,
                    workers=workers, continuation=bool(continuation))


def _threads(opts: _Options, N: int) -> int:
    """Threads a run of N points uses: ``workers``, but one for small maps and no more than
    there are chunks."""
    if N < PARALLEL_MIN_POINTS:
        return 1
    return max(1, min(opts.workers, -(-N // opts.chunk)))


class _Masks:
    """The per-point masks of a run, (N,) each: ``evaluated``, ``reachable``, ``singular``,
    ``rank`` (int8, -1 where unknown) and, in loaded mode, ``loaded_converged`` and ``stable``
    (None otherwise); ``out_of_limits`` for a robot with joint limits (None otherwise)."""

    def __init__(self, n: int, loaded: bool, limits: bool = False):
        self.evaluated = np.zeros(n, dtype=bool)
        self.reachable = np.zeros(n, dtype=bool)
        self.singular = np.zeros(n, dtype=bool)
        self.rank = np.full(n, -1, dtype=np.int8)
        self.loaded_converged = np.zeros(n, dtype=bool) if loaded else None
        self.stable = np.zeros(n, dtype=bool) if loaded else None
        self.out_of_limits = np.zeros(n, dtype=bool) if limits else None

    def put(self, s: slice, r: dict) -> None:
        """The masks of the chunk ``s`` from its results ``r`` (:func:`_evaluate_chunk`)."""
        self.reachable[s] = r["reachable"]
        self.singular[s] = r["singular"]
        self.rank[s] = r["rank"]
        if self.loaded_converged is not None:
            self.loaded_converged[s] = r["loaded_converged"]
            self.stable[s] = r["stable"]
        if self.out_of_limits is not None:
            self.out_of_limits[s] = r["out_of_limits"]
        self.evaluated[s] = True

    def discard(self, s: slice) -> None:
        """Mark the chunk ``s`` not evaluated again (the chunk in progress at an interrupt)."""
        self.reachable[s] = self.singular[s] = self.evaluated[s] = False
        self.rank[s] = -1
        if self.loaded_converged is not None:
            self.loaded_converged[s] = self.stable[s] = False
        if self.out_of_limits is not None:
            self.out_of_limits[s] = False


def _allocate(N: int, opts: _Options, rot, limits: bool = False):
    """(masks, results) of a run: :class:`_Masks` and where the results go, a :class:`_Streamed`
    file (created here, so that an unwritable ``out`` fails before computing) or
    :class:`_InMemory` arrays; running out of memory is a :class:`ResourceLimitError`."""
    layout = opts.layout()
    dt = np.dtype(opts.dtype)
    results = None
    if opts.out is not None:
        fixed = {"points": (np.float64, (N, 3)), "rotation": (np.float64, np.shape(rot)),
                 "evaluated": (bool, (N,)), "reachable": (bool, (N,)), "singular": (bool, (N,)),
                 "rank": (np.int8, (N,))}
        if opts.loaded:
            fixed.update(loaded_converged=(bool, (N,)), stable=(bool, (N,)))
        if limits:
            fixed.update(out_of_limits=(bool, (N,)))
        results = _Streamed(opts.out, fixed, layout, dt)        # fails here, before computing
    try:
        masks = _Masks(N, opts.loaded, limits)
        if opts.out is None:
            results = _InMemory(N, layout, dt)
    except MemoryError:
        if opts.out is not None:
            results.abort()
        need = N * storage_per_point(wrench=opts.wrench is not None, loaded=opts.loaded,
                                     matrices=opts.keep, dtype=opts.dtype,
                                     per_point_rotation=rot.ndim == 2, extra_indices=opts.extra)
        raise ResourceLimitError(
            f"not enough memory for a map of {N} points ({need / 1e9:.3g} GB of results); stream "
            "it to disk (out='map.npz', pkmstiff map -o), keep fewer matrices (matrices=(), or "
            "--store indices) and/or store float32", estimate=need) from None
    return masks, results


def _chunk(robot, layout, points, rot_all, n_line, check, grid, opts: _Options, s: slice) -> dict:
    """The results of the chunk ``s`` (:func:`_evaluate_chunk`), its IK by
    :func:`~.continuation.solve_chunk` over the whole point set (its stencils reach beyond the
    chunk)."""
    posture, _ = solve_chunk(robot, layout, points, rot_all, s, n_line, opts.ik_options,
                             opts.continuation, check, grid)
    return _evaluate_chunk(robot, points[s], rot_all[s], opts.wrench, opts.loaded, opts.ik_options,
                           opts.loaded_options, opts.keep, opts.extra, posture=posture)


def _evaluate_all(robot, ps, rot_all, per_point_rotation, opts: _Options, masks: _Masks, results,
                  progress):
    """Evaluate the points chunk by chunk into ``masks`` and ``results``, calling ``progress``
    after each chunk, on :func:`_threads` threads (results put in chunk order here). Returns the
    KeyboardInterrupt that stopped the run (the chunks not yet put discarded), or None; any other
    exception aborts ``results`` and propagates."""
    points = ps.points
    N = len(points)
    n_line = line_length(ps.kind, ps.shape, N)
    grid = ps.kind in ("box", "plane")
    check = not grid or per_point_rotation              # a grid's stencils fit by construction
    layout = Layout(robot) if opts.continuation else None
    slices = (slice(start, min(N, start + opts.chunk)) for start in range(0, N, opts.chunk))
    threads = _threads(opts, N)
    pool = ThreadPoolExecutor(threads, thread_name_prefix="pkmstiff-map") if threads > 1 else None
    pending = collections.deque()

    def task(s):
        # the map's threads are its parallelism: each chunk's kernels on its own thread
        with parallel.limited(1):
            return _chunk(robot, layout, points, rot_all, n_line, check, grid, opts, s)

    def submit():
        s = next(slices, None)
        if s is not None:
            pending.append((s, pool.submit(task, s) if pool is not None else None))

    current = slice(0, 0)
    try:
        for _ in range(threads + 1 if pool is not None else 1):
            submit()
        while pending:
            current, future = pending[0]
            r = future.result() if future is not None else task(current)
            pending.popleft()
            submit()                      # keep the workers busy while this chunk is put
            results.put(current, r)
            masks.put(current, r)
            current_stop, current = current.stop, slice(0, 0)
            if progress is not None:
                progress(current_stop, N)
    except KeyboardInterrupt as exc:
        _stop(pool, pending)
        if current.stop > current.start:                  # the chunk in progress: not evaluated
            masks.discard(current)
            results.discard(current)
        return exc
    except BaseException:
        _stop(pool, pending)
        results.abort()
        raise
    finally:
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
        if isinstance(progress, ProgressBar):
            progress.close()
    return None


def _stop(pool, pending) -> None:
    """Cancel the chunks not started and wait for those running (at most one chunk's time;
    nothing of theirs is put), so that no thread of the map outlives it."""
    for _, future in pending:
        if future is not None:
            future.cancel()
    if pool is not None:
        pool.shutdown(wait=True, cancel_futures=True)


def _assemble(robot, ps, rot, opts: _Options, masks: _Masks, results, elapsed: float,
              interrupted: bool) -> StiffnessMap:
    """The :class:`StiffnessMap` of a run; for a streamed run the file is completed here and the
    map returned reads its values from it."""
    arrays = (results.arrays if opts.out is None else   # a streamed map's values are in the file
              {group: dict.fromkeys(members) for group, members in opts.layout().items()})
    result = StiffnessMap(
        points=ps.points, rotation=np.array(rot, dtype=float), shape=tuple(ps.shape),
        kind=ps.kind, axes=tuple(ps.axes), axis_names=tuple(ps.axis_names), plane=ps.plane,
        evaluated=masks.evaluated, reachable=masks.reachable, singular=masks.singular,
        rank=masks.rank, indices=arrays["indices"], vectors=arrays["vectors"],
        matrices=arrays["matrices"], wrench=opts.wrench, loaded=opts.loaded,
        loaded_converged=masks.loaded_converged, stable=masks.stable,
        out_of_limits=masks.out_of_limits,
        robot_name=robot.name, robot_source=robot.source, units=dict(robot.units),
        elapsed=elapsed, interrupted=interrupted, options=opts.record())
    if opts.out is not None:
        result = results.finish(result)
    return result
