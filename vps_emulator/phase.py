"""Free mode's phase lock: the bench's tick kept a fixed lead after the host's commands land.

Host and bench each run their own clock of the same period. What free mode needs of their phase
is that every command is in before the bench tick that uses it and the reply is back before the
host's next tick (feedback age 1, as in lockstep). Near the wrong phase every other command is
overtaken by the next before the bench ticks, and the feedback age alternates between 1 and 2.

The first command alone fixes a poor phase: the host's first exchange is its slowest (first-call
work, up to a few hundred us late), and the bench may read that command late (measured here: 464
us after the kernel received it). So the bench locks on every accepted command, the way a CAN
node synchronises to a master's cyclic frames (TTCAN reference messages; EtherCAT's SYNC): the
*lead* of a command is the time from its arrival (the kernel's receive timestamp where the bus
gives one) to the scheduled bench tick that consumed it, and the lock moves the bench's schedule,
window by window, so that the median lead (modulo the period: a command read after a stall still
tells the phase) sits at the target lead (:func:`target_lead_ns`: ``lead_fraction`` of a period,
less at high rates, where the reply must still be back before the host's next tick). The median
makes it immune to the platform's stalls and the host's catch-up bursts; a dead band keeps it
from hunting on jitter.
Both clocks count the same CLOCK_MONOTONIC, so after acquisition there is no drift to follow:
corrections are rare and small, and each shift is far below the eCVT's time constants.

The lock sets the median; a single command can still land after the tick meant for it (the
host's wake-up and send jitter are tens of µs here, of the order of the lead at 5 kHz). Then
that tick would step on the previous command again and the next one take two, the first never
answered. So a tick whose command is not in waits for it on the bus up to a *sync window* past
its due time (:func:`sync_window_ns`), the way a time-triggered CAN node opens its cycle on the
reference message or, if none comes, at its own time: the model still advances exactly one
period per tick, only the instant it samples the command moves, and never by more than the
window. A host that stopped sending costs each tick the window (asleep on the bus), no more.
"""

from __future__ import annotations

import time

import numpy as np

__all__ = ["COMMAND_LEAD", "PhaseLock", "arrival_ns", "sync_window_ns", "target_lead_ns"]

#: target time from a command's arrival to the bench tick that uses it [fraction of a period]:
#: the host sends ~30 us after its tick and a frame takes ~100 us each way here, so a lead of 0.4
#: puts the bench tick near mid-period, ~0.35 periods of margin on either side
COMMAND_LEAD = 0.4
#: what one round of the exchange takes besides the bench's lead [ns], measured here at 5 kHz
#: (frames' kernel receive timestamps; bench/exchange_breakdown.py): the host's command leaves
#: ~15-20 us after its tick, the bench's period to its feedback's send is ~50-65 us, the host
#: has read and checked the feedback ~25-35 us after it landed; ~100 us, and 20 us to spare. The
#: reply is back before the host's next tick only if lead + reserve < period, so at high rates
#: the lead is the middle of what is left (5 kHz: 40 us), never less than MIN_LEAD
EXCHANGE_RESERVE_NS = 120_000
MIN_LEAD = 0.1
#: commands per correction: a short first window (the first command's phase is the worst), then
#: longer ones (only the median moves the schedule)
FIRST_WINDOW = 16
WINDOW = 128
#: median phase errors below this fraction of a period are left alone (jitter, not phase)
DEAD_BAND = 0.05
#: a frame timestamp this far behind the read time is not a receive timestamp of this frame [s]
MAX_TIMESTAMP_AGE_S = 0.1


def target_lead_ns(period_ns: int, lead_fraction: float = COMMAND_LEAD) -> int:
    """The lead the lock aims at [ns]: ``lead_fraction`` of the period, or at high rates the
    middle of what the rest of the round (:data:`EXCHANGE_RESERVE_NS`) leaves of it.

    Examples
    --------
    >>> [target_lead_ns(p) for p in (1_000_000, 500_000, 200_000, 100_000)]  # 1, 2, 5, 10 kHz
    [400000, 190000, 40000, 10000]
    """
    spare = (period_ns - EXCHANGE_RESERVE_NS) // 2
    return round(max(MIN_LEAD * period_ns, min(lead_fraction * period_ns, spare)))


def sync_window_ns(period_ns: int, lead_fraction: float = COMMAND_LEAD) -> int:
    """How long past its due time a tick waits for a command not yet in [ns]: half the time to
    the next command's expected arrival (a period after this one's, the lead before the next
    tick), so that a late command is still this tick's and the next one is never taken early.

    Examples
    --------
    >>> [sync_window_ns(p) for p in (1_000_000, 500_000, 200_000)]  # 1, 2, 5 kHz
    [300000, 155000, 80000]
    """
    return (period_ns - target_lead_ns(period_ns, lead_fraction)) // 2


def arrival_ns(timestamp_s: float) -> int:
    """When a frame arrived, on the ``perf_counter_ns`` scale of the bench clock.

    python-can's socket interfaces (socketcan, udp_multicast) stamp each frame with the kernel's
    receive time (CLOCK_REALTIME); the frame may have waited in the socket since. The age is taken
    on the wall clock and subtracted from now on the monotonic one. A stamp that cannot be a
    receive time (in the future, or older than ``MAX_TIMESTAMP_AGE_S``) gives the read time.
    """
    now_perf = time.perf_counter_ns()
    age_ns = time.time_ns() - round(timestamp_s * 1e9)
    if 0 <= age_ns <= MAX_TIMESTAMP_AGE_S * 1e9:
        return now_perf - age_ns
    return now_perf


class PhaseLock:
    """Median-of-window phase lock of the bench schedule on the host's command arrivals.

    Parameters
    ----------
    period_ns : int
        The exchange period [ns].
    lead_fraction : float
        Target lead of a command before the bench tick that uses it [fraction of a period].

    Attributes
    ----------
    corrections : int
        Schedule shifts applied so far.
    shifted_ns : int
        Sum of the shifts [ns] (positive: the bench ticks later).
    last_error_ns : int | None
        Median phase error of the last full window [ns] (lead minus target; None before one).
    """

    def __init__(self, period_ns: int, lead_fraction: float = COMMAND_LEAD) -> None:
        if not 0.0 < lead_fraction < 1.0:
            raise ValueError(f"lead_fraction: expected (0, 1) of a period, got {lead_fraction}")
        self.period_ns = int(period_ns)
        self.lead_ns = target_lead_ns(self.period_ns, lead_fraction)
        #: how long past its due time a tick waits for its command [ns]
        self.window_ns = sync_window_ns(self.period_ns, lead_fraction)
        #: ticks whose command came in the sync window, and ticks that waited it out in vain
        self.caught_in_window = 0
        self.window_expired = 0
        self._errors = np.empty(WINDOW, np.int64)
        self._n = 0
        self._window = FIRST_WINDOW
        self.corrections = 0
        self.shifted_ns = 0
        self.last_error_ns: int | None = None

    def first_tick(self, first_arrival_ns: int) -> int:
        """Tick 0 of the bench clock: the target lead after the first command arrived."""
        return first_arrival_ns + self.lead_ns

    def observe(self, due_ns: int, command_arrival_ns: int) -> None:
        """A command that arrived at ``command_arrival_ns`` was consumed by the tick due at
        ``due_ns`` (both ``perf_counter_ns``)."""
        if self._n == self._errors.size:  # a burst after a stall: the window has enough
            return
        period = self.period_ns
        lead = due_ns - command_arrival_ns
        # phase error wrapped into [-P/2, P/2): a command read periods late still gives the phase
        self._errors[self._n] = (lead - self.lead_ns + period // 2) % period - period // 2
        self._n += 1

    def correction(self) -> int:
        """The shift of the bench schedule [ns] due now (0 until a window is full).

        Positive: tick later (the commands land too close before the tick, or after it).
        """
        if self._n < self._window:
            return 0
        error = int(np.median(self._errors[: self._n]))
        self._n = 0
        self._window = WINDOW
        self.last_error_ns = error
        if abs(error) < DEAD_BAND * self.period_ns:
            return 0
        self.corrections += 1
        self.shifted_ns -= error
        return -error  # lead too short (error < 0): tick later by that much

    def summary(self) -> dict[str, float | int | None]:
        """JSON-ready figures of the lock (in us)."""
        return {"lead_target_us": self.lead_ns / 1e3, "sync_window_us": self.window_ns / 1e3,
                "caught_in_window": self.caught_in_window,
                "window_expired": self.window_expired, "corrections": self.corrections,
                "shifted_us": self.shifted_ns / 1e3,
                "last_error_us": None if self.last_error_ns is None else self.last_error_ns / 1e3}
