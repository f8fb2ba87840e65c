"""Nothing is reachable from a non-loopback address by default: a host + emulator run on the
default bus (auto: interface-local UDP multicast, no TCP server) has no TCP listener off
127.0.0.1/::1 and no UDP socket bound to a host address other than loopback (the bus sockets are
bound to the multicast group itself, so a unicast datagram to their port is never read)."""

from __future__ import annotations

import ipaddress
import socket
import subprocess
import sys
import time

import psutil
import pytest

from tests.faults.conftest import PROJECT_ROOT


def _reachable(ip: str) -> bool:
    """A local address a datagram or connection from the network can be addressed to."""
    address = ipaddress.ip_address(ip.split("%")[0])
    return not (address.is_loopback or address.is_multicast)


def _receiving(root: psutil.Process) -> list[tuple[int, str, str, int]]:
    """(pid, kind, address, port) of every TCP listener and every bound UDP socket."""
    found = []
    for proc in [root, *root.children(recursive=True)]:
        try:
            for conn in proc.net_connections(kind="inet"):
                if conn.type == socket.SOCK_STREAM and conn.status == psutil.CONN_LISTEN:
                    found.append((proc.pid, "tcp", conn.laddr.ip, conn.laddr.port))
                elif conn.type == socket.SOCK_DGRAM and conn.laddr:
                    found.append((proc.pid, "udp", conn.laddr.ip, conn.laddr.port))
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
    return found


@pytest.mark.timeout(90)
def test_default_run_listens_on_loopback_only() -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "hil.commands.host", "--spawn-vps", "--brakes", "fom", "--rate",
         "200", "--duration", "3", "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True,
        cwd=PROJECT_ROOT)
    seen: set[tuple[int, str, str, int]] = set()
    n_procs = 0
    try:
        root = psutil.Process(proc.pid)
        deadline = time.monotonic() + 60
        while proc.poll() is None and time.monotonic() < deadline:
            seen.update(_receiving(root))
            n_procs = max(n_procs, 1 + len(root.children(recursive=True)))
            time.sleep(0.1)
    finally:
        _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 0, stderr
    assert n_procs >= 2  # host and the emulator were both watched
    # the bus sockets were seen (the check looked at something), bound to the group
    assert "udp" in {kind for _, kind, _, _ in seen}, seen
    # the default bus needs no server; no socket takes datagrams addressed to this host
    assert not [s for s in seen if _reachable(s[2])], seen


# -- buses whose frames leave the host: a warning naming the network (no such bus is opened) --
@pytest.mark.parametrize(("spec", "words"), [
    ("udp_multicast:239.74.163.2", "IPv4 multicast"),
    ("udp_multicast:ff02::1:2,port=47100", "every host on the network link"),
    ("udp_multicast:ff05::7079", "site-local"),
    ("udp_multicast:ff0e::7079", "global"),
    ("remote:ws://192.0.2.7:54701/", "host 192.0.2.7"),
    ("remote:ws://bench.example:54701/", "host bench.example"),
])
def test_a_bus_that_leaves_the_host_is_opened_with_a_warning(spec, words, monkeypatch,
                                                              caplog) -> None:
    from hil.link import bus as hil_bus

    opened = []
    monkeypatch.setattr(hil_bus.can, "Bus", lambda **kw: opened.append(kw) or "bus")
    with caplog.at_level("WARNING", logger="hil.link.bus"):
        assert hil_bus.open_bus(spec) == "bus"
    assert words in caplog.text and spec.split(":", 1)[1].split(",")[0] in caplog.text
    assert opened  # the mock only: nothing was sent anywhere


@pytest.mark.parametrize("spec", ["udp_multicast:ff01::7079:7468:6f6e", "auto", "virtual:x",
                                  "remote:ws://127.0.0.1:54701/", "remote:ws://[::1]:5/",
                                  "remote:ws://localhost:5/"])
def test_a_bus_that_stays_on_the_host_says_nothing(spec, monkeypatch, caplog) -> None:
    from hil.link import bus as hil_bus

    monkeypatch.setattr(hil_bus.can, "Bus", lambda **kw: "bus")
    monkeypatch.setattr(hil_bus, "vcan_available", lambda name="vcan0": False)
    with caplog.at_level("WARNING", logger="hil.link.bus"):
        hil_bus.open_bus(spec)
    assert not caplog.records
