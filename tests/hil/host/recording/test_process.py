"""The recorders in a process of their own: what the loop publishes in shared memory is what
the files hold, a host that dies leaves finished files marked incomplete, a writer that dies is
reported, and nothing is left in /dev/shm."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import psutil
import pytest

from hil.host.recording.hdf5 import read_group, read_recording
from hil.host.recording.outputs import OutputPaths
from hil.host.recording.process import HOST_GONE, OutputProcess, SharedRun
from hil.host.signals import DELAY_UNITS, SIGNAL_UNITS

N = 2500


def _filled(rows: int) -> SharedRun:
    shared = SharedRun(N + 1, len(SIGNAL_UNITS), N)
    shared.signals[:rows] = np.arange(rows)[:, None] * 0.5
    shared.signals[:rows, 0] = np.arange(rows) * 1e-3
    shared.delays[:rows] = np.arange(rows)[:, None] * 2.0
    return shared


def _outputs(tmp_path: Path, shared: SharedRun, **paths) -> OutputProcess:
    return OutputProcess(OutputPaths(out=tmp_path / "run.h5", **paths), shared=shared,
                         signal_names=list(SIGNAL_UNITS), period_s=1e-3,
                         metadata={"source": "test"}, recording_attrs={"prototype": "{}"})


def _left_in_shm(shared: SharedRun) -> bool:
    return Path(shared.spec.path).exists()


def test_a_shared_run_is_the_same_memory_in_both_mappings() -> None:
    shared = SharedRun(11, 3, 10)
    assert np.isnan(shared.signals).all() and np.isnan(shared.delays).all()
    other = SharedRun.attach(shared.spec)
    shared.signals[4, 2] = 7.0
    other.delays[9, 3] = -1.0
    shared.set_problem("recording writer failed: disk full")
    assert other.signals[4, 2] == 7.0 and shared.delays[9, 3] == -1.0
    assert other.problem() == "recording writer failed: disk full"
    shared.unlink()
    assert not _left_in_shm(shared)
    shared.header[0] = 5  # still mapped after the name is gone
    assert other.rows_done == 5


@pytest.mark.timeout(120)
def test_the_writer_process_writes_what_the_loop_published(tmp_path) -> None:
    shared = _filled(2000)
    outputs = _outputs(tmp_path, shared)
    assert not _left_in_shm(shared)  # the name goes as soon as both have it mapped
    assert outputs.records and outputs.problem() == ""
    for k in range(1999):
        outputs.progress(k)
    time.sleep(0.3)  # the writer takes its blocks while the loop goes on
    outputs.close(rows=2000, complete=True, attrs={"frames_sent": 3})
    data, attrs = read_recording(tmp_path / "run.h5")
    assert attrs["complete"] is True and attrs["frames_sent"] == 3
    for j, name in enumerate(SIGNAL_UNITS):
        np.testing.assert_array_equal(data[name], shared.signals[:2000, j])
    delays = read_group(tmp_path / "run.h5", "delays")
    for j, name in enumerate(DELAY_UNITS):
        np.testing.assert_array_equal(delays[name], shared.delays[:2000, j])
    assert outputs.problem() == ""


@pytest.mark.timeout(120)
def test_a_host_that_dies_leaves_the_rows_it_published_marked_incomplete(tmp_path) -> None:
    shared = _filled(1500)
    outputs = _outputs(tmp_path, shared)
    outputs.progress(1499)  # rows_done 1500
    outputs._conn.close()  # what the writer sees when the host process is gone
    assert outputs._process.wait(60) == 0
    data, attrs = read_recording(tmp_path / "run.h5")
    assert attrs["complete"] is False and attrs["incomplete_reason"] == HOST_GONE
    assert data["t"].shape == (1500,)
    np.testing.assert_array_equal(data["t"], shared.signals[:1500, 0])


@pytest.mark.timeout(120)
def test_a_writer_process_that_dies_is_reported(tmp_path) -> None:
    shared = _filled(10)
    outputs = _outputs(tmp_path, shared)
    os.kill(outputs._process.pid, signal.SIGKILL)
    outputs._process.wait(30)
    assert outputs.problem() == "output writer process ended unexpectedly (exit code -9)"
    with pytest.raises(OSError, match="ended unexpectedly"):
        outputs.close(rows=10)


@pytest.mark.timeout(120)
def test_an_output_that_cannot_be_opened_is_said_at_start(tmp_path) -> None:
    shared = _filled(10)
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(OSError, match="File exists"):
        OutputProcess(OutputPaths(out=blocker / "run.h5", log_frames=tmp_path / "frames.blf"),
                      shared=shared, signal_names=list(SIGNAL_UNITS), period_s=1e-3,
                      metadata={}, recording_attrs={})
    assert not _left_in_shm(shared)
    # the frame log kept in this process is closed too
    assert not [t for t in threading.enumerate() if t.name == "host-outputs"]


@pytest.mark.timeout(180)
def test_a_killed_host_leaves_a_finished_recording(tmp_path) -> None:
    out = tmp_path / "run.h5"
    log = tmp_path / "host.log"
    with log.open("wb") as stderr:
        host = subprocess.Popen(
            [sys.executable, "-m", "hil.commands.host", "--spawn-vps", "--pacing", "realtime",
             "--brakes", "fom", "--duration", "45", "--out", str(out), "--quiet"],
            stdout=subprocess.DEVNULL, stderr=stderr)
    family: list[psutil.Process] = []
    try:
        deadline = time.monotonic() + 120
        writer = None
        while writer is None and time.monotonic() < deadline and host.poll() is None:
            time.sleep(0.2)
            family = psutil.Process(host.pid).children()
            writer = next((p for p in family
                           if "hil.host.recording.process" in " ".join(p.cmdline())), None)
        assert writer is not None, f"no writer process; host: {_ended(host, log)}"
        # the loop has run once the writer's first block of rows reached the file: its
        # datasets' first chunks (32 KiB each) make it grow by far more than its attributes do
        while (not (out.exists() and out.stat().st_size > 200_000)
               and time.monotonic() < deadline and host.poll() is None):
            time.sleep(0.1)
        assert out.exists() and out.stat().st_size > 200_000, \
            f"the run wrote no rows; host: {_ended(host, log)}"
        time.sleep(1.0)  # and goes on for a while
        assert host.poll() is None, f"the host ended before it was killed: {_ended(host, log)}"
        host.kill()
        host.wait()
        others = [p for p in family if p.pid != writer.pid]
        for bench in others:  # it would end on the host's silence, after its idle timeout
            bench.kill()
        psutil.wait_procs(others, timeout=30)
        writer.wait(60)
    finally:
        _end_all(host, family)
    data, attrs = read_recording(out)
    assert attrs["complete"] is False and attrs["incomplete_reason"] == HOST_GONE
    assert data["t"].shape[0] > 1000
    np.testing.assert_allclose(np.diff(data["t"]), 1e-3, rtol=1e-9)
    assert np.isfinite(data["v"]).all()


def _ended(host: subprocess.Popen, log: Path) -> str:
    """How the host stands, with the end of what it wrote to stderr."""
    code = host.poll()
    tail = log.read_text(errors="replace")[-800:].strip()
    return f"{'running' if code is None else f'exit {code}'}; stderr: {tail or '(none)'}"


def _end_all(host: subprocess.Popen, family: list[psutil.Process]) -> None:
    """Kill and reap the host and the children it had, whatever the test's path was."""
    if host.poll() is None:
        host.kill()
    host.wait()
    for child in family:
        try:
            child.kill()
        except psutil.NoSuchProcess:
            pass
    psutil.wait_procs(family, timeout=30)
