"""Every core for large batches: the compiled kernels' posture loops split into contiguous pieces
that run on threads at once (leaf module).

The numba kernels release the GIL and compute each posture on its own (their results do not
depend on the batch, bit for bit), so a batch of N postures can be cut into pieces of rows, each
piece's kernel call made on its own thread, writing its own rows of the outputs: the results are
those of one call, whatever the number of threads. :func:`pieces` says how a batch is cut (one
piece -- no threads -- for small batches, inside a thread of the pool and where the caller asked
for one worker; else up to :data:`PIECES_PER_WORKER` a thread), :func:`run_pieces` runs a
function of a row range over them: the calling thread and threads of a pool kept for the
process each take the next piece not yet taken, so that a slow piece or a busy core does not
leave the others idle.

The number of threads is, in order: the innermost :func:`limited` block of this thread (maps and
sweeps, which run their chunks on threads of their own, evaluate each chunk with one), else
:func:`set_workers`'s choice, else the environment variable ``PKMSTIFF_WORKERS``, else every
core the process may run on (:func:`default_workers`).
"""

from __future__ import annotations

import contextlib
import os
import threading

from ..errors import InputError

__all__ = ["default_workers", "set_workers", "get_workers", "workers", "limited", "pieces",
           "run_pieces", "MIN_PIECE", "PIECES_PER_WORKER"]

#: pieces per thread of a large batch (:func:`pieces`): the threads share them out as they finish
PIECES_PER_WORKER = 4
#: the fewest postures of a piece: a kernel call on fewer costs less than handing it to a thread
#: (~20-50 us with the wake-up; a posture's unloaded stiffness is ~1.5 us, its IK ~1 us a chain)
MIN_PIECE = 512

_requested = None           # set_workers' choice (None: the environment's or every core)
_local = threading.local()  # .limit: the innermost limited() of this thread; .in_pool: a worker
_pool = None
_pool_size = 0
_pool_pid = None            # the process that made the pool (a forked child makes its own)
_pool_lock = threading.Lock()


def default_workers() -> int:
    """The cores this process may run on (its CPU affinity mask; else ``os.cpu_count()``)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def _count(n, what) -> int:
    """``n`` if it is a positive int (a number of threads), else an InputError naming ``what``."""
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise InputError(f"{what} must be a positive int (a number of threads), got {n!r}",
                         argument="workers")
    return n


def set_workers(n: int | None) -> None:
    """Threads of the kernels' large batches for the rest of the session (``None``: back to
    ``PKMSTIFF_WORKERS`` or every core). Results do not depend on it."""
    global _requested
    _requested = None if n is None else _count(n, "set_workers(n)")


def get_workers() -> int:
    """The threads a large batch of this thread uses now (module docstring)."""
    limit = getattr(_local, "limit", None)
    if limit is not None:
        return limit
    if _requested is not None:
        return _requested
    raw = os.environ.get("PKMSTIFF_WORKERS", "").strip()
    if raw:
        try:
            value = int(raw)
        except ValueError:
            value = 0
        return _count(value if value >= 1 else raw, "PKMSTIFF_WORKERS")
    return default_workers()


@contextlib.contextmanager
def workers(n: int):
    """Context manager: the kernels' large batches on ``n`` threads inside the block (this
    thread), then the previous choice back."""
    with limited(_count(n, "workers(n)")):
        yield


@contextlib.contextmanager
def limited(n: int):
    """This thread's batches on at most ``n`` threads inside the block (nested blocks: the
    innermost)."""
    previous = getattr(_local, "limit", None)
    _local.limit = n
    try:
        yield
    finally:
        _local.limit = previous


def pieces(n_rows: int, min_piece: int = MIN_PIECE) -> list:
    """[(start, stop), ...]: ``n_rows`` rows in contiguous pieces of nearly equal size, none under
    ``min_piece`` rows and at most :data:`PIECES_PER_WORKER` per thread of :func:`get_workers`
    (more pieces than threads: :func:`run_pieces` hands them out as threads become free, so a
    slow piece or a slow core does not leave the others waiting); one piece inside a thread of
    the pool (no nesting)."""
    count = 1
    if n_rows >= 2 * min_piece and not getattr(_local, "in_pool", False):   # (small: at once)
        workers = get_workers()
        if workers > 1:
            count = max(1, min(PIECES_PER_WORKER * workers, n_rows // max(1, min_piece)))
    bounds = [n_rows * i // count for i in range(count + 1)]
    return [(bounds[i], bounds[i + 1]) for i in range(count)]


def _mark_pool_thread():
    _local.in_pool = True


def _executor(size: int):
    """The process's pool, with at least ``size`` threads (created on first use, grown by
    replacing it; its threads never split their own work). A child process made by ``fork``
    inherits the pool object but not its threads: it makes a pool of its own."""
    from concurrent.futures import ThreadPoolExecutor   # (not at import: ~6 ms of it)

    global _pool, _pool_size, _pool_pid
    with _pool_lock:
        forked = _pool_pid != os.getpid()
        if _pool is None or _pool_size < size or forked:
            old = None if forked else _pool
            _pool = ThreadPoolExecutor(size, thread_name_prefix="pkmstiff-kernel",
                                       initializer=_mark_pool_thread)
            _pool_size, _pool_pid = size, os.getpid()
            if old is not None:
                old.shutdown(wait=False)
        return _pool


def run_pieces(fn, parts) -> None:
    """``fn(start, stop)`` for every piece of ``parts`` (:func:`pieces`), by this thread and up to
    :func:`get_workers` - 1 threads of the pool, each taking the next piece not yet taken; all
    finished before it returns. An exception of a piece is raised after every piece has ended
    (the lowest piece's first), as one call would have raised it."""
    if len(parts) == 1:
        fn(*parts[0])
        return
    helpers = min(len(parts), get_workers()) - 1
    taken = iter(range(len(parts)))      # next() of a range iterator is atomic under the GIL
    errors = {}

    def drain():
        for i in taken:
            if errors and not all(isinstance(e, Exception) for e in errors.values()):
                return                    # an interrupt: no further pieces
            try:
                fn(*parts[i])
            except BaseException as exc:  # noqa: BLE001 - re-raised below, once all are done
                errors[i] = exc

    futures = []
    if helpers > 0:
        pool = _executor(helpers)
        futures = [pool.submit(drain) for _ in range(helpers)]
    drain()
    for f in futures:
        f.result()                        # drain() itself never raises
    if errors:
        raise errors[min(errors)]
