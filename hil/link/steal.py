"""CPU time the hypervisor took from this machine's CPUs: the ``steal`` column of ``/proc/stat``.

On a virtual machine the hypervisor can deschedule one virtual CPU while the other runs on: the
node on the stolen CPU stops, the other does not, and the running node's supervision sees a real
silence (a bench's watchdog trips on a host that did not send for its limit). Neither node can
tell that from a lost peer, so the host reports the steal accrued on each CPU over its run beside
its own wake-up gaps: a stop that follows a stall of the host's own CPU says so.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["cpu_steal_ms", "steal_since"]

_STAT = Path("/proc/stat")
#: the steal column of a ``cpuN`` line (after the name: user nice system idle iowait irq softirq)
_STEAL_FIELD = 8


def _ticks_per_s() -> int:
    try:
        return int(os.sysconf("SC_CLK_TCK"))
    except (AttributeError, ValueError, OSError):
        return 100


def cpu_steal_ms(stat_text: str | None = None) -> dict[int, float]:
    r"""Steal time so far per CPU [ms] (empty where the platform does not account it).

    Examples
    --------
    >>> text = "cpu  1 2 3 4 5 6 7 9 0 0\ncpu0 1 2 3 4 5 6 7 4 0 0\ncpu1 1 2 3 4 5 6 7 5 0 0"
    >>> {cpu: round(ms * _ticks_per_s() / 1000) for cpu, ms in cpu_steal_ms(text).items()}
    {0: 4, 1: 5}
    """
    if stat_text is None:
        try:
            stat_text = _STAT.read_text()
        except OSError:
            return {}
    ms_per_tick = 1000.0 / _ticks_per_s()
    steal: dict[int, float] = {}
    for line in stat_text.splitlines():
        name, _, rest = line.partition(" ")
        if not name.startswith("cpu") or not name[3:].isdigit():
            continue
        fields = rest.split()
        if len(fields) >= _STEAL_FIELD:
            steal[int(name[3:])] = int(fields[_STEAL_FIELD - 1]) * ms_per_tick
    return steal


def steal_since(before: dict[int, float], after: dict[int, float] | None = None
                ) -> dict[str, float]:
    """Steal per CPU [ms] between two readings (``after`` None: now), keyed by CPU number as
    text (JSON-ready)."""
    now = cpu_steal_ms() if after is None else after
    return {str(cpu): round(now[cpu] - before[cpu], 1) for cpu in sorted(now) if cpu in before}
