"""Streaming exchange statistics: round trip, feedback age, compute time, lateness, frame losses."""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from hil.link.contract import Check

__all__ = ["RECORD_DTYPE", "DelayStats"]

#: one row per exchange k, as recorded (``-1`` = not available)
RECORD_DTYPE = np.dtype(
    [
        ("k", np.int64),  # exchange index
        ("send_ns", np.int64),  # host perf_counter_ns when command k was sent [ns]
        ("rtt_ns", np.int64),  # send of command k -> receipt of the feedback echoing k [ns]
        ("age", np.int32),  # exchange k used feedback echoing k - age [periods]
        ("compute_ns", np.int64),  # host compute time of exchange k [ns]
        ("lateness_ns", np.int64),  # clock lateness of tick k [ns]
    ]
)
_NONE = -1


def _pcts(values: npt.NDArray[Any], scale: float, keys: tuple[str, ...]) -> dict[str, float | None]:
    if values.size == 0:
        return dict.fromkeys(keys)
    out: dict[str, float | None] = {}
    for key in keys:
        if key == "max":
            out[key] = float(values.max()) * scale
        else:
            out[key] = float(np.percentile(values, float(key[1:]))) * scale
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
    when it arrives after the exchange that should have used it (``j + 1 < k_now``); *lost*
    when a sent command never got one (the last ``in_flight`` commands excluded). A deadline
    miss is a tick later than one period.

    Parameters
    ----------
    n_exchanges : int
        Capacity (exchanges beyond it are counted but not stored).
    period_ns : int
        Exchange period [ns].
    seq_modulus : int
        Modulus of the sequence number on the bus (256 for the 8-bit ``seq``).

    Attributes
    ----------
    send_ns, rtt_ns, compute_ns, lateness_ns : ndarray of int64, shape (n_exchanges,), [ns]
        Per exchange, ``-1`` where not available.
    age : ndarray of int32, shape (n_exchanges,), [periods]
        Feedback age used at each exchange, ``-1`` before any feedback.
    checks : ndarray of int64, shape (len(Check),)
        Received frames per E2E verdict.
    """

    def __init__(self, n_exchanges: int, period_ns: int, *, seq_modulus: int = 256) -> None:
        if n_exchanges < 0:
            raise ValueError(f"n_exchanges: expected >= 0, got {n_exchanges}")
        if period_ns <= 0:
            raise ValueError(f"period_ns: expected > 0 [ns], got {period_ns}")
        self.capacity = n_exchanges
        self.period_ns = period_ns
        self.seq_modulus = seq_modulus
        self.send_ns = np.full(n_exchanges, _NONE, np.int64)
        self.rtt_ns = np.full(n_exchanges, _NONE, np.int64)
        self.age = np.full(n_exchanges, _NONE, np.int32)
        self.compute_ns = np.full(n_exchanges, _NONE, np.int64)
        self.lateness_ns = np.full(n_exchanges, _NONE, np.int64)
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
        if j < 0 or j >= self.capacity or self.send_ns[j] < 0:
            self.unmatched += 1
            return _NONE
        if self.rtt_ns[j] >= 0:
            self.duplicates += 1
            return _NONE
        self.rtt_ns[j] = t_ns - self.send_ns[j]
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
            self.lateness_ns[k] = lateness_ns
            self.compute_ns[k] = compute_ns
            self.age[k] = age

    # -- results -----------------------------------------------------------------------------
    def lost(self, in_flight: int = 1) -> int:
        """Sent commands without feedback, excluding the last ``in_flight`` sent."""
        top = min(self.last_sent + 1 - in_flight, self.capacity)
        if top <= 0:
            return 0
        sent = self.send_ns[:top] >= 0
        return int(np.count_nonzero(sent & (self.rtt_ns[:top] < 0)))

    def records(self) -> npt.NDArray[np.void]:
        """The stored exchanges as a structured array (:data:`RECORD_DTYPE`), shape (n,)."""
        n = min(self.n, self.capacity)
        out = np.empty(n, RECORD_DTYPE)
        out["k"] = np.arange(n)
        out["send_ns"] = self.send_ns[:n]
        out["rtt_ns"] = self.rtt_ns[:n]
        out["age"] = self.age[:n]
        out["compute_ns"] = self.compute_ns[:n]
        out["lateness_ns"] = self.lateness_ns[:n]
        return out

    def summary(self, *, in_flight: int = 1) -> dict[str, Any]:
        """JSON-ready summary; percentiles are ``None`` when there is no sample.

        Returns
        -------
        dict
            ``rtt_us`` {p50, p99, max}, ``feedback_age_periods`` {p50, max}, ``compute_us``
            {p50, p99, max}, ``lateness_us`` {p50, p99, max}, and the counters ``exchanges``,
            ``answered``, ``deadline_misses``, ``lost``, ``late``, ``rejected``,
            ``skipped_counter``, ``duplicates``, ``unmatched``, ``checks`` {verdict: count}.
        """
        n = min(self.n, self.capacity)
        rtt = self.rtt_ns[self.rtt_ns >= 0]
        age = self.age[:n][self.age[:n] >= 0]
        comp = self.compute_ns[:n][self.compute_ns[:n] >= 0]
        late = self.lateness_ns[:n][self.lateness_ns[:n] >= 0]
        p3 = ("p50", "p99", "max")
        rejected = int(self.checks[Check.SKIPPED_COUNTER + 1 :].sum())
        return {
            "period_us": self.period_ns / 1e3,
            "exchanges": int(self.n),
            "answered": int(rtt.size),
            "rtt_us": _pcts(rtt, 1e-3, p3),
            "feedback_age_periods": _pcts(age, 1.0, ("p50", "max")),
            "compute_us": _pcts(comp, 1e-3, p3),
            "lateness_us": _pcts(late, 1e-3, p3),
            "deadline_misses": int(self.deadline_misses),
            "lost": self.lost(in_flight),
            "late": int(self.late),
            "rejected": rejected,
            "skipped_counter": int(self.checks[Check.SKIPPED_COUNTER]),
            "duplicates": int(self.duplicates),
            "unmatched": int(self.unmatched),
            "overflow": int(self.overflow),
            "checks": {c.name.lower(): int(self.checks[c]) for c in Check if self.checks[c]},
        }
