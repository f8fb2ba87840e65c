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

from hil.link.clock import DEFAULT_SPIN_NS, RealtimeClock

__all__ = ["THRESHOLDS_MS", "LatencyReport", "probe"]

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
    spin_us : the clock's spin window [us].
    """

    rate_hz: float
    duration_s: float
    sched: str
    lateness_us: np.ndarray
    spin_us: float = 0.0

    def summary(self) -> dict[str, Any]:
        """JSON-ready figures: p50/p99/p999/max [us] and counts above 1/3/10 ms."""
        late = self.lateness_us
        return {
            "rate_hz": self.rate_hz, "duration_s": self.duration_s, "sched": self.sched,
            "spin_us": self.spin_us, "ticks": int(late.size),
            "lateness_us": {"p50": float(np.percentile(late, 50)),
                            "p99": float(np.percentile(late, 99)),
                            "p999": float(np.percentile(late, 99.9)),
                            "max": float(late.max())},
            "over_ms": {f"{t:g}": int(np.count_nonzero(late > t * 1e3)) for t in THRESHOLDS_MS},
        }


def probe(rate_hz: float, duration_s: float, *, priority: int = 50,
          spin_us: float | None = None) -> LatencyReport:
    """Run the loop for ``duration_s`` [s] at ``rate_hz`` [Hz] and measure every wake-up.

    ``spin_us``: the clock's spin window (None: its default, as the nodes run it; 0: sleep
    only, the overshoot of a sleep that sizes the window)."""
    if not 1.0 <= rate_hz <= 20_000.0:
        raise ValueError(f"--rate: expected [1, 20000] Hz, got {rate_hz}")
    if not 0.0 < duration_s <= 3600.0:
        raise ValueError(f"--duration: expected (0, 3600] s, got {duration_s}")
    if spin_us is not None and not 0.0 <= spin_us <= 1e6 / rate_hz:
        raise ValueError(f"--spin-us: expected [0, {1e6 / rate_hz:g}] us (a period), got "
                         f"{spin_us}")
    n = max(1, round(rate_hz * duration_s))
    late = np.empty(n)
    spin_ns = DEFAULT_SPIN_NS if spin_us is None else round(spin_us * 1e3)
    with RealtimeClock(round(1e9 / rate_hz), realtime=True, priority=priority,
                       spin_ns=spin_ns) as clock:
        for k in range(n):
            clock.wait()
            late[k] = clock.lateness_ns
        sched, window_ns = clock.sched, clock.spin_ns
    return LatencyReport(rate_hz, duration_s, sched, late / 1e3, window_ns / 1e3)
