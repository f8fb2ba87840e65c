"""A bench or a host stopped by its operator (SIGINT / SIGTERM) stops honestly.

The bench ramps its torque to its safe state, says so on the bus (BenchStatus SAFE_STOP, reason
``operator_stop``), writes its summary and exits 130 / 143; the host names it: "bench stopped by
its operator", not "bench lost". A host ended by Ctrl-C prints the summary of the exchanges it
ran, in JSON and in text, with their statistics.
"""

from __future__ import annotations

import _thread
import json
import signal

import pytest

from hil.commands import host as host_cli
from hil.host.loop import Host, HostConfig
from hil.host.recording.hdf5 import read_recording
from hil.link.bus import private_spec
from tests.faults.conftest import after_exchange

RATE_HZ = 200.0
STOP_AT = 200  # 1 s at 200 Hz


@pytest.mark.timeout(60)
@pytest.mark.parametrize(("signum", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_bench_stopped_by_its_operator(signum, code, emulator, linear_rom_slots,
                                       tmp_path) -> None:
    spec = str(private_spec())
    emu = emulator("--bus", spec, "--mode", "free", "--json", "--idle-timeout", "30")
    config = HostConfig(bus=spec, brakes="pce", duration=6.0, rate_hz=RATE_HZ,
                        pacing="realtime", sync="free", out=tmp_path / "run.h5")
    with Host(config, linear_rom_slots) as host:
        with after_exchange(host, STOP_AT, lambda: emu.signal(signum)):
            result = host.run()
    assert emu.finish(exit_within=10.0) == code, emu.stderr
    bench = emu.summary()
    assert bench["reason"] == "operator_stop" and bench["safe_stops"] == 1, bench
    assert bench["torque_scale"] == 0.0 and bench["ramp_done_periods"] > 0, bench
    assert not result.complete
    assert "bench stopped by its operator" in result.reason, result.reason
    assert "bench lost" not in result.reason
    assert "bench stopped by its operator" in read_recording(tmp_path / "run.h5")[1][
        "incomplete_reason"]


class _CtrlCHost(Host):
    """The host, interrupted by a Ctrl-C (SIGINT to the main thread) after STOP_AT exchanges."""

    def run(self):
        with after_exchange(self, STOP_AT, lambda: _thread.interrupt_main(signal.SIGINT)):
            return super().run()


@pytest.mark.timeout(90)
@pytest.mark.parametrize("mode", ["json", "text"])
def test_host_summary_after_ctrl_c(mode, emulator, tmp_path, capsys, monkeypatch) -> None:
    """Before, `--json` said "steps": 0 with no statistics while the HDF5 held the exchanges,
    and the text mode printed no summary at all."""
    spec = str(private_spec())
    emulator("--bus", spec, "--mode", "free", "--idle-timeout", "30")
    out = tmp_path / "run.h5"
    argv = ["--bus", spec, "--brakes", "fom", "--duration", "20", "--exchange-rate", "200",
            "--out", str(out), *(["--json", "--quiet"] if mode == "json" else [])]
    monkeypatch.setattr(host_cli, "Host", _CtrlCHost)
    assert host_cli.main(argv) == 130
    rows = read_recording(out)[0]["t"].size
    captured = capsys.readouterr()
    if mode == "json":
        summary = json.loads(captured.out.strip().splitlines()[-1])
        assert summary["exit_code"] == 130 and not summary["complete"]
        assert summary["steps"] > 0 and abs(summary["steps"] - rows) <= 1
        assert summary["rtt_us"]["p50"] is not None and "deadline_misses" in summary
        assert "SIGINT received" in summary["reason"]
        assert summary["verdict"]["status"] == "INVALID"
    else:
        assert f"{rows - 1} exchanges" in captured.out or f"{rows} exchanges" in captured.out
        assert "complete=False" in captured.out
        assert "verdict: INVALID" in captured.out
