"""`hil rom export`: ROM artifacts as C FMUs, checked against the Python evaluators."""

from __future__ import annotations

import json
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest

from hil.cli import main
from hil.offline.rom_fmu import CompilerMissingError, export_rom_fmu
from hil.substructures.fmu import FmuSubstructure
from tests.hil.substructures.conftest import needs_c_compiler

UNSEEN_CSV = Path(__file__).resolve().parents[2] / ".." / "bench" / "results" / \
    "unseen_brake_profile.csv"


@pytest.fixture(autouse=True)
def _compiler() -> None:
    needs_c_compiler()


@pytest.fixture(scope="module")
def static_artifacts(tmp_path_factory):
    """A PCE and an FFNN brake artifact (fitted on a cheap synthetic torque map)."""
    from models.brake import FRONT_DESIGN_BOUNDS
    from models.rom.ffnn import BayesianFFNN
    from models.rom.pce import PolynomialChaos
    from models.rom.store import save_rom

    root = tmp_path_factory.mktemp("static")
    b = np.asarray(FRONT_DESIGN_BOUNDS)
    rng = np.random.default_rng(0)
    X = b[:, 0] + rng.random((120, 2)) * (b[:, 1] - b[:, 0])
    y = np.where(X[:, 0] <= 1.5, 0.0, 0.7 * (X[:, 0] - 1.5) * np.tanh(X[:, 1] / 3.0))
    pce = PolynomialChaos(bounds=b, output_floor=0.0, input_cutoff=1.5).fit(X, y)
    ffnn = BayesianFFNN(hidden=6, n_init=1, bounds=b, output_floor=0.0, input_cutoff=1.5,
                        seed=0).fit(X, y)
    out = {}
    for name, est in (("pce", pce), ("ffnn", ffnn)):
        out[name] = save_rom(root / f"front-{name}.rom.npz", est, brake="front",
                             design_hash="synthetic", metrics={})
    return out


def _narx_artifact(root: Path, method: str) -> Path:
    from models.rom.dynamic_design import evaluate_dynamic_design
    from models.rom.narx import NarxFFNN, NarxPCE
    from models.rom.store import save_rom

    design = evaluate_dynamic_design("front", duration=2.0, seed=0)
    bounds = ((0.0, 50.0), (0.0, 51.3))
    est = NarxPCE(bounds) if method == "narx-pce" else NarxFFNN(bounds, max_iter=60)
    est.fit(np.column_stack([design.force, design.omega]), design.torque, clamp=design.clamp)
    return save_rom(root / f"front-{method}.rom.npz", est, brake="front",
                    design_hash=design.hash, metrics={})


def unseen_inputs(step: float = 1e-4) -> np.ndarray:
    """Brake force of the unseen CSV profile (F_br column, 17-32 s) at the host step, with a
    wheel speed coasting down from 40 rad/s to a stop and standing still at the end."""
    rows = np.loadtxt(UNSEEN_CSV, delimiter=",", skiprows=1)
    t = np.arange(17.0, 32.0, step)
    force = np.interp(t, rows[:, 0], rows[:, 2])
    omega = np.maximum(0.0, 40.0 - 3.0 * (t - 17.0))
    return np.column_stack([force, omega])


def _fmu_outputs(path: Path, inputs: list[str], output: str, U: np.ndarray, h: float
                 ) -> np.ndarray:
    with FmuSubstructure(path, inputs, [output]) as fmu:
        return np.array([fmu.step(k * h, h, u)[0] for k, u in enumerate(U)])


@pytest.mark.parametrize("method", ["pce", "ffnn"])
def test_static_fmu_equals_the_evaluator(static_artifacts, method, tmp_path, capsys):
    from fmpy.validation import validate_fmu

    from models.rom.evaluator import Evaluator
    from models.rom.store import load_rom

    target = tmp_path / f"front_{method}.fmu"
    assert main(["rom", "export", str(static_artifacts[method]), "--to", str(target),
                 "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["kind"] == method and summary["inputs"] == ["F_br_fw", "w_fw"]
    assert validate_fmu(str(target)) == []
    art = load_rom(static_artifacts[method])
    rng = np.random.default_rng(7)
    X = rng.uniform([-5.0, -5.0], [55.0, 56.0], size=(10_000, 2))  # some clamped on purpose
    got = _fmu_outputs(target, ["F_br_fw", "w_fw"], "tau_fw", X, 1e-4)
    want = Evaluator(art.packed).predict(X)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=0.0)
    assert np.count_nonzero(want == 0.0) > 100  # the dead zone and the floor are in the C too


@pytest.mark.parametrize("method", ["narx-pce", "narx-ffnn"])
def test_narx_fmu_equals_the_evaluator_on_the_unseen_profile(method, tmp_path):
    from models.rom.evaluator import narx_simulate
    from models.rom.store import load_rom

    artifact = _narx_artifact(tmp_path, method)
    target = export_rom_fmu(artifact, tmp_path / "narx.fmu")["path"]
    U = unseen_inputs()
    got = _fmu_outputs(Path(target), ["F_br_fw", "w_fw"], "tau_fw", U, 1e-4)
    want = narx_simulate(load_rom(artifact).packed, U)
    assert np.abs(want).max() > 5.0
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=0.0)
    with FmuSubstructure(target, ["F_br_fw", "w_fw"], ["tau_fw"]) as fmu:  # 10 ROM steps
        one = fmu.step(0.0, 1e-3, U[0])
    assert one[0] == narx_simulate(load_rom(artifact).packed, np.repeat(U[:1], 10, axis=0))[-1]


def test_blackbox_narx_fmu_equals_the_evaluator(tmp_path):
    from hil.substructures.artifact import load_blackbox_rom, save_blackbox_rom
    from models.rom.blackbox_narx import BlackBoxNarxPCE, blackbox_narx_simulate

    rng = np.random.default_rng(3)
    U = np.column_stack([np.repeat(rng.uniform(0, 6, 200), 100),
                         np.repeat(rng.uniform(0, 1, 200), 100)])
    y = np.convolve(np.maximum(0.0, U[:, 0] - 1.0) * (1 + U[:, 1]), np.full(50, 0.02))[:U.shape[0]]
    est = BlackBoxNarxPCE(bounds=((0.0, 6.0), (0.0, 1.0))).fit(U, y)
    path = save_blackbox_rom(tmp_path / "lag-y-narx-pce.rom.npz", est, method="narx-pce",
                             source={"kind": "python", "callable": "m:f"},
                             inputs=[{"name": "u", "lo": 0.0, "hi": 6.0},
                                     {"name": "v", "lo": 0.0, "hi": 1.0}],
                             output={"name": "y"}, dead_zone={}, design={}, metrics={},
                             packed=est.to_packed())
    target = export_rom_fmu(path, tmp_path / "bb.fmu")["path"]
    V = np.column_stack([rng.uniform(-1, 7, 5000), rng.uniform(-0.2, 1.2, 5000)])
    got = _fmu_outputs(Path(target), ["u", "v"], "y", V, 1e-4)
    want = blackbox_narx_simulate(load_blackbox_rom(path).packed, V)
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=0.0)


def test_sources_rebuild_from_the_unpacked_fmu(static_artifacts, tmp_path):
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave

    summary = export_rom_fmu(static_artifacts["pce"], tmp_path / "rebuild.fmu")
    unpacked = tmp_path / "unpacked"
    with zipfile.ZipFile(summary["path"]) as zf:
        zf.extractall(unpacked)
    names = sorted(p.name for p in (unpacked / "sources").iterdir())
    assert names == ["buildDescription.xml", "fmi2FunctionTypes.h", "fmi2Functions.h",
                     "fmi2TypesPlatform.h", "rebuild.c"]
    shutil.rmtree(unpacked / "binaries")
    (unpacked / "binaries" / "linux64").mkdir(parents=True)
    subprocess.run(summary["rebuild"].split(), cwd=unpacked, check=True)  # the one command
    md = read_model_description(str(unpacked))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=str(unpacked),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="r")
    slave.instantiate()
    slave.setupExperiment(startTime=0.0)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    slave.setReal([0, 1], [30.0, 20.0])
    slave.doStep(currentCommunicationPoint=0.0, communicationStepSize=1e-4)
    rebuilt = slave.getReal([2])[0]
    slave.terminate()
    slave.freeInstance()
    from models.rom.evaluator import Evaluator
    from models.rom.store import load_rom

    assert rebuilt == Evaluator(load_rom(static_artifacts["pce"]).packed)(30.0, 20.0)[0]


def test_a_missing_compiler_is_named(static_artifacts, tmp_path, monkeypatch):
    monkeypatch.setenv("CC", "no-such-cc-xyz")
    with pytest.raises(CompilerMissingError, match="CC: no C compiler found"):
        export_rom_fmu(static_artifacts["pce"], tmp_path / "x.fmu")
    assert not (tmp_path / "x.fmu").exists()


def test_bad_target_and_artifact(static_artifacts, tmp_path, capsys):
    assert main(["rom", "export", str(static_artifacts["pce"]), "--to",
                 str(tmp_path / "x.zip")]) == 2
    assert "--to: expected a file name ending in .fmu" in capsys.readouterr().err
    (tmp_path / "bad.rom.npz").write_bytes(b"junk")
    assert main(["rom", "export", str(tmp_path / "bad.rom.npz"), "--to",
                 str(tmp_path / "x.fmu")]) == 2
    assert "ARTIFACT" in capsys.readouterr().err
