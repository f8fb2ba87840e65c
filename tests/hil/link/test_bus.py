"""Tests of hil.link.bus (spec parsing, open_bus) and hil.link.transport (loopback server child)."""

from __future__ import annotations

import ipaddress
import json
import os
import shutil
import socket
import subprocess
import sys
import textwrap
import time
import uuid

import can
import psutil
import pytest

from hil.host.delays import DelayStats
from hil.link import bus as hil_bus
from hil.link import multicast
from hil.link.bus import (
    AUTO_GROUP,
    AUTO_PORT,
    BusSpec,
    auto_spec,
    open_bus,
    parse_bus_spec,
    private_spec,
    vcan_available,
)
from hil.link.contract import Check, load_contract
from hil.link.errors import BusConfigError, HilError, TransportError
from hil.link.transport import LoopbackTransport

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
PERIOD_NS = 1_000_000


def _channel() -> str:
    return f"test-{uuid.uuid4().hex[:8]}"


def _listen_addresses(pid: int) -> list[str]:
    proc = psutil.Process(pid)
    conns = proc.net_connections("inet") if hasattr(proc, "net_connections") else proc.connections()
    return [c.laddr.ip for c in conns if c.status == psutil.CONN_LISTEN]


# ---------------------------------------------------------------------------- parsing
@pytest.mark.parametrize(
    ("spec", "interface", "channel", "options"),
    [
        ("socketcan:vcan0", "socketcan", "vcan0", {}),
        ("virtual:hil", "virtual", "hil", {}),
        ("remote:ws://127.0.0.1:54701/", "remote", "ws://127.0.0.1:54701/", {}),
        ("udp_multicast:239.74.163.2", "udp_multicast", "239.74.163.2", {}),
        (
            "virtual:x,receive_own_messages=true,bitrate=500000,name=a b",
            "virtual",
            "x",
            {"receive_own_messages": True, "bitrate": 500000, "name": "a b"},
        ),
        ("remote:ws://127.0.0.1:1/,timeout=0.5", "remote", "ws://127.0.0.1:1/", {"timeout": 0.5}),
        ("  SocketCAN:vcan0 ", "socketcan", "vcan0", {}),
        ("auto", "auto", "", {}),
        ("AUTO", "auto", "", {}),
    ],
)
def test_parse_bus_spec(spec, interface, channel, options):
    parsed = parse_bus_spec(spec)
    assert (parsed.interface, parsed.channel, dict(parsed.options)) == (
        interface,
        channel,
        options,
    )
    assert parse_bus_spec(str(parsed)) == parsed  # round trip through str
    assert parse_bus_spec(parsed) is parsed


@pytest.mark.parametrize(
    ("spec", "fragment"),
    [
        ("pcan_usb:1", "unknown interface 'pcan_usb'"),
        ("vcan0", "expected 'INTERFACE:CHANNEL"),
        ("virtual:", "empty channel"),
        ("virtual:x,novalue", "option 'novalue': expected key=value"),
        ("virtual:x,channel=y", "given by the INTERFACE:CHANNEL part"),
    ],
)
def test_parse_bus_spec_errors(spec, fragment):
    with pytest.raises(BusConfigError) as info:
        parse_bus_spec(spec)
    err = info.value
    assert isinstance(err, ValueError) and isinstance(err, HilError)
    assert fragment in str(err) and repr(spec) in str(err) and "or 'auto'" in str(err)
    assert err.spec == spec


def test_unknown_interface_lists_allowed():
    with pytest.raises(ValueError, match=r"INTERFACE one of \[.*'socketcan'.*'virtual'"):
        open_bus("nosuchbus:0")


def test_parse_rejects_non_str():
    with pytest.raises(BusConfigError, match="expected str, got int"):
        parse_bus_spec(3)  # type: ignore[arg-type]


# ---------------------------------------------------------------------------- virtual bus
@pytest.mark.timeout(30)
def test_virtual_round_trip_with_contract():
    """Host and an echoing 'bench' on two virtual buses in one process, E2E-checked."""
    contract = load_contract()
    channel = _channel()
    n = 200
    stats = DelayStats(n, PERIOD_NS)
    host_tx = contract.command.sender_state()
    bench_tx = contract.feedback.sender_state()
    host_rx = contract.host_receiver()
    bench_rx = contract.bench_receiver()
    with open_bus(f"virtual:{channel}") as host, open_bus(f"virtual:{channel}") as bench:
        for k in range(n):
            data = host_tx.pack(k, 1.0 + k * 0.01, 50.0, 0.25)
            stats.on_send(k, time.perf_counter_ns())
            host.send(can.Message(arbitration_id=contract.command.frame_id, data=data,
                                  is_extended_id=False))
            msg = bench.recv(2.0)
            check, frame, values = bench_rx.check(msg.arbitration_id, msg.data)
            assert check == Check.OK and frame is contract.command
            seq, tau_en, w_vd, _thr = values
            reply = bench_tx.pack(seq, w_vd * 2, tau_en * 3)
            bench.send(can.Message(arbitration_id=contract.feedback.frame_id, data=reply,
                                   is_extended_id=False))
            msg = host.recv(2.0)
            t_rx = time.perf_counter_ns()
            check, frame, values = host_rx.check(msg.arbitration_id, msg.data)
            stats.on_check(check)
            assert check == Check.OK and frame is contract.feedback
            assert stats.on_feedback(values[0], t_rx, k + 1) == k
            assert values[1] == pytest.approx(100.0, abs=1e-3)
            stats.on_exchange(k, lateness_ns=0, compute_ns=0, age=1)
    summary = stats.summary(in_flight=0)
    assert summary["answered"] == n and summary["unanswered"] == 0 and summary["rejected"] == 0
    print("virtual RTT", json.dumps(summary["rtt_us"]))


def test_open_bus_context_and_idempotent_close():
    bus = open_bus(f"virtual:{_channel()}")
    with bus:
        assert isinstance(bus, can.BusABC)
    bus.shutdown()  # second close: no error
    bus.shutdown()


def test_open_bus_kwargs_override_spec_options():
    channel = _channel()
    with open_bus(f"virtual:{channel},receive_own_messages=false", receive_own_messages=True) as b:
        b.send(can.Message(arbitration_id=1, data=b"\1", is_extended_id=False))
        assert b.recv(1.0) is not None


@pytest.mark.skipif(vcan_available(), reason="vcan0 exists here")
def test_python_can_errors_pass_through():
    with pytest.raises(Exception) as info:
        open_bus("socketcan:vcan0")
    assert not isinstance(info.value, BusConfigError)
    assert isinstance(info.value, (OSError, can.CanError))


# ---------------------------------------------------------------------------- transport
def test_transport_refuses_non_loopback():
    for host in ("0.0.0.0", "192.168.1.10", "localhost-ish"):
        with pytest.raises(BusConfigError, match="loopback"):
            LoopbackTransport(host=host)


@pytest.mark.timeout(60)
def test_transport_binds_loopback_only_and_stops():
    transport = LoopbackTransport()
    with transport:
        pid = transport.pid
        assert pid is not None and transport.spec == f"remote:ws://127.0.0.1:{transport.port}/"
        addrs = _listen_addresses(pid)
        assert addrs and all(a == "127.0.0.1" for a in addrs), addrs
        assert "0.0.0.0" not in addrs
    assert transport.pid is None and transport.returncode == 0 and not transport.killed
    assert not psutil.pid_exists(pid) or psutil.Process(pid).status() == psutil.STATUS_ZOMBIE
    transport.close()  # idempotent


@pytest.mark.timeout(60)
def test_clients_close_cleanly_after_transport_died():
    transport = LoopbackTransport().start()
    a, b = open_bus(transport.spec), open_bus(transport.spec)
    a.send(can.Message(arbitration_id=1, data=b"1", is_extended_id=False))
    assert b.recv(5.0) is not None
    transport.close()  # server gone first (crash, or wrong close order)
    a.shutdown()
    b.shutdown()
    b.shutdown()


@pytest.mark.timeout(60)
def test_transport_sigkill_when_sigterm_ignored():
    transport = LoopbackTransport(ignore_sigterm=True, stop_timeout=0.5).start()
    pid = transport.pid
    transport.close()
    assert transport.killed and transport.returncode == -9
    assert not psutil.pid_exists(pid)


@pytest.mark.timeout(60)
def test_transport_startup_failure_is_reported():
    with LoopbackTransport() as first:
        second = LoopbackTransport(port=first.port, startup_timeout=10.0)
        with pytest.raises(TransportError, match="exited") as info:
            second.start()
        assert info.value.returncode not in (None, 0)
        assert second.pid is None


_BENCH_ECHO = textwrap.dedent(
    """
    import sys, can
    from hil.link.bus import open_bus
    from hil.link.contract import Check, load_contract
    contract = load_contract()
    rx, tx = contract.bench_receiver(), contract.feedback.sender_state()
    n, bad = int(sys.argv[2]), 0
    with open_bus(sys.argv[1]) as bus:
        bus.send(can.Message(arbitration_id=contract.bench_status.frame_id, is_extended_id=False,
                             data=contract.bench_status.sender_state().pack(1, 1, 0, 0, 0, 0)))
        for _ in range(n):
            msg = bus.recv(10.0)
            while msg is not None and msg.arbitration_id != contract.command.frame_id:
                msg = bus.recv(10.0)  # skip own echoes (udp_multicast)
            if msg is None:
                sys.exit(3)
            check, frame, values = rx.check(msg.arbitration_id, msg.data)
            if check > Check.SKIPPED_COUNTER:
                bad += 1
                continue
            seq, tau_en, w_vd, thr = values
            bus.send(can.Message(arbitration_id=contract.feedback.frame_id, is_extended_id=False,
                                 data=tx.pack(seq, w_vd, tau_en)))
    sys.exit(10 + bad if bad else 0)
    """
)


def _exchange_with_subprocess_bench(spec: str, n: int) -> dict:
    """Run the echo bench as a real subprocess on ``spec``; return the host-side summary."""
    contract = load_contract()
    env = dict(os.environ, PYTHONPATH=ROOT)
    stats = DelayStats(n, PERIOD_NS)
    tx, rx = contract.command.sender_state(), contract.host_receiver()
    with open_bus(spec) as host:
        bench = subprocess.Popen([sys.executable, "-c", _BENCH_ECHO, spec, str(n)], env=env)
        try:
            hello = host.recv(30.0)  # the bench is up and subscribed
            assert hello is not None and hello.arbitration_id == contract.bench_status.frame_id
            for k in range(n):
                stats.on_send(k, time.perf_counter_ns())
                host.send(can.Message(arbitration_id=contract.command.frame_id,
                                      data=tx.pack(k, 10.0, 100.0 + k % 50, 0.5),
                                      is_extended_id=False))
                while True:  # a bus may echo our own frames (udp_multicast): skip them
                    msg = host.recv(5.0)
                    assert msg is not None, f"no feedback for k={k}"
                    if msg.arbitration_id != contract.command.frame_id:
                        break
                t_rx = time.perf_counter_ns()
                check, frame, values = rx.check(msg.arbitration_id, msg.data)
                stats.on_check(check)
                assert check == Check.OK and frame is contract.feedback
                assert stats.on_feedback(values[0], t_rx, k + 1) == k
                assert values[1] == pytest.approx(100.0 + k % 50, abs=1e-3)
                stats.on_exchange(k, lateness_ns=0, compute_ns=0, age=1)
            assert bench.wait(timeout=30) == 0
        finally:
            if bench.poll() is None:
                bench.kill()
                bench.wait()
    return stats.summary(in_flight=0)


@pytest.mark.timeout(120)
def test_two_processes_exchange_over_loopback_transport():
    n = 500
    with LoopbackTransport() as transport:
        summary = _exchange_with_subprocess_bench(transport.spec, n)
        pid = transport.pid
    assert summary["answered"] == n and summary["unanswered"] == 0 and summary["rejected"] == 0
    assert transport.returncode == 0 and not psutil.pid_exists(pid)
    print("loopback transport RTT", json.dumps(summary["rtt_us"]))  # measured, not asserted


def test_auto_is_the_shared_interface_local_group(monkeypatch):
    monkeypatch.setattr(hil_bus, "vcan_available", lambda name="vcan0": False)
    monkeypatch.delenv("HIL_AUTO_PORT", raising=False)
    assert auto_spec() == BusSpec("udp_multicast", AUTO_GROUP, {"port": AUTO_PORT})
    assert ipaddress.ip_address(AUTO_GROUP).is_multicast and AUTO_GROUP.startswith("ff01:")
    monkeypatch.setenv("HIL_AUTO_PORT", "47123")
    assert auto_spec().options == {"port": 47123}
    monkeypatch.setenv("HIL_AUTO_PORT", "0")
    with pytest.raises(BusConfigError, match=r"HIL_AUTO_PORT: expected a UDP port 1\.\.65535"):
        auto_spec()


@pytest.mark.timeout(60)
def test_two_auto_opens_meet_and_never_see_their_own_frames(monkeypatch):
    """What two shells with `--bus auto` get: one bus; each node sees only the other's frames."""
    monkeypatch.setattr(hil_bus, "vcan_available", lambda name="vcan0": False)
    monkeypatch.setenv("HIL_AUTO_PORT", str(private_spec().options["port"]))  # not the shared one
    with open_bus("auto") as host, open_bus("auto") as bench:
        for i in range(20):
            host.send(can.Message(arbitration_id=0x100, data=bytes([i]), is_extended_id=False))
            bench.send(can.Message(arbitration_id=0x101, data=bytes([i]), is_extended_id=False))
        got_bench = [bench.recv(2.0) for _ in range(20)]
        got_host = [host.recv(2.0) for _ in range(20)]
        assert [m.arbitration_id for m in got_bench] == [0x100] * 20
        assert [bytes(m.data)[0] for m in got_bench] == list(range(20))
        assert [m.arbitration_id for m in got_host] == [0x101] * 20
        assert host.recv(0.2) is None and bench.recv(0.0) is None  # own copies all dropped
        # ... by the kernel (Linux socket filters): none reached either node
        assert host.kernel_own_filter and bench.kernel_own_filter
        assert host.own_dropped == 0 and bench.own_dropped == 0


def _host_addresses() -> list[str]:
    """This host's own IPv6 unicast addresses (loopback included), scoped where needed."""
    found = []
    for addrs in psutil.net_if_addrs().values():
        for a in addrs:
            if a.family == socket.AF_INET6:
                found.append(a.address)
    return found


@pytest.mark.timeout(30)
def test_bus_socket_reads_only_datagrams_sent_to_its_group():
    """A unicast datagram to the bus port, addressed to any address of this host
    (what a node on the network could send), is never read as a frame; the group's are."""
    from can.interfaces.udp_multicast.utils import pack_message

    port = private_spec().options["port"]
    spec = f"udp_multicast:{AUTO_GROUP},port={port}"
    frame = pack_message(can.Message(arbitration_id=0x123, data=b"\x01", is_extended_id=False))
    with open_bus(spec) as bus, socket.socket(socket.AF_INET6, socket.SOCK_DGRAM) as sender:
        addresses = _host_addresses()
        assert "::1" in addresses
        for address in addresses:
            target = socket.getaddrinfo(address, port, socket.AF_INET6, socket.SOCK_DGRAM)[0][4]
            sender.sendto(frame, target)
        assert bus.recv(0.3) is None, addresses
        with open_bus(spec) as peer:
            peer.send(can.Message(arbitration_id=0x124, data=b"\x02", is_extended_id=False))
            assert bus.recv(2.0).arbitration_id == 0x124


def test_multicast_ifindex_takes_the_most_specific_multicast_route(tmp_path, monkeypatch):
    routes = tmp_path / "ipv6_route"
    zero = "0" * 32
    routes.write_text(
        f"ff000000000000000000000000000000 08 {zero} 00 {zero} 00000100 00000005 00000000 "
        f"00000001       lo\n"
        f"00000000000000000000000000000001 80 {zero} 00 {zero} 00000000 00000005 00000000 "
        f"80200001       lo\n")
    monkeypatch.setattr(multicast, "_IPV6_ROUTES", routes)
    assert multicast.multicast_ifindex(AUTO_GROUP) == socket.if_nametoindex("lo")
    routes.write_text("")
    with pytest.raises(BusConfigError, match="no IPv6 multicast route"):
        multicast.multicast_ifindex(AUTO_GROUP)


def test_private_spec_is_vcan_when_present(monkeypatch):
    monkeypatch.setattr(hil_bus, "vcan_available", lambda name="vcan0": True)
    assert private_spec() == BusSpec("socketcan", "vcan0")


def test_private_spec_gives_a_pair_a_port_of_its_own(monkeypatch):
    monkeypatch.setattr(hil_bus, "vcan_available", lambda name="vcan0": False)
    first, second = private_spec(), private_spec()
    assert first.interface == second.interface == "udp_multicast"
    assert first.channel == second.channel == AUTO_GROUP
    assert AUTO_PORT != first.options["port"] != second.options["port"]


# ---------------------------------------------------------------------------- netns (optional)
NETNS_CAN = os.geteuid() == 0 and shutil.which("ip") is not None


@pytest.mark.netns
@pytest.mark.timeout(120)
@pytest.mark.skipif(not NETNS_CAN, reason="needs root and ip(8)")
def test_udp_multicast_in_private_netns():
    """udp_multicast host <-> subprocess bench inside a network namespace made for this test."""
    ns = f"hiltest{os.getpid()}"
    run = ["ip", "netns", "exec", ns]
    made = subprocess.run(["ip", "netns", "add", ns], check=False, capture_output=True, text=True)
    if made.returncode != 0:
        pytest.skip(f"ip netns add failed: {made.stderr.strip()}")
    try:
        subprocess.run([*run, "ip", "link", "set", "lo", "up"], check=True)
        subprocess.run([*run, "ip", "route", "add", "224.0.0.0/4", "dev", "lo"], check=True)
        script = textwrap.dedent(
            f"""
            import json, sys
            sys.path.insert(0, {ROOT!r})
            from tests.hil.link.test_bus import _exchange_with_subprocess_bench
            print(json.dumps(_exchange_with_subprocess_bench("udp_multicast:239.74.163.2", 200)))
            """
        )
        out = subprocess.run(
            [*run, sys.executable, "-c", script], check=True, capture_output=True, text=True,
            timeout=100,
        )
        summary = json.loads(out.stdout.strip().splitlines()[-1])
        assert summary["answered"] == 200 and summary["rejected"] == 0
        print("udp_multicast (netns) RTT", json.dumps(summary["rtt_us"]))
    finally:
        subprocess.run(["ip", "netns", "delete", ns], check=False)
