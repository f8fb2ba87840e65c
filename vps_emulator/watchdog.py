"""The bench's command watchdog, the whole policy in one place: no valid command for too long ->
safe stop.

The rule mirrors the host's feedback timeout (:func:`hil.host.loop.feedback_overdue_ns`, which
counts from the host's own send, so a host stall is never taken for a silent bench): the bench's
silence is counted from its **first feedback sent after the newest valid command**, never from the
command itself. A stall of the bench process (it sends nothing, its clock then runs catch-up
ticks) therefore never counts against the host: when it wakes, it drains the commands queued
meanwhile before it looks at the watchdog, and a fresh silence only starts with its next
feedback. A host that stops sending is still caught ``limit`` after the bench's next feedback,
i.e. within one bench period of the limit (AUTOSAR E2E's timeout window, in time, not in the
bench's period count: catch-up ticks run microseconds apart and would count as "missed" periods).

- A stall of the whole machine (these VMs stop every process for up to 6-8 ms, measured: `hil
  latency`; tens of ms under load) stops host and bench alike, so nothing is queued when the bench
  wakes: the time the bench itself did not run is not the host's silence. :meth:`Watchdog.woke`,
  called once per bench period, takes a gap of more than two periods between two wake-ups
  (less the one period that is the bench's own) out of the silence.
- Before the first command of a run (start grace, wall clock since START): :data:`START_GRACE_S`,
  generous on purpose: between the bench's RUNNING and command 0 the host freezes its collector
  and starts its clock, which took over 2 s on a 2-core machine at load 16; a bench without
  commands steps nothing and drives no torque, so waiting costs nothing.
- ``free`` mode: ``limit_periods`` bench periods of time (the host sends the count in
  HostControl, derived from its ``--watchdog-ms``; default 50 ms, well above the 6-8 ms stalls of
  the platform).
- ``lockstep`` mode: ``lockstep_timeout_s`` (the host waits for each reply, so its next command
  comes one host step after the bench's feedback).
"""

from __future__ import annotations

import time

#: how long a started bench waits for the host's first command before safe stop [s]; the host
#: waits as long for the bench (``HostConfig.start_timeout``)
START_GRACE_S = 30.0


class Watchdog:
    """Fed by every valid command of a run, told of every feedback sent; says when the bench must
    enter safe stop.

    Parameters
    ----------
    mode : "free" or "lockstep".
    limit_periods : free mode: the limit in bench periods (of ``period_s``).
    lockstep_timeout_s : lockstep mode: the limit [s].
    period_s : the bench period [s].
    start_grace_s : before the first command: wall-clock silence since START that trips it [s].

    Attributes
    ----------
    silence_ns : the silence that tripped it [ns] (0 while not tripped).
    expired_at_ns : ``perf_counter_ns`` when it tripped (0 while not tripped).
    """

    def __init__(self, mode: str, *, limit_periods: int, lockstep_timeout_s: float,
                 period_s: float = 1e-3, start_grace_s: float = START_GRACE_S) -> None:
        if limit_periods < 1 or min(lockstep_timeout_s, period_s, start_grace_s) <= 0:
            raise ValueError(f"watchdog: expected limit_periods >= 1 and times > 0 s, got "
                             f"{limit_periods}, {lockstep_timeout_s}, {period_s}, "
                             f"{start_grace_s}")
        self.mode = mode
        self.period_s = period_s
        limit_s = limit_periods * period_s if mode == "free" else lockstep_timeout_s
        self.limit_ns = round(limit_s * 1e9)
        self._grace_ns = round(start_grace_s * 1e9)
        self._since_ns: int | None = time.perf_counter_ns()  # START: the grace runs from here
        self.fed = False
        self.silence_ns = 0
        self.expired_at_ns = 0
        self._period_ns = round(period_s * 1e9)
        self._woke_ns: int | None = None

    def feed(self) -> None:
        """A valid command arrived: no silence until the bench answers it."""
        self.fed = True
        self._since_ns = None

    def woke(self, now_ns: int | None = None) -> None:
        """The bench's period starts (free mode): a wake-up more than two periods after the last
        one means the bench itself did not run meanwhile; that time leaves the silence."""
        now = time.perf_counter_ns() if now_ns is None else now_ns
        if self._woke_ns is not None and self._since_ns is not None:
            gap = now - self._woke_ns
            if gap > 2 * self._period_ns:  # one period is the bench's own; the rest it missed
                self._since_ns += gap - self._period_ns
        self._woke_ns = now

    def sent(self, now_ns: int | None = None) -> None:
        """The bench sent a feedback: the first one after a command starts the silence."""
        if self.fed and self._since_ns is None:
            self._since_ns = time.perf_counter_ns() if now_ns is None else now_ns

    def expired(self, now_ns: int | None = None) -> bool:
        """True once the silence has lasted the limit (the start grace before the first
        command). Call it after the received frames were handled."""
        if self._since_ns is None:
            return False
        limit = self.limit_ns if self.fed else self._grace_ns
        now = time.perf_counter_ns() if now_ns is None else now_ns
        if now - self._since_ns < limit:
            return False
        if not self.expired_at_ns:
            self.expired_at_ns = now
            self.silence_ns = now - self._since_ns
        return True

    @property
    def silence_periods(self) -> int:
        """The tripping silence in whole bench periods (0 while not tripped)."""
        return int(self.silence_ns * 1e-9 / self.period_s + 1e-9)
