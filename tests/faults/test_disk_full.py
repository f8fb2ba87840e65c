"""Recordings that never lie: a full disk or a failing writer ends the run with the
reason and exit 1, and leaves readable files holding exactly the rows produced, marked
complete = false, never a segfault. On a small tmpfs (needs root to mount) and with injected
writer faults."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest

from hil.host.loop import Host, HostConfig
from hil.host.recording.hdf5 import read_group, read_recording
from tests.hil.conftest import bench_in_thread

FOM = (("fom", None), ("fom", None))


@pytest.fixture
def small_disk(tmp_path):
    """A 700 KiB tmpfs: about 5000 rows of the 13 signals plus their delays."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=700k", "tmpfs", str(mnt)],
                          capture_output=True, text=True, check=False)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs: {done.stderr.strip()}")
    yield mnt
    subprocess.run(["umount", "-l", str(mnt)], check=False)


def _assert_exact_rows(path) -> int:
    data, attrs = read_recording(path)
    assert attrs["complete"] is False
    assert "No space left on device" in attrs["incomplete_reason"]
    rows = {name: values.shape[0] for name, values in data.items()}
    assert len(set(rows.values())) == 1, rows  # every signal the same rows
    n = data["t"].shape[0]
    assert n > 0
    np.testing.assert_allclose(np.diff(data["t"]), 1e-3, rtol=1e-9)  # no zeros, no repeats
    assert np.isfinite(data["v"]).all()
    return n


@pytest.mark.timeout(300)
def test_simulate_on_a_full_disk(small_disk) -> None:
    out = small_disk / "sim.h5"
    proc = subprocess.run(
        [sys.executable, "-m", "hil.cli", "simulate", "--brakes", "fom", "--duration", "10",
         "--out", str(out), "--json", "--quiet"],
        capture_output=True, text=True, timeout=280, check=False)
    assert proc.returncode == 1, proc.stderr  # not -11
    summary = json.loads(proc.stdout)
    assert summary["complete"] is False and "No space left" in summary["reason"]
    n = _assert_exact_rows(out)
    assert n < 10001


@pytest.mark.timeout(300)
@pytest.mark.parametrize("pacing, duration", [("fast", "20"), ("realtime", "12")])
def test_host_on_a_full_disk(small_disk, pacing, duration) -> None:
    """In real time the recording is written by a process of its own: its failure ends the run
    the same way as a writer thread's."""
    out = small_disk / "run.h5"
    proc = subprocess.run(
        [sys.executable, "-m", "hil.commands.host", "--spawn-vps", "--pacing", pacing,
         "--brakes", "fom", "--duration", duration, "--out", str(out), "--json", "--quiet"],
        capture_output=True, text=True, timeout=280, check=False)
    assert proc.returncode == 1, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["complete"] is False and "No space left" in summary["reason"]
    n = _assert_exact_rows(out)
    # stopped within a few exchanges of the error, not at the end
    assert n <= summary["steps"] <= n + 1000
    assert read_group(out, "delays")["t"].shape[0] <= n


def _failing(monkeypatch, module, name, after: int) -> None:
    calls = [0]
    original = getattr(module, name)

    def wrapper(*args, **kwargs):
        calls[0] += 1
        if calls[0] > after:
            raise OSError(5, "Input/output error")
        return original(*args, **kwargs)

    monkeypatch.setattr(module, name, wrapper)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("output", ["hdf5", "frames", "rerun"])
def test_writer_error_stops_the_host(output, virtual_channel, tmp_path, monkeypatch) -> None:
    """EIO in the middle of the run, injected in each writer: exit reason, files readable."""
    import hil.host.recording.hdf5 as hdf5

    config = HostConfig(bus=f"virtual:{virtual_channel}", brakes="fom", duration=5.0,
                        pacing="fast", sync="lockstep", out=tmp_path / "run.h5",
                        log_frames=tmp_path / "frames.blf", rerun_file=tmp_path / "run.rrd")
    with bench_in_thread(virtual_channel), Host(config, FOM) as host:
        if output == "hdf5":
            _failing(monkeypatch, hdf5, "_put", after=18)  # the second block (13 + 5 per block)
        elif output == "frames":
            _failing(monkeypatch, host.outputs.frame_log._writer, "on_message_received", after=2500)
        else:
            _failing(monkeypatch, host.outputs.streamer._rr, "send_columns", after=40)
        result = host.run()
    assert result.complete is False
    assert "Input/output error" in result.reason
    assert result.steps < 5000
    data, attrs = read_recording(tmp_path / "run.h5")
    assert attrs["complete"] is False
    assert data["t"].shape[0] <= result.steps
    if output == "hdf5":  # exactly the rows handed to the recorder before the error
        kept = int(re.search(r"recording failed after (\d+) rows", attrs["incomplete_reason"])[1])
        assert data["t"].shape[0] == kept > 0
        assert np.isfinite(data["v"]).all()


@pytest.mark.timeout(300)
def test_study_run_store_on_a_full_disk(small_disk) -> None:
    """Three stored runs do not fit: each is either whole (complete, every row) or reported
    failed with the reason, nothing on disk claims otherwise, no worker crashes, and a resume
    reuses the whole ones and tries the others again."""
    from hil.offline.study import StudyConfig, run_study

    cfg = StudyConfig(prototypes=3, configs=("fom",), out=small_disk / "s", jobs=1,
                      duration=4.0, progress=False)  # ~420 KiB per run in chunked form
    result = run_study(cfg, build_slots=lambda config: FOM)
    hit = 0
    for run in result.runs:
        if run.complete:
            data, attrs = read_recording(run.path)
            assert attrs["complete"] is True and data["t"].shape == (4001,)
            hit += "rewritten_after" in attrs
        else:
            hit += 1
            assert "No space left on device" in run.reason  # not a crashed worker
            if run.path.exists():
                assert read_recording(run.path)[1]["complete"] is False
    assert hit >= 1  # the disk really filled up
    again = run_study(cfg, build_slots=lambda config: FOM)
    assert again.summary()["runs"]["reused"] == sum(r.complete for r in result.runs)
