"""The bench killed (SIGKILL), frozen (SIGSTOP) or its bus gone, across two real processes.

The emulator runs as a subprocess (free mode, its own real-time clock) on a bus of the pair's own
(the loopback transport where its server dying is the fault); the host runs in this process
(real-time pacing, free sync, ROM-cost brakes) with every output on. The host must stop once the
oldest unanswered command has waited longer than the feedback timeout (default 50 ms = 10 periods
at 200 Hz), integrate nothing after, and leave every output flushed, readable and marked
incomplete. The promise is in time: the wait the rule measured at the stop lies between the
timeout and the timeout plus two periods (checked at every wake-up, the host's own stalls longer
than two periods excused), whatever the VM's stalls do to the count of exchanges (a stall of the
host adds exchanges to that count, not wait: 12 periods for 53 ms in one CI run).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import pytest

from hil.host.loop import FEEDBACK_TIMEOUT_MS, Host, HostConfig
from hil.link.bus import private_spec
from tests.faults.conftest import PROJECT_ROOT, after_exchange, assert_outputs_incomplete

RATE_HZ = 200.0
#: the default feedback timeout in exchanges at RATE_HZ
TIMEOUT_PERIODS = round(FEEDBACK_TIMEOUT_MS * 1e-3 * RATE_HZ)
#: exchange after which the fault is applied (1 s at 200 Hz)
FAULT_AT = 200
PERIOD_MS = 1e3 / RATE_HZ


def assert_detected_in_time(detection_ms: float, periods: int) -> None:
    """The feedback timeout's promise: caught after the timeout, within two periods of it."""
    assert FEEDBACK_TIMEOUT_MS < detection_ms <= FEEDBACK_TIMEOUT_MS + 2 * PERIOD_MS
    # the exchanges counted cannot be fewer than the timeout's: the loop catches up after lateness
    assert periods >= TIMEOUT_PERIODS


def _config(spec: str, tmp_path) -> HostConfig:
    return HostConfig(bus=spec, brakes="pce", duration=4.0, rate_hz=RATE_HZ, pacing="realtime",
                      sync="free", out=tmp_path / "run.h5", rerun_file=tmp_path / "run.rrd",
                      log_frames=tmp_path / "frames.blf")


@pytest.mark.timeout(60)
@pytest.mark.parametrize("fault", ["sigkill", "sigstop", "bus_gone"])
def test_host_detects_lost_bench(fault, loopback, emulator, linear_rom_slots, tmp_path) -> None:
    # the default kind of bus (a pair of its own); the relay only where its server is the fault
    spec = loopback.spec if fault == "bus_gone" else str(private_spec())
    emu = emulator("--bus", spec, "--mode", "free", "--json", "--idle-timeout", "30")
    fault_k: list[int] = []

    def apply_fault() -> None:
        fault_k.append(host.rows_done)
        if fault == "sigkill":
            emu.signal(signal.SIGKILL)
        elif fault == "sigstop":
            emu.signal(signal.SIGSTOP)
        else:  # the bus server process dies: every client's connection drops
            os.kill(loopback.pid, signal.SIGKILL)

    with Host(_config(spec, tmp_path), linear_rom_slots) as host:
        with after_exchange(host, FAULT_AT, apply_fault):
            result = host.run()
    assert fault_k, f"the fault was never applied: {result.reason}"
    assert not result.complete
    assert result.stop_exchange >= fault_k[0], f"stopped before the fault: {result.reason}"
    # detection, counted in exchange periods from the last answered exchange
    periods = result.stop_exchange - result.last_answered - 1
    print(f"fault-figures {fault} detection_periods={result.detection_periods} "
          f"detection_ms={result.detection_ms:.1f} stall_excused_ms={result.stall_excused_ms:.1f} "
          f"last_answered={result.last_answered} stop={result.stop_exchange} "
          f"fault_at={fault_k[0]}")
    if fault == "bus_gone":
        assert "bus lost" in result.reason
        # the relay's clients notice a dead server late; still within the feedback timeout
        assert 0 <= result.detection_periods <= TIMEOUT_PERIODS
    else:
        assert "bench lost" in result.reason and "no valid feedback for" in result.reason
        assert f"no valid feedback for {result.detection_ms:.1f} ms" in result.reason
        assert_detected_in_time(result.detection_ms, result.detection_periods)
    assert periods == result.detection_periods
    assert result.steps == result.stop_exchange  # nothing integrated after the detection
    assert_outputs_incomplete(result, tmp_path / "run.h5", tmp_path / "run.rrd",
                              tmp_path / "frames.blf")
    code = emu.finish(exit_within=10.0 if fault == "bus_gone" else 0.0)
    if fault == "sigkill":
        assert code == -signal.SIGKILL
    elif fault == "bus_gone":
        assert code == 1 and "lost" in emu.stderr


@pytest.mark.timeout(90)
def test_cli_bench_crash_exit_code_and_outputs(tmp_path) -> None:
    """`hil-host --spawn-vps --inject-vps crash@1s`: exit 1, one-line reason, outputs marked."""
    out, rrd, blf = tmp_path / "run.h5", tmp_path / "run.rrd", tmp_path / "frames.blf"
    proc = subprocess.run(
        [sys.executable, "-m", "hil.commands.host", "--bus", "auto", "--spawn-vps",
         "--brakes", "fom",
         "--rate", str(RATE_HZ), "--duration", "4", "--inject-vps", "crash@1s", "--out", str(out),
         "--rerun", str(rrd), "--log-frames", str(blf), "--json", "--quiet"],
        capture_output=True, text=True, timeout=80, check=False, cwd=PROJECT_ROOT)
    assert proc.returncode == 1, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert lines[0].startswith("hil-host: bus udp_multicast:ff01::")  # the resolved bus
    assert lines[-1].startswith("hil-host: run incomplete: no valid feedback")
    # in between only the start-up lines of both sides (the child shares stderr)
    assert all(line.startswith(("hil-host: bus load", "hil-host: waiting for the bench on",
                                "vps-emulator: bus"))
               for line in lines[1:-1]), lines
    summary = json.loads(proc.stdout)
    detection = summary["detection_periods"]
    assert summary["complete"] is False
    assert_detected_in_time(summary["detection_ms"], detection)
    assert summary["stop_exchange"] - summary["last_answered_exchange"] - 1 == detection
    # the bench crashed at its simulated 1 s, i.e. around exchange 200
    assert 190 <= summary["stop_exchange"] <= 215

    class _R:  # the fields assert_outputs_incomplete reads
        reason = summary["reason"]
        steps = summary["steps"]
        frames_sent = summary["frames_sent"]

    assert_outputs_incomplete(_R, out, rrd, blf)
