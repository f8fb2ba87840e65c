"""The ``hil-remote`` python-can interface: a client of python-can-remote 0.3's websocket bus.

It speaks python-can-remote's wire protocol (a JSON ``bus_request`` / ``bus_response``, then
frames as binary ``can.binary+json.v1`` messages, or JSON ``can.json.v1`` ones) over the
``websockets`` library's client, so every wait is bounded: connecting and the upgrade
(``timeout``), the bus request (``timeout``), one send (``io_timeout``, the socket's send
timeout) and the closing handshake (``shutdown_timeout``). python-can-remote's own client opens
its connection without a timeout and waits for the upgrade forever.

Registered under the ``can.interface`` entry point, so ``can.Bus(interface="hil-remote",
channel="ws://127.0.0.1:PORT/")`` opens it; ``remote:`` bus specs open it too
(:func:`hil.link.bus.open_bus`). Frame filters (``can_filters``) go to the server in the bus
request: the project's relay (:mod:`hil.link.relay`) never sends a client a frame its filters
refuse.
"""

from __future__ import annotations

import json
import socket
import struct
import urllib.parse
from typing import Any

import can
import websockets
from websockets.sync.client import connect
from websockets.typing import Subprotocol

from hil.link.errors import BusConfigError, TransportError

__all__ = ["BINARY_PROTOCOL", "JSON_PROTOCOL", "RemoteBus", "frame_bytes", "frame_message"]

#: websocket sub-protocols of python-can-remote 0.3 (binary preferred, as its server does)
BINARY_PROTOCOL = Subprotocol("can.binary+json.v1")
JSON_PROTOCOL = Subprotocol("can.json.v1")
#: python-can-remote binary frame: type byte 1, then ">dIBB" (timestamp, id, dlc, flags), data
BINARY_HEADER = struct.Struct(">BdIBB")
BINARY_MESSAGE_TYPE = 1
IS_EXTENDED, IS_FD = 0x1, 0x8
#: CAN FD carries at most 64 data bytes; nothing larger is a frame
MAX_FRAME_DATA = 64
#: default bound on connecting, the websocket handshake and the bus request [s]
CONNECT_TIMEOUT_S = 5.0
#: bound on one blocking send [s]
IO_TIMEOUT_S = 2.0
#: bound on the closing handshake when the bus shuts down [s]
SHUTDOWN_TIMEOUT_S = 1.0


def frame_bytes(msg: can.Message) -> bytes:
    """A frame in python-can-remote's binary form."""
    flags = (IS_EXTENDED if msg.is_extended_id else 0) | (IS_FD if msg.is_fd else 0)
    return BINARY_HEADER.pack(BINARY_MESSAGE_TYPE, msg.timestamp, msg.arbitration_id,
                              len(msg.data), flags) + bytes(msg.data)


def frame_message(frame: bytes) -> can.Message | None:
    """The frame of a binary python-can-remote message (None: not a frame)."""
    if len(frame) < BINARY_HEADER.size or frame[0] != BINARY_MESSAGE_TYPE:
        return None
    _, timestamp, arb_id, dlc, flags = BINARY_HEADER.unpack_from(frame)
    data = frame[BINARY_HEADER.size:]
    if dlc != len(data) or dlc > MAX_FRAME_DATA:
        return None
    return can.Message(timestamp=timestamp, arbitration_id=arb_id, data=data,
                       is_extended_id=bool(flags & IS_EXTENDED), is_fd=bool(flags & IS_FD))


def _send_timeout(sock: socket.socket, seconds: float) -> None:
    """A kernel send timeout (SO_SNDTIMEO): a send into a peer that stopped reading fails after
    ``seconds`` while receives keep waiting as long as they are asked to."""
    whole = int(seconds)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDTIMEO,
                    struct.pack("ll", whole, int((seconds - whole) * 1e6)))


class RemoteBus(can.BusABC):
    """A python-can-remote 0.3 client whose connect, handshake, sends and shutdown are bounded.

    Parameters
    ----------
    channel : str
        ``ws://HOST:PORT/`` of a :class:`hil.link.relay.BusRelay` (or any python-can-remote 0.3
        server).
    timeout : float
        Bound on TCP connect, websocket upgrade and the bus request/response [s].
    io_timeout : float
        Bound on one send [s].
    shutdown_timeout : float
        Bound on the closing handshake [s]; then the socket is closed regardless.
    can_filters : list of dict, optional
        python-can filters, applied here and sent to the server in the bus request.
    **config
        Forwarded in the bus request (the project's relay ignores all but ``can_filters``).

    Raises
    ------
    TimeoutError
        The peer did not answer within ``timeout``.
    TransportError
        The peer refused the upgrade or answered something else than a bus response.
    """

    def __init__(self, channel: str, *, timeout: float = CONNECT_TIMEOUT_S,
                 io_timeout: float = IO_TIMEOUT_S, shutdown_timeout: float = SHUTDOWN_TIMEOUT_S,
                 can_filters: can.typechecking.CanFilters | None = None,
                 **config: Any) -> None:
        url = channel if "://" in channel else "ws://" + channel
        if urllib.parse.urlsplit(url).scheme != "ws":
            raise BusConfigError(f"remote bus {url!r}: expected a ws:// URL", spec=url)
        self.shutdown_timeout = shutdown_timeout
        try:
            self._ws = connect(url, subprotocols=[BINARY_PROTOCOL, JSON_PROTOCOL],
                               open_timeout=timeout, close_timeout=shutdown_timeout,
                               ping_interval=None, compression=None, max_size=1 << 16,
                               legacy=True)
        except websockets.InvalidStatus as err:
            raise TransportError(f"remote bus {url}: websocket upgrade refused "
                                 f"(HTTP {err.response.status_code})") from err
        except websockets.InvalidHandshake as err:
            raise TransportError(f"remote bus {url}: websocket upgrade failed: {err}") from err
        try:
            _send_timeout(self._ws.socket, io_timeout)
            self.channel_info = self._request_bus(url, timeout,
                                                  {**config, "can_filters": can_filters})
        except BaseException:
            self._ws.close()
            raise
        self._binary = self._ws.subprotocol == BINARY_PROTOCOL
        self.channel = channel
        super().__init__(channel, can_filters=can_filters)

    def _request_bus(self, url: str, timeout: float, config: dict[str, Any]) -> str:
        self._ws.send(json.dumps({"type": "bus_request", "payload": {"config": config}}))
        try:
            reply = self._ws.recv(timeout)
            event = json.loads(reply) if isinstance(reply, str) else None
        except (TimeoutError, ValueError, websockets.ConnectionClosed) as err:
            raise TransportError(f"remote bus {url}: no bus response within {timeout} s "
                                 f"({type(err).__name__})") from err
        if not isinstance(event, dict) or event.get("type") != "bus_response":
            raise TransportError(f"remote bus {url}: expected a bus response, got {event!r}")
        return f"{event.get('payload', {}).get('channel_info', 'remote bus')} on {url}"

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self._binary:
            self._ws.send(frame_bytes(msg))
            return
        payload: dict[str, Any] = {"timestamp": msg.timestamp,
                                   "arbitration_id": msg.arbitration_id,
                                   "is_extended_id": msg.is_extended_id, "dlc": msg.dlc,
                                   "data": list(msg.data)}
        if msg.is_fd:
            payload["is_fd"] = True
        self._ws.send(json.dumps({"type": "message", "payload": payload}))

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        try:
            data = self._ws.recv(timeout)
        except TimeoutError:
            if self._peer_gone():
                raise can.CanOperationError(
                    f"remote bus {self.channel}: the server closed the connection") from None
            return None, False
        except websockets.ConnectionClosed as err:
            raise can.CanOperationError(f"remote bus {self.channel}: connection closed") from err
        if isinstance(data, bytes):
            return frame_message(data), False
        event = json.loads(data)
        if isinstance(event, dict) and event.get("type") == "message":
            return can.Message(**event["payload"]), False
        if isinstance(event, dict) and event.get("type") == "error":
            raise can.CanOperationError(f"remote bus {self.channel}: {event.get('payload')}")
        return None, False

    def _peer_gone(self) -> bool:
        """True once the server's end of the socket is closed (EOF is pending), read at once in
        the caller's thread: the client's reader thread may be scheduled late on a loaded
        machine, and a dead server must show within the feedback timeout."""
        try:
            return self._ws.socket.recv(1, socket.MSG_PEEK | socket.MSG_DONTWAIT) == b""
        except BlockingIOError:
            return False
        except OSError:
            return True

    def shutdown(self) -> None:
        """Close within ``shutdown_timeout`` even if the server is frozen or already gone."""
        if self._is_shutdown:
            return
        try:
            self._ws.close()
        finally:
            super().shutdown()
