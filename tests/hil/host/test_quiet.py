"""The loop's quiet window (hil.host.quiet): writers go ahead when no loop runs or enough quiet
is left, wait while the loop works, and are never starved beyond MAX_WAIT_S."""

from __future__ import annotations

import threading
import time

import pytest

from hil.host import quiet as quiet_module
from hil.host.quiet import QuietWindow


def test_no_loop_means_no_wait() -> None:
    gate = QuietWindow()
    gate.wait()  # until_ns is None: returns at once
    assert gate.forced == 0


def test_enough_quiet_left_goes_ahead() -> None:
    gate = QuietWindow(budget_ns=300_000)
    gate.quiet_until(time.perf_counter_ns() + 50_000_000)
    gate.wait()
    assert gate.forced == 0


def test_a_busy_loop_holds_the_writer_until_its_wait_begins(monkeypatch: pytest.MonkeyPatch
                                                              ) -> None:
    # no forced release in this test: on a loaded machine the main thread can be descheduled for
    # longer than MAX_WAIT_S, and only the loop's window may let the writer go here
    monkeypatch.setattr(quiet_module, "MAX_WAIT_S", 30.0)
    gate = QuietWindow(budget_ns=300_000)
    gate.busy()
    released = threading.Event()

    def writer() -> None:
        gate.wait()
        released.set()

    thread = threading.Thread(target=writer)
    thread.start()
    assert not released.wait(0.02)  # the loop works: the writer waits
    gate.quiet_until(time.perf_counter_ns() + 50_000_000)  # the loop waits 50 ms now
    assert released.wait(1.0)
    thread.join()
    assert gate.forced == 0


def test_too_little_quiet_is_not_enough() -> None:
    gate = QuietWindow(budget_ns=300_000)
    gate.quiet_until(time.perf_counter_ns() + 100_000)  # 0.1 ms left: below the budget
    gate.wait()  # never gets a window: goes ahead after MAX_WAIT_S, counted as forced
    assert gate.forced == 1


def test_release_frees_a_waiting_writer(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(quiet_module, "MAX_WAIT_S", 30.0)
    gate = QuietWindow()
    gate.busy()
    done = threading.Event()
    thread = threading.Thread(target=lambda: (gate.wait(), done.set()))
    thread.start()
    time.sleep(0.01)
    gate.release()
    assert done.wait(1.0)
    thread.join()
    assert gate.forced == 0
