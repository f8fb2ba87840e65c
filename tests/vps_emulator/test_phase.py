"""The free-mode phase lock (vps_emulator.phase) on synthetic arrival streams: it pulls a bad
start phase to the target lead, ignores stalls and bursts, and wraps across the period."""

from __future__ import annotations

import time

import numpy as np
import pytest

from hil.link.clock import RealtimeClock
from vps_emulator.phase import COMMAND_LEAD, DEAD_BAND, PhaseLock, arrival_ns

PERIOD = 1_000_000  # 1 kHz [ns]


def _run_lock(first_arrival_offset_ns: int, *, n: int = 3000, outliers: float = 0.0,
              seed: int = 0) -> tuple[PhaseLock, np.ndarray]:
    """Host commands land at k P + 130 us (+ 20 us jitter, a fraction ``outliers`` anywhere);
    the bench starts from a first command landing ``first_arrival_offset_ns`` late and ticks
    on its own schedule. Returns the lock and each consumed command's lead [ns]."""
    rng = np.random.default_rng(seed)
    arrivals = np.arange(n) * PERIOD + 130_000 + rng.normal(0, 20_000, n).astype(np.int64)
    wild = rng.random(n) < outliers
    arrivals[wild] += rng.integers(0, 3 * PERIOD, wild.sum())
    arrivals.sort()
    lock = PhaseLock(PERIOD)
    due = lock.first_tick(int(arrivals[0]) + first_arrival_offset_ns)
    leads = []
    i = 1
    while i < n:
        while i < n and arrivals[i] <= due:
            lock.observe(due, int(arrivals[i]))
            leads.append(due - int(arrivals[i]))
            i += 1
        due += PERIOD + lock.correction()
    return lock, np.array(leads)


@pytest.mark.parametrize("late_us", [0, 300, 464, 700, -200])
def test_a_bad_start_phase_is_pulled_to_the_target_lead(late_us: int) -> None:
    lock, leads = _run_lock(late_us * 1000)
    settled = leads[-1000:]
    target = COMMAND_LEAD * PERIOD
    assert abs(np.median(settled) - target) <= DEAD_BAND * PERIOD + 5_000
    # every settled command is in well before the tick that uses it
    assert settled.min() > 0.2 * PERIOD
    if abs(late_us) * 1000 > DEAD_BAND * PERIOD:
        assert lock.corrections >= 1


def test_stalls_and_bursts_do_not_move_a_locked_phase() -> None:
    lock, noisy = _run_lock(0, outliers=0.1, seed=1)
    target = COMMAND_LEAD * PERIOD
    assert abs(np.median(noisy[-1000:]) - target) <= DEAD_BAND * PERIOD + 5_000
    assert lock.corrections <= 2


def test_the_error_wraps_across_the_period() -> None:
    lock = PhaseLock(PERIOD)
    for _ in range(16):  # the commands land 0.1 P *after* the tick: lead -0.1 P = 0.9 P
        lock.observe(10 * PERIOD, 10 * PERIOD + PERIOD // 10)
    shift = lock.correction()
    assert shift == pytest.approx((COMMAND_LEAD + 0.1) * PERIOD)  # tick 0.5 P later


def test_the_first_window_is_short_and_a_burst_cannot_overflow_it() -> None:
    lock = PhaseLock(PERIOD)
    for _ in range(300):  # a catch-up burst larger than any window
        lock.observe(PERIOD, PERIOD - 100_000)
    assert lock.correction() == round((COMMAND_LEAD - 0.1) * PERIOD)
    assert lock.summary()["corrections"] == 1


def test_lead_fraction_out_of_range_is_refused() -> None:
    with pytest.raises(ValueError, match="lead_fraction"):
        PhaseLock(PERIOD, lead_fraction=1.0)


def test_arrival_uses_the_receive_timestamp_when_it_can_be_one() -> None:
    before = time.perf_counter_ns()
    stamped = arrival_ns(time.time() - 0.002)  # received 2 ms ago, read now
    assert before - 2_500_000 < stamped < before - 1_500_000
    for bogus in (0.0, time.time() + 10.0):  # no stamp / a sender's clock: the read time
        assert arrival_ns(bogus) >= before


def test_clock_shift_moves_the_schedule_not_the_tick_count() -> None:
    clock = RealtimeClock(PERIOD, pacing="fast").start(0)
    clock.wait()
    due = clock.due_ns
    clock.shift(250_000)
    assert clock.due_ns == due + 250_000 and clock.t0_ns == 250_000 and clock.k == 1
    clock.close()


def test_at_high_rates_the_lead_leaves_room_for_the_reply() -> None:
    from vps_emulator.phase import EXCHANGE_RESERVE_NS, target_lead_ns

    assert PhaseLock(PERIOD).lead_ns == COMMAND_LEAD * PERIOD  # 1 kHz: a fraction of the period
    for period in (500_000, 250_000, 200_000):  # 2, 4, 5 kHz
        lead = PhaseLock(period).lead_ns
        assert lead == target_lead_ns(period) and lead + EXCHANGE_RESERVE_NS < period
    assert PhaseLock(100_000).lead_ns == 10_000  # 10 kHz: a tenth, the least
