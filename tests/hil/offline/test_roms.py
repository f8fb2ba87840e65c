"""`hil rom build`, `hil rom sobol` and ROM brakes on first use, on a small real design."""

from __future__ import annotations

import json

import pytest
import torch

from hil.cli import main
from hil.link.errors import ConfigError
from hil.offline.roms import artifact_path, brake_slots, build_rom, ensure_rom
from models.errors import ArtifactError
from models.rom.store import load_rom
from tests.models.rom._rewrite import rewrite

torch.set_num_threads(1)  # the fits are sequential; more threads only contend

POINTS = 30  # small real design (FOM-settled torques): seconds, not minutes


@pytest.fixture(scope="module")
def roms_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("roms")


@pytest.mark.parametrize("method", ["pce", "ffnn"])
def test_rom_build_json(method, roms_dir, capsys) -> None:
    assert main(["rom", "build", "--brake", "front", "--method", method, "--points",
                 str(POINTS), "--out", str(roms_dir), "--json", "--quiet"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("method", "brake", "n_train", "n_val", "n_test", "test_nrmse_pct", "fit_s",
                "eval_us"):
        assert key in out
    assert out["method"] == method and out["brake"] == "front"
    assert out["n_train"] + out["n_val"] + out["n_test"] == POINTS
    assert ("degree" in out and "loo_error" in out) if method == "pce" else (
        "hidden" in out and "gamma" in out)
    assert 0.0 <= out["test_nrmse_pct"] < 10.0
    assert load_rom(artifact_path(roms_dir, "front", method)).method == method
    _assert_released_brake_is_exact(load_rom(artifact_path(roms_dir, "front", method)).packed,
                                    "front")


def _assert_released_brake_is_exact(packed, brake: str) -> None:
    """The built artifact carries a dead zone learned from the design (within one sampling
    interval of the FOM's cut-off, which only this test reads) and gives exactly 0 in it."""
    import numpy as np

    from hil.offline.roms import fom_cutoff_force
    from models.rom.evaluator import Evaluator

    learned = float(packed[13])
    interval = 50.0 / POINTS  # Latin hypercube: one point per stratum of the force range
    assert packed[12] == 1.0 and abs(learned - fom_cutoff_force(brake)) < interval
    ev = Evaluator(packed)
    w = np.linspace(0.0, 1.0, 101)  # the released-brake corner
    assert np.all(ev.predict(np.column_stack([np.zeros_like(w), w])) == 0.0)
    w_all = np.linspace(0.0, float(packed[6]), 301)
    for force in (0.25 * learned, 0.5 * learned, learned):
        assert np.all(ev.predict(np.column_stack([np.full_like(w_all, force), w_all])) == 0.0)


def test_rom_sobol(roms_dir, capsys) -> None:
    build_rom("rear", "pce", points=POINTS, roms_dir=roms_dir, progress=False)
    assert main(["rom", "sobol", str(artifact_path(roms_dir, "rear", "pce")), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    first, total = out["sobol_first"], out["sobol_total"]
    assert set(first) == {"F_br_rw", "w_rw"}  # the rear brake's inputs
    # the force dominates the brake torque; indices are proper fractions
    force = next(iter(first))
    assert first[force] > 0.9
    for name in first:
        assert 0.0 <= first[name] <= total[name] + 1e-12 <= 1.0 + 1e-9


def test_sobol_of_a_non_pce_file_is_a_config_error(roms_dir, capsys) -> None:
    build_rom("rear", "ffnn", points=POINTS, roms_dir=roms_dir, progress=False)
    assert main(["rom", "sobol", str(artifact_path(roms_dir, "rear", "ffnn"))]) == 2
    assert "FILE" in capsys.readouterr().err


def test_ensure_rom_caches_and_rebuilds_a_corrupt_file_only_when_asked(roms_dir, capsys) -> None:
    first = ensure_rom("front", "pce", roms_dir, points=POINTS, progress=False)
    path = artifact_path(roms_dir, "front", "pce")
    stamp = path.stat().st_mtime_ns
    again = ensure_rom("front", "pce", roms_dir, points=POINTS, progress=False)
    assert path.stat().st_mtime_ns == stamp  # cached: not rebuilt
    assert (again.packed == first.packed).all()
    path.write_bytes(path.read_bytes()[:100])  # truncated
    with pytest.raises(ArtifactError):
        load_rom(path)
    truncated = path.read_bytes()
    with pytest.raises(ConfigError, match="--rebuild") as err:
        ensure_rom("front", "pce", roms_dir, points=POINTS, progress=False)
    assert str(path) in str(err.value)
    assert path.read_bytes() == truncated  # the user's file is left alone
    capsys.readouterr()
    rebuilt = ensure_rom("front", "pce", roms_dir, points=POINTS, progress=False, rebuild=True)
    assert (rebuilt.packed == first.packed).all()  # same design, same fit
    assert "rebuilding" in capsys.readouterr().err  # on stderr, TTY or not
    stamp = path.stat().st_mtime_ns
    with pytest.raises(ConfigError, match="--rebuild"):  # an artifact of other --points
        ensure_rom("front", "pce", roms_dir, points=POINTS + 10, progress=False)
    assert path.stat().st_mtime_ns == stamp


def test_mixed_config_runs_ffnn_front_and_pce_rear(roms_dir) -> None:
    from hil.offline.simulate import simulate
    from models.parameters import PrototypeParameters
    from models.rom.evaluator import KIND_FFNN, KIND_PCE

    assert brake_slots("fom", roms_dir) == (("fom", None), ("fom", None))
    front, rear = brake_slots("mixed", roms_dir, points=POINTS, progress=False)
    assert front[0] == rear[0] == "rom"
    assert front[1][0] == KIND_FFNN and rear[1][0] == KIND_PCE
    result = simulate(PrototypeParameters.nominal(), "mixed", duration=1.0, slots=(front, rear))
    assert result.complete and result.steps == 1000
    with pytest.raises(ValueError, match="--brakes"):
        brake_slots("nonsense", roms_dir)


def test_sobol_is_computed_from_the_coefficients_and_untrusted_files_exit_2(
        roms_dir, tmp_path, capsys) -> None:
    import numpy as np

    from models.rom.pce import sobol_indices

    built = build_rom("rear", "pce", points=POINTS, roms_dir=roms_dir, progress=False)
    copy = tmp_path / "rear-pce.rom.npz"
    copy.write_bytes(built.path.read_bytes())
    rewrite(copy, lambda a, m: a.update({"state/sobol_first_": np.array([0.5, 0.5])}))
    capsys.readouterr()
    assert main(["rom", "sobol", str(copy)]) == 2  # not in any lock: refused, no traceback
    assert "hil rom trust" in capsys.readouterr().err
    assert main(["rom", "trust", str(copy), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["method"] == "pce"
    assert main(["rom", "sobol", str(copy), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    est = load_rom(copy).estimator
    _, _, first, total = sobol_indices(est.coef_, est.multi_indices_)
    assert list(out["sobol_first"].values()) == first.tolist() != [0.5, 0.5]
    assert list(out["sobol_total"].values()) == total.tolist()


def test_trust_refuses_an_invalid_file_with_exit_2(tmp_path, capsys) -> None:
    bad = tmp_path / "front-pce.rom.npz"
    bad.write_bytes(b"PK\x03\x04 not a ROM")
    assert main(["rom", "trust", str(bad)]) == 2
    assert "FILE" in capsys.readouterr().err
    assert not (tmp_path / "roms.lock.json").exists()


def test_ensure_rom_refuses_an_artifact_made_by_other_training_code(roms_dir, capsys) -> None:
    from models.rom.identity import training_code_hash
    from models.rom.store import trust_rom

    ensure_rom("front", "pce", roms_dir, points=POINTS, progress=False, rebuild=True)
    path = artifact_path(roms_dir, "front", "pce")
    rewrite(path, lambda a, m: m["identity"].update(code_sha256="0" * 64))
    trust_rom(path)  # trusted, but made by other code: still refused
    with pytest.raises(ConfigError, match=r"made by other code.*--rebuild"):
        ensure_rom("front", "pce", roms_dir, points=POINTS, progress=False)
    rebuilt = ensure_rom("front", "pce", roms_dir, points=POINTS, progress=False, rebuild=True)
    assert rebuilt.metadata["identity"]["code_sha256"] == training_code_hash("pce")
    capsys.readouterr()
