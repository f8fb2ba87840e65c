"""The verdict on a run: each criterion trips at its stated limit; a ROM leaving its training box
is named with its share of time and its worst excursion, in the console, the JSON summary and
the recording."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hil import cli
from hil.host.recording.hdf5 import read_recording
from hil.link.errors import ConfigError
from hil.offline.verdict import (
    INVALID,
    VALID,
    WARNINGS,
    RomInput,
    RunFacts,
    VerdictLimits,
    excursion,
    judge,
)
from tests.hil.offline._linear_roms import save_linear_roms, slots_of

#: full throttle long enough for the wheels to pass the design box (~51 rad/s), then braking
FAST_CSV = "t,thr,F_br\n0,0,0\n1,0,0\n3,1,0\n9,1,0\n10,0,0\n11,0,30\n12,0,30\n"


def _realtime(**kw):
    base = {"exchanges_planned": 1000, "exchanges_done": 1000, "deadline_misses": 0,
            "feedback_age_max": 1.0, "frames_received": 2000, "frames_lost": 0,
            "supervision_events": 0}
    return RunFacts(**{**base, **kw})


def _status(verdict, name):
    return next(c.status for c in verdict.criteria if c.name == name)


def test_a_clean_realtime_run_is_valid_and_an_offline_run_skips_realtime_criteria() -> None:
    assert judge(_realtime()).status == VALID
    offline = judge(RunFacts(exchanges_planned=10, exchanges_done=10))
    assert offline.status == VALID
    assert _status(offline, "deadline_miss_rate") == "n/a"


@pytest.mark.parametrize("facts,name,status", [
    ({"deadline_misses": 5}, "deadline_miss_rate", "ok"),          # 0.5 %: at the limit
    ({"deadline_misses": 6}, "deadline_miss_rate", "warning"),     # 0.6 % > 0.5 %
    ({"deadline_misses": 51}, "deadline_miss_rate", "invalid"),    # 5.1 % > 5 %
    ({"feedback_age_max": 3.0}, "feedback_age_max", "warning"),
    ({"frames_lost": 1}, "frames_lost", "warning"),
    ({"frames_lost": 30}, "frames_lost", "invalid"),               # 1.5 % > 1 %
    ({"supervision_events": 2}, "supervision_events", "warning"),
    ({"exchanges_done": 400, "reason": "bench lost"}, "exchanges_missing", "invalid"),
])
def test_each_criterion_trips_at_its_limit(facts, name, status) -> None:
    verdict = judge(_realtime(**facts))
    assert _status(verdict, name) == status
    assert verdict.status == {"ok": VALID, "warning": WARNINGS, "invalid": INVALID}[status]


def test_limits_are_configurable_and_refused_with_every_problem_named() -> None:
    lenient = VerdictLimits.from_mapping({"deadline_miss_rate_warn": 2.0})
    assert judge(_realtime(deadline_misses=6), lenient).status == VALID
    with pytest.raises(ConfigError) as err:
        VerdictLimits.from_mapping({"miss_rate": 1, "frames_lost_warn": -1})
    assert "verdict.miss_rate: unknown limit" in str(err.value)
    assert "verdict.frames_lost_warn: expected a number >= 0, got -1" in str(err.value)


def test_excursion_share_and_worst_value() -> None:
    t = np.arange(10) * 0.1
    values = np.array([0, 10, 52, 55, 53, 40, 30, -1, 20, 10], dtype=float)
    ex = excursion(RomInput("front", "w_fw", "rad/s", 0.0, 50.0, t, values))
    assert ex["share_pct"] == pytest.approx(40.0)       # 52, 55, 53 and -1
    assert ex["worst_value"] == 55.0 and ex["worst_excursion"] == pytest.approx(5.0)
    assert ex["excursion_pct"] == pytest.approx(10.0) and ex["worst_t"] == pytest.approx(0.3)


def test_simulate_names_a_rom_input_outside_its_box(tmp_path, monkeypatch, capsys) -> None:
    """Before the verdict, a CSV manoeuvre past the PCE's wheel-speed box showed only in the
    --json counters (rom_clamps_*)."""
    paths = save_linear_roms(tmp_path / "roms")
    monkeypatch.setattr("hil.offline.simulate.brake_slots", lambda *a, **k: slots_of(paths))
    csv = tmp_path / "fast.csv"
    csv.write_text(FAST_CSV)
    out = tmp_path / "run.h5"
    argv = ["simulate", "--brakes", "pce", "--roms", str(tmp_path / "roms"), "--scenario",
            str(csv), "--out", str(out), "--quiet"]
    assert cli.main([*argv, "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    verdict = summary["verdict"]
    assert verdict["status"] == WARNINGS
    by_name = {c["name"]: c for c in verdict["criteria"]}
    front = by_name["rom_front_w_fw_outside"]
    assert front["status"] == "warning" and front["figure"] > 0
    assert "outside the box [0, 51.31] rad/s" in front["detail"]
    assert by_name["rom_front_w_fw_excursion"]["figure"] > 0
    assert by_name["rom_front_F_br_fw_outside"]["status"] == "ok"
    assert read_recording(out)[1]["verdict"] == verdict
    assert cli.main([*argv, "--overwrite"]) == 0
    text = capsys.readouterr().out
    assert "verdict: VALID WITH WARNINGS (rom_front_w_fw_outside" in text
    assert "rom_rear_w_rw_excursion" in text
