"""`hil` ends on SIGTERM and SIGHUP as on Ctrl-C: outputs flushed, marked, exit 128 + N.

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
