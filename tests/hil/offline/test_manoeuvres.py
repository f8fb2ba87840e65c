"""The study's manoeuvre (``--scenario``) and its per-manoeuvre brake-torque table."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

import hil.offline.simulate
from hil.cli import main
from hil.offline.manoeuvres import PERFECT_STATIC, manoeuvre_table, perfect_static_torques
from hil.offline.report import write_report
from hil.offline.study import StudyConfig, run_study
from models.brake import FRONT_BRAKE, REAR_BRAKE, steady_state_torque
from models.scenario import parse_scenario_csv
from tests.hil.offline.test_study import _calls, fake_slots, make_fake_simulate

#: front and rear forces differ, so a table that used one force for both brakes would fail
CSV = "t,thr,F_br_front,F_br_rear\n0,0.3,0,0\n0.5,0,30,10\n1.5,0,30,10\n2,0,0,0\n"


@pytest.fixture
def fake(monkeypatch, tmp_path):
    log = tmp_path / "calls.log"
    monkeypatch.setattr(hil.offline.simulate, "simulate", make_fake_simulate(log))
    return log


def test_perfect_static_uses_each_brakes_force() -> None:
    sc = parse_scenario_csv(CSV, "two.csv")
    t = np.array([0.0, 0.25, 1.0, 1.9])
    w = np.array([30.0, 20.0, 10.0, 0.5])
    front, rear = perfect_static_torques(t, w, 0.5 * w, sc)
    forces = sc.inputs(t)
    assert front[0] == 0.0 and rear[0] == 0.0  # released brake: exactly 0 N m
    for k in range(t.size):
        assert front[k] == steady_state_torque(FRONT_BRAKE, forces[k, 1], w[k])
        assert rear[k] == steady_state_torque(REAR_BRAKE, forces[k, 2], 0.5 * w[k])
    assert front[2] != steady_state_torque(FRONT_BRAKE, forces[2, 2], w[2])


def test_study_on_a_manoeuvre_tags_runs_and_reports_the_table(fake, tmp_path) -> None:
    sc = parse_scenario_csv(CSV, "two.csv")
    cfg = StudyConfig(prototypes=2, configs=("fom", "pce"), out=tmp_path / "s", jobs=1,
                      duration=2.0, scenario=sc)
    result = run_study(cfg, build_slots=fake_slots)
    assert result.complete and len(_calls(fake)) == 4
    with h5py.File(tmp_path / "s" / "runs" / "p00-pce.h5") as f:
        assert f.attrs["scenario"] == "two.csv" and len(f.attrs["scenario_hash"]) == 16
    table = manoeuvre_table(result)
    assert table["scenario"] == "two.csv"
    assert list(table["nrmse_pct"]) == [PERFECT_STATIC, "pce"]
    for row in table["nrmse_pct"].values():
        assert all(np.isfinite(row[b]) and row[b] > 0.0 for b in ("front", "rear"))
    assert table["nrmse_pct"]["pce"]["front"] == result.nrmse_pct["pce"]["tau_fw"]["mean"]
    paths = write_report(result, tmp_path / "s")
    report = json.loads(paths["json"].read_text())
    assert report["manoeuvre"]["scenario"] == "two.csv"
    md = paths["markdown"].read_text()
    assert "## Brake torques on the manoeuvre `two.csv`" in md and "--scenario two.csv" in md
    # the same runs are not reused for another manoeuvre (nor the paper scenario)
    run_study(StudyConfig(prototypes=2, configs=("fom", "pce"), out=tmp_path / "s", jobs=1,
                          duration=2.0), build_slots=fake_slots)
    assert len(_calls(fake)) == 8
    run_study(cfg, build_slots=fake_slots)
    assert len(_calls(fake)) == 12


def test_cli_study_scenario_errors_exit_2(tmp_path, capsys) -> None:
    rc = main(["study", "--scenario", "no-such", "--out", str(tmp_path / "s"), "--quiet"])
    assert rc == 2 and "--scenario" in capsys.readouterr().err
    rc = main(["study", "--scenario", "creep-stop", "--duration", "30", "--out",
               str(tmp_path / "s"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "--duration" in err and "(0, 25]" in err
