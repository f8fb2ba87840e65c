"""The bus relay: python-can-remote 0.3's websocket protocol served on loopback by the project.

Every client connected to it shares one bus, across processes (as python-can's ``virtual``
interface does between its instances, without echo). The child process ``python -m
hil.commands.relay`` runs it (:class:`hil.link.transport.LoopbackTransport` starts and stops it);
clients open it with ``can.Bus(interface="hil-remote", channel="ws://127.0.0.1:PORT/")``.

Why not python-can-remote's own ``RemoteServer``: it serves files from its package directory
with the path taken verbatim from the request (``GET /../../../../etc/hostname`` returns the
file), accepts websocket upgrades from any ``Origin`` (any web page in a local browser can put
frames on the bus), opens whatever python-can interface the client's bus request names, and has
no handshake timeout. See docs/security.md.
"""

from __future__ import annotations

import asyncio
import ipaddress
import json
import logging
import signal
import struct
import sys
import threading
import urllib.parse
from collections.abc import Sequence
from typing import Any

import websockets
from websockets.typing import Subprotocol

from hil.link.clock import request_realtime_io
from hil.link.errors import BusConfigError
from hil.link.remote import (
    BINARY_HEADER,
    BINARY_MESSAGE_TYPE,
    BINARY_PROTOCOL,
    IS_EXTENDED,
    IS_FD,
    JSON_PROTOCOL,
    MAX_FRAME_DATA,
)

__all__ = ["READY_PREFIX", "BusRelay", "check_loopback", "loopback_origin", "serve"]

logger = logging.getLogger(__name__)

#: first line the child prints on stdout once it listens: "HIL-TRANSPORT LISTENING <host> <port>"
READY_PREFIX = "HIL-TRANSPORT LISTENING"
HANDSHAKE_TIMEOUT_S = 5.0
#: closing handshake budget per connection [s]
CLOSE_TIMEOUT_S = 1.0
#: a client that stops reading is dropped once this much is queued for it [bytes]
#: (about 40 s of 1 kHz traffic: far above any stall, far below memory trouble)
MAX_CLIENT_BACKLOG = 1 << 20


def check_loopback(host: str) -> None:
    try:
        addr = ipaddress.ip_address(host)
    except ValueError:
        raise BusConfigError(
            f"loopback transport host: expected a loopback IP address such as 127.0.0.1, "
            f"got {host!r}",
            spec=host,
        ) from None
    if not addr.is_loopback:
        raise BusConfigError(
            f"loopback transport host: expected a loopback address (127.0.0.0/8 or ::1), "
            f"got {host!r}; it never listens on other interfaces",
            spec=host,
        )


def loopback_origin(origin: str | None) -> bool:
    """True for no Origin header or an Origin whose host is a loopback address or localhost.

    Browsers send ``Origin`` on every websocket upgrade; local programs (python-can-remote
    clients) send none. A page from any other site must never reach the bus.

    Examples
    --------
    >>> loopback_origin(None), loopback_origin("http://127.0.0.1:8000")
    (True, True)
    >>> loopback_origin("http://evil.example"), loopback_origin("null")
    (False, False)
    """
    if origin is None:
        return True
    host = urllib.parse.urlsplit(origin).hostname
    if host is None:
        return False
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def client_filters(request: dict[str, Any]) -> tuple[tuple[int, int], ...]:
    """The ``can_filters`` of a bus request as ``(can_id, can_mask)`` pairs (none or malformed:
    every frame passes). The relay sends a client only the frames its filters pass, so frames
    nobody there listens to cost that client nothing (the role of a kernel filter)."""
    config = request.get("payload", {}).get("config", {}) if isinstance(request, dict) else {}
    raw = config.get("can_filters") if isinstance(config, dict) else None
    try:
        return tuple((int(f["can_id"]), int(f["can_mask"])) for f in raw or ())
    except (KeyError, TypeError, ValueError):
        return ()


def _passes(filters: tuple[tuple[int, int], ...], arb_id: int) -> bool:
    return not filters or any((arb_id ^ can_id) & mask == 0 for can_id, mask in filters)


def _frame_to_binary(event: dict[str, Any]) -> bytes | None:
    """A python-can-remote JSON ``message`` event as the binary frame, or None if malformed."""
    try:
        payload = event["payload"]
        data = bytes(payload.get("data", ()))
        flags = (IS_EXTENDED if payload.get("is_extended_id") else 0) | (
            IS_FD if payload.get("is_fd") else 0
        )
        header = BINARY_HEADER.pack(
            BINARY_MESSAGE_TYPE,
            float(payload.get("timestamp", 0.0)),
            int(payload["arbitration_id"]),
            len(data),
            flags,
        )
    except (KeyError, TypeError, ValueError, AttributeError, struct.error):
        return None
    return header + data if len(data) <= MAX_FRAME_DATA else None


def _binary_to_json(frame: bytes) -> str:
    _, timestamp, arb_id, dlc, flags = BINARY_HEADER.unpack_from(frame)
    payload: dict[str, Any] = {
        "timestamp": timestamp,
        "arbitration_id": arb_id,
        "is_extended_id": bool(flags & IS_EXTENDED),
        "is_remote_frame": False,
        "is_error_frame": False,
        "dlc": dlc,
        "data": list(frame[BINARY_HEADER.size :]),
    }
    if flags & IS_FD:
        payload["is_fd"] = True
    return json.dumps({"type": "message", "payload": payload})


def _valid_binary(frame: bytes) -> bool:
    if len(frame) < BINARY_HEADER.size or frame[0] != BINARY_MESSAGE_TYPE:
        return False
    dlc = BINARY_HEADER.unpack_from(frame)[3]
    data_len = len(frame) - BINARY_HEADER.size
    return data_len <= MAX_FRAME_DATA and dlc == data_len


class BusRelay:
    """The bus as a websocket relay speaking python-can-remote 0.3's protocol, nothing else.

    Every frame one client sends reaches every other client (as python-can's ``virtual``
    interface does between its instances, without echo). It serves no files, accepts only the
    path ``/``, refuses upgrades with a non-loopback ``Origin`` (403), ignores the client's bus
    configuration (it can open no other interface) and refuses periodic tasks. Every stage is
    bounded: handshake and bus request (:data:`HANDSHAKE_TIMEOUT_S`), close
    (:data:`CLOSE_TIMEOUT_S`), and a client that stops reading is dropped at
    :data:`MAX_CLIENT_BACKLOG`.
    """

    def __init__(self) -> None:
        self.clients: dict[Any, str] = {}  # connection -> negotiated sub-protocol
        #: connection -> its frame filters ((id, mask) pairs; none: every frame)
        self.filters: dict[Any, tuple[tuple[int, int], ...]] = {}
        self.relayed = 0

    @staticmethod
    def process_request(connection: Any, request: Any) -> Any:
        """Refuse everything but a websocket upgrade of ``/`` from no or a loopback Origin."""
        origin = request.headers.get("Origin")
        if not loopback_origin(origin):
            logger.warning("transport: refused websocket upgrade from Origin %r", origin)
            return connection.respond(403, "foreign Origin refused\n")
        if request.path != "/":
            return connection.respond(404, "only the bus is served here\n")
        if request.headers.get("Upgrade", "").lower() != "websocket":
            return connection.respond(426, "websocket upgrade required\n")
        return None

    @staticmethod
    def select_subprotocol(connection: Any, offered: Sequence[Subprotocol]) -> Subprotocol:
        """Binary frames when the client offers them (as the upstream server chooses)."""
        return BINARY_PROTOCOL if BINARY_PROTOCOL in offered else JSON_PROTOCOL

    async def handler(self, connection: Any) -> None:
        """One client: answer its bus request, then relay its frames until it leaves."""
        try:
            async with asyncio.timeout(HANDSHAKE_TIMEOUT_S):
                request = json.loads(await connection.recv())
            if not isinstance(request, dict) or request.get("type") != "bus_request":
                raise ValueError("expected a bus_request")
        except (TimeoutError, ValueError, websockets.ConnectionClosed) as err:
            logger.warning("transport: client without a valid bus request (%s)", err)
            await connection.close(1002, "expected a bus_request")
            return
        await connection.send(json.dumps(
            {"type": "bus_response", "payload": {"channel_info": "hil loopback bus relay"}}
        ))
        self.filters[connection] = client_filters(request)
        self.clients[connection] = connection.subprotocol or JSON_PROTOCOL
        try:
            async for message in connection:
                await self._on_message(connection, message)
        except websockets.ConnectionClosed:
            pass
        finally:
            self.clients.pop(connection, None)
            self.filters.pop(connection, None)

    async def _on_message(self, sender: Any, message: str | bytes) -> None:
        if isinstance(message, bytes):
            frame: bytes | None = message if _valid_binary(message) else None
        else:
            try:
                event = json.loads(message)
            except ValueError:
                event = None
            if not isinstance(event, dict) or event.get("type") != "message":
                await sender.send(json.dumps(
                    {"type": "error", "payload": "this relay carries frames only"}
                ))
                return
            frame = _frame_to_binary(event)
        if frame is None:
            logger.warning("transport: dropped a malformed frame")
            return
        self._broadcast(sender, frame)

    def _broadcast(self, sender: Any, frame: bytes) -> None:
        arb_id = BINARY_HEADER.unpack_from(frame)[2]
        wanted = [c for c in self.clients if c is not sender and _passes(self.filters[c], arb_id)]
        binary = [c for c in wanted if self.clients[c] == BINARY_PROTOCOL]
        text = [c for c in wanted if self.clients[c] != BINARY_PROTOCOL]
        websockets.broadcast(binary, frame)
        if text:
            websockets.broadcast(text, _binary_to_json(frame))
        self.relayed += 1
        for client in binary + text:
            if client.transport.get_write_buffer_size() > MAX_CLIENT_BACKLOG:
                logger.warning("transport: client %s stopped reading; dropped",
                               client.remote_address)
                self.clients.pop(client, None)
                client.transport.abort()


async def _serve_async(host: str, port: int, ignore_sigterm: bool) -> int:
    relay = BusRelay()
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    async with websockets.serve(
        relay.handler,
        host,
        port,
        process_request=relay.process_request,
        select_subprotocol=relay.select_subprotocol,
        subprotocols=[BINARY_PROTOCOL, JSON_PROTOCOL],
        open_timeout=HANDSHAKE_TIMEOUT_S,
        close_timeout=CLOSE_TIMEOUT_S,
        ping_interval=None,  # python-can-remote clients answer pings only while they read
        max_size=4096,
        compression=None,
    ) as server:
        bound_host, bound_port = next(iter(server.sockets)).getsockname()[:2]
        if not ipaddress.ip_address(bound_host).is_loopback:  # defensive: never serve elsewhere
            return 2
        if not ignore_sigterm:
            loop.add_signal_handler(signal.SIGTERM, stop.set)
        else:
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
        loop.add_signal_handler(signal.SIGINT, stop.set)

        def watch_stdin() -> None:
            # EOF on stdin: the parent closed it or died -> stop serving
            try:
                while sys.stdin.buffer.read(4096):
                    pass
            except (OSError, ValueError):
                pass
            if not ignore_sigterm:
                loop.call_soon_threadsafe(stop.set)

        threading.Thread(target=watch_stdin, name="hil-transport-stdin", daemon=True).start()
        sys.stdout.write(f"{READY_PREFIX} {bound_host} {bound_port}\n")
        sys.stdout.flush()
        await stop.wait()
        # stopping already: a SIGTERM that arrives now (the parent's, after closing our stdin)
        # must not kill the shutdown half-way once the event loop drops its handler
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        server.close(close_connections=True)
        async with asyncio.timeout(CLOSE_TIMEOUT_S * 2):
            await server.wait_closed()
    return 0


def serve(host: str, port: int, ignore_sigterm: bool = False) -> int:
    """The child's main: relay the bus on host:port until stdin EOF or SIGTERM/SIGINT; prints
    ``HIL-TRANSPORT LISTENING <host> <port>`` once it listens. Returns the exit status."""
    logging.basicConfig(format="%(asctime)s transport %(levelname)s %(message)s")
    logging.getLogger().setLevel(logging.WARNING)
    # the relay's event loop runs in this thread: frames are relayed at RT priority
    sched = request_realtime_io()
    logging.getLogger(__name__).info("transport: %s", sched)
    try:
        return asyncio.run(_serve_async(host, port, ignore_sigterm))
    except TimeoutError:
        logger.warning("transport: clients did not close within %.1f s", CLOSE_TIMEOUT_S * 2)
        return 0
    finally:
        # closing the event loop put SIGTERM back to its default: the parent's SIGTERM (sent
        # right after it closed our stdin) would kill a clean exit half-way (exit -15)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
