"""The host killed (SIGKILL) or frozen (SIGSTOP): the bench's watchdog enters safe stop 50 ms (the
default; 10 of its periods at 200 Hz) after its first reply to the host's last command, ramps the
output torque to zero and says so in its BenchStatus frames.

Three processes on the loopback transport: `vps-emulator` (free mode), `hil-host` (subprocess,
200 Hz, see test_bench_lost.py for the rate) and an observer bus client in this test that records
every frame.
"""

from __future__ import annotations

import signal
import subprocess
import sys

import pytest

from hil.host.loop import HostConfig
from hil.link.contract import Reason, State, load_contract
from tests.faults.conftest import PROJECT_ROOT, BusObserver, wait_for

RATE_HZ = 200.0
#: the default watchdog (50 ms) as the bench counts it at RATE_HZ
WATCHDOG_PERIODS = HostConfig(rate_hz=RATE_HZ).bench_watchdog_periods


def _host(spec: str, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "hil.commands.host", "--bus", spec, "--brakes", "fom", "--rate",
         str(RATE_HZ), "--duration", "5", "--quiet", *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True,
        cwd=PROJECT_ROOT)


def _safe_stop_figures(obs: BusObserver) -> dict[str, object]:
    """From the frames on the bus: bench periods between the host's last command and the
    SAFE_STOP status, and the torque ramp after it."""
    c = load_contract()
    frames = list(obs.frames)
    last_cmd = max(i for i, f in enumerate(frames) if f[1] == c.command.frame_id)
    stop_at = next(i for i, f in enumerate(frames) if f[1] == c.bench_status.frame_id
                   and f[3] is not None and f[3][0] == State.SAFE_STOP)
    between = [f for f in frames[last_cmd + 1:stop_at] if f[1] == c.feedback.frame_id]
    after = [f[3][2] for f in frames[stop_at:] if f[1] == c.feedback.frame_id][:4]
    return {"periods_to_safe_stop": len(between), "reason": Reason(frames[stop_at][3][1]),
            "ramp_tau_vd": after, "before_tau_vd": between[-1][3][2] if between else None}


@pytest.mark.timeout(90)
@pytest.mark.parametrize("fault", ["sigkill", "sigstop"])
def test_bench_safe_stops_when_host_lost(fault, loopback, emulator) -> None:
    c = load_contract()
    emu = emulator("--bus", loopback.spec, "--mode", "free", "--json")
    with BusObserver(loopback.spec) as obs:
        extra = ("--inject", "crash@1s") if fault == "sigkill" else ()
        host = _host(loopback.spec, *extra)
        try:
            if fault == "sigstop":
                assert wait_for(lambda: len(obs.of(c.command.frame_id)) >= 200, 40.0)
                host.send_signal(signal.SIGSTOP)
            else:
                host.wait(timeout=40.0)
                assert host.returncode == -signal.SIGKILL, host.communicate()  # died by SIGKILL
            assert wait_for(lambda: any(f[3] is not None and f[3][0] == State.SAFE_STOP
                                        for f in obs.of(c.bench_status.frame_id)), 5.0)
            # the ramp: ramp_periods (2) feedback frames after the SAFE_STOP status
            assert wait_for(lambda: len(_safe_stop_figures(obs)["ramp_tau_vd"]) >= 2, 2.0)
            figures = _safe_stop_figures(obs)
            if fault == "sigstop":  # the host resumes, sees the bench in safe stop and stops
                host.send_signal(signal.SIGCONT)
                _, stderr = host.communicate(timeout=30.0)
                assert host.returncode == 1
                lines = stderr.strip().splitlines()
                assert "bench entered safe_stop (watchdog)" in lines[-1]
                # the silence was the host's own: it says so, with its wake-up gap
                assert "after this host had not run for" in lines[-1]
        finally:
            if host.poll() is None:
                host.send_signal(signal.SIGCONT)
                host.kill()
            host.communicate()
    emu.finish()
    summary = emu.summary()
    print(f"fault-figures {fault} bench_safe_stop_periods={summary['safe_stop_periods']}")
    print(f"fault-figures {fault} bus_periods_to_safe_stop={figures['periods_to_safe_stop']}")
    assert figures["reason"] == Reason.WATCHDOG
    # on the bus: feedback frames between the last command and the SAFE_STOP status; one more
    # than the bench's periods when that command landed after its tick's drain
    assert WATCHDOG_PERIODS == 10
    assert figures["periods_to_safe_stop"] <= WATCHDOG_PERIODS + 1
    assert summary["state"] == "safe_stop" and summary["reason"] == "watchdog"
    # its own figure: the silence since its first reply after the last command, at least the
    # limit, at most one period and one platform stall (8 ms) more
    limit_ms = WATCHDOG_PERIODS * 1e3 / RATE_HZ
    assert limit_ms <= summary["safe_stop_silence_ms"] <= limit_ms + 1e3 / RATE_HZ + 8.0
    assert WATCHDOG_PERIODS <= summary["safe_stop_periods"] <= WATCHDOG_PERIODS + 2
    assert summary["ramp_done_periods"] == 2 and summary["torque_scale"] == 0.0
    ramp = figures["ramp_tau_vd"]
    # at t = 1 s the clutch is open and the torque is already 0: the ramp's values are checked
    # with a loaded node in tests/vps_emulator/test_node.py; here: it ends at exactly 0
    assert ramp[1] == 0.0 and abs(ramp[0]) <= abs(figures["before_tau_vd"]) / 2 + 1e-3
