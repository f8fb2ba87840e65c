"""Tests of models.rom.store: round trip and every failure mode naming the file."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest
import torch

from models.errors import ArtifactError
from models.rom.archive import array_sha256
from models.rom.ffnn import BayesianFFNN
from models.rom.identity import params_hash, training_code_hash
from models.rom.pce import PolynomialChaos
from models.rom.store import FORMAT_VERSION, load_rom, lock_path, save_rom, trust_rom

torch.set_num_threads(1)

BOUNDS = np.array([[0.0, 50.0], [0.0, 51.3]])


@pytest.fixture(scope="module")
def data():
    X = np.random.default_rng(10).uniform(BOUNDS[:, 0], BOUNDS[:, 1], size=(100, 2))
    return X, 0.3 * X[:, 0] * np.tanh(X[:, 1] / 5.0)


@pytest.fixture(scope="module", params=["pce", "ffnn"])
def model(request, data):
    X, y = data
    if request.param == "pce":
        return request.param, PolynomialChaos(BOUNDS).fit(X, y)
    return request.param, BayesianFFNN(hidden=4, n_init=1, max_epochs=20, bounds=BOUNDS).fit(X, y)


@pytest.fixture
def saved(tmp_path, model):
    method, est = model
    path = save_rom(tmp_path / "rom.npz", est, brake="front", design_hash="abc123",
                    metrics={"test_nrmse_pct": 0.5})
    return path, method, est


def test_round_trip(saved, data) -> None:
    path, method, est = saved
    art = load_rom(path, expect_brake="front", expect_method=method, expect_design_hash="abc123")
    assert art.method == method
    assert art.brake == "front"
    np.testing.assert_array_equal(art.packed, est.to_packed())
    X, _ = data
    np.testing.assert_array_equal(art.estimator.predict(X), est.predict(X))
    meta = art.metadata
    assert meta["format_version"] == FORMAT_VERSION
    assert meta["input_names"] == ["F_br_fw", "w_fw"]
    assert meta["input_units"] == ["N", "rad/s"]
    assert meta["metrics"] == {"test_nrmse_pct": 0.5}
    assert meta["bounds"] == BOUNDS.tolist()
    assert "numpy" in meta["package_versions"]
    assert meta["created"].endswith("+00:00")
    if method == "pce":
        np.testing.assert_array_equal(art.estimator.sobol_total_, est.sobol_total_)


def test_missing_file(tmp_path) -> None:
    with pytest.raises(ArtifactError, match=r"nope\.npz.*expected an existing regular file"):
        load_rom(tmp_path / "nope.npz")


def test_truncated(saved) -> None:
    path, _, _ = saved
    raw = path.read_bytes()
    path.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ArtifactError, match=r"rom\.npz.*corrupt or truncated"):
        load_rom(path, require_lock=False)


def test_corrupt_bytes(saved) -> None:
    path, _, _ = saved
    path.write_bytes(b"this is not a zip file at all" * 10)
    with pytest.raises(ArtifactError, match=r"rom\.npz.*corrupt or truncated"):
        load_rom(path, require_lock=False)


def _rewrite(path, mutate) -> None:
    with np.load(path, allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    meta = json.loads(arrays["__metadata__"].tobytes())
    mutate(arrays, meta)
    arrays["__metadata__"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)


def test_wrong_version(saved) -> None:
    path, _, _ = saved
    _rewrite(path, lambda a, m: m.update(format_version=FORMAT_VERSION + 1))
    with pytest.raises(ArtifactError,
                       match=rf"rom\.npz: expected format_version {FORMAT_VERSION}, found "
                             rf"{FORMAT_VERSION + 1}"):
        load_rom(path, require_lock=False)


def test_tampered_array_fails_checksum(saved) -> None:
    path, _, _ = saved

    def mutate(arrays, meta):
        arrays["packed"] = arrays["packed"].copy()
        arrays["packed"][-1] += 1.0

    _rewrite(path, mutate)
    with pytest.raises(ArtifactError,
                       match=r"different from the file in .*roms\.lock\.json.*hil rom trust"):
        load_rom(path)  # the lock refuses a changed file before anything else
    with pytest.raises(ArtifactError, match="sha256 of 'packed'"):
        load_rom(path, require_lock=False)


def test_corrupt_member_crc(saved) -> None:
    path, _, _ = saved
    raw = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo("packed.npy")
    start = info.header_offset + 30 + len(info.filename) + len(info.extra) + 200
    raw[start] ^= 0xFF
    path.write_bytes(bytes(raw))
    with pytest.raises(ArtifactError, match=r"rom\.npz"):
        load_rom(path, require_lock=False)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"expect_brake": "rear"}, "expected brake 'rear', found 'front'"),
        ({"expect_design_hash": "zzz"}, "expected design hash 'zzz', found 'abc123'"),
    ],
)
def test_mismatch(saved, kwargs, message) -> None:
    path, _, _ = saved
    with pytest.raises(ArtifactError, match=message):
        load_rom(path, **kwargs)


def test_method_mismatch(saved) -> None:
    path, method, _ = saved
    other = "ffnn" if method == "pce" else "pce"
    with pytest.raises(ArtifactError, match=f"expected method '{other}', found '{method}'"):
        load_rom(path, expect_method=other)


def test_save_rejects_bad_input(tmp_path, data) -> None:
    with pytest.raises(ValueError, match="unknown brake 'middle'"):
        save_rom(tmp_path / "x.npz", PolynomialChaos(BOUNDS).fit(*data), brake="middle",
                 design_hash="h", metrics={})
    with pytest.raises(ValueError, match=r"non-scalar values for \['curve'\]"):
        save_rom(tmp_path / "x.npz", PolynomialChaos(BOUNDS).fit(*data), brake="front",
                 design_hash="h", metrics={"curve": [1.0, 2.0], "n": 3})
    with pytest.raises(ValueError, match="unknown estimator type"):
        save_rom(tmp_path / "x.npz", object(), brake="front", design_hash="h", metrics={})


def test_declared_sizes_are_capped_before_decompression(tmp_path) -> None:
    from models.rom.archive import MAX_MEMBER_BYTES

    bomb = tmp_path / "bomb.rom.npz"
    meta = np.frombuffer(json.dumps({"format_version": FORMAT_VERSION}).encode(), dtype=np.uint8)
    np.savez_compressed(bomb, __metadata__=meta, packed=np.zeros(MAX_MEMBER_BYTES // 8 + 1))
    assert bomb.stat().st_size < MAX_MEMBER_BYTES // 100  # small on disk, large when expanded
    with pytest.raises(ArtifactError, match=r"bomb\.rom\.npz: expected arrays of at most"):
        load_rom(bomb, require_lock=False)


def test_an_array_header_larger_than_its_data_is_refused(tmp_path) -> None:
    path = tmp_path / "liar.rom.npz"
    header = "{'descr': '<f8', 'fortran_order': False, 'shape': (1000000000000,), }"
    npy = b"\x93NUMPY\x01\x00" + len(header.ljust(118) + "\n").to_bytes(2, "little")
    npy += (header.ljust(118) + "\n").encode() + b"\0" * 64
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("packed.npy", npy)
    with pytest.raises(ArtifactError, match=r"array 'packed\.npy': expected its header"):
        load_rom(path, require_lock=False)


def test_a_dunder_state_key_is_refused_with_a_message(saved) -> None:
    path, _, _ = saved

    def mutate(arrays, meta):
        arrays["state/__class__"] = np.zeros(1)
        meta["state_keys"].append("__class__")
        meta["checksums"]["state/__class__"] = array_sha256(arrays["state/__class__"])

    _rewrite(path, mutate)
    with pytest.raises(ArtifactError, match=r"state keys, found \['__class__'\]"):
        load_rom(path, require_lock=False)


def test_a_state_that_does_not_pack_to_the_stored_array_is_refused(saved) -> None:
    path, method, _ = saved
    key = "state/coef_" if method == "pce" else "state/W2_"

    def mutate(arrays, meta):
        arrays[key] = arrays[key] * 100.0
        meta["checksums"][key] = array_sha256(arrays[key])

    _rewrite(path, mutate)
    with pytest.raises(ArtifactError, match="packs to another"):
        load_rom(path, require_lock=False)


def test_the_lock_and_trust(saved, tmp_path) -> None:
    path, method, _ = saved
    assert json.loads(lock_path(path).read_text())["artifacts"][path.name]["source"] == "built"
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    copy = elsewhere / path.name
    copy.write_bytes(path.read_bytes())
    with pytest.raises(ArtifactError, match=r"not in .*roms\.lock\.json.*hil rom trust"):
        load_rom(copy)
    assert trust_rom(copy).method == method
    assert load_rom(copy).method == method
    copy.write_bytes(copy.read_bytes()[:-10])
    with pytest.raises(ArtifactError, match="corrupt or truncated"):
        trust_rom(copy)  # an invalid file is never trusted
    with pytest.raises(ArtifactError, match="different from the file in"):
        load_rom(copy)


def test_identity_names_the_training_code(saved) -> None:
    path, method, est = saved
    identity = load_rom(path).metadata["identity"]
    assert identity["code_sha256"] == training_code_hash(method)
    assert identity["design_hash"] == "abc123"
    assert identity["params_sha256"] == params_hash(
        json.loads(json.dumps(est.get_params(deep=False), default=list)))
    with pytest.raises(ArtifactError, match="made by other code"):
        load_rom(path, expect_code_hash="0" * 64)


def test_the_code_hash_is_derived_from_the_source(monkeypatch) -> None:
    import models.rom.identity as identity

    before = training_code_hash("ffnn")
    real = identity._source
    monkeypatch.setattr(identity, "_source", lambda m: real(m) + (b"#" if "ffnn" in m else b""))
    assert training_code_hash("ffnn") != before  # a changed trainer, a new identity
    assert training_code_hash("pce") == identity.training_code_hash("pce")
