"""Where a loop's period goes: the duration of each named phase of each period, preallocated.

Both nodes time their per-period path with it (the host's exchange: drain, supervise, command,
send, model, bookkeeping; the bench's period: receive, model, send), so a profile of the real
run, not of a micro-benchmark, says what is physics and what is plumbing. A period's phases are
the gaps between ``len(names) + 1`` marks taken with :func:`time.perf_counter_ns`; the loop
writes the marks into :attr:`PhaseTimes.marks` (a flat ``array('q')``: an item store costs tens
of ns, no allocation), row ``k % capacity``: a loop that runs longer than ``capacity`` periods
keeps the latest ones.
"""

from __future__ import annotations

from array import array
from typing import Any

import numpy as np

__all__ = ["PhaseTimes"]

#: percentiles each phase is summarised by
PERCENTILES = (50.0, 99.0)


class PhaseTimes:
    """Per-period phase durations of a loop (``names``: the phases, in the order they run).

    Examples
    --------
    >>> times = PhaseTimes(("receive", "model"), capacity=4)
    >>> for k in range(3):
    ...     base = times.row(k)
    ...     times.marks[base:base + 3] = array("q", [10, 10 + 1_000 * (k + 1), 5_010])
    >>> times.summary()["receive"], times.summary()["total"]
    ({'p50': 2.0, 'p99': 2.98}, {'p50': 5.0, 'p99': 5.0})
    >>> times.periods
    3
    """

    def __init__(self, names: tuple[str, ...], capacity: int) -> None:
        if capacity < 1:
            raise ValueError(f"capacity: expected >= 1 period, got {capacity}")
        self.names = names
        self.capacity = capacity
        #: marks per period (one before the first phase, one after each)
        self.width = len(names) + 1
        #: the marks [perf_counter_ns], period after period (row k % capacity)
        self.marks = array("q", bytes(8 * self.width * capacity))
        #: periods recorded so far (:meth:`row` counts them)
        self.periods = 0

    def row(self, k: int) -> int:
        """The index of period ``k``'s first mark in :attr:`marks` (and count the period)."""
        self.periods = max(self.periods, k + 1)
        return (k % self.capacity) * self.width

    def durations_us(self) -> np.ndarray:
        """The recorded periods' phase durations [µs], one row per period (complete rows only:
        a period whose last mark is unset, e.g. the one a stop ended, is left out)."""
        rows = min(self.periods, self.capacity)
        marks = np.frombuffer(self.marks, dtype=np.int64, count=rows * self.width)
        marks = marks.reshape(rows, self.width)
        marks = marks[(marks[:, 0] > 0) & (marks[:, -1] >= marks[:, 0])]
        return np.diff(marks, axis=1) / 1e3

    def summary(self) -> dict[str, Any]:
        """``{phase: {"p50": µs, "p99": µs}}`` and ``"total"`` (first mark to last)."""
        durations = self.durations_us()
        out: dict[str, Any] = {}
        if durations.shape[0] == 0:
            return {name: {"p50": None, "p99": None} for name in (*self.names, "total")}
        columns = [*durations.T, durations.sum(axis=1)]
        for name, values in zip((*self.names, "total"), columns, strict=True):
            p50, p99 = np.percentile(values, PERCENTILES)
            out[name] = {"p50": round(float(p50), 2), "p99": round(float(p99), 2)}
        return out
