"""Command watchdog of the bench: no valid command for too long -> safe stop."""

from __future__ import annotations

import time


class Watchdog:
    """Wall-clock watchdog fed by every valid command.

    Parameters
    ----------
    timeout_ns : how long without a valid command is tolerated [ns].

    Attributes
    ----------
    expired_at_ns : ``perf_counter_ns`` when it expired (0 while not expired).
    """

    def __init__(self, timeout_ns: int) -> None:
        if timeout_ns <= 0:
            raise ValueError(f"watchdog timeout: expected > 0 ns, got {timeout_ns}")
        self.timeout_ns = int(timeout_ns)
        self._last_ns = time.perf_counter_ns()
        self.expired_at_ns = 0

    def feed(self, now_ns: int | None = None) -> None:
        """A valid command arrived."""
        self._last_ns = time.perf_counter_ns() if now_ns is None else now_ns

    def expired(self, now_ns: int | None = None) -> bool:
        """True once more than ``timeout_ns`` passed since the last feed."""
        now = time.perf_counter_ns() if now_ns is None else now_ns
        if now - self._last_ns > self.timeout_ns:
            if not self.expired_at_ns:
                self.expired_at_ns = now
            return True
        return False

    def silence_ns(self, now_ns: int | None = None) -> int:
        """Time since the last valid command [ns]."""
        now = time.perf_counter_ns() if now_ns is None else now_ns
        return now - self._last_ns
