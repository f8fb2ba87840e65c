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


def test_a_busy_loop_holds_the_writer_until_its_wait_begins() -> None:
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


def test_sleep_without_a_loop_is_a_timed_wait_that_stop_ends() -> None:
    gate, stop = QuietWindow(), threading.Event()
    assert gate.sleep(0.0, stop) is False  # interval over, no loop: back at once
    stop.set()
    assert gate.sleep(30.0, stop) is True  # stop set: never sleeps the 30 s


def test_sleep_ends_in_a_window_after_the_interval_not_on_its_timer(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(quiet_module, "MAX_WAIT_S", 30.0)
    gate, stop = QuietWindow(budget_ns=300_000), threading.Event()
    gate.busy()
    woke = threading.Event()
    thread = threading.Thread(target=lambda: (gate.sleep(0.01, stop), woke.set()))
    thread.start()
    # the loop works through the interval and beyond: the sleeper stays asleep
    assert not woke.wait(0.1)
    gate.quiet_until(time.perf_counter_ns() + 100_000)  # a window too short for the budget
    assert not woke.wait(0.05)
    gate.quiet_until(time.perf_counter_ns() + 50_000_000)  # a window that fits
    assert woke.wait(1.0)
    thread.join()
    assert gate.forced == 0


def test_windows_before_the_wake_time_do_not_notify(monkeypatch: pytest.MonkeyPatch) -> None:
    gate, stop = QuietWindow(), threading.Event()
    gate.busy()
    notified: list[int] = []
    original = gate._notify
    monkeypatch.setattr(gate, "_notify", lambda: (notified.append(1), original()))
    thread = threading.Thread(target=gate.sleep, args=(30.0, stop))
    thread.start()
    for _ in range(200):  # the sleeper has registered its wake time
        if gate._waiting:
            break
        time.sleep(0.005)
    assert gate._waiting == 1
    gate.quiet_until(time.perf_counter_ns() + 50_000_000)  # 30 s before its wake time
    assert notified == []  # no lock, no futex for a sleeper that is not due
    stop.set()
    gate.release()  # the loop ends: the sleeper wakes, sees stop
    thread.join(2.0)
    assert not thread.is_alive() and notified == [1]
