"""Tests of hil.host.delays: matching echoed sequence numbers, ages, losses, summary shape."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hil.host.delays import DELAY_UNITS, DelayStats
from hil.link.contract import Check

T = 1_000_000  # [ns]


def _lockstep(stats: DelayStats, n: int, rtt_ns: int, *, skip=()) -> None:
    """Ideal exchange: command k at k*T, its feedback rtt later, used at k+1 (age 1)."""
    last_j = -1
    for k in range(n):
        t = k * T
        stats.on_send(k, t)
        if k > 0 and (k - 1) not in skip:
            stats.on_check(Check.OK)
            j = stats.on_feedback((k - 1) % 256, (k - 1) * T + rtt_ns, k)
            assert j == k - 1
            last_j = j
        stats.on_exchange(k, lateness_ns=1_000 + k % 7, compute_ns=200_000, age=k - last_j)


def test_lockstep_summary_exact():
    stats = DelayStats(3000, T)  # wraps the 8-bit seq 11 times
    _lockstep(stats, 3000, 300_000)
    s = stats.summary()
    assert s["rtt_us"] == {"p50": 300.0, "p99": 300.0, "max": 300.0}
    assert s["feedback_age_periods"]["p50"] == 1.0
    assert s["compute_us"] == {"p50": 200.0, "p99": 200.0, "max": 200.0}
    assert s["lateness_us"]["max"] == pytest.approx(1.006)
    assert s["exchanges"] == 3000 and s["answered"] == 2999
    assert s["unanswered"] == 0 and s["late"] == 0 and s["deadline_misses"] == 0
    assert s["checks"] == {"ok": 2999}
    json.dumps(s)  # JSON-ready


def test_lost_and_age():
    stats = DelayStats(100, T)
    _lockstep(stats, 100, 100_000, skip={10, 11, 50})
    s = stats.summary()
    assert s["unanswered"] == 3
    assert s["feedback_age_periods"]["max"] == 3.0  # at k=12 the newest feedback echoes 9
    assert stats.age[12] == 3 and stats.age[13] == 1


def test_late_duplicate_unmatched():
    stats = DelayStats(10, T)
    for k in range(5):
        stats.on_send(k, k * T)
    assert stats.on_feedback(1, 4 * T, k_now=4) == 1  # answers 1, needed at 2: late
    assert stats.late == 1
    assert stats.on_feedback(1, 4 * T, k_now=4) == -1 and stats.duplicates == 1
    assert stats.on_feedback(200, 4 * T, k_now=4) == -1  # unwraps to a negative k
    assert stats.unmatched == 1


def test_deadline_misses_and_rejections():
    stats = DelayStats(4, T)
    stats.on_exchange(0, lateness_ns=T + 1, compute_ns=1, age=-1)
    stats.on_exchange(1, lateness_ns=T, compute_ns=1, age=-1)  # exactly one period: not a miss
    for check in (Check.BAD_CRC, Check.BAD_CRC, Check.SKIPPED_COUNTER, Check.NAN_CODED):
        stats.on_check(check)
    s = stats.summary()
    assert s["deadline_misses"] == 1
    assert s["rejected"] == 3 and s["skipped_counter"] == 1
    assert s["checks"] == {"bad_crc": 2, "skipped_counter": 1, "nan_coded": 1}
    assert s["feedback_age_periods"] == {"p50": None, "max": None}
    assert s["rtt_us"] == {"p50": None, "p99": None, "max": None}


def test_overflow_counted_not_stored():
    stats = DelayStats(2, T)
    for k in range(4):
        stats.on_send(k, k)
        stats.on_exchange(k, lateness_ns=0, compute_ns=0, age=1)
    assert stats.overflow == 2 and stats.summary()["exchanges"] == 4
    assert stats.series.shape == (2, len(DELAY_UNITS))


def test_series_is_the_one_store_of_the_figures():
    stats = DelayStats(50, T)
    _lockstep(stats, 20, 250_000)
    assert list(DELAY_UNITS) == ["rtt_us", "feedback_age", "compute_us", "lateness_us"]
    assert np.isnan(stats.rtt_us[19]) and (stats.rtt_us[:19] == 250.0).all()
    assert (stats.series[:20, 2] == 200.0).all()  # compute 200_000 ns
    assert stats.summary()["rtt_us"]["p50"] == 250.0


def test_validation():
    with pytest.raises(ValueError, match="period_ns"):
        DelayStats(1, 0)
    with pytest.raises(ValueError, match="n_exchanges"):
        DelayStats(-1, T)
