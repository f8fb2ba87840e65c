"""The loop's quiet window: writer threads make their GIL-holding calls while the loop waits.

The recorders that run in threads of the host process (the frame log; in a run without
deadlines every writer: HDF5 blocks, Rerun batches; in real time the recording and the Rerun
stream are a process of their own, :mod:`hil.host.recording.process`) share its GIL.
Each of their library calls holds the GIL: one ``rr.send_columns`` 90 us at the median and up to
0.7 ms, one h5py dataset extension ~0.2 ms. A call that is under way when the tick comes delays
the loop by the rest of it, however short the GIL switch interval (measured: compute p99 1.05 ms
with the Rerun stream on, against 0.26-0.34 ms without). The loop therefore says when it will
not need the interpreter (from the end of its exchange to its next tick, less the spin and a
guard), and the writers wait for enough of that window before each call: the same cooperative
split of one core between a cyclic task and background work as a fixed-priority executive
(AUTOSAR OS background tasks below the cyclic ones), done here because Python threads cannot be
given priorities.
"""

from __future__ import annotations

import threading
import time

__all__ = ["QuietWindow"]

#: a writer starts a call only when at least this much quiet is left [ns] (covers a p99 call)
DEFAULT_BUDGET_NS = 300_000
#: a writer never waits longer than this for a window [s] (a loop that never waits, e.g. while
#: catching up after a stall, must not starve its recorders into losing data)
MAX_WAIT_S = 0.1


class QuietWindow:
    """When the loop does not need the GIL, on the ``perf_counter_ns`` scale.

    ``until_ns`` is ``None`` while no loop runs (the gate is open), ``0`` while the loop works,
    and the end of the current wait while it waits (one attribute: atomic under the GIL). A
    waiting writer sleeps on a condition the loop notifies when its next window opens, not on a
    poll: a writer that woke while the loop works would take the GIL the moment the loop
    released it in a system call (send, select), and handing it back costs the loop a
    thread wake-up (measured: the drain's p99 140 us with a polling writer, 31 us without one).
    """

    def __init__(self, budget_ns: int = DEFAULT_BUDGET_NS) -> None:
        self.budget_ns = int(budget_ns)
        self.until_ns: int | None = None
        #: calls that went ahead after MAX_WAIT_S without a window
        self.forced = 0
        self._window = threading.Condition()
        self._generation = 0
        self._waiting = 0

    def quiet_until(self, t_ns: int) -> None:
        """The loop waits until ``t_ns`` (the next tick less its spin)."""
        self.until_ns = t_ns
        if self._waiting:  # a notify only when somebody waits: no lock, no syscall otherwise
            self._notify()

    def busy(self) -> None:
        """The loop works now (from its tick to the end of the exchange)."""
        self.until_ns = 0

    def release(self) -> None:
        """No loop runs any more: writers go ahead at once."""
        self.until_ns = None
        self._notify()

    def _notify(self) -> None:
        with self._window:
            self._generation += 1
            self._window.notify_all()

    def wait(self) -> None:
        """Block the calling writer until at least ``budget_ns`` of quiet remain."""
        deadline = time.monotonic() + MAX_WAIT_S
        while True:
            until = self.until_ns
            if until is None or until - time.perf_counter_ns() >= self.budget_ns:
                return
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self.forced += 1
                return
            with self._window:  # until the loop's next window (a missed one: the one after)
                self._waiting += 1
                try:
                    generation = self._generation
                    self._window.wait_for(lambda g=generation: self._generation != g,
                                          timeout=remaining)
                finally:
                    self._waiting -= 1
