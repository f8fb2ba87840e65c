"""ROMs of any black box through `hil rom build --fmu/--python`: designs, dead zones, accuracy."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from hil.cli import main
from hil.offline.blackbox import dead_zone_from_data
from hil.offline.blackbox_design import (
    BlackBox,
    InputBox,
    SettleCriterion,
    parse_inputs,
    settle,
    static_design,
)
from hil.substructures.python_model import PythonSubstructure
from tests.hil.substructures.conftest import fmu_dir, lag_fmu, lag_map  # noqa: F401  (fixtures)

pytestmark = pytest.mark.pythonfmu_inprocess


class PyLag:
    """The lag model of tests/hil/substructures/conftest.py as a Python stepping class."""

    def __init__(self) -> None:
        self.y = 0.0

    def reset(self) -> None:
        self.y = 0.0

    def step(self, t: float, h: float, inputs: dict[str, float]) -> dict[str, float]:
        target = float(lag_map(np.array(inputs["u"]), np.array(inputs["v"])))
        self.y = target + (self.y - target) * math.exp(-h / 0.05)
        return {"y": self.y}


def _build(capsys, *argv: str) -> dict:
    assert main(["rom", "build", *argv, "--json", "--quiet", "--jobs", "1"]) == 0
    return json.loads(capsys.readouterr().out)


def test_dead_zone_is_read_from_the_data():
    rng = np.random.default_rng(0)
    X = rng.uniform([0.0, 0.0], [10.0, 5.0], size=(300, 2))
    y = np.where(X[:, 1] <= 1.0, 0.0, X[:, 0] * (X[:, 1] - 1.0))
    dz = dead_zone_from_data(X, y)
    assert dz.floor == 0.0 and dz.input_index == 1
    below = X[:, 1][X[:, 1] <= 1.0].max()
    above = X[:, 1][X[:, 1] > 1.0].min()
    assert below < dz.cutoff < above and dz.points == int(np.sum(X[:, 1] <= 1.0))
    smooth = dead_zone_from_data(X, 1.0 + X[:, 0])
    assert smooth.floor is None and smooth.cutoff is None
    floored = dead_zone_from_data(X, np.maximum(2.0, X[:, 0]))  # a floor, but not at zero
    assert floored.floor == 2.0 and floored.cutoff is None


def test_settle_waits_out_a_dead_time_shorter_than_the_span():
    crit = SettleCriterion(step_s=1e-3, span_s=0.5)
    with PythonSubstructure(f"{__name__}:PyLag", ["u", "v"], ["y"]) as sub:
        y, took = settle(sub, np.array([4.0, 0.5]), crit)
    assert y[0] == pytest.approx(float(lag_map(np.array(4.0), np.array(0.5))), rel=2e-9)
    assert 0.5 <= took < 3.0
    with pytest.raises(Exception, match=r"not settled within 0\.6 s"), \
            PythonSubstructure(f"{__name__}:PyLag", ["u", "v"], ["y"]) as sub:
        settle(sub, np.array([4.0, 0.5]), SettleCriterion(step_s=1e-3, span_s=0.5,
                                                          max_time_s=0.6))


def test_an_fmu_we_did_not_write_gets_a_pce_within_one_percent(lag_fmu, tmp_path,  # noqa: F811
                                                               capsys):
    summary = _build(capsys, "--fmu", str(lag_fmu), "--input", "u=0:6", "--input", "v=0:1",
                     "--output", "y", "--method", "pce", "--points", "80", "--step-s", "1e-3",
                     "--out", str(tmp_path))
    rom = summary["roms"][0]
    assert summary["source"]["sha256"] and summary["source"]["guid"]
    assert rom["dead_zone"]["input"] == "u" and 0.85 < rom["dead_zone"]["cutoff"] < 1.15
    assert rom["floor"] == 0.0
    from hil.substructures.artifact import load_blackbox_rom

    art = load_blackbox_rom(rom["path"])
    rng = np.random.default_rng(1000)  # independent points, the FMU's own map
    X = rng.uniform([0.0, 0.0], [6.0, 1.0], size=(400, 2))
    from models.rom.metrics import nrmse_pct

    assert nrmse_pct(lag_map(X[:, 0], X[:, 1]), art.estimator.predict(X)) < 1.0
    assert main(["rom", "sobol", rom["path"], "--json"]) == 0
    sobol = json.loads(capsys.readouterr().out)
    assert sobol["inputs"] == ["u", "v"] and sobol["sobol_total"]["u"] > sobol["sobol_total"]["v"]


@pytest.mark.slow  # the FFNN's size search: ~2 min on a shared machine
def test_ffnn_from_a_python_model(tmp_path, capsys):
    summary = _build(capsys, "--python", f"{__name__}:PyLag", "--input", "u=0:6",
                     "--input", "v=0:1", "--output", "y", "--method", "ffnn", "--points", "60",
                     "--step-s", "1e-3", "--out", str(tmp_path))
    assert summary["source"]["kind"] == "python" and summary["source"]["sha256"]
    assert summary["roms"][0]["test_nrmse_pct"] < 5.0


@pytest.mark.slow  # a 60 s dynamic design driven through the model: ~25-50 s
def test_narx_pce_from_a_python_model(tmp_path, capsys):
    summary = _build(capsys, "--python", f"{__name__}:PyLag", "--input", "u=0:6",
                     "--input", "v=0:1", "--output", "y", "--method", "narx-pce",
                     "--out", str(tmp_path))
    rom = summary["roms"][0]
    assert rom["n_train"] == 600_000 and rom["n_test"] == 100_000
    assert rom["test_nrmse_pct"] < 10.0


def test_static_design_is_cached_and_seeded(tmp_path):
    box = InputBox(("u", "v"), ((0.0, 6.0), (0.0, 1.0)))
    model = BlackBox("python", f"{__name__}:PyLag")
    crit = SettleCriterion(step_s=1e-3, span_s=0.2)
    a = static_design(model, box, ["y"], n=6, seed=3, criterion=crit, cache_dir=tmp_path,
                      jobs=1, progress=False)
    b = static_design(model, box, ["y"], n=6, seed=3, criterion=crit, cache_dir=tmp_path,
                      jobs=1, progress=False)
    assert np.array_equal(a.X, b.X) and np.array_equal(a.Y, b.Y) and a.hash == b.hash
    assert len(list(tmp_path.glob("bb-static-*.npz"))) == 1


@pytest.mark.parametrize(("argv", "message"), [
    (["--input", "u=0"], "--input: expected NAME=LO:HI"),
    (["--input", "u=3:1"], "--input: u: expected LO < HI"),
    (["--input", "u=0:1"], "--output: expected at least one --output"),
    (["--input", "u=0:1", "--output", "y", "--brake", "front"], "--brake: --brake builds"),
])
def test_bad_options_exit_2_naming_the_option(argv, message, capsys):
    code = main(["rom", "build", "--python", f"{__name__}:PyLag", "--method", "pce", *argv])
    assert code == 2
    assert message in capsys.readouterr().err


def test_parse_inputs_lists_every_problem():
    with pytest.raises(ValueError, match=r"expected NAME=LO:HI.*'a'.*b: expected LO < HI"):
        parse_inputs(["a", "b=2:1"])
