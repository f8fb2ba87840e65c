"""`hil` ends on SIGTERM and SIGHUP as on Ctrl-C: outputs flushed, marked, exit 128 + N; the
signal reaches long work (compiled calls bounded in compute, a signal that lands in a
finaliser delivered again).

Not dying of SIGTERM (exit -15) with no message, no ``incomplete_reason`` and the rows of the
last chunk lost.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.timeout(240)
@pytest.mark.parametrize(("signum", "code"), [(signal.SIGTERM, 143), (signal.SIGHUP, 129),
                                              (signal.SIGINT, 130)])
def test_simulate_signal_flushes_and_marks(tmp_path, signum, code):
    out = tmp_path / "s.h5"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        # the 1 us reference FOM takes ~25 s for 45 s: the signal lands inside the run
        [sys.executable, "-m", "hil.cli", "simulate", "--brakes", "fom-reference", "--duration",
         "45",
         "--quiet", "--out", str(out)], env=env, cwd=tmp_path,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    try:
        deadline = time.monotonic() + 200
        while not out.exists() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.2)
        time.sleep(1.5)  # some chunks recorded
        os.kill(proc.pid, signum)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    name = signal.Signals(signum).name
    assert proc.returncode == code, err
    assert f"{name} received; outputs flushed and marked incomplete" in err.decode()
    with h5py.File(out, "r") as f:
        assert not f.attrs["complete"]
        assert name in f.attrs["incomplete_reason"]
        t = f["t"][:]
        assert 0 < len(t) < 45_001
        # exactly the rows produced: consecutive exchanges, no padding
        np.testing.assert_allclose(t, np.arange(len(t)) * 1e-3, atol=1e-9)
        assert not np.isnan(f["v"][:]).any()


def _hour_csv(tmp_path: Path) -> Path:
    csv = tmp_path / "hour.csv"
    csv.write_text("t,thr,F_br\n0,0,0\n10,0.5,0\n3600,0.5,0\n")
    return csv


@pytest.mark.timeout(300)
def test_sigint_ends_an_hour_long_simulation_at_once(tmp_path):
    """The functional promise: Ctrl-C during a 3600 s run ends it with a readable file marked
    incomplete. The bound is generous (this VM stalls, and the CPU is shared); the
    reaction itself is one compiled call (models.hybrid.MAX_CALL_S) plus the flush."""
    out = tmp_path / "hour.h5"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "hil.cli", "simulate", "--scenario", str(_hour_csv(tmp_path)),
         "--quiet", "--out", str(out)], env=env, cwd=tmp_path,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    try:
        deadline = time.monotonic() + 240
        while not out.exists() and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.1)
        time.sleep(2.0)  # rows of the hour being computed
        sent = time.monotonic()
        os.kill(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
        gone_after = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err
    assert gone_after < 15.0, gone_after
    with h5py.File(out, "r") as f:
        assert not f.attrs["complete"] and "SIGINT" in f.attrs["incomplete_reason"]
        t = f["t"][:]
        assert 0 < len(t) < 3_600_001
        np.testing.assert_allclose(t, np.arange(len(t)) * 1e-3, atol=1e-6)


def test_compiled_calls_are_bounded_in_compute_not_only_in_simulated_time(monkeypatch):
    """A chunk that would take longer than MAX_CALL_S runs as several compiled calls, however
    long ``chunk`` is (on_chunk still at the chunk's end); the result does not depend on how
    the run was split."""
    import models.hybrid
    from models.hybrid import HybridModel
    from models.parameters import PrototypeParameters

    kernel = models.hybrid.run_offline

    def run(max_call_s: float) -> tuple[int, list[int], np.ndarray]:
        calls, chunks = [], []

        def counted(*args):
            calls.append(1)
            return kernel(*args)

        model = HybridModel(PrototypeParameters.nominal())  # (its warm-up call not counted)
        monkeypatch.setattr(models.hybrid, "MAX_CALL_S", max_call_s)
        monkeypatch.setattr(models.hybrid, "run_offline", counted)
        record = model.run(0.2, chunk=0.1, on_chunk=lambda done, rec: chunks.append(done))
        return len(calls), chunks, record

    calls, chunks, split = run(1e-12)  # every call over budget: one exchange each after the first
    assert calls == 1 + (200 - models.hybrid.FIRST_CALL_EXCHANGES)
    assert chunks == [100, 200]
    whole_calls, whole_chunks, whole = run(3600.0)
    assert whole_calls <= 4 and whole_chunks == [100, 200]
    np.testing.assert_array_equal(split, whole)


def test_a_signal_swallowed_by_a_finaliser_is_delivered_again():
    """Python ignores an exception raised in ``__del__`` or a weakref callback; a signal that
    lands there must still end the command (seen: a 3600 s run went on to its end, exit 0)."""
    from hil.commands import _signals

    class Finalised:
        def __del__(self) -> None:
            signal.raise_signal(signal.SIGINT)  # the handler runs here, inside the finaliser
            for _ in range(100):
                pass

    restore = _signals.install()
    try:
        with pytest.raises(_signals.Terminated, match="SIGINT"):
            obj = Finalised()
            del obj
            deadline = time.monotonic() + 30.0
            while time.monotonic() < deadline:
                time.sleep(0.001)
    finally:
        restore()


@pytest.mark.slow  # builds ROMs first (~16 s); the signals in the loop are checked quickly
@pytest.mark.timeout(120)
def test_hil_host_signalled_while_building_a_missing_rom_exits_143_without_traceback(tmp_path):
    """The ROMs a host needs are built before its bus opens (tens of seconds): a SIGTERM there
    ends it like one in the loop, with a one-line reason, not a ``Terminated`` traceback."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-m", "hil.commands.host", "--brakes", "pce", "--roms",
         str(tmp_path / "roms"), "--duration", "1", "--quiet"], env=env, cwd=tmp_path,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while not (tmp_path / "roms").exists() and time.monotonic() < deadline \
                and proc.poll() is None:
            time.sleep(0.1)
        time.sleep(1.0)  # inside the front brake's design (200 FOM settles)
        os.kill(proc.pid, signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    text = err.decode()
    assert proc.returncode == 143, text
    assert "Traceback" not in text
    assert "SIGTERM received while setting up; nothing was run" in text
