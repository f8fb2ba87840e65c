"""Tests of models.rom.store: round trip and every failure mode naming the file."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest
import torch

from models.errors import ArtifactError
from models.rom.ffnn import BayesianFFNN
from models.rom.pce import PolynomialChaos
from models.rom.store import FORMAT_VERSION, load_rom, save_rom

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
