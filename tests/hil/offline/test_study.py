"""`hil study`: end to end on the real model, resumability, failures, and option checks."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import h5py
import numpy as np
import pytest

import hil.offline.simulate
import hil.offline.study
from hil.cli import main
from hil.host.recording.hdf5 import Hdf5Recorder
from hil.host.signals import SIGNAL_UNITS, TABLE3_SIGNALS, TABLE4_SIGNALS
from hil.link.errors import ConfigError
from hil.offline.simulate import SimulationResult
from hil.offline.study import StudyConfig, parse_configs, run_study, stored_run

EPS = {"fom": 0.0, "pce": 0.02, "ffnn": 0.01, "mixed": 0.015}


def _trapezoid(t: np.ndarray, a: float, b: float, c: float, d: float, h: float) -> np.ndarray:
    return h * np.clip(np.minimum((t - a) / (b - a), (d - t) / (d - c)), 0.0, 1.0)


def fake_signals(prototype: Any, brakes: str, duration: float, period: float
                 ) -> dict[str, np.ndarray]:
    """Scenario-shaped synthetic signals; ROM configs deviate by a known factor."""
    t = np.arange(round(duration / period) + 1) * period
    eps = EPS[brakes]
    thr = _trapezoid(t, 5, 9, 13, 17, 0.5)
    force = _trapezoid(t, 20, 25, 32, 37, 50.0)
    v = np.maximum(np.cumsum(thr * 2.0 * 300.0 / prototype.M - force * 0.012 * (1 + eps))
                   * period, 0.0) + 0.1 * t * (1 + eps)
    return {"t": t, "v": v, "x": np.cumsum(v) * period, "w_en": 167.55 + 30 * thr + t * eps,
            "w_vd": v / 0.3, "w_rw": v / 0.3, "w_fw": v / 0.29, "tau_en": 20 * thr + t,
            "tau_vd": 15 * thr + t * (1 + eps), "tau_rw": (0.3 * force + t) * (1 + eps),
            "tau_fw": (0.35 * force + t) * (1 + 2 * eps), "thr": thr, "F_br": force}


def make_fake_simulate(log: Path, *, fail: set[tuple[str, str]] = frozenset(),
                       shift_t: set[str] = frozenset()):
    """A stand-in for hil.offline.simulate.simulate that logs each call to ``log`` (works in forked
    workers) and records like the real one: attributes, then ``complete`` at the end."""

    def fake_simulate(prototype, brakes, *, duration=45.0, exchange_period=1e-3, roms_dir=None,
                      slots=None, out=None, progress=False, attrs=None,
                      scenario=None) -> SimulationResult:
        with open(log, "a", encoding="utf-8") as f:
            f.write(f"{Path(out).name}\n")
        sig = fake_signals(prototype, brakes, duration, exchange_period)
        if brakes in shift_t:
            sig["t"] = sig["t"] + 0.5 * exchange_period
        block = np.column_stack([sig[s] for s in SIGNAL_UNITS])
        rec = Hdf5Recorder(out, SIGNAL_UNITS, {
            "brakes": brakes, "prototype": prototype.to_json(), "duration_s": duration,
            "exchange_period_s": exchange_period, **(attrs or {})})
        rec.append(block[: block.shape[0] // 2])
        if (Path(out).name.split("-")[0], brakes) in fail:
            rec.close(complete=False, reason="fault: test")
            raise FloatingPointError("non-finite state (test)")
        rec.append(block[block.shape[0] // 2:])
        compute_s = {"fom": 0.4, "pce": 0.1}.get(brakes, 0.2) * duration
        rec.set_attrs(compute_s=compute_s)
        rec.close(complete=True)
        return SimulationResult(brakes=brakes, prototype=prototype, duration_s=duration,
                                exchange_period_s=exchange_period, signals=sig,
                                steps=block.shape[0] - 1, compute_s=compute_s, complete=True)

    return fake_simulate


def fake_slots(config: str):
    if config == "fom":
        return ("fom", None), ("fom", None)
    return ("rom", np.full(4, float(len(config)))), ("rom", np.full(4, 2.0))


def test_pce_slot() -> np.ndarray:
    """A small real PCE packed for the hybrid model (no experimental design needed)."""
    from models.rom.pce import PolynomialChaos

    rng = np.random.default_rng(0)
    X = rng.uniform([0.0, 0.0], [50.0, 51.3], size=(40, 2))
    y = 0.3 * X[:, 0] * np.tanh(X[:, 1] / 5.0)
    return PolynomialChaos([[0.0, 50.0], [0.0, 51.3]], degree=3).fit(X, y).to_packed()


test_pce_slot.__test__ = False  # a helper, not a test


def _calls(log: Path) -> list[str]:
    return log.read_text().split() if log.exists() else []


@pytest.fixture
def fake(monkeypatch, tmp_path) -> Path:
    log = tmp_path / "calls.log"
    monkeypatch.setattr(hil.offline.simulate, "simulate", make_fake_simulate(log))
    return log


def test_cli_study_on_the_real_model_writes_report(tmp_path, monkeypatch, capsys) -> None:
    packed = test_pce_slot()

    def slots(config, roms_dir, *, progress=True, rebuild=False):
        return (("fom", None),) * 2 if config == "fom" else (("rom", packed),) * 2

    # patched where the study looks it up (imported at the top of hil.offline.study)
    monkeypatch.setattr(hil.offline.study, "brake_slots", slots)
    out = tmp_path / "study"
    rc = main(["study", "--prototypes", "3", "--configs", "fom,pce", "--duration", "1",
               "--out", str(out), "--jobs", "1", "--roms", str(tmp_path / "roms"), "--json",
               "--quiet"])
    summary = json.loads(capsys.readouterr().out)
    assert rc == 0
    assert {"prototypes", "complete", "nrmse_pct", "timing"} <= set(summary)
    assert summary["prototypes"] == 3 and summary["complete"] is True
    assert set(summary["nrmse_pct"]) == {"pce"}
    assert set(summary["nrmse_pct"]["pce"]) == {*TABLE3_SIGNALS, *TABLE4_SIGNALS}
    for stats in summary["nrmse_pct"]["pce"].values():
        assert set(stats) == {"mean", "std", "max"}
    assert set(summary["timing"]) == {"fom", "pce"}
    for row in summary["timing"].values():
        assert set(row) == {"compute_s_median", "realtime_factor", "speedup_vs_fom"}
        assert row["compute_s_median"] > 0
    assert summary["timing"]["fom"]["speedup_vs_fom"] == 1.0
    assert sorted(p.name for p in (out / "runs").iterdir()) == [
        f"p{i:02d}-{c}.h5" for i in range(3) for c in ("fom", "pce")]
    report = json.loads((out / "report.json").read_text())
    assert report["nrmse_definition"].startswith("NRMSE = RMSE(reference, other)")
    assert report["timing_conditions"] == [{"executor": "local", "jobs": 1}]
    assert "missing ROM artifact" in " ".join(report["notes"])
    md = (out / "report.md").read_text()
    assert "## Table 3" in md and "## Table 4" in md and "## Timing" in md
    for name in ("fig4_fom_histories", "fig5_brake_torques", "fig6_speeds", "fig7_torques_v"):
        assert (out / "figures" / f"{name}.png").read_bytes()[:4] == b"\x89PNG"
    with h5py.File(out / "runs" / "p01-pce.h5") as f:
        assert f.attrs["study_executor"] == "local" and f.attrs["prototype_index"] == 1
        assert f.attrs["complete"]


def test_second_invocation_reuses_stored_runs(fake, tmp_path) -> None:
    cfg = StudyConfig(prototypes=3, configs=("fom", "pce"), out=tmp_path / "s", jobs=2,
                      duration=2.0)
    first = run_study(cfg, build_slots=fake_slots)
    assert len(_calls(fake)) == 6 and first.complete
    second = run_study(cfg, build_slots=fake_slots)
    assert len(_calls(fake)) == 6
    assert second.summary()["runs"] == {"total": 6, "reused": 6, "run": 0}
    assert second.nrmse_pct == first.nrmse_pct
    assert second.timing == first.timing
    # a changed ROM (slot contents) makes its runs stale, and only those
    run_study(cfg, build_slots=lambda c: fake_slots(c) if c == "fom" else
              (("rom", np.zeros(4)), ("rom", np.zeros(4))))
    assert sorted(_calls(fake)[6:]) == ["p00-pce.h5", "p01-pce.h5", "p02-pce.h5"]


def test_interrupted_runs_are_run_again(fake, tmp_path) -> None:
    cfg = StudyConfig(prototypes=3, configs=("fom", "pce"), out=tmp_path / "s", jobs=1,
                      duration=2.0)
    run_study(cfg, build_slots=fake_slots)
    runs = tmp_path / "s" / "runs"
    with h5py.File(runs / "p01-pce.h5", "a") as f:  # as a run killed part-way leaves it
        f.attrs["complete"] = False
    (runs / "p02-fom.h5").write_bytes((runs / "p02-fom.h5").read_bytes()[:2000])  # truncated
    result = run_study(cfg, build_slots=fake_slots)
    assert sorted(_calls(fake)[6:]) == ["p01-pce.h5", "p02-fom.h5"]
    assert result.complete


def test_stored_run_checks_attributes(fake, tmp_path) -> None:
    cfg = StudyConfig(prototypes=1, configs=("fom",), out=tmp_path / "s", duration=1.0, jobs=1)
    result = run_study(cfg, build_slots=fake_slots)
    path = result.runs[0].path
    expected = {"brakes": "fom", "prototype": json.dumps(result.prototypes[0]),
                "duration_s": 1.0, "exchange_period_s": 1e-3}
    assert stored_run(path, expected)[0] is not None
    attrs, why = stored_run(path, {**expected, "duration_s": 2.0})
    assert attrs is None and "duration_s" in why  # the attribute name, not a timing
    assert "brakes" in stored_run(path, {**expected, "brakes": "pce"})[1]
    assert stored_run(tmp_path / "none.h5", expected) == (None, "not stored")


def test_failed_run_is_reported_not_dropped(monkeypatch, tmp_path) -> None:
    log = tmp_path / "calls.log"
    monkeypatch.setattr(hil.offline.simulate, "simulate",
                        make_fake_simulate(log, fail={("p01", "pce")}))
    cfg = StudyConfig(prototypes=3, configs=("fom", "pce"), out=tmp_path / "s", jobs=2,
                      duration=2.0)
    result = run_study(cfg, build_slots=fake_slots)
    assert not result.complete and result.summary()["complete"] is False
    assert [(f["prototype"], f["config"]) for f in result.failed] == [(1, "pce")]
    assert "FloatingPointError" in result.failed[0]["reason"]
    assert result.nrmse_runs["pce"]["v"][1] is None
    assert result.counts["pce"] == 2
    # the next invocation retries exactly the failed run
    monkeypatch.setattr(hil.offline.simulate, "simulate", make_fake_simulate(log))
    assert run_study(cfg, build_slots=fake_slots).complete
    assert _calls(log)[6:] == ["p01-pce.h5"]


def test_time_grid_mismatch_is_a_failure(monkeypatch, tmp_path) -> None:
    monkeypatch.setattr(hil.offline.simulate, "simulate",
                        make_fake_simulate(tmp_path / "log", shift_t={"pce"}))
    result = run_study(StudyConfig(prototypes=2, configs=("fom", "pce"), out=tmp_path / "s",
                                   jobs=1, duration=1.0), build_slots=fake_slots)
    assert not result.complete
    assert {f["config"] for f in result.failed} == {"pce"}
    assert "time grid" in result.failed[0]["reason"]
    assert result.nrmse_pct["pce"]["v"] == {"mean": None, "std": None, "max": None}


def test_nrmse_matches_the_definition(fake, tmp_path) -> None:
    from models.parameters import PrototypeParameters
    from models.rom.metrics import nrmse_pct

    result = run_study(StudyConfig(prototypes=2, configs=("fom", "pce"), out=tmp_path / "s",
                                   jobs=1, duration=3.0), build_slots=fake_slots)
    per = []
    for proto in result.prototypes:
        p = PrototypeParameters.from_dict(proto)
        ref, oth = fake_signals(p, "fom", 3.0, 1e-3), fake_signals(p, "pce", 3.0, 1e-3)
        per.append(nrmse_pct(ref["tau_rw"], oth["tau_rw"]))
    stats = result.nrmse_pct["pce"]["tau_rw"]
    assert stats["mean"] == pytest.approx(np.mean(per), rel=1e-12)
    assert stats["std"] == pytest.approx(np.std(per, ddof=1), rel=1e-12, abs=1e-15)
    assert stats["max"] == pytest.approx(max(per), rel=1e-12)
    assert result.timing["pce"]["speedup_vs_fom"] == pytest.approx(4.0)
    assert result.timing["fom"]["realtime_factor"] == pytest.approx(0.4)


def test_parse_configs() -> None:
    assert parse_configs("pce,ffnn") == ("fom", "pce", "ffnn")
    assert parse_configs("fom,mixed") == ("fom", "mixed")
    with pytest.raises(ConfigError) as err:
        parse_configs("fom,foo,,pce,pce")
    assert err.value.field == "--configs"
    for part in ("unknown ['foo']", "repeated ['pce']", "empty name"):
        assert part in str(err.value)


@pytest.mark.parametrize(("argv", "field", "text"), [
    (["--configs", "fom,rom"], "--configs", "unknown ['rom']"),
    (["--scheduler", "tcp://127.0.0.1:8786"], "--scheduler", "only used with --executor dask"),
])
def test_bad_options_exit_2_naming_the_field(tmp_path, capsys, argv, field, text) -> None:
    rc = main(["study", "--out", str(tmp_path / "s"), "--quiet", *argv])
    err = capsys.readouterr().err
    assert rc == 2
    assert f"hil: error: {field}:" in err and text in err
    assert not list((tmp_path / "s" / "runs").glob("*.h5"))


@pytest.mark.slow  # ~40-80 s; test_via_bus_cross_check_follows_the_study_scenario is the quick one
@pytest.mark.timeout(300)
def test_via_bus_cross_check_matches_offline(tmp_path, linear_rom_slots) -> None:
    """Two prototypes re-run through hil-host --sync lockstep and a bench process."""
    from hil.offline.study import StudyConfig, cross_check_via_bus, run_study

    fom = (("fom", None), ("fom", None))
    cfg = StudyConfig(prototypes=2, seed=1, configs=("fom", "pce"), out=tmp_path, jobs=1,
                      duration=8.0)

    def slots(config: str):
        return fom if config == "fom" else linear_rom_slots

    result = run_study(cfg, build_slots=slots)
    check = cross_check_via_bus(cfg, result, n_prototypes=2, build_slots=slots)
    assert check["config"] == "pce" and check["prototypes"] == [0, 1]
    assert check["passed"], check["nrmse_pct"]
    assert 0.0 < check["max_nrmse_pct"] < 0.1  # quantisation only: small but not zero
    result.via_bus = check
    assert result.summary()["via_bus"]["passed"] is True


@pytest.mark.timeout(300)
def test_via_bus_cross_check_follows_the_study_scenario(tmp_path, linear_rom_slots) -> None:
    """A study of another scenario than the paper's is cross-checked on that scenario: the
    throttle opened at once, where the paper's scenario idles for 5 s (the bus run would
    differ)."""
    from hil.host.recording.hdf5 import read_recording
    from hil.offline.study import cross_check_via_bus, run_name
    from models.scenario import Scenario

    early_throttle = Scenario("early-throttle", np.array([0.0, 0.2, 1.0]),
                              np.array([[0.0, 0.0, 0.0], [0.4, 0.0, 0.0], [0.4, 0.0, 0.0]]))
    cfg = StudyConfig(prototypes=1, seed=1, configs=("fom", "pce"), out=tmp_path, jobs=1,
                      duration=1.0, scenario=early_throttle)

    def slots(config: str):
        return (("fom", None), ("fom", None)) if config == "fom" else linear_rom_slots

    result = run_study(cfg, build_slots=slots)
    check = cross_check_via_bus(cfg, result, n_prototypes=1, build_slots=slots)
    assert check["prototypes"] == [0]
    assert check["passed"], json.dumps(check, default=str)
    _, attrs = read_recording(tmp_path / "via_bus" / run_name(0, "pce"))
    assert attrs["scenario"] == "early-throttle"
