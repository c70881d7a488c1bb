"""Running a study's tasks on Dask: a local cluster of worker processes (``workers=N``), a scheduler
by address, or a ``dask.distributed.Client`` of the caller's.

Dask is optional (``pip install 'pkmstiff[dask]'``), imported through
:func:`pkmstiff._util.optional.require` only when a scheduler or workers are asked for. Results are
put back by task index (never in completion order), so they do not depend on the cluster.
"""

from __future__ import annotations

import multiprocessing
import re
import time
import uuid
import warnings

from .._util.optional import require
from ..errors import DaskUnavailableError, SweepError, WorkersUnavailableError
from .evaluate import evaluate_task
from .results import versions

__all__ = ["run_dask"]


def _dask():
    """``dask.distributed``, or a :class:`DaskUnavailableError` saying how to install it."""
    def unavailable(_message, **what):
        return DaskUnavailableError(
            "running on Dask (scheduler or workers) needs dask.distributed: install pkmstiff[dask] "
            "(pip install 'pkmstiff[dask]')", **what)

    return require("dask.distributed", "dask", "running on Dask (scheduler or workers)",
                   package="dask.distributed", error=unavailable)


def _worker_versions():
    """Run on each worker: the versions that decide the results' bits."""
    return versions()


def _check_workers(client) -> None:
    """Refuse workers that run another pkmstiff (or none); warn of other numpy/scipy/machines."""
    try:
        seen = client.run(_worker_versions)
    except Exception as exc:  # e.g. pkmstiff not importable on a worker
        raise SweepError(f"the Dask workers cannot run pkmstiff ({type(exc).__name__}: {exc}); "
                         "install the same pkmstiff on every worker") from None
    here = versions()
    for worker, theirs in seen.items():
        if theirs.get("pkmstiff") != here["pkmstiff"]:
            raise SweepError(f"Dask worker {worker} runs pkmstiff {theirs.get('pkmstiff')}, this "
                             f"client {here['pkmstiff']}: install the same version everywhere")
        diff = [k for k in ("numpy", "scipy", "machine") if theirs.get(k) != here[k]]
        if diff:
            warnings.warn(f"Dask worker {worker} differs from this client in "
                          + ", ".join(f"{k} ({theirs.get(k)} vs {here[k]})" for k in diff)
                          + ": results may differ from an in-process run in the last bits",
                          stacklevel=3)


def _kill_stuck_workers(before) -> None:
    """Kill the Dask worker processes this process started since ``before`` (a set of
    ``multiprocessing.active_children()``) that are still alive after a failed cluster start:
    one hanging in its start-up would otherwise keep this process from exiting until it ends."""
    # Dask may still be starting (or restarting) a process while its failure is raised: look for
    # half a second after the last one found, at most 5 s
    deadline, calm = time.monotonic() + 5.0, None
    while time.monotonic() < deadline:
        alive = [p for p in multiprocessing.active_children()
                 if p not in before and p.name.startswith("Dask Worker process")]
        for proc in alive:
            try:
                proc.kill()
                proc.join(1)
            except Exception:  # noqa: BLE001 - best effort
                pass
        now = time.monotonic()
        if alive:
            calm = None
        elif calm is None:
            calm = now
        elif now - calm > 0.5:
            break
        time.sleep(0.05)


def _wait_for_workers(client, where, timeout, say) -> None:
    """Return once the scheduler has a worker; a :class:`WorkersUnavailableError` naming the
    scheduler and the timeout when none joins within ``timeout`` seconds (None: no bound)."""
    try:
        have = len(client.scheduler_info().get("workers", {}))
    except Exception:  # noqa: BLE001 - an old scheduler: let wait_for_workers tell
        have = 0
    if have:
        return
    say(f"waiting for a Dask worker to join the scheduler at {where}"
        + ("" if timeout is None else f" (up to {timeout:g} s)"))
    try:
        client.wait_for_workers(1, timeout=timeout)
    except (TimeoutError, OSError):
        raise WorkersUnavailableError(
            f"no Dask worker joined the scheduler at {where} within {timeout:g} s; start workers "
            f"for it (dask worker {where} --nthreads 1), check that they can reach it, or wait "
            "longer (--worker-timeout SECONDS)") from None


def _start_local_cluster(dd, workers: int, worker_timeout, say):
    """A ``LocalCluster`` of ``workers`` processes of one thread; a
    :class:`WorkersUnavailableError` (after killing the processes that hang) when it does not
    start within ``worker_timeout``."""
    bound = "" if worker_timeout is None else f" (up to {worker_timeout:g} s)"
    say(f"starting a local Dask cluster of {workers} worker process(es){bound}")
    # no dashboard; the scheduler's small HTTP server (health, metrics) on a free local port.
    # death_timeout bounds each worker's start (a process that hangs while starting would
    # otherwise be waited for without end) and its wait for the scheduler.
    before = set(multiprocessing.active_children())
    try:
        return dd.LocalCluster(n_workers=workers, processes=True, threads_per_worker=1,
                               dashboard_address=None,
                               scheduler_kwargs={"dashboard_address": "127.0.0.1:0",
                                                 "dashboard": False},
                               **({} if worker_timeout is None
                                  else {"death_timeout": worker_timeout}))
    except Exception as exc:  # noqa: BLE001 - Dask raises RuntimeError, TimeoutError, OSError
        _kill_stuck_workers(before)
        timed_out = isinstance(exc, TimeoutError) or "Status.starting" in str(exc)
        detail = "still starting" if timed_out else f"{type(exc).__name__}: {exc}"
        raise WorkersUnavailableError(
            f"the local Dask cluster of {workers} worker process(es) did not start"
            f"{' within ' + format(worker_timeout, 'g') + ' s' if worker_timeout else ''} "
            f"({detail}); the worker processes failed to start: check that "
            "'python -c \"import pkmstiff\"' works in a fresh process with this environment "
            "(PYTHONPATH, PYTHONHOME, the virtual environment), or run in-process without "
            "--workers") from None


def _client(dd, scheduler, workers, connect_timeout, worker_timeout, say) -> tuple:
    """``(client, cluster or None, whether the client is ours to close, where)`` for a run."""
    if workers is not None:
        cluster = _start_local_cluster(dd, int(workers), worker_timeout, say)
        return (dd.Client(cluster), cluster, True,
                f"local-cluster ({int(workers)} worker processes)")
    if isinstance(scheduler, str):
        if not re.match(r"^[a-z][a-z0-9+]*://", scheduler):
            raise SweepError(f"a scheduler address looks like tcp://host:8786, got {scheduler!r}")
        say(f"connecting to the Dask scheduler at {scheduler} (up to {connect_timeout:g} s)")
        try:
            client = dd.Client(scheduler, timeout=connect_timeout)
        except (OSError, TimeoutError) as exc:
            raise SweepError(f"cannot connect to the Dask scheduler at {scheduler}: {exc}") from None
        return client, None, True, scheduler
    if isinstance(scheduler, dd.Client):
        return scheduler, None, False, str(scheduler.scheduler.address)
    raise SweepError(f"scheduler is an address like tcp://host:8786 or a dask.distributed.Client, "
                     f"got {scheduler!r}")


def _collect(dd, client, tasks, args, store, progress) -> None:
    """Submit every task (unique keys per run), store each result by its task index as it comes
    back; unfinished tasks are cancelled on the way out (Ctrl-C, an error)."""
    futures = []
    try:
        run = uuid.uuid4().hex[:12]
        futures = [client.submit(evaluate_task, *args(i), key=f"pkmstiff-sweep-{run}-{i}",
                                 pure=False) for i in range(len(tasks))]
        index = {f.key: i for i, f in enumerate(futures)}
        done = 0
        for fut in dd.as_completed(futures):
            store(index[fut.key], fut.result())
            fut.release()
            done += 1
            if progress is not None:
                progress(done, len(tasks))
    finally:
        if futures:
            try:
                client.cancel([f for f in futures if not f.done()])
            except Exception:  # noqa: BLE001 - best effort while shutting down
                pass


def run_dask(tasks, args, store, progress, scheduler, workers, connect_timeout,
             worker_timeout=None, report=None) -> str:
    """Run ``tasks`` on Dask and return where they ran (for :attr:`StudyResult.scheduler`).

    ``args(i)`` are the arguments of :func:`~pkmstiff.sweep.evaluate_task` for task ``i``,
    ``store(i, result)`` puts its result back, ``progress(done, total)`` is called after each
    task and ``report(message)`` at each stage. A cluster or client made here is closed on the way
    out; the workers are checked to run the same pkmstiff first."""
    dd = _dask()

    def say(message):
        if report is not None:
            report(f"sweep: {message}")

    client, cluster, own_client, where = _client(dd, scheduler, workers, connect_timeout,
                                                 worker_timeout, say)
    try:
        _wait_for_workers(client, where, worker_timeout, say)
        _check_workers(client)
        _collect(dd, client, tasks, args, store, progress)
    finally:
        if own_client:
            client.close()
        if cluster is not None:
            cluster.close()
    return where
