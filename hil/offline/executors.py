"""Executors of a study's runs: a name registry of interchangeable pools (local processes, Dask).

Every executor runs the *same* module-level function on picklable items and hands back its result
(or the exception it raised) as each run finishes, so a study's outputs do not depend on which
executor ran it. Executors are context managers; :meth:`StudyExecutor.close` is idempotent.

Registry: ``{"local": LocalExecutor, "dask": DaskExecutor}``, extended by the ``hil.executor``
entry-point group (``name = "package.module:ClassName"``).
"""

from __future__ import annotations

import importlib
import os
import warnings
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Iterator
from importlib.metadata import entry_points
from types import TracebackType
from typing import Any, ClassVar

#: executor name -> (module, class); modules are imported only when the executor is chosen
EXECUTORS: dict[str, tuple[str, str]] = {
    "local": ("hil.offline.executors", "LocalExecutor"),
    "dask": ("hil.offline.executors", "DaskExecutor"),
}
ENTRY_POINT_GROUP = "hil.executor"


def _registry() -> dict[str, tuple[str, str]]:
    reg = dict(EXECUTORS)
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        module, _, attr = ep.value.partition(":")
        reg.setdefault(ep.name, (module, attr))
    return reg


def executor_names() -> list[str]:
    """Names accepted by :func:`get_executor` (built-in and entry points), sorted."""
    return sorted(_registry())


def get_executor(name: str, *, jobs: int | None = None, scheduler: str | None = None
                 ) -> StudyExecutor:
    """Create the executor registered under ``name``.

    Parameters
    ----------
    name : str
        ``"local"``, ``"dask"`` or a ``hil.executor`` entry point.
    jobs : int or None
        Number of concurrent runs (None: one per CPU core; ignored with a Dask ``scheduler``).
    scheduler : str or None
        Address of a running Dask scheduler (``tcp://host:port``); only for ``"dask"``.

    Raises
    ------
    ValueError
        If ``name`` is not registered, or ``scheduler`` is given to an executor without one.
    """
    reg = _registry()
    try:
        module, attr = reg[name]
    except KeyError:
        raise ValueError(f"unknown executor '{name}'; expected one of {sorted(reg)}") from None
    cls = getattr(importlib.import_module(module), attr)
    return cls(jobs=jobs, scheduler=scheduler)


class StudyExecutor(ABC):
    """Runs one function over many picklable items; results come back as runs finish.

    Subclasses implement :meth:`_submit_internal`, :meth:`_as_completed_internal` and
    :meth:`_close_internal`; :meth:`map_unordered` does the shared work (indexing, error capture).

    Attributes
    ----------
    jobs : int
        Runs that may execute at the same time (worker processes).
    """

    #: registry name, recorded with every run (timing honesty)
    name: ClassVar[str] = ""

    def __init__(self, *, jobs: int | None = None, scheduler: str | None = None) -> None:
        if jobs is not None and (not isinstance(jobs, int) or jobs < 1):
            raise ValueError(f"executor {self.name!r}: expected jobs >= 1 or None, got {jobs!r}")
        #: concurrent runs
        self.jobs: int = jobs or os.cpu_count() or 1
        self._closed = False

    def map_unordered(self, fn: Callable[[Any], Any], items: Iterable[Any]
                      ) -> Iterator[tuple[int, Any, BaseException | None]]:
        """Submit ``fn(item)`` for every item; yield ``(index, result, error)`` as each finishes.

        ``error`` is the exception the run raised (``result`` is then None); a failed run never
        stops the others.
        """
        if self._closed:
            raise ValueError(f"executor {self.name!r}: already closed")
        futures = {}
        for index, item in enumerate(items):
            futures[self._submit_internal(fn, item)] = index
        for future in self._as_completed_internal(list(futures)):
            index = futures[future]
            try:
                yield index, future.result(), None
            except Exception as err:  # the run's own error, reported by the study
                yield index, None, err

    @abstractmethod
    def _submit_internal(self, fn: Callable[[Any], Any], item: Any) -> Any:
        """Submit one call; return a future with ``.result()``."""

    @abstractmethod
    def _as_completed_internal(self, futures: list[Any]) -> Iterable[Any]:
        """Yield the futures as they complete."""

    @abstractmethod
    def _close_internal(self) -> None:
        """Release workers (called once)."""

    def describe(self) -> dict[str, Any]:
        """What ran the runs: recorded in every run's attributes and in the report."""
        return {"executor": self.name, "jobs": self.jobs}

    def close(self) -> None:
        """Shut the workers down. Idempotent."""
        if not self._closed:
            self._closed = True
            self._close_internal()

    def __enter__(self) -> StudyExecutor:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def __del__(self) -> None:
        if getattr(self, "_closed", True) is False:
            warnings.warn(f"executor {self.name!r} was not properly shut down", ResourceWarning,
                          stacklevel=1)


class LocalExecutor(StudyExecutor):
    """A :class:`concurrent.futures.ProcessPoolExecutor` of ``jobs`` processes on this machine.

    Workers are forked (POSIX) so they start without re-importing and re-compiling the model;
    a worker that dies makes its run (and the pending ones) fail, which the study reports.
    """

    name = "local"

    def __init__(self, *, jobs: int | None = None, scheduler: str | None = None) -> None:
        super().__init__(jobs=jobs)
        if scheduler is not None:
            self._closed = True
            raise ValueError(f"executor 'local': a scheduler address is only used by 'dask', "
                             f"got {scheduler!r}")
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
        self._pool = ProcessPoolExecutor(max_workers=self.jobs,
                                         mp_context=multiprocessing.get_context(method))

    def _submit_internal(self, fn: Callable[[Any], Any], item: Any) -> Any:
        return self._pool.submit(fn, item)

    def _as_completed_internal(self, futures: list[Any]) -> Iterable[Any]:
        from concurrent.futures import as_completed

        return as_completed(futures)

    def _close_internal(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


class DaskExecutor(StudyExecutor):
    """A :class:`dask.distributed.Client`: on ``scheduler`` if given, else a private LocalCluster.

    The LocalCluster listens on 127.0.0.1 only, without a dashboard, with ``jobs`` worker
    processes of one thread each; it is closed with the executor. With a remote scheduler, the
    output directory must be on a file system the workers share.

    Attributes
    ----------
    client : distributed.Client
    scheduler : str
        Address of the scheduler in use.
    """

    name = "dask"

    def __init__(self, *, jobs: int | None = None, scheduler: str | None = None) -> None:
        super().__init__(jobs=jobs)
        from distributed import Client, LocalCluster

        self._cluster = None
        try:
            if scheduler is None:
                self._cluster = LocalCluster(n_workers=self.jobs, threads_per_worker=1,
                                             processes=True, host="127.0.0.1",
                                             dashboard_address=None, silence_logs=40)
                self.client = Client(self._cluster)
            else:
                self.client = Client(scheduler)
                self.jobs = max(1, sum(w.get("nthreads", 1) for w in
                                       self.client.scheduler_info()["workers"].values()))
        except BaseException:
            self._closed = True
            if self._cluster is not None:
                self._cluster.close()
            raise
        #: scheduler address in use
        self.scheduler: str = self.client.scheduler.address

    def describe(self) -> dict[str, Any]:
        return {**super().describe(), "scheduler": self.scheduler,
                "local_cluster": self._cluster is not None}

    def _submit_internal(self, fn: Callable[[Any], Any], item: Any) -> Any:
        # pure=False: a re-run must really run (its file may have been deleted in between)
        return self.client.submit(fn, item, pure=False)

    def _as_completed_internal(self, futures: list[Any]) -> Iterable[Any]:
        from distributed import as_completed

        return as_completed(futures)

    def _close_internal(self) -> None:
        self.client.close()
        if self._cluster is not None:
            self._cluster.close()
