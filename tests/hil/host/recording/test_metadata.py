"""One metadata dict for every writer and summary: what made the run."""

from __future__ import annotations

import json
import os
import time
from datetime import datetime

import h5py
import numpy as np
import pytest

from hil import cli
from hil.host.recording.metadata import rom_metadata, run_metadata, sha256
from hil.host.recording.mf4 import read_mf4_metadata
from tests.hil.conftest import bench_in_thread

FOM = (("fom", None), ("fom", None))

KEYS = ("software_version", "git_revision", "seed", "prototype_label", "scenario", "bus",
        "started_utc", "source", "brakes")


def test_run_metadata_is_flat_and_native(tmp_path) -> None:
    meta = run_metadata(source="x", scenario="paper", brakes="fom", seed=4, prototype="2",
                        duration_s=1.0, exchange_period_s=1e-3, bus="virtual:a", sync="free")
    for key in KEYS:
        assert key in meta
    assert all(isinstance(v, (str, int, float, bool)) for v in meta.values())
    assert datetime.fromisoformat(meta["started_utc"]).utcoffset().total_seconds() == 0
    assert meta["seed"] == 4 and meta["sync"] == "free"


def test_rom_artifacts_hash_and_rebuilt_flag(tmp_path) -> None:
    old, new = tmp_path / "old.npz", tmp_path / "new.npz"
    old.write_bytes(b"old artifact")
    os.utime(old, (time.time() - 10 ** 6, time.time() - 10 ** 6))  # before this process
    new.write_bytes(b"built just now")
    meta = rom_metadata({"front": new, "rear": old})
    assert meta["rom_front_rebuilt"] is True and meta["rom_rear_rebuilt"] is False
    assert meta["rom_rear_sha256"] == sha256(old) and len(meta["rom_front_sha256"]) == 64
    assert meta["rom_rear_path"] == str(old)


def test_simulate_json_and_hdf5_carry_the_same_metadata(tmp_path, capsys) -> None:
    out = tmp_path / "run.h5"
    code = cli.main(["simulate", "--duration", "0.05", "--seed", "3", "--out", str(out),
                     "--json", "--quiet"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    meta = summary["metadata"]
    with h5py.File(out) as f:
        for key, value in meta.items():
            stored = f.attrs[key]
            stored = stored.decode() if isinstance(stored, bytes) else stored
            if isinstance(value, bool):
                assert stored.dtype == np.uint8 and bool(stored) is value, key
            else:
                assert stored == value, key
    assert meta["seed"] == 3 and meta["source"] == "hil simulate"


def _recorded_scenario(path) -> str:
    if path.suffix == ".mf4":
        return read_mf4_metadata(path)["scenario"]
    with h5py.File(path, "r") as f:
        return str(f.attrs["scenario"])


@pytest.mark.timeout(300)
@pytest.mark.parametrize("suffix", [".h5", ".mf4"])
def test_simulate_records_the_chosen_scenario(suffix, tmp_path, capsys) -> None:
    """`hil simulate --scenario emergency-stop --out run.h5|.mf4`: the metadata names it."""
    out = tmp_path / f"run{suffix}"
    code = cli.main(["simulate", "--scenario", "emergency-stop", "--duration", "0.02",
                     "--out", str(out), "--json", "--quiet"])
    assert code == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["metadata"]["scenario"] == "emergency-stop"
    assert _recorded_scenario(out) == "emergency-stop"


@pytest.mark.timeout(300)
@pytest.mark.parametrize("suffix", [".h5", ".mf4"])
def test_host_records_the_chosen_scenario(suffix, tmp_path, virtual_channel) -> None:
    """hil-host with a scenario other than the paper's: every output's metadata names it."""
    from hil.host.loop import Host, HostConfig
    from models.scenario import emergency_stop_scenario

    out = tmp_path / f"run{suffix}"
    config = HostConfig(bus=f"virtual:{virtual_channel}", duration=0.02, pacing="fast",
                        sync="lockstep", scenario=emergency_stop_scenario(), out=out)
    with bench_in_thread(virtual_channel), Host(config, FOM) as host:
        result = host.run()
    assert result.complete, result.reason
    assert result.metadata["scenario"] == "emergency-stop"
    assert _recorded_scenario(out) == "emergency-stop"
