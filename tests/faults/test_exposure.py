"""Nothing listens on a non-loopback interface by default: a host + emulator run on the default
bus (auto: interface-local UDP multicast, no TCP server) has every LISTEN socket of its
processes on 127.0.0.1/::1."""

from __future__ import annotations

import subprocess
import sys
import time

import psutil
import pytest

from tests.faults.conftest import PROJECT_ROOT

LOOPBACK = ("127.0.0.1", "::1")


def _listening(root: psutil.Process) -> list[tuple[int, str, int]]:
    found = []
    for proc in [root, *root.children(recursive=True)]:
        try:
            for conn in proc.net_connections(kind="inet"):
                if conn.status == psutil.CONN_LISTEN:
                    found.append((proc.pid, conn.laddr.ip, conn.laddr.port))
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
    return found


@pytest.mark.timeout(90)
def test_default_run_listens_on_loopback_only() -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "hil.commands.host", "--spawn-vps", "--brakes", "fom", "--rate", "200",
         "--duration", "3", "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True,
        cwd=PROJECT_ROOT)
    seen: set[tuple[int, str, int]] = set()
    n_procs = 0
    try:
        root = psutil.Process(proc.pid)
        deadline = time.monotonic() + 60
        while proc.poll() is None and time.monotonic() < deadline:
            seen.update(_listening(root))
            n_procs = max(n_procs, 1 + len(root.children(recursive=True)))
            time.sleep(0.1)
    finally:
        _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 0, stderr
    assert n_procs >= 2  # host and the emulator were both watched
    # the default bus needs no server: nothing listens at all (and never off loopback)
    assert all(ip in LOOPBACK for _, ip, _ in seen), seen
