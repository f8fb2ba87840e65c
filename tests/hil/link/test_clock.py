"""Tests of hil.link.clock: tick counting, absolute deadlines, scheduling fallback.

No timing asserts (speed is measured in bench/).
"""

from __future__ import annotations

import os
import time

import pytest

from hil.link.clock import RealtimeClock

PERIOD_NS = 1_000_000


def test_fast_mode_counts_ticks_and_time_from_counter():
    with RealtimeClock(PERIOD_NS, pacing="fast") as clock:
        assert clock.sched == "fast"
        t0 = time.perf_counter_ns()
        ks = [clock.wait() for _ in range(10_000)]
        elapsed = time.perf_counter_ns() - t0
    assert ks == list(range(10_000))
    assert clock.k == 10_000
    assert clock.t == 9_999 * 1e-3 == clock.time_of(9_999)
    assert clock.lateness_ns == 0 and clock.misses == 0
    assert clock.due_ns == clock.t0_ns + 10_000 * PERIOD_NS  # integer deadlines, no drift
    assert elapsed < 10_000 * PERIOD_NS  # fast never sleeps (10 s of ticks)


@pytest.mark.timeout(30)
@pytest.mark.parametrize("realtime", [True, False])
def test_short_realtime_run(realtime):
    policy_before = os.sched_getscheduler(0)
    n = 200
    released = []
    with RealtimeClock(PERIOD_NS, realtime=realtime) as clock:
        for _ in range(n):
            k = clock.wait()
            released.append((k, time.perf_counter_ns(), clock.lateness_ns))
    if realtime:
        assert clock.sched.startswith(("SCHED_FIFO:", "SCHED_OTHER (SCHED_FIFO refused"))
    else:
        assert clock.sched == "SCHED_OTHER"
    assert os.sched_getscheduler(0) == policy_before  # restored
    assert [k for k, _, _ in released] == list(range(n))
    for k, t_ns, late in released:
        due = clock.t0_ns + k * PERIOD_NS
        assert t_ns >= due  # never released before its deadline
        assert late <= t_ns - due  # the lateness recorded at release, measured before t_ns
    times = [t for _, t, _ in released]
    assert times == sorted(times)
    assert clock.max_lateness_ns == max(late for _, _, late in released)
    assert clock.misses == sum(late > PERIOD_NS for _, _, late in released)
    lat = sorted(late for _, _, late in released)
    print(f"{clock.sched}: lateness p50 {lat[n // 2] / 1e3:.1f} us, "
          f"p99 {lat[int(n * 0.99)] / 1e3:.1f} us, max {lat[-1] / 1e3:.1f} us, "
          f"misses {clock.misses}")


@pytest.mark.timeout(30)
def test_the_poll_runs_in_the_spin_window_only():
    """``poll`` is called while spinning, inside the window before each deadline (a tick that
    is late has none), never in fast pacing; the ticks are released as without it."""
    calls: list[int] = []
    polled = 0
    with RealtimeClock(PERIOD_NS, realtime=False) as clock:
        clock.start()
        for i in range(50):
            due = clock.due_ns
            calls.clear()
            k = clock.wait(lambda: calls.append(time.perf_counter_ns()))
            released = time.perf_counter_ns()
            assert k == i and released >= due  # order, not speed: never before the deadline
            assert all(t >= due - clock.spin_ns for t in calls)
            polled += len(calls)
    assert polled > 0
    calls.clear()
    with RealtimeClock(PERIOD_NS, pacing="fast") as fast:
        fast.wait(lambda: calls.append(0))
    assert calls == []


@pytest.mark.timeout(30)
def test_late_ticks_fire_immediately_and_count_misses():
    with RealtimeClock(PERIOD_NS, realtime=False) as clock:
        clock.wait()
        time.sleep(0.0035)  # overrun: ticks 1..3 are now > 1 period late... tick 1 surely
        k = clock.wait()
        assert k == 1 and clock.lateness_ns > PERIOD_NS
        assert clock.misses >= 1
        clock.wait()  # schedule stays absolute: catches up without skipping k
        assert clock.k == 3


def test_validation_lists_every_problem():
    with pytest.raises(ValueError) as info:
        RealtimeClock(0.001, pacing="warp", spin_ns=-1, priority=0)  # type: ignore[arg-type]
    text = str(info.value)
    for fragment in ("period_ns", "pacing", "spin_ns", "priority"):
        assert fragment in text


def test_spin_capped_at_a_tenth_of_the_period():
    clock = RealtimeClock(100_000, spin_ns=1_000_000)
    assert clock.spin_ns == 10_000
    assert RealtimeClock(1_000_000).spin_ns == 100_000  # 1 kHz: the default window
    assert RealtimeClock(200_000).spin_ns == 20_000  # 5 kHz
    clock.close()
    clock.close()  # idempotent


def test_start_at_given_t0():
    clock = RealtimeClock(PERIOD_NS, pacing="fast").start(t0_ns=123)
    assert clock.t0_ns == 123 and clock.due_ns == 123
    clock.wait()
    assert clock.due_ns == 123 + PERIOD_NS
    clock.close()
