"""Streaming exchange statistics: round trip, feedback age, compute time, lateness, frame losses."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from hil.host.signals import DELAY_UNITS
from hil.link.contract import Check

__all__ = ["DELAY_UNITS", "DelayStats"]

_NONE = -1

# the per-exchange delay series are the columns of :attr:`DelayStats.series`, in the order of
# DELAY_UNITS (hil.host.signals: the one home of recorded names, units and descriptions)
_RTT, _AGE, _COMPUTE, _LATENESS = range(len(DELAY_UNITS))


def _pcts(values: npt.NDArray[Any], keys: tuple[str, ...]) -> dict[str, float | None]:
    values = values[~np.isnan(values)]
    if values.size == 0:
        return dict.fromkeys(keys)
    out: dict[str, float | None] = {}
    for key in keys:
        if key == "max":
            out[key] = float(values.max())
        else:
            out[key] = float(np.percentile(values, float(key[1:])))
    return out


class DelayStats:
    """Per-exchange delay and loss statistics in preallocated arrays (recordable as is).

    The host calls, per exchange ``k``: :meth:`on_send` when command ``k`` leaves, :meth:`on_check`
    for every received frame's E2E verdict, :meth:`on_feedback` for every accepted feedback
    (it matches the echoed sequence number to the own send time), and :meth:`on_exchange` once
    the tick's work is done. Nothing allocates on those paths.

    Definitions: round trip = host monotonic time from sending command ``j`` to receiving the
    feedback that echoes ``j``. Feedback age at exchange ``k`` = ``k - j`` for the feedback
    (echoing ``j``) the host used; 1 is the ideal of the Jacobi scheme. A feedback is *late*
    when it arrives after the exchange that should have used it (``j + 1 < k_now``); a command is
    *unanswered* when it never got one (the last ``in_flight`` commands excluded): its frame or
    the reply was lost, or (free sync) a newer command overtook it before the bench's tick. A
    deadline miss is a tick later than one period.

    Parameters
    ----------
    n_exchanges : int
        Capacity (exchanges beyond it are counted but not stored).
    period_ns : int
        Exchange period [ns].
    seq_modulus : int
        Modulus of the sequence number on the bus (256 for the 8-bit ``seq``).
    series : ndarray of float64, shape (n_exchanges, 4), optional
        Where to keep :attr:`series` (e.g. memory shared with a writer process); allocated
        when None.

    Attributes
    ----------
    series : ndarray of float64, shape (n_exchanges, 4)
        The one home of the per-exchange figures, columns as :data:`DELAY_UNITS` (round trip
        [us], feedback age [periods], compute [us], lateness [us]); NaN where not available.
        Recorders read it as is.
    send_ns : ndarray of int64, shape (n_exchanges,), [ns]
        When each command left (``-1``: not sent); the round trip is measured against it.
    checks : ndarray of int64, shape (len(Check),)
        Received frames per E2E verdict.
    """

    def __init__(self, n_exchanges: int, period_ns: int, *, seq_modulus: int = 256,
                 series: npt.NDArray[np.float64] | None = None) -> None:
        if n_exchanges < 0:
            raise ValueError(f"n_exchanges: expected >= 0, got {n_exchanges}")
        if period_ns <= 0:
            raise ValueError(f"period_ns: expected > 0 [ns], got {period_ns}")
        self.capacity = n_exchanges
        self.period_ns = period_ns
        self.seq_modulus = seq_modulus
        self.send_ns = np.full(n_exchanges, _NONE, np.int64)
        shape = (n_exchanges, len(DELAY_UNITS))
        if series is not None and (series.shape != shape or series.dtype != np.float64):
            raise ValueError(f"series: expected float64 of shape {shape}, got {series.dtype} "
                             f"{series.shape}")
        self.series = np.full(shape, np.nan) if series is None else series
        self.series.fill(np.nan)
        self.checks = np.zeros(len(Check), np.int64)
        self.n = 0  # exchanges recorded (highest k + 1)
        self.last_sent = -1
        self.deadline_misses = 0
        self.late = 0
        self.duplicates = 0
        self.unmatched = 0
        self.overflow = 0

    # -- hot path ----------------------------------------------------------------------------
    def on_send(self, k: int, t_ns: int) -> None:
        """Command ``k`` was sent at host time ``t_ns`` (``perf_counter_ns``)."""
        if k < self.capacity:
            self.send_ns[k] = t_ns
        else:
            self.overflow += 1
        if k > self.last_sent:
            self.last_sent = k

    def on_check(self, check: int) -> None:
        """Count one received frame's E2E verdict (:class:`hil.link.contract.Check`)."""
        self.checks[check] += 1

    def on_feedback(self, seq: int, t_ns: int, k_now: int) -> int:
        """An accepted feedback echoing ``seq`` arrived at ``t_ns`` while preparing ``k_now``.

        Returns
        -------
        int
            The exchange ``j`` it answers (unwrapped from ``seq``), or -1 if it matches no sent
            command or is a duplicate.
        """
        last = self.last_sent
        j = last - ((last - seq) % self.seq_modulus)
        # scalar reads and writes, no row view or ufunc: this runs for every received feedback
        sent = int(self.send_ns[j]) if 0 <= j < self.capacity else _NONE
        if sent < 0:
            self.unmatched += 1
            return _NONE
        series = self.series
        if not math.isnan(series[j, _RTT]):
            self.duplicates += 1
            return _NONE
        series[j, _RTT] = (t_ns - sent) * 1e-3
        if j + 1 < k_now:
            self.late += 1
        return j

    def on_exchange(self, k: int, *, lateness_ns: int, compute_ns: int, age: int) -> None:
        """Exchange ``k`` is done: clock lateness, host compute time [ns], feedback age used."""
        if lateness_ns > self.period_ns:
            self.deadline_misses += 1
        if k >= self.n:
            self.n = k + 1
        if k < self.capacity:
            series = self.series
            series[k, _LATENESS] = lateness_ns * 1e-3
            series[k, _COMPUTE] = compute_ns * 1e-3
            if age >= 0:
                series[k, _AGE] = age

    @property
    def age(self) -> npt.NDArray[np.float64]:
        """Feedback age used at each exchange [periods] (NaN before any feedback); a view."""
        return self.series[:, _AGE]

    @property
    def rtt_us(self) -> npt.NDArray[np.float64]:
        """Round trip of each command [us] (NaN: no feedback echoed it); a view."""
        return self.series[:, _RTT]

    @property
    def lateness_us(self) -> npt.NDArray[np.float64]:
        """Clock lateness of each tick [us]; a view."""
        return self.series[:, _LATENESS]

    # -- results -----------------------------------------------------------------------------
    def unanswered(self, in_flight: int = 1) -> int:
        """Sent commands without feedback, excluding the last ``in_flight`` sent."""
        top = min(self.last_sent + 1 - in_flight, self.capacity)
        if top <= 0:
            return 0
        sent = self.send_ns[:top] >= 0
        return int(np.count_nonzero(sent & np.isnan(self.series[:top, _RTT])))

    def summary(self, *, in_flight: int = 1) -> dict[str, Any]:
        """JSON-ready summary; percentiles are ``None`` when there is no sample.

        Returns
        -------
        dict
            ``rtt_us`` {p50, p99, max}, ``feedback_age_periods`` {p50, max}, ``compute_us``
            {p50, p99, max}, ``lateness_us`` {p50, p99, max}, and the counters ``exchanges``,
            ``answered``, ``deadline_misses``, ``unanswered``, ``late``, ``rejected``,
            ``skipped_counter``, ``duplicates``, ``unmatched``, ``checks`` {verdict: count}.
        """
        n = min(self.n, self.capacity)
        rows = self.series[:n]
        p3 = ("p50", "p99", "max")
        rejected = int(self.checks[Check.SKIPPED_COUNTER + 1 :].sum())
        return {
            "period_us": self.period_ns / 1e3,
            "exchanges": int(self.n),
            "answered": int(np.count_nonzero(~np.isnan(self.series[:, _RTT]))),
            "rtt_us": _pcts(self.series[:, _RTT], p3),
            "feedback_age_periods": _pcts(rows[:, _AGE], ("p50", "max")),
            "compute_us": _pcts(rows[:, _COMPUTE], p3),
            "lateness_us": _pcts(rows[:, _LATENESS], p3),
            "deadline_misses": int(self.deadline_misses),
            "unanswered": self.unanswered(in_flight),
            "late": int(self.late),
            "rejected": rejected,
            "skipped_counter": int(self.checks[Check.SKIPPED_COUNTER]),
            "duplicates": int(self.duplicates),
            "unmatched": int(self.unmatched),
            "overflow": int(self.overflow),
            "checks": {c.name.lower(): int(self.checks[c]) for c in Check if self.checks[c]},
        }
