"""Executors of a study's runs: standard :class:`concurrent.futures.Executor` objects.

``local`` is a :class:`~concurrent.futures.ProcessPoolExecutor`; ``dask`` is the
``Client.get_executor()`` of a :class:`distributed.Client` (a private LocalCluster, or a running
scheduler). Both run the same module-level function on picklable items, so a study's outputs do
not depend on which one ran it. :func:`open_executor` is a context manager yielding the executor
and what it is (recorded with every run): on a normal exit it waits for the workers; on an
exception, in particular the :class:`KeyboardInterrupt` that SIGINT, SIGTERM and SIGHUP raise in
``hil`` (:mod:`hil.commands._signals`), it cancels the pending runs and ends the running workers,
so no worker outlives the study (the interrupted runs stay incomplete on disk and are redone on
resume).

Registry: :data:`EXECUTORS`, extended by the ``hil.executor`` entry-point group
(``name = "package.module:factory"``, a factory with the signature of :func:`local_executor`).
"""

from __future__ import annotations

import importlib
import multiprocessing
import os
import signal
from collections.abc import Callable, Iterator
from concurrent.futures import Executor, ProcessPoolExecutor
from contextlib import AbstractContextManager, contextmanager
from importlib.metadata import entry_points
from typing import Any

#: executor name -> "module:factory"; modules are imported only when the executor is chosen
EXECUTORS: dict[str, str] = {
    "local": "hil.offline.executors:local_executor",
    "dask": "hil.offline.executors:dask_executor",
}
ENTRY_POINT_GROUP = "hil.executor"
#: seconds a terminated local worker gets before SIGKILL [s]
WORKER_STOP_S = 5.0

Factory = Callable[..., AbstractContextManager[tuple[Executor, dict[str, Any]]]]


def _registry() -> dict[str, str]:
    reg = dict(EXECUTORS)
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        reg.setdefault(ep.name, ep.value)
    return reg


def executor_names() -> list[str]:
    """Names accepted by :func:`open_executor` (built-in and entry points), sorted."""
    return sorted(_registry())


def open_executor(name: str, *, jobs: int | None = None, scheduler: str | None = None
                  ) -> AbstractContextManager[tuple[Executor, dict[str, Any]]]:
    """Context manager yielding ``(executor, info)`` for the executor registered as ``name``.

    Parameters
    ----------
    name : str
        ``"local"``, ``"dask"`` or a ``hil.executor`` entry point.
    jobs : int or None
        Concurrent runs (None: one per CPU core; ignored with a Dask ``scheduler``).
    scheduler : str or None
        Address of a running Dask scheduler (``tcp://host:port``); only for ``"dask"``.

    Raises
    ------
    ValueError
        Unknown ``name``, ``jobs`` < 1, or a ``scheduler`` given to ``local``.
    """
    reg = _registry()
    if name not in reg:
        raise ValueError(f"unknown executor '{name}'; expected one of {sorted(reg)}")
    if jobs is not None and (isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1):
        raise ValueError(f"executor {name!r}: expected jobs >= 1 or None, got {jobs!r}")
    module, _, attr = reg[name].partition(":")
    factory: Factory = getattr(importlib.import_module(module), attr)
    return factory(jobs=jobs or os.cpu_count() or 1, scheduler=scheduler)


def _worker_signals() -> None:
    """Worker initializer: a forked worker must not run the parent's ``hil`` handlers.

    Ctrl-C reaches the whole process group: the parent handles it and ends the workers, so a
    worker ignores SIGINT; SIGTERM and SIGHUP end a worker at once (its run stays incomplete).
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGHUP, signal.SIG_DFL)


def _end_workers(pool: ProcessPoolExecutor) -> None:
    """Cancel the pending runs and end the running workers (SIGTERM, then SIGKILL)."""
    # ProcessPoolExecutor has no public "terminate" before Python 3.14: its process table is
    # the only handle on the workers
    workers = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in workers:
        if proc.is_alive():
            proc.terminate()
    for proc in workers:
        proc.join(WORKER_STOP_S)
        if proc.is_alive():
            proc.kill()
            proc.join()


@contextmanager
def local_executor(*, jobs: int, scheduler: str | None = None
                   ) -> Iterator[tuple[Executor, dict[str, Any]]]:
    """A :class:`ProcessPoolExecutor` of ``jobs`` processes on this machine.

    Workers are forked (POSIX) so they start without re-importing and re-compiling the model;
    a worker that dies makes its run (and the pending ones) fail, which the study reports.
    """
    if scheduler is not None:
        raise ValueError(f"executor 'local': a scheduler address is only used by 'dask', got "
                         f"{scheduler!r}")
    method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
    pool = ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context(method),
                               initializer=_worker_signals)
    try:
        yield pool, {"executor": "local", "jobs": jobs}
    except BaseException:
        _end_workers(pool)
        raise
    pool.shutdown(wait=True)


@contextmanager
def dask_executor(*, jobs: int, scheduler: str | None = None
                  ) -> Iterator[tuple[Executor, dict[str, Any]]]:
    """``Client.get_executor()`` on ``scheduler`` if given, else on a private LocalCluster.

    The LocalCluster listens on 127.0.0.1 only, without a dashboard, with ``jobs`` worker
    processes of one thread each; it is closed (its workers ended) on the way out, whatever
    ended the study. With a remote scheduler, the output directory must be on a file system the
    workers share, and an interrupted study cancels its pending runs there.
    """
    from distributed import Client, LocalCluster  # noqa: PLC0415  distributed 0.45 s, only the dask back-end needs it

    cluster = None
    client = None
    try:
        if scheduler is None:
            cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True,
                                   host="127.0.0.1", dashboard_address=None, silence_logs=40)
            client = Client(cluster)
        else:
            client = Client(scheduler)
            jobs = max(1, sum(w.get("nthreads", 1) for w in
                              client.scheduler_info()["workers"].values()))
        info = {"executor": "dask", "jobs": jobs, "scheduler": client.scheduler.address,
                "local_cluster": cluster is not None}
        # pure=False: a re-run must really run (its file may have been deleted in between)
        executor = client.get_executor(pure=False)
        try:
            yield executor, info
        except BaseException:
            executor.shutdown(wait=False)
            raise
        executor.shutdown(wait=True)
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
