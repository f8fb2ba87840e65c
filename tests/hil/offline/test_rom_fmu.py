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
from hil.offline.rom_fmu import (
    CompilerMissingError,
    PortMismatchError,
    RomSpec,
    export_rom_fmu,
    generate_c,
    layout_defines,
    ported_versions,
    write_fmu,
)
from hil.substructures.fmu import FmuSubstructure
from tests.hil.substructures.conftest import needs_c_compiler

UNSEEN_CSV = Path(__file__).resolve().parents[2] / ".." / "bench" / "results" / \
    "unseen_brake_profile.csv"


@pytest.fixture(autouse=True)
def _compiler() -> None:
    needs_c_compiler()


@pytest.fixture(scope="module")
def static_artifacts(tmp_path_factory):
    """A PCE and an FFNN brake artifact (fitted on a cheap synthetic torque map), and the same
    estimators as black-box artifacts (``bb-pce``, ``bb-ffnn``: inputs u, v, output y)."""
    from hil.substructures.artifact import save_blackbox_rom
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
        out[f"bb-{name}"] = save_blackbox_rom(
            root / f"map-y-{name}.rom.npz", est, method=name,
            source={"kind": "python", "callable": "m:f"},
            inputs=[{"name": "u", "lo": float(b[0, 0]), "hi": float(b[0, 1])},
                    {"name": "v", "lo": float(b[1, 0]), "hi": float(b[1, 1])}],
            output={"name": "y"}, dead_zone={}, design={}, metrics={}, packed=est.to_packed())
    return out


@pytest.fixture(scope="module")
def narx_artifacts(tmp_path_factory):
    """A NARX-PCE and a NARX-FFNN front-brake artifact (2 s dynamic design)."""
    from models.rom.dynamic_design import evaluate_dynamic_design
    from models.rom.narx import NarxFFNN, NarxPCE
    from models.rom.store import save_rom

    root = tmp_path_factory.mktemp("narx")
    design = evaluate_dynamic_design("front", duration=2.0, seed=0)
    bounds = ((0.0, 50.0), (0.0, 51.3))
    out = {}
    for method in ("narx-pce", "narx-ffnn"):
        est = NarxPCE(bounds) if method == "narx-pce" else NarxFFNN(bounds, max_iter=60)
        est.fit(np.column_stack([design.force, design.omega]), design.torque,
                clamp=design.clamp)
        out[method] = save_rom(root / f"front-{method}.rom.npz", est, brake="front",
                               design_hash=design.hash, metrics={})
    return out


def unseen_inputs(step: float = 1e-4) -> np.ndarray:
    """Brake force of the unseen CSV profile (F_br column, 17-32 s) at the host step, with a
    wheel speed coasting down from 40 rad/s to a stop and standing still at the end."""
    rows = np.loadtxt(UNSEEN_CSV, delimiter=",", skiprows=1)
    t = np.arange(17.0, 32.0, step)
    force = np.interp(t, rows[:, 0], rows[:, 2])
    omega = np.maximum(0.0, 40.0 - 3.0 * (t - 17.0))
    return np.column_stack([force, omega])


def _fmu_outputs(path: Path, inputs: list[str], output: str, U: np.ndarray, h: float
                 ) -> tuple[np.ndarray, np.ndarray]:
    """The FMU's output and its ``clamped`` flags (Integer 0) after each step of ``U``."""
    y, flags = np.empty(U.shape[0]), np.empty(U.shape[0], dtype=np.int64)
    with FmuSubstructure(path, inputs, [output]) as fmu:
        for k, u in enumerate(U):
            y[k] = fmu.step(k * h, h, u)[0]
            flags[k] = fmu.slave.getInteger([0])[0]
    return y, flags


def _assert_same(got: tuple[np.ndarray, np.ndarray], want: tuple[np.ndarray, np.ndarray],
                 what: str) -> None:
    """Outputs within 1e-12 relative (the largest relative difference printed) and the same
    flags."""
    y, want_y = got[0], want[0]
    scale = np.maximum(np.abs(want_y), np.finfo(float).tiny)
    rel = float(np.max(np.abs(y - want_y) / scale))
    print(f"{what}: max relative difference {rel:.3g} over {y.size} points")
    np.testing.assert_allclose(y, want_y, rtol=1e-12, atol=0.0)
    np.testing.assert_array_equal(got[1], want[1])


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
    want = Evaluator(art.packed).predict(X, return_clamped=True)
    _assert_same(got, want, f"static {method}")
    assert np.count_nonzero(want[0] == 0.0) > 100  # the dead zone and the floor are in the C too
    assert np.count_nonzero(want[1] & 1) > 100


@pytest.mark.parametrize("method", ["pce", "ffnn"])
def test_blackbox_static_fmu_equals_the_evaluator(static_artifacts, method, tmp_path):
    from hil.substructures.artifact import load_blackbox_rom
    from models.rom.evaluator import Evaluator

    summary = export_rom_fmu(static_artifacts[f"bb-{method}"], tmp_path / "bb.fmu")
    assert summary["kind"] == method and summary["inputs"] == ["u", "v"]
    X = np.random.default_rng(8).uniform([-5.0, -5.0], [55.0, 56.0], size=(10_000, 2))
    got = _fmu_outputs(Path(summary["path"]), ["u", "v"], "y", X, 1e-4)
    want = Evaluator(load_blackbox_rom(static_artifacts[f"bb-{method}"]).packed).predict(
        X, return_clamped=True)
    _assert_same(got, want, f"black-box static {method}")


def _tight(packed: np.ndarray, at: int, lo: float, hi: float) -> np.ndarray:
    """``packed`` with its output limits (flag at ``at``) narrowed to [lo, hi]."""
    out = np.array(packed)
    assert out[at] == 1.0
    out[at + 1:at + 3] = lo, hi
    return out


@pytest.mark.parametrize("method", ["pce", "ffnn"])
def test_static_output_limits_clamp_as_the_evaluator(static_artifacts, method, tmp_path):
    from models.rom.evaluator import CLAMPED_OUTPUT, Evaluator
    from models.rom.store import load_rom

    X = np.random.default_rng(9).uniform([-5.0, -5.0], [55.0, 56.0], size=(10_000, 2))
    packed = load_rom(static_artifacts[method]).packed
    lo, hi = np.quantile(Evaluator(packed).predict(X), [0.6, 0.8])
    tight = _tight(packed, layout_defines()["LIMITS_AT"], float(lo), float(hi))
    spec = RomSpec(tight, ("F_br_fw", "w_fw"), "tau_fw", 0.0, "tight", "tight limits")
    write_fmu(spec, tmp_path / "tight.fmu")
    got = _fmu_outputs(tmp_path / "tight.fmu", ["F_br_fw", "w_fw"], "tau_fw", X, 1e-4)
    want = Evaluator(tight).predict(X, return_clamped=True)
    _assert_same(got, want, f"static {method}, tight limits")
    assert np.count_nonzero(want[1] & CLAMPED_OUTPUT) > 3000


@pytest.mark.parametrize("method", ["narx-pce", "narx-ffnn"])
def test_narx_fmu_equals_the_evaluator_on_the_unseen_profile(narx_artifacts, method, tmp_path):
    from fmpy.validation import validate_fmu

    from models.rom.narx_evaluator import narx_simulate
    from models.rom.store import load_rom

    artifact = narx_artifacts[method]
    target = export_rom_fmu(artifact, tmp_path / "narx.fmu")["path"]
    assert validate_fmu(target) == []
    U = unseen_inputs()
    got = _fmu_outputs(Path(target), ["F_br_fw", "w_fw"], "tau_fw", U, 1e-4)
    want = narx_simulate(load_rom(artifact).packed, U, return_clamped=True)
    assert np.abs(want[0]).max() > 5.0
    _assert_same(got, want, f"{method}, unseen profile")
    with FmuSubstructure(target, ["F_br_fw", "w_fw"], ["tau_fw"]) as fmu:  # 10 ROM steps
        one = fmu.step(0.0, 1e-3, U[0])
    assert one[0] == narx_simulate(load_rom(artifact).packed, np.repeat(U[:1], 10, axis=0))[-1]


@pytest.mark.parametrize("method", ["narx-pce", "narx-ffnn"])
def test_narx_output_limits_clamp_as_the_evaluator(narx_artifacts, method, tmp_path):
    from models.rom.evaluator import CLAMPED_OUTPUT
    from models.rom.narx_evaluator import narx_simulate
    from models.rom.store import load_rom

    U = unseen_inputs()[:40_000]
    packed = load_rom(narx_artifacts[method]).packed
    live = narx_simulate(packed, U)
    lo, hi = np.quantile(live[live > 0.0], [0.3, 0.7])
    tight = _tight(packed, layout_defines()["NARX_LIMITS_AT"], float(lo), float(hi))
    write_fmu(RomSpec(tight, ("F_br_fw", "w_fw"), "tau_fw", 1e-4, "tight", "tight limits"),
              tmp_path / "tight.fmu")
    got = _fmu_outputs(tmp_path / "tight.fmu", ["F_br_fw", "w_fw"], "tau_fw", U, 1e-4)
    want = narx_simulate(tight, U, return_clamped=True)
    _assert_same(got, want, f"{method}, tight limits")
    assert np.count_nonzero(want[1] & CLAMPED_OUTPUT) > 1000
    held = np.repeat([[60.0, 20.0]], 50, axis=0)  # force beyond the box, torque rising
    steps = narx_simulate(tight, held, return_clamped=True)[1].reshape(5, 10)
    with FmuSubstructure(tmp_path / "tight.fmu", ["F_br_fw", "w_fw"], ["tau_fw"]) as fmu:
        flags = []
        for k in range(5):  # 10 ROM steps per doStep: their flags or-ed
            fmu.step(k * 1e-3, 1e-3, held[0])
            flags.append(fmu.slave.getInteger([0])[0])
    assert flags == np.bitwise_or.reduce(steps, axis=1).tolist()
    assert flags[-1] == 1 | CLAMPED_OUTPUT


@pytest.mark.parametrize("method", ["narx-pce", "narx-ffnn"])
def test_blackbox_narx_fmu_equals_the_evaluator(method, tmp_path):
    from hil.substructures.artifact import load_blackbox_rom, save_blackbox_rom
    from models.rom.blackbox_narx import (
        BlackBoxNarxFFNN,
        BlackBoxNarxPCE,
        blackbox_narx_simulate,
    )

    rng = np.random.default_rng(3)
    U = np.column_stack([np.repeat(rng.uniform(0, 6, 200), 100),
                         np.repeat(rng.uniform(0, 1, 200), 100)])
    y = np.convolve(np.maximum(0.0, U[:, 0] - 1.0) * (1 + U[:, 1]), np.full(50, 0.02))[:U.shape[0]]
    bounds = ((0.0, 6.0), (0.0, 1.0))
    est = (BlackBoxNarxPCE(bounds=bounds) if method == "narx-pce" else
           BlackBoxNarxFFNN(bounds=bounds, hidden=8, max_iter=40)).fit(U, y)
    path = save_blackbox_rom(tmp_path / f"lag-y-{method}.rom.npz", est, method=method,
                             source={"kind": "python", "callable": "m:f"},
                             inputs=[{"name": "u", "lo": 0.0, "hi": 6.0},
                                     {"name": "v", "lo": 0.0, "hi": 1.0}],
                             output={"name": "y"}, dead_zone={}, design={}, metrics={},
                             packed=est.to_packed())
    summary = export_rom_fmu(path, tmp_path / "bb.fmu")
    assert summary["kind"] == method
    V = np.column_stack([rng.uniform(-1, 7, 5000), rng.uniform(-0.2, 1.2, 5000)])
    got = _fmu_outputs(Path(summary["path"]), ["u", "v"], "y", V, 1e-4)
    want = blackbox_narx_simulate(load_blackbox_rom(path).packed, V, return_clamped=True)
    _assert_same(got, want, f"black-box {method}")
    assert np.count_nonzero(want[1] == 1) > 100


def test_the_c_port_reads_the_python_layouts(static_artifacts, narx_artifacts):
    """The layout constants of the generated C are the Python modules' own, none is written by
    hand in rom_c/, and the layout versions the C port implements are the current ones."""
    from models.rom import blackbox_narx, evaluator, narx_common, narx_evaluator
    from models.rom.floor import output_limits
    from models.rom.store import load_rom

    defines = layout_defines()
    want = {"HEADER": evaluator.HEADER, "NARX_HEADER": narx_evaluator.NARX_HEADER,
            "BB_HEADER": blackbox_narx.BB_HEADER, "TABLE": narx_common.TABLE,
            "PACKED_VERSION": evaluator.PACKED_VERSION,
            "NARX_VERSION": narx_evaluator.NARX_VERSION,
            "BB_NARX_VERSION": blackbox_narx.BB_NARX_VERSION,
            "CLAMPED_INPUT": evaluator.CLAMPED_INPUT, "CLAMPED_OUTPUT": evaluator.CLAMPED_OUTPUT}
    assert {k: defines[k] for k in want} == want
    assert ported_versions() == {k: want[k] for k in want if k.endswith("_VERSION")}
    at = defines["LIMITS_AT"]
    probe = evaluator.pack_pce([[0, 1], [0, 1]], [[0, 0]], [1.0], limits=(-3.0, 5.0))
    assert probe[at:at + 3].tolist() == [1.0, -3.0, 5.0]
    art = load_rom(narx_artifacts["narx-pce"])
    at = defines["NARX_LIMITS_AT"]
    assert art.packed[at:at + 3].tolist() == [1.0, *output_limits(art.estimator.output_range_)]
    c_dir = Path(__file__).resolve().parents[3] / "hil" / "offline" / "rom_c"
    for source in ("kernels.c", "fmi2_wrapper.c"):
        text = (c_dir / source).read_text(encoding="utf-8")
        assert not [n for n in defines if f"#define {n} " in text], source
    source = generate_c(RomSpec(load_rom(static_artifacts["pce"]).packed, ("F", "w"), "tau",
                                0.0, "m", "d"), "{g}")
    for name, value in defines.items():
        assert f"\n#define {name} {value}\n" in source, name


def test_a_layout_the_c_port_does_not_implement_is_refused(static_artifacts, monkeypatch):
    from models.rom import narx_evaluator
    from models.rom.store import load_rom

    monkeypatch.setattr(narx_evaluator, "NARX_VERSION", narx_evaluator.NARX_VERSION + 1)
    spec = RomSpec(load_rom(static_artifacts["pce"]).packed, ("F", "w"), "tau", 0.0, "m", "d")
    with pytest.raises(PortMismatchError, match="port the C kernels"):
        generate_c(spec, "{g}")


def test_sources_rebuild_from_the_unpacked_fmu(static_artifacts, tmp_path):
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave

    summary = export_rom_fmu(static_artifacts["pce"], tmp_path / "rebuild.fmu")
    docs = (Path(__file__).resolve().parents[3] / "docs" / "fmi.md").read_text(encoding="utf-8")
    documented = [line for line in docs.splitlines() if line.startswith("gcc ")]
    assert documented == [summary["rebuild"].replace("rebuild", "<id>")]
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


def test_an_array_of_another_layout_is_refused(static_artifacts, tmp_path):
    """An evaluator array of another layout version never becomes an artifact the exporter
    could read: the saver refuses it (the loader does too: tests/hil/substructures)."""
    from hil.substructures.artifact import load_blackbox_rom, save_blackbox_rom

    bb = load_blackbox_rom(static_artifacts["bb-pce"])
    old = np.array(bb.packed)
    old[1] -= 1.0  # an older layout version
    with pytest.raises(ValueError, match="layout version"):
        save_blackbox_rom(tmp_path / "old-y-pce.rom.npz", bb.estimator, method="pce",
                          source=bb.metadata["source"], inputs=bb.metadata["inputs"],
                          output=bb.metadata["output"], dead_zone={}, design={},
                          metrics={}, packed=old)
    assert not (tmp_path / "old-y-pce.rom.npz").exists()


def test_bad_target_and_artifact(static_artifacts, tmp_path, capsys):
    assert main(["rom", "export", str(static_artifacts["pce"]), "--to",
                 str(tmp_path / "x.zip")]) == 2
    assert "--to: expected a file name ending in .fmu" in capsys.readouterr().err
    (tmp_path / "bad.rom.npz").write_bytes(b"junk")
    assert main(["rom", "export", str(tmp_path / "bad.rom.npz"), "--to",
                 str(tmp_path / "x.fmu")]) == 2
    assert "ARTIFACT" in capsys.readouterr().err
