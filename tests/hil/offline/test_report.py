"""The study report: tables beside the source's values, strict JSON, readable figures."""

from __future__ import annotations

import json
import sys
import types
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest

import hil.offline.simulate
from hil.offline.labels import LABELS
from hil.offline.markdown import _fmt
from hil.offline.paper import NRMSE_DEFINITION, SOURCE_COMPUTE_S, SOURCE_TABLE3, SOURCE_TABLE4
from hil.offline.report import json_safe, write_report
from hil.offline.roms import artifact_path
from hil.offline.study import StudyConfig, run_study
from tests.hil.offline.test_study import fake_slots, make_fake_simulate


@dataclass
class _Artifact:
    estimator: Any
    brake: str
    metadata: dict[str, Any] = field(default_factory=dict)


@pytest.fixture
def study(monkeypatch, tmp_path):
    monkeypatch.setattr(hil.offline.simulate, "simulate", make_fake_simulate(tmp_path / "log"))
    cfg = StudyConfig(prototypes=3, configs=("fom", "pce", "ffnn", "mixed"),
                      out=tmp_path / "study", jobs=1, duration=30.0,
                      roms_dir=tmp_path / "roms")
    return run_study(cfg, build_slots=fake_slots)


def _strict(path) -> dict[str, Any]:
    def no_constants(name: str) -> None:
        raise ValueError(f"non-standard JSON constant {name}")

    return json.loads(path.read_text(), parse_constant=no_constants)


def test_report_tables_json_and_figures(study) -> None:
    out = study.config.out
    paths = write_report(study, out)
    md = paths["markdown"].read_text()
    assert NRMSE_DEFINITION in md
    table3 = md[md.index("## Table 3"):md.index("## Table 4")]
    assert "| 2.75 |" in table3 and "| 6.54 |" in table3
    assert "| 1.47 |" in md[md.index("## Table 4"):]
    assert "### Table 3 read both ways" in table3 and "Variant shown above" in table3
    # Table 4 as the source defines it (NRMSE of the mean histories) and as the mean of runs
    table4 = md[md.index("## Table 4"):md.index("## Timing")]
    assert "### Table 4 read both ways" in table4 and "The source's Table 4 is the NRMSE of the " \
        "mean histories" in table4
    variants = _strict(paths["json"])["nrmse_variants"]
    for config in ("pce", "ffnn"):
        reading = variants[config]["v"]["of_mean_histories"]["whole"]
        assert f"| {LABELS[config]} | v | " in table4 and f" | {_fmt(reading)} | " in table4
    # the source constants reach the report as they are
    report_source = _strict(paths["json"])["source"]
    assert report_source["table3"] == SOURCE_TABLE3 and report_source["table4"] == SOURCE_TABLE4
    assert report_source["compute_s"] == SOURCE_COMPUTE_S
    timing = md[md.index("## Timing"):]
    assert "| FOM (efficient) | 12 | 0.4 | 1 | 42 | 0.933 | 1 |" in timing
    assert "executor=local, jobs=1" in timing
    report = _strict(paths["json"])
    for key in ("prototypes", "complete", "nrmse_pct", "timing", "versions", "machine",
                "seeds", "source", "run_list", "figures"):
        assert key in report
    assert report["machine"]["cpu_count"] >= 1 and "numpy" in report["versions"]
    assert report["nrmse_pct"]["ffnn"]["v"]["mean"] > 0
    for name in ("fom_histories", "brake_torques", "speeds", "torques_v"):
        assert (out / report["figures"][name]).read_bytes()[:4] == b"\x89PNG"
    assert report["figures"]["sobol"] is None and report["figures"]["rom_surfaces"] is None
    # the reproducibility section names the revision and the command with every shaping option
    repro = md[md.index("## Reproducibility"):]
    assert f"- git revision: {report['git_revision']}" in repro and report["git_revision"]
    assert "--executor local" in repro and "--duration" in repro
    assert "--jobs 1" in repro  # the study fixture runs with jobs=1


def test_rom_figures_from_artifacts(study, monkeypatch) -> None:
    from models.rom.pce import PolynomialChaos

    rng = np.random.default_rng(1)
    X = rng.uniform([0.0, 0.0], [50.0, 51.3], size=(60, 2))
    y = 0.3 * X[:, 0] * (1.0 + 0.01 * X[:, 1])
    pce = PolynomialChaos([[0.0, 50.0], [0.0, 51.3]], degree=2).fit(X, y)
    roms = study.config.roms_dir
    for brake in ("front", "rear"):
        path = artifact_path(roms, brake, "pce")
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"")
    (roms / "designs").mkdir()
    np.savez(roms / "designs" / "d0.npz", X=X, y=y)
    store = types.ModuleType("models.rom.store")
    store.load_rom = lambda path: _Artifact(pce, "front" if "front" in str(path) else "rear",
                                            {"input_names": ["F_br", "omega"],
                                             "design_hash": "d0" if "front" in str(path) else
                                             "missing"})
    monkeypatch.setitem(sys.modules, "models.rom.store", store)
    report = _strict(write_report(study, study.config.out)["json"])
    assert report["figures"]["sobol"] == "figures/sobol.png"
    assert report["figures"]["rom_surfaces"] == "figures/rom_surfaces.png"
    first = report["sobol"]["front"]["first"]
    np.testing.assert_allclose(first, pce.sobol_first_)
    notes = " ".join(report["notes"])
    assert "front-ffnn" in notes and "rear pce: design points not shown" in notes
    assert "front pce: design points" not in notes


def test_report_names_and_draws_narx_configurations(monkeypatch, tmp_path) -> None:
    """A study of the dynamic ROMs: every table, legend and caption has their names."""
    monkeypatch.setattr(hil.offline.simulate, "simulate", make_fake_simulate(tmp_path / "log"))
    cfg = StudyConfig(prototypes=2, configs=("fom", "narx-pce", "narx-ffnn", "narx-mixed"),
                      out=tmp_path / "study", jobs=1, duration=30.0, roms_dir=tmp_path / "roms")
    study = run_study(cfg, build_slots=fake_slots)
    paths = write_report(study, cfg.out)
    md = paths["markdown"].read_text()
    table3 = md[md.index("## Table 3"):md.index("## Table 4")]
    for label in ("NARX-PCE", "NARX-FFNN", "NARX mixed"):
        assert f"FOM-{label} ours" in table3
        assert label in md[:md.index("## Table 3")]
    report = _strict(paths["json"])
    assert (cfg.out / report["figures"]["brake_torques"]).read_bytes()[:4] == b"\x89PNG"


def test_every_configuration_has_a_label_and_a_style() -> None:
    from hil.offline.labels import LABELS, STYLES
    from models.rom.configs import BRAKE_CONFIGS

    assert set(BRAKE_CONFIGS) <= set(LABELS) and set(BRAKE_CONFIGS) <= set(STYLES)
    assert len(set(LABELS.values())) == len(LABELS)


def test_json_safe() -> None:
    assert json_safe({"a": float("nan"), "b": [np.float64(1.5), float("inf")],
                      "c": np.int64(2)}) == {"a": None, "b": [1.5, None], "c": 2}


def test_convergence_figure_reads_the_convergence_json(tmp_path) -> None:
    import json as _json

    from hil.offline.figures import figure_convergence
    from hil.offline.roms import convergence_path

    assert figure_convergence(tmp_path, tmp_path / "c.png")[0] is None  # nothing yet: a note
    recs = [{"points": n, "seed": s, "test_nrmse_pct": 2.0 / n ** 0.5 + 0.01 * s}
            for n in (50, 100) for s in (0, 1)]
    doc = {"brake": "front", "method": "pce", "test_points": 200, "records": recs,
           "median_test_nrmse_pct": {"50": 0.29, "100": 0.21}}
    path = convergence_path(tmp_path, "front", "pce")
    path.parent.mkdir(parents=True)
    path.write_text(_json.dumps(doc))
    png, notes = figure_convergence(tmp_path, tmp_path / "c.png")
    assert png is not None and png.stat().st_size > 1000 and notes == []


def test_the_report_names_its_runs_relative_to_itself(study) -> None:
    """A report copied elsewhere still finds its runs, and names no path of the machine."""
    out = study.config.out
    text = write_report(study, out)["json"].read_text()
    assert str(out) not in text and str(out.resolve()) not in text
    for run in _strict(out / "report.json")["run_list"]:
        assert not run["path"].startswith("/") and (out / run["path"]).exists()
