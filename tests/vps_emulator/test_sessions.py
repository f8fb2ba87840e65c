"""A hand-started bench serves host session after session; a second host on its bus is refused."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time

import can
import pytest

from hil.link.bus import AUTO_GROUP, open_bus, private_spec
from hil.link.contract import load_contract
from tests.faults.conftest import PROJECT_ROOT


def _host(spec: str, *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "hil.commands.host", "--bus", spec, "--sync", "lockstep",
         "--pacing", "fast", "--brakes", "fom", "--duration", "0.2", "--json", "--quiet",
         *extra], capture_output=True, text=True, timeout=120, check=False, cwd=PROJECT_ROOT)


@pytest.mark.timeout(240)
def test_one_bench_serves_two_sessions_and_keeps_running() -> None:
    spec = str(private_spec())
    assert spec.startswith(f"udp_multicast:{AUTO_GROUP}")
    bench = subprocess.Popen([sys.executable, "-m", "vps_emulator", "--bus", spec, "--json"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             cwd=PROJECT_ROOT)
    try:
        for session in range(2):
            proc = _host(spec)
            assert proc.returncode == 0, f"session {session}: {proc.stderr}"
            assert json.loads(proc.stdout)["complete"] is True
        # the contract's load said at the start and in the summary: a simulated bus is told
        # what a real CAN bus would carry
        assert ("bus load 30 % of 1 Mbit/s classic CAN at 1000 Hz (on a real CAN bus; this one "
                "is simulated)") in proc.stderr
        load = json.loads(proc.stdout)["bus_load"]
        assert load["kind"] == "1 Mbit/s classic CAN" and load["real_can"] is False
        assert bench.poll() is None, "the bench exited after serving"
    finally:
        bench.terminate()
        out, err = bench.communicate(timeout=30)
    assert f"vps-emulator: bus {spec}" in err
    summary = json.loads(out)
    # terminated by its operator between sessions: 128 + SIGTERM, the reason said
    assert summary["exit_code"] == 143 and summary["steps"] > 0
    assert summary["reason"] == "operator_stop"


@pytest.mark.timeout(120)
def test_a_second_host_on_an_occupied_bus_is_refused() -> None:
    spec = str(private_spec())
    contract = load_contract()
    tx = contract.command.sender_state()
    stop = threading.Event()

    def other_host() -> None:  # another host's commands at 1 kHz
        with open_bus(spec) as bus:
            k = 0
            while not stop.is_set():
                bus.send(can.Message(arbitration_id=contract.command.frame_id, is_extended_id=False,
                                     data=tx.pack(k % 256, 0.0, 0.0, 0.0)))
                k += 1
                time.sleep(1e-3)

    thread = threading.Thread(target=other_host, name="other-host")
    thread.start()
    try:
        proc = _host(spec)
    finally:
        stop.set()
        thread.join(timeout=10)
    assert proc.returncode == 2, proc.stderr
    assert "is in use by another host" in proc.stderr and "--bus" in proc.stderr
    assert json.loads(proc.stdout)["exit_code"] == 2


@pytest.mark.timeout(120)
def test_a_second_authenticated_host_is_refused_at_once(tmp_path) -> None:
    """Authenticated mode: another host's run (its own session's MACs, the same key) is on the
    bus. The bench could not answer our offer with a refusal we can verify, so the host must see
    the other host itself before it offers: refused in well under its 30 s start timeout."""
    from hil.link.auth import Authenticator

    key = tmp_path / "bench.key"
    key.write_bytes(bytes(range(32)))
    key.chmod(0o600)
    spec = str(private_spec())
    contract = load_contract()
    auth = Authenticator(key.read_bytes(), contract)
    auth.set_session(0x5EED1234)  # the other run's session
    tx = contract.command.sender_state(0x5EED1234)
    stop = threading.Event()

    def other_host() -> None:
        with open_bus(spec) as bus:
            k = 0
            while not stop.is_set():
                pdu = tx.pack(k % 256, 0.0, 0.0, 0.0)
                bus.send(can.Message(arbitration_id=contract.command.frame_id, is_fd=True,
                                     is_extended_id=False,
                                     data=auth.protect(contract.command.frame_id, pdu)))
                k += 1
                time.sleep(1e-3)

    thread = threading.Thread(target=other_host, name="other-authenticated-host")
    thread.start()
    try:
        proc = _host(spec, "--auth", str(key))
    finally:
        stop.set()
        thread.join(timeout=10)
    assert proc.returncode == 2, proc.stderr
    # the busy-bus refusal (before any offer), not "bench did not reach ready" after 30 s
    assert "is in use by another host" in proc.stderr
    assert "did not reach" not in proc.stderr
