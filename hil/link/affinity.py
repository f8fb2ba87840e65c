"""CPU affinity of a node's loop: the loop thread on a core of its own, everything else off it.

On a machine with few cores the loop's worst enemies are its neighbours: a recorder thread, a
Rerun logger, the other node's process, each of which can take the loop's core (and its
caches) at the moment of a tick. :class:`LoopCore` pins the calling thread to one CPU and every
other thread of the process (Linux: ``/proc/self/task``; the native threads of libraries
included) to the remaining ones, and puts every mask back on exit. :func:`pin_process` puts a
whole process on given CPUs (the bench beside the host's loop).
"""

from __future__ import annotations

import os
import threading
from pathlib import Path
from types import TracebackType

__all__ = ["LoopCore", "allowed_cpus", "pick_cpus", "pin_process"]

_TASKS = Path("/proc/self/task")


def allowed_cpus() -> frozenset[int]:
    """The CPUs this process may run on (empty where the platform cannot say)."""
    if not hasattr(os, "sched_getaffinity"):
        return frozenset()
    return frozenset(os.sched_getaffinity(0))


def pick_cpus() -> tuple[int, frozenset[int]] | None:
    """The loop's CPU (the highest allowed) and the others', or None on one CPU."""
    cpus = allowed_cpus()
    if len(cpus) < 2:
        return None
    loop = max(cpus)
    return loop, cpus - {loop}


def _other_tasks() -> list[int]:
    me = threading.get_native_id()
    try:
        return [int(t) for t in os.listdir(_TASKS) if int(t) != me]
    except OSError:
        return []


def pin_process(cpus: frozenset[int] | set[int]) -> str:
    """Every thread of this process on ``cpus``; what was done, in words."""
    os.sched_setaffinity(0, cpus)
    for task in _other_tasks():
        try:
            os.sched_setaffinity(task, cpus)
        except OSError:  # a thread that ended meanwhile
            continue
    return f"CPU {','.join(map(str, sorted(cpus)))}"


class LoopCore:
    """The calling thread on ``cpu``, the process's other threads on ``others`` (a context
    manager; the previous masks come back on exit). ``cpu`` None: nothing is changed.

    Attributes
    ----------
    placement : str
        What was obtained, in words (``"loop on CPU 1, 3 other threads on CPU 0"``, or why not).
    """

    def __init__(self, cpu: int | None, others: frozenset[int] | None = None) -> None:
        self.cpu = cpu
        self.others = others
        self.placement = "not pinned"
        self._saved: dict[int, set[int]] = {}

    def __enter__(self) -> LoopCore:
        if self.cpu is None or not hasattr(os, "sched_setaffinity"):
            return self
        allowed = allowed_cpus()
        others = set(self.others if self.others is not None else allowed - {self.cpu})
        if self.cpu not in allowed or not others:
            self.placement = f"not pinned (CPU {self.cpu} of {sorted(allowed)})"
            return self
        self._saved[0] = set(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {self.cpu})
        moved = 0
        for task in _other_tasks():
            try:
                self._saved[task] = set(os.sched_getaffinity(task))
                os.sched_setaffinity(task, others)
                moved += 1
            except OSError:  # a thread that ended meanwhile
                self._saved.pop(task, None)
        self.placement = (f"loop on CPU {self.cpu}, {moved} other threads on CPU "
                          f"{','.join(map(str, sorted(others)))}")
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        for task, mask in self._saved.items():
            try:
                os.sched_setaffinity(task, mask)
            except OSError:
                continue
        self._saved.clear()
