"""The platform probe (`hil latency`, the role cyclictest plays on Linux RT systems).

A SCHED_FIFO sleep-then-spin loop on :class:`hil.link.clock.RealtimeClock` at the chosen rate;
per tick the wake-up lateness (release time minus absolute deadline). Its figures are what the
supervision defaults rest on (docs/faults.md): a host feedback timeout or bench watchdog below the
measured maximum lateness would stop healthy runs on this machine.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from hil.link.clock import RealtimeClock

__all__ = ["LatencyReport", "THRESHOLDS_MS", "probe"]

#: lateness counts are reported above these [ms]
THRESHOLDS_MS = (1.0, 3.0, 10.0)


@dataclass(frozen=True)
class LatencyReport:
    """Wake-up lateness of one probe run.

    Attributes
    ----------
    rate_hz, duration_s : the loop's rate [Hz] and length [s].
    sched : scheduler obtained (``SCHED_FIFO:<prio>`` or why not).
    lateness_us : per-tick lateness [us].
    """

    rate_hz: float
    duration_s: float
    sched: str
    lateness_us: np.ndarray

    def summary(self) -> dict[str, Any]:
        """JSON-ready figures: p50/p99/p999/max [us] and counts above 1/3/10 ms."""
        late = self.lateness_us
        return {
            "rate_hz": self.rate_hz, "duration_s": self.duration_s, "sched": self.sched,
            "ticks": int(late.size),
            "lateness_us": {"p50": float(np.percentile(late, 50)),
                            "p99": float(np.percentile(late, 99)),
                            "p999": float(np.percentile(late, 99.9)),
                            "max": float(late.max())},
            "over_ms": {f"{t:g}": int(np.count_nonzero(late > t * 1e3)) for t in THRESHOLDS_MS},
        }


def probe(rate_hz: float, duration_s: float, *, priority: int = 50) -> LatencyReport:
    """Run the loop for ``duration_s`` [s] at ``rate_hz`` [Hz] and measure every wake-up."""
    if not 1.0 <= rate_hz <= 20_000.0:
        raise ValueError(f"--rate: expected [1, 20000] Hz, got {rate_hz}")
    if not 0.0 < duration_s <= 3600.0:
        raise ValueError(f"--duration: expected (0, 3600] s, got {duration_s}")
    n = max(1, round(rate_hz * duration_s))
    late = np.empty(n)
    with RealtimeClock(round(1e9 / rate_hz), realtime=True, priority=priority) as clock:
        for k in range(n):
            clock.wait()
            late[k] = clock.lateness_ns
        sched = clock.sched
    return LatencyReport(rate_hz, duration_s, sched, late / 1e3)
