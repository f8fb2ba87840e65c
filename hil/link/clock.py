"""Absolute-deadline real-time clock: integer ns deadlines, sleep-then-spin, optional SCHED_FIFO."""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import logging
import os
import time
import warnings
from collections.abc import Callable, Iterator
from types import TracebackType

__all__ = ["PACING", "RealtimeClock"]

logger = logging.getLogger(__name__)

#: pacing modes: ``realtime`` sleeps to wall-clock deadlines, ``fast`` never sleeps
PACING = ("realtime", "fast")
#: default spin window before each deadline [ns]; sleep covers the rest of the period
DEFAULT_SPIN_NS = 100_000
#: never spin longer than this fraction of the period: a spin is CPU time taken from the other
#: threads and nodes of a small machine (and, under SCHED_FIFO, a step towards RT throttling);
#: a sleep under SCHED_FIFO overshoots by p50 4 / p99 16 us here (`hil latency --rate 5000
#: --spin-us 0`), so 10 %
#: leaves the 1 kHz window at 100 us and still covers p99 at 5 kHz (20 us)
MAX_SPIN_FRACTION = 0.1
_PR_SET_TIMERSLACK = 29


def _set_timerslack(ns: int) -> bool:
    """Set this thread's timer slack (prctl PR_SET_TIMERSLACK); False if unavailable."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return int(libc.prctl(_PR_SET_TIMERSLACK, ctypes.c_ulong(ns), 0, 0, 0)) == 0
    except (OSError, AttributeError):
        return False


#: SCHED_FIFO priority of the I/O path (transport server, bus client threads): below the loop
IO_PRIORITY = 40


def request_realtime_io(priority: int = IO_PRIORITY) -> str:
    """Ask SCHED_FIFO ``priority`` for the calling thread *and the threads it creates later*.

    The bus clients (python-can-remote's websocket reader, a socket's receive thread) and the
    loopback transport server hand frames over in threads of their own; under load, a normal
    priority there adds milliseconds of queueing that no loop clock can win back. Linux threads
    inherit their creator's policy, so call this before opening the bus. Returns what was
    obtained (``"SCHED_FIFO:<prio>"`` or ``"SCHED_OTHER (...)"``); never raises.
    """
    if not hasattr(os, "sched_setscheduler"):
        return "SCHED_OTHER (SCHED_FIFO not supported on this platform)"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as err:
        return f"SCHED_OTHER (SCHED_FIFO refused: {err.strerror or err})"
    return f"SCHED_FIFO:{priority}"


@contextlib.contextmanager
def realtime_io(priority: int = IO_PRIORITY) -> Iterator[str]:
    """:func:`request_realtime_io` for the threads created inside the block (e.g. by opening a
    bus); the calling thread gets its previous policy back on exit."""
    saved = None
    if hasattr(os, "sched_getscheduler"):
        saved = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
    sched = request_realtime_io(priority)
    try:
        yield sched
    finally:
        if saved is not None and sched.startswith("SCHED_FIFO"):
            with contextlib.suppress(OSError):
                os.sched_setscheduler(0, saved[0], os.sched_param(saved[1]))


class RealtimeClock:
    """Tick source on absolute integer deadlines ``due_k = t0_ns + k * period_ns``.

    :meth:`wait` sleeps until ``due_k - spin_ns`` (``time.sleep``), spins on
    ``time.perf_counter_ns`` to ``due_k``, records the lateness and returns ``k``. Sim time comes
    from the counter (``t = k * period``), never from summed float steps. Late ticks are not
    skipped: the schedule stays absolute and later ticks fire immediately until caught up.

    With ``realtime=True`` the calling thread asks for ``SCHED_FIFO`` (``priority``) on
    :meth:`start` and restores its previous policy on :meth:`close`; if refused it falls back to
    the normal scheduler with 1 ns timer slack, and ``sched`` says what was obtained. Pure
    busy-waiting under SCHED_FIFO trips RT throttling, so the spin is capped at a tenth of a period
    (:data:`MAX_SPIN_FRACTION`).

    Parameters
    ----------
    period_ns : int
        Tick period [ns] (1_000_000 for 1 kHz).
    realtime : bool
        Request SCHED_FIFO and 1 ns timer slack for the calling thread.
    spin_ns : int
        Spin window before each deadline [ns].
    pacing : {"realtime", "fast"}
        ``fast``: no sleeping at all (as-fast-as-possible / offline); lateness is recorded as 0.
    priority : int
        SCHED_FIFO priority (1..99).

    Attributes
    ----------
    k : int
        Index of the next tick :meth:`wait` will return.
    lateness_ns : int
        Lateness of the last tick [ns] (``now - due`` when released; >= 0).
    max_lateness_ns : int
        Largest lateness so far [ns].
    misses : int
        Ticks later than one full period.
    sched : str
        What was obtained: ``"SCHED_FIFO:<prio>"``, ``"SCHED_OTHER"`` (not requested),
        ``"SCHED_OTHER (SCHED_FIFO refused: ...)"`` or ``"fast"``.
    t0_ns : int
        ``perf_counter_ns`` of tick 0.

    Examples
    --------
    >>> with RealtimeClock(1_000_000, pacing="fast") as clock:
    ...     ks = [clock.wait() for _ in range(3)]
    >>> ks, clock.t
    ([0, 1, 2], 0.002)
    """

    def __init__(
        self,
        period_ns: int,
        *,
        realtime: bool = True,
        spin_ns: int = DEFAULT_SPIN_NS,
        pacing: str = "realtime",
        priority: int = 50,
    ) -> None:
        problems = []
        if not isinstance(period_ns, int) or isinstance(period_ns, bool) or period_ns <= 0:
            problems.append(f"period_ns: expected a positive int [ns], got {period_ns!r}")
        if pacing not in PACING:
            problems.append(f"pacing: expected one of {PACING}, got {pacing!r}")
        if not isinstance(spin_ns, int) or spin_ns < 0:
            problems.append(f"spin_ns: expected an int >= 0 [ns], got {spin_ns!r}")
        if not 1 <= priority <= 99:
            problems.append(f"priority: expected 1..99, got {priority!r}")
        if problems:
            raise ValueError("RealtimeClock: " + "; ".join(problems))
        self.period_ns = period_ns
        self.realtime = realtime
        self.spin_ns = min(spin_ns, int(period_ns * MAX_SPIN_FRACTION))
        self.pacing = pacing
        self.priority = priority
        self.k = 0
        self.lateness_ns = 0
        self.max_lateness_ns = 0
        self.misses = 0
        self.sched = "not started"
        self.t0_ns = 0
        self._due_ns = 0
        self._started = False
        self._closed = False
        self._saved_sched: tuple[int, int] | None = None

    # -- lifecycle ---------------------------------------------------------------------------
    def start(self, t0_ns: int | None = None) -> RealtimeClock:
        """Fix tick 0 at ``t0_ns`` (default: now) and apply the scheduling policy.

        Call it from the thread that will call :meth:`wait` (the policy is per thread).
        """
        if self._started:
            return self
        self._started = True
        if self.pacing == "fast":
            self.sched = "fast"
        elif self.realtime:
            self.sched = self._enter_fifo()
        else:
            self.sched = "SCHED_OTHER"
        self.t0_ns = time.perf_counter_ns() if t0_ns is None else int(t0_ns)
        self._due_ns = self.t0_ns
        logger.info("clock: period %d ns, pacing %s, %s", self.period_ns, self.pacing, self.sched)
        return self

    def _enter_fifo(self) -> str:
        if not hasattr(os, "sched_setscheduler"):
            return "SCHED_OTHER (SCHED_FIFO refused: not supported on this platform)"
        try:
            policy = os.sched_getscheduler(0)
            param = os.sched_getparam(0).sched_priority
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.priority))
        except OSError as err:
            slack = _set_timerslack(1)
            logger.warning("clock: SCHED_FIFO refused (%s); using the normal scheduler", err)
            return (
                f"SCHED_OTHER (SCHED_FIFO refused: {err.strerror or err}"
                f"{'; timerslack 1 ns' if slack else ''})"
            )
        self._saved_sched = (policy, param)
        return f"SCHED_FIFO:{self.priority}"

    def close(self) -> None:
        """Restore the thread's previous scheduling policy. Idempotent."""
        if self._closed:
            return
        self._closed = True
        if self._saved_sched is not None:
            policy, param = self._saved_sched
            self._saved_sched = None
            try:
                os.sched_setscheduler(0, policy, os.sched_param(param))
            except OSError as err:  # e.g. closed from another thread
                logger.warning("clock: could not restore scheduling policy: %s", err)

    def __enter__(self) -> RealtimeClock:
        return self.start()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def __del__(self) -> None:
        if getattr(self, "_saved_sched", None) is not None and not getattr(self, "_closed", True):
            warnings.warn("RealtimeClock was not properly shut down", ResourceWarning, stacklevel=1)

    # -- ticking -----------------------------------------------------------------------------
    @property
    def t(self) -> float:
        """Sim time of the last returned tick [s] (``(k - 1) * period``; 0 before the first)."""
        return max(self.k - 1, 0) * self.period_ns / 1e9

    @property
    def due_ns(self) -> int:
        """Deadline of the next tick (``perf_counter_ns`` scale) [ns]."""
        return self._due_ns

    def shift(self, delta_ns: int) -> None:
        """Move the schedule (tick 0 and every later deadline) by ``delta_ns`` (positive:
        later). A phase lock's correction (vps_emulator.phase); tick indices are unchanged."""
        self.t0_ns += int(delta_ns)
        self._due_ns += int(delta_ns)

    def time_of(self, k: int) -> float:
        """Sim time of tick ``k`` [s]."""
        return k * self.period_ns / 1e9

    def wait(self, poll: Callable[[], object] | None = None) -> int:
        """Block until the next deadline and return its tick index ``k`` (a tick later than
        one period counts in :attr:`misses`).

        ``poll``: called over and over in the spin window instead of only reading the clock (a
        look at the bus without waiting): the next exchange's intake begins there, and the code
        it runs is warm at the tick; the time a call runs past the deadline is lateness."""
        if not self._started:
            self.start()
        k = self.k
        due = self._due_ns
        if self.pacing == "fast":
            lateness = 0
        else:
            now = time.perf_counter_ns()
            sleep_ns = due - self.spin_ns - now
            if sleep_ns > 0:
                time.sleep(sleep_ns * 1e-9)
            now = time.perf_counter_ns()
            if poll is None:
                while now < due:
                    now = time.perf_counter_ns()
            else:
                while now < due:
                    poll()
                    now = time.perf_counter_ns()
            lateness = now - due
        self.lateness_ns = lateness
        if lateness > self.max_lateness_ns:
            self.max_lateness_ns = lateness
        self.k = k + 1
        self._due_ns = due + self.period_ns
        if lateness > self.period_ns:
            self.misses += 1
        return k

    def __repr__(self) -> str:
        return (
            f"RealtimeClock(period_ns={self.period_ns}, pacing={self.pacing!r}, "
            f"sched={self.sched!r}, k={self.k}, misses={self.misses})"
        )
