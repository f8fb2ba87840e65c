"""bench/rate_campaign.py: what counts against a run, and which stops are false."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent.parent / "bench"))
import rate_campaign

RATE = 5000.0
WATCHDOG = {"bench_watchdog_periods": 250}  # 50 ms at 5 kHz


def _run(**kw: object) -> dict[str, object]:
    run: dict[str, object] = {"complete": True, "reason": "", "deadline_misses": 100,
                              "commands_unanswered": 200, "feedback_age_periods": {"p50": 1.0},
                              "nrmse_pct": {"v": 0.01, "tau_vd": 0.1}, "supervision": WATCHDOG,
                              "own_stall_ms": 0.0}
    run.update(kw)
    return run


def test_a_run_inside_every_limit_meets_it_and_each_miss_is_named() -> None:
    assert rate_campaign.verdict(_run(), 225_000) == []
    missed = rate_campaign.verdict(_run(deadline_misses=2000, commands_unanswered=3000,
                                        feedback_age_periods={"p50": 2.0}), 225_000)
    assert [m.split()[0] for m in missed] == ["misses", "unanswered", "age"]
    assert rate_campaign.verdict(_run(nrmse_pct={"v": 0.06, "tau_vd": 0.1}), 225_000) == [
        "NRMSE v 0.06 %"]


@pytest.mark.parametrize(("gap_ms", "own_stall"), [(0.2, False), (49.9, False), (50.0, True),
                                                   (101.3, True)])
def test_a_stop_is_the_hosts_own_stall_only_after_a_gap_of_the_watchdog(gap_ms, own_stall
                                                                        ) -> None:
    stopped = _run(complete=False, reason="bench entered safe_stop (watchdog)",
                   own_stall_ms=gap_ms)
    assert rate_campaign.stopped_by_own_stall(stopped, RATE) is own_stall
    assert rate_campaign.verdict(stopped, 225_000)[0].startswith("incomplete")
    # a complete run is never a stop, whatever its last gap
    assert not rate_campaign.stopped_by_own_stall(_run(own_stall_ms=gap_ms), RATE)
