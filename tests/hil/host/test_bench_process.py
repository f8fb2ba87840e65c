"""The bench as a child process: started with the host's settings, watched, stopped."""

from __future__ import annotations

import time

import pytest

from hil.host.bench_process import BenchProcess


def test_command_line_carries_the_host_settings(tmp_path) -> None:
    key = tmp_path / "k.key"
    with BenchProcess("nosuch:thing", sync="free", pacing="fast", lockstep_timeout=2.0,
                      inject="drop=0.1", seed=7, auth=key) as bench:
        cmd = bench.command
        assert cmd[cmd.index("--bus") + 1] == "nosuch:thing"
        assert cmd[cmd.index("--mode") + 1] == "free"
        assert cmd[cmd.index("--pacing") + 1] == "fast"
        assert cmd[cmd.index("--inject") + 1] == "drop=0.1"
        assert cmd[cmd.index("--seed") + 1] == "7"
        assert cmd[cmd.index("--auth") + 1] == str(key)
        assert "--exit-on-stop" in cmd


@pytest.mark.timeout(120)
def test_a_bench_that_cannot_start_reports_its_exit_code() -> None:
    bench = BenchProcess("nosuch:thing", sync="lockstep", pacing="realtime",
                         lockstep_timeout=1.0)
    deadline = time.monotonic() + 60.0
    while bench.exit_code is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert bench.exit_code == 2  # vps-emulator: configuration error (the bus)
    bench.close()
    bench.close()  # idempotent
