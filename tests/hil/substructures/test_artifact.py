"""Tests of hil.substructures.artifact: black-box ROM files get the brake ROMs' guarantees (size
caps before decompression, checksums, the lock, a validated packed array), messages naming the
file, and `hil rom trust` / `sobol` / `export` refusing with exit 2 in one line."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hil.cli import main
from hil.substructures.artifact import (
    FORMAT,
    FORMAT_VERSION,
    check_blackbox_packed,
    is_blackbox_rom,
    load_blackbox_rom,
    save_blackbox_rom,
    trust_blackbox_rom,
)
from models.errors import ArtifactError
from models.rom.archive import MAX_MEMBER_BYTES
from models.rom.blackbox_narx import BB_HEADER, BlackBoxNarxPCE
from models.rom.layout import lock_path
from models.rom.pce import PolynomialChaos
from tests.models.rom._rewrite import rewrite

BOX = ((0.0, 6.0), (0.0, 1.0))
INPUTS = [{"name": "u", "lo": 0.0, "hi": 6.0}, {"name": "v", "lo": 0.0, "hi": 1.0}]


def _save(path, est, method):
    return save_blackbox_rom(path, est, method=method,
                             source={"kind": "python", "callable": "m:f"}, inputs=INPUTS,
                             output={"name": "y"}, dead_zone={}, design={}, metrics={},
                             packed=est.to_packed())


@pytest.fixture(scope="module")
def fitted():
    rng = np.random.default_rng(3)
    X = rng.uniform([0.0, 0.0], [6.0, 1.0], size=(80, 2))
    pce = PolynomialChaos(bounds=BOX, degree=3).fit(X, np.tanh(X[:, 0]) * (1.0 + X[:, 1]))
    U = np.column_stack([np.repeat(rng.uniform(0, 6, 60), 40),
                         np.repeat(rng.uniform(0, 1, 60), 40)])
    y = np.convolve(np.maximum(0.0, U[:, 0] - 1.0) * (1 + U[:, 1]), np.full(20, 0.05))[:len(U)]
    narx = BlackBoxNarxPCE(bounds=BOX, degree=2).fit(U, y)
    return {"pce": pce, "narx-pce": narx}


@pytest.fixture(params=["pce", "narx-pce"])
def saved(request, fitted, tmp_path):
    method = request.param
    return _save(tmp_path / f"lag-y-{method}.rom.npz", fitted[method], method), method


def test_save_records_the_file_in_the_lock_and_it_round_trips(saved, fitted) -> None:
    path, method = saved
    entry = json.loads(lock_path(path).read_text())["artifacts"][path.name]
    assert entry["source"] == "built"
    rom = load_blackbox_rom(path, expect_method=method)
    np.testing.assert_array_equal(rom.packed, fitted[method].to_packed())
    assert not rom.packed.flags.writeable
    assert rom.input_names == ("u", "v") and rom.output_name == "y"
    assert "fmpy" in rom.metadata["package_versions"]


def test_an_oversized_member_is_refused_before_anything_is_decompressed(tmp_path,
                                                                        monkeypatch) -> None:
    bomb = tmp_path / "bomb-y-pce.rom.npz"
    meta = json.dumps({"format": FORMAT, "format_version": FORMAT_VERSION, "method": "pce"})
    np.savez_compressed(bomb, __metadata__=np.frombuffer(meta.encode(), dtype=np.uint8),
                        packed=np.zeros(MAX_MEMBER_BYTES // 8 + 1))
    assert bomb.stat().st_size < MAX_MEMBER_BYTES // 100  # small on disk, large when expanded

    def no_load(*args, **kwargs):
        raise AssertionError("np.load reached: the member was not capped first")

    monkeypatch.setattr(np, "load", no_load)
    with pytest.raises(ArtifactError, match=r"bomb-y-pce\.rom\.npz: expected arrays of at most"):
        load_blackbox_rom(bomb, require_lock=False)
    assert not is_blackbox_rom(bomb)  # telling the format apart reads with the caps too


def test_an_artifact_not_in_the_lock_is_refused_until_trusted(saved, tmp_path, capsys) -> None:
    path, method = saved
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    copy = elsewhere / path.name
    copy.write_bytes(path.read_bytes())
    with pytest.raises(ArtifactError, match=rf"{copy.name}: expected an artifact built here or "
                                            r"trusted, found one not in .*roms\.lock\.json.*"
                                            r"hil rom trust"):
        load_blackbox_rom(copy)
    assert main(["rom", "export", str(copy), "--to", str(tmp_path / "x.fmu")]) == 2
    err = capsys.readouterr().err
    assert "hil rom trust" in err and len(err.strip().splitlines()) == 1
    assert "Traceback" not in err
    assert main(["rom", "trust", str(copy), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["method"] == method and summary["output"] == "y"
    assert json.loads(lock_path(copy).read_text())["artifacts"][copy.name]["source"] == "trusted"
    assert load_blackbox_rom(copy).method == method
    copy.write_bytes(copy.read_bytes()[:-10])
    with pytest.raises(ArtifactError, match="different from the file in"):
        load_blackbox_rom(copy)


def test_sobol_of_an_edited_pce_is_exit_2_in_one_line(fitted, tmp_path, capsys) -> None:
    path = _save(tmp_path / "lag-y-pce.rom.npz", fitted["pce"], "pce")
    rewrite(path, lambda a, m: m["metrics"].update(note="edited"))  # not the locked bytes
    assert main(["rom", "sobol", str(path)]) == 2
    err = capsys.readouterr().err
    assert "different from the file in" in err and len(err.strip().splitlines()) == 1


def _mutate_packed(at, value):
    def mutate(arrays, meta):
        arrays["packed"] = arrays["packed"].copy()
        arrays["packed"][at(arrays["packed"])] = value
    return mutate


#: (method, mutation of the packed array, what the refusal says)
PACKED_MUTANTS = [
    ("pce", _mutate_packed(lambda p: 0, 2.0), r"packed ROM \(ffnn\): header field \[8\]"),
    ("pce", _mutate_packed(lambda p: 8, 41.0), "degree: expected an integer in"),
    ("pce", _mutate_packed(lambda p: 4, 7.0), "input box to be the metadata's"),
    ("pce", _mutate_packed(lambda p: -1, np.nan), "non-finite or too large"),
    ("narx-pce", _mutate_packed(lambda p: 10, 9.0), r"\[10\] top degree: expected an integer"),
    ("narx-pce", _mutate_packed(lambda p: 2, 9.0), "expected length"),
    ("narx-pce", _mutate_packed(lambda p: BB_HEADER + 4, 1.5), "filter poles"),
    ("narx-pce", _mutate_packed(lambda p: BB_HEADER + 7, 7.0), "PCE multi-indices"),
    ("narx-pce", _mutate_packed(lambda p: BB_HEADER + 1, 7.0), "input box to be the metadata"),
    ("narx-pce", _mutate_packed(lambda p: 9, -1e6),
     r"\[8:10\] \(output scaling\): expected y_lo < y_hi"),
]


@pytest.mark.parametrize(("method", "mutate", "message"), PACKED_MUTANTS)
def test_a_mutated_packed_array_is_refused_with_a_message(method, mutate, message, fitted,
                                                          tmp_path, capsys) -> None:
    path = _save(tmp_path / f"lag-y-{method}.rom.npz", fitted[method], method)
    rewrite(path, mutate)
    with pytest.raises(ArtifactError, match=rf"{path.name}: .*{message}"):
        load_blackbox_rom(path, require_lock=False)
    before = lock_path(path).read_text()
    assert main(["rom", "trust", str(path)]) == 2  # never trusted
    err = capsys.readouterr().err
    assert path.name in err and len(err.strip().splitlines()) == 1
    assert lock_path(path).read_text() == before


def test_a_state_that_does_not_pack_to_the_stored_array_is_refused(saved) -> None:
    path, _ = saved

    def mutate(arrays, meta):
        arrays["state/coef_"] = arrays["state/coef_"] * 2.0

    rewrite(path, mutate)
    with pytest.raises(ArtifactError, match="packs to another"):
        trust_blackbox_rom(path)


def test_metadata_that_does_not_describe_the_interface_is_refused(saved) -> None:
    path, _ = saved
    rewrite(path, lambda a, m: m["inputs"][1].update(hi=float("nan")))
    with pytest.raises(ArtifactError, match=r"expected inputs .* finite lo < hi"):
        load_blackbox_rom(path, require_lock=False)
    rewrite(path, lambda a, m: m.pop("source"))
    with pytest.raises(ArtifactError, match=r"expected metadata keys \['source \(dict\)'\]"):
        load_blackbox_rom(path, require_lock=False)


def test_save_refuses_a_packed_array_that_is_not_the_estimators(fitted, tmp_path) -> None:
    est = fitted["narx-pce"]
    other = est.to_packed()
    other[-1] += 1.0
    with pytest.raises(ValueError, match="estimator's own evaluator array"):
        save_blackbox_rom(tmp_path / "x.rom.npz", est, method="narx-pce", source={},
                          inputs=INPUTS, output={"name": "y"}, dead_zone={}, design={},
                          metrics={}, packed=other)
    with pytest.raises(ValueError, match="runs on its packed array"):
        save_blackbox_rom(tmp_path / "x.rom.npz", est, method="narx-pce", source={},
                          inputs=INPUTS, output={"name": "y"}, dead_zone={}, design={},
                          metrics={}, packed=None)
    with pytest.raises(ValueError, match="expected the kind of a ffnn ROM, got one of a pce"):
        check_blackbox_packed("ffnn", fitted["pce"].to_packed())
    assert not (tmp_path / "x.rom.npz").exists()
