"""The loopback transport serves nothing but the bus, and every wait on it is bounded."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import threading
from collections.abc import Callable
from typing import Any

import can
import pytest

from hil.link.bus import open_bus
from hil.link.transport import LoopbackTransport, RemoteBus, loopback_origin

pytestmark = pytest.mark.timeout(60)


@pytest.fixture(scope="module")
def transport():
    with LoopbackTransport() as t:
        yield t


def _raw_http(port: int, request: bytes, timeout: float = 5.0) -> bytes:
    """Send REQUEST verbatim (no path normalisation: ``curl --path-as-is``), read the reply."""
    with socket.create_connection(("127.0.0.1", port), timeout=timeout) as sock:
        sock.sendall(request)
        chunks = []
        with contextlib.suppress(TimeoutError):
            while chunk := sock.recv(65536):
                chunks.append(chunk)
                if b"\r\n\r\n" in b"".join(chunks) and not request.startswith(b"GET / "):
                    break
        return b"".join(chunks)


def _upgrade(path: str = "/", origin: str | None = None) -> bytes:
    lines = [f"GET {path} HTTP/1.1", "Host: 127.0.0.1", "Upgrade: websocket",
             "Connection: Upgrade", "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==",
             "Sec-WebSocket-Version: 13", "Sec-WebSocket-Protocol: can.binary+json.v1"]
    if origin is not None:
        lines.append(f"Origin: {origin}")
    return ("\r\n".join(lines) + "\r\n\r\n").encode()


@pytest.mark.parametrize("path", ["/../../../../etc/hostname", "/index.html", "/",
                                  "/%2e%2e/%2e%2e/etc/hostname", "/web/../../../etc/passwd"])
def test_no_file_for_any_path(transport, path):
    with open("/etc/hostname", "rb") as f:
        secret = f.read().strip()
    reply = _raw_http(transport.port, f"GET {path} HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n".encode())
    status = reply.split(b"\r\n", 1)[0]
    assert b" 200 " not in status, reply[:200]
    assert status.split()[1] in (b"404", b"426", b"400"), status
    body = reply.split(b"\r\n\r\n", 1)[-1]
    assert secret not in body and b"<html" not in body.lower()


@pytest.mark.parametrize("origin", ["http://evil.example", "null", "http://127.0.0.1.evil.example",
                                    "https://localhost.evil.example:443"])
def test_foreign_origin_refused(transport, origin):
    reply = _raw_http(transport.port, _upgrade(origin=origin))
    assert reply.startswith(b"HTTP/1.1 403"), reply[:200]


@pytest.mark.parametrize("origin", [None, "http://127.0.0.1:8000", "http://localhost",
                                    "http://[::1]:3000"])
def test_loopback_or_no_origin_upgraded(transport, origin):
    reply = _raw_http(transport.port, _upgrade(origin=origin), timeout=1.0)
    assert reply.startswith(b"HTTP/1.1 101"), reply[:200]


def test_upgrade_on_another_path_refused(transport):
    reply = _raw_http(transport.port, _upgrade(path="/../etc/hostname"))
    assert reply.startswith(b"HTTP/1.1 404"), reply[:200]


def test_loopback_origin_parser():
    assert loopback_origin(None) and loopback_origin("http://127.8.9.1")
    assert not loopback_origin("http://10.0.0.1") and not loopback_origin("file://")


def test_relay_between_clients_and_no_echo(transport):
    spec = transport.spec
    with open_bus(spec) as a, open_bus(spec) as b, open_bus(spec) as c:
        a.send(can.Message(arbitration_id=0x101, data=bytes(range(8)), is_extended_id=False))
        for bus in (b, c):
            msg = bus.recv(5.0)
            assert msg is not None and msg.arbitration_id == 0x101
            assert bytes(msg.data) == bytes(range(8))
        assert a.recv(0.2) is None  # no echo to the sender, as the virtual interface


def test_fd_frames_relayed(transport):
    data = bytes(range(16))
    with open_bus(transport.spec) as a, open_bus(transport.spec) as b:
        a.send(can.Message(arbitration_id=0x100, data=data, is_fd=True, is_extended_id=False))
        msg = b.recv(5.0)
        assert msg is not None and msg.is_fd and bytes(msg.data) == data


def test_bus_request_cannot_open_another_interface(transport):
    # upstream merged the client's config into can.Bus(...): any interface, any channel
    with RemoteBus(transport.url, bustype="socketcan", interface_name="x") as a, \
            open_bus(transport.spec) as b:
        a.send(can.Message(arbitration_id=7, data=b"\x01", is_extended_id=False))
        assert b.recv(5.0) is not None


def test_periodic_tasks_refused(transport):
    with open_bus(transport.spec) as a:
        # python-can-remote's periodic-task request, as its client sends it
        a._ws.send(json.dumps({"type": "periodic_start", "payload": {
            "period": 0.01, "duration": None, "msg": {"arbitration_id": 1, "data": []}}}))
        with pytest.raises(can.CanError, match="frames only"):
            for _ in range(50):
                a.recv(0.1)


def _silent_server() -> tuple[socket.socket, int, threading.Event]:
    """Accepts TCP connections and never answers (a peer that hangs a client without timeouts)."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen()
    done = threading.Event()
    held = []

    def accept() -> None:
        srv.settimeout(0.1)
        while not done.is_set():
            with contextlib.suppress(TimeoutError, OSError):
                held.append(srv.accept()[0])
        for conn in held:
            conn.close()

    threading.Thread(target=accept, daemon=True).start()
    return srv, srv.getsockname()[1], done


def _returns_within(bound_s: float, fn: Callable[[], Any]) -> BaseException | None:
    """Run ``fn`` in a thread; fail if it has not returned after ``bound_s`` (a hang, not a
    speed check: the bounds are several times the timeouts under test). Returns what it raised."""
    raised: list[BaseException] = []

    def call() -> None:
        try:
            fn()
        except BaseException as err:  # handed to the test
            raised.append(err)
    worker = threading.Thread(target=call, daemon=True)
    worker.start()
    worker.join(bound_s)
    assert not worker.is_alive(), f"still running after {bound_s} s"
    return raised[0] if raised else None


def test_silent_peer_connect_bounded():
    srv, port, done = _silent_server()
    try:
        err = _returns_within(3.0, lambda: open_bus(f"remote:ws://127.0.0.1:{port}/,timeout=0.5"))
        assert isinstance(err, (TimeoutError, OSError))
    finally:
        done.set()
        srv.close()


def test_frozen_transport_shutdown_bounded():
    transport = LoopbackTransport().start()
    try:
        bus = RemoteBus(transport.url, shutdown_timeout=0.5)
        os.kill(transport.pid, signal.SIGSTOP)
        assert _returns_within(2.0, bus.shutdown) is None
    finally:
        os.kill(transport.pid, signal.SIGCONT)
        transport.close()


def test_client_that_sends_no_bus_request_is_dropped(transport):
    import hil.link.relay as mod

    # a raw upgraded connection that never sends its bus request is closed by the relay
    wait = mod.HANDSHAKE_TIMEOUT_S + 5
    with socket.create_connection(("127.0.0.1", transport.port), timeout=wait) as s:
        s.sendall(_upgrade())
        received = bytearray()

        def read_until_closed() -> None:
            while chunk := s.recv(4096):
                received.extend(chunk)
        assert _returns_within(mod.HANDSHAKE_TIMEOUT_S + 3, read_until_closed) is None
        assert received.startswith(b"HTTP/1.1 101")


def test_hil_remote_is_a_python_can_interface(transport):
    with can.Bus(interface="hil-remote", channel=transport.url) as a, \
            can.Bus(interface="hil-remote", channel=transport.url) as b:
        assert isinstance(a, RemoteBus)
        a.send(can.Message(arbitration_id=0x55, data=b"\x01", is_extended_id=False))
        assert b.recv(5.0).arbitration_id == 0x55


def test_the_relay_sends_a_client_only_what_its_filters_pass(transport):
    keep = [{"can_id": 0x101, "can_mask": 0x7FF}]
    with open_bus(transport.spec, can_filters=keep) as rx, open_bus(transport.spec) as tx:
        for arb_id in (0x300, 0x101, 0x301):
            tx.send(can.Message(arbitration_id=arb_id, data=b"\x00", is_extended_id=False))
        assert rx.recv(5.0).arbitration_id == 0x101
        # nothing else was even sent to it: its websocket holds no further message
        with pytest.raises(TimeoutError):
            rx._ws.recv(0.3)
