"""The bench's command watchdog, the whole policy in one place: no valid command for too long ->
safe stop.

- Before the first command of a run (start grace, wall clock): :data:`START_GRACE_S`.
- ``free`` mode, after the first command: ``limit_periods`` bench periods in a row without a fresh
  valid command (counted on the bench's own clock, one :meth:`Watchdog.period` call per tick),
  the AUTOSAR E2E style of a counter window. The host sends the limit in HostControl, derived
  from its ``--watchdog-ms`` (default 50 ms: well above the 6-8 ms stalls of the platform).
- ``lockstep`` mode, after the first command: ``lockstep_timeout_s`` of wall clock (the host
  waits for each reply, so periods mean nothing there).
"""

from __future__ import annotations

import time

#: how long a started bench waits for the host's first command before safe stop [s]
START_GRACE_S = 2.0


class Watchdog:
    """Fed by every valid command of a run; says when the bench must enter safe stop.

    Parameters
    ----------
    mode : "free" or "lockstep".
    limit_periods : free mode: periods in a row without a fresh command that trip it.
    lockstep_timeout_s : lockstep mode: wall-clock silence that trips it [s].
    start_grace_s : before the first command: wall-clock silence that trips it [s].

    Attributes
    ----------
    missed : periods in a row without a fresh command (free mode).
    expired_at_ns : ``perf_counter_ns`` when it tripped (0 while not tripped).
    """

    def __init__(self, mode: str, *, limit_periods: int, lockstep_timeout_s: float,
                 start_grace_s: float = START_GRACE_S) -> None:
        if limit_periods < 1 or lockstep_timeout_s <= 0 or start_grace_s <= 0:
            raise ValueError(f"watchdog: expected limit_periods >= 1 and timeouts > 0 s, got "
                             f"{limit_periods}, {lockstep_timeout_s}, {start_grace_s}")
        self.mode = mode
        self.limit_periods = int(limit_periods)
        self._lockstep_ns = int(lockstep_timeout_s * 1e9)
        self._grace_ns = int(start_grace_s * 1e9)
        self._last_ns = time.perf_counter_ns()
        self.fed = False
        self._fresh = False
        self.missed = 0
        self.expired_at_ns = 0

    def feed(self, now_ns: int | None = None) -> None:
        """A valid command arrived."""
        self._last_ns = time.perf_counter_ns() if now_ns is None else now_ns
        self.fed = True
        self._fresh = True

    def period(self) -> bool:
        """Free mode, once per bench period after the frames were handled: True if it trips."""
        if not self.fed:
            return self.expired()
        self.missed = 0 if self._fresh else self.missed + 1
        self._fresh = False
        if self.missed >= self.limit_periods:
            self.expired_at_ns = time.perf_counter_ns()
            return True
        return False

    def expired(self, now_ns: int | None = None) -> bool:
        """Wall-clock check (start grace; lockstep mode): True once the silence is too long."""
        if self.fed and self.mode == "free":
            return False  # counted in periods
        limit = self._lockstep_ns if self.fed else self._grace_ns
        now = time.perf_counter_ns() if now_ns is None else now_ns
        if now - self._last_ns > limit:
            if not self.expired_at_ns:
                self.expired_at_ns = now
            return True
        return False
