"""Loopback CAN transport for machines without SocketCAN: a bus relay child process and its client.

The child (``python -m hil.link.transport``) runs :class:`BusRelay`, a websocket server of the
project's own (on the ``websockets`` library) that speaks python-can-remote 0.3's wire protocol,
bound to a loopback address only, on a free port chosen by the kernel (port 0, no race). Every
client connected to it shares one bus, across processes. Clients open it with
``open_bus("remote:ws://127.0.0.1:PORT/")``, which uses :class:`RemoteBus` (python-can-remote's
client with every wait bounded).

Why not python-can-remote's own ``RemoteServer``: it serves files from its package directory
with the path taken verbatim from the request (``GET /../../../../etc/hostname`` returns the
file), accepts websocket upgrades from any ``Origin`` (any web page in a local browser can put
frames on the bus), opens whatever python-can interface the client's bus request names, and has
no handshake timeout. See docs/security.md.

The parent stops the child by PID only: it closes the child's stdin (the child exits on EOF, so
it also dies with its parent), sends SIGTERM, and SIGKILL after ``stop_timeout``.
"""

from __future__ import annotations

import asyncio
import base64
import http.client
import ipaddress
import json
import logging
import os
import select
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import threading
import time
import urllib.parse
import warnings
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import can
import can_remote
import can_remote.client
import can_remote.protocol
import websockets
from can_remote.websocket import (
    WebSocket,
    WebsocketClosed,
    get_accept_key,
)
from websockets.typing import Subprotocol

from hil.link.clock import request_realtime_io
from hil.link.errors import BusConfigError, HilTimeoutError, TransportError

__all__ = ["BusRelay", "LoopbackTransport", "RemoteBus", "loopback_origin", "main"]

logger = logging.getLogger(__name__)

#: first line the child prints on stdout once it listens: "HIL-TRANSPORT LISTENING <host> <port>"
_READY_PREFIX = "HIL-TRANSPORT LISTENING"
_PROJECT_ROOT = str(Path(__file__).resolve().parent.parent)


def _check_loopback(host: str) -> None:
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


class LoopbackTransport:
    """The bus relay (:class:`BusRelay`) on loopback, as a child process (context manager).

    Parameters
    ----------
    host : str
        Loopback address to bind (127.0.0.0/8 or ::1); anything else raises BusConfigError.
    port : int
        TCP port; 0 (default) lets the kernel pick a free one.
    startup_timeout : float
        Seconds to wait for the child to listen and accept a connection [s].
    stop_timeout : float
        Seconds to wait after SIGTERM before SIGKILL [s].
    ignore_sigterm : bool
        Test hook: the child ignores SIGTERM (as the stock server was seen to), so that the
        SIGKILL escalation can be tested. Never needed in production.

    Attributes
    ----------
    spec : str
        Bus specification for :func:`hil.link.bus.open_bus`, e.g. ``remote:ws://127.0.0.1:40123/``.
    url : str
        The websocket URL (the python-can ``remote`` channel).
    port : int
        The bound port (after :meth:`start`).
    pid : int or None
        PID of the child while it runs.
    returncode : int or None
        Exit status after :meth:`close` (negative = killed by that signal).
    killed : bool
        True if stopping needed SIGKILL.

    Examples
    --------
    >>> with LoopbackTransport() as transport:          # doctest: +SKIP
    ...     with open_bus(transport.spec) as a, open_bus(transport.spec) as b:
    ...         a.send(can.Message(arbitration_id=1, is_extended_id=False))
    ...         b.recv(1.0)
    """

    def __init__(
        self,
        *,
        host: str = "127.0.0.1",
        port: int = 0,
        startup_timeout: float = 10.0,
        stop_timeout: float = 2.0,
        ignore_sigterm: bool = False,
    ) -> None:
        self._proc: subprocess.Popen[bytes] | None = None
        self._closed = False
        _check_loopback(host)
        self.host = host
        self.port = port
        self.startup_timeout = startup_timeout
        self.stop_timeout = stop_timeout
        self.ignore_sigterm = ignore_sigterm
        self.returncode: int | None = None
        self.killed = False
        self._log: IO[bytes] | None = None

    # -- properties --------------------------------------------------------------------------
    @property
    def pid(self) -> int | None:
        """PID of the running child, or None."""
        return self._proc.pid if self._proc is not None and self.returncode is None else None

    @property
    def url(self) -> str:
        """Websocket URL of the server (python-can ``remote`` channel)."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}/"

    @property
    def spec(self) -> str:
        """Bus specification, ``remote:ws://HOST:PORT/``."""
        return f"remote:{self.url}"

    # -- lifecycle ---------------------------------------------------------------------------
    def start(self) -> LoopbackTransport:
        """Start the child, wait until it listens and accepts a TCP connection.

        Raises
        ------
        TransportError
            The child exited or printed something unexpected (its log tail is in the message).
        HilTimeoutError
            It did not listen within ``startup_timeout``.
        """
        if self._proc is not None:
            raise TransportError("loopback transport: already started")
        cmd = [sys.executable, "-m", "hil.link.transport", "--host", self.host,
               "--port", str(self.port)]
        if self.ignore_sigterm:
            cmd.append("--ignore-sigterm")
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(
            p for p in (_PROJECT_ROOT, env.get("PYTHONPATH", "")) if p
        )
        self._log = tempfile.TemporaryFile(prefix="hil-transport-")
        self._proc = subprocess.Popen(
            cmd,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=self._log,
            env=env,
            close_fds=True,
        )
        try:
            self.port = self._wait_ready()
            self._wait_accepts()
        except BaseException:
            self.close()
            raise
        logger.info("loopback transport pid %d listening on %s", self._proc.pid, self.url)
        return self

    def _log_tail(self) -> str:
        if self._log is None:
            return ""
        self._log.seek(0)
        text = self._log.read().decode(errors="replace")
        return text[-2000:]

    def _wait_ready(self) -> int:
        assert self._proc is not None and self._proc.stdout is not None
        deadline = time.monotonic() + self.startup_timeout
        fd = self._proc.stdout.fileno()
        buf = b""
        while b"\n" not in buf:
            left = deadline - time.monotonic()
            if left <= 0:
                raise HilTimeoutError(
                    f"loopback transport: not listening after {self.startup_timeout} s; "
                    f"log: {self._log_tail()!r}"
                )
            ready, _, _ = select.select([fd], [], [], min(left, 0.1))
            if ready:
                chunk = os.read(fd, 4096)
                if not chunk:
                    code = self._proc.wait(timeout=self.stop_timeout)
                    raise TransportError(
                        f"loopback transport: child exited with {code} before listening; "
                        f"log: {self._log_tail()!r}",
                        returncode=code,
                    )
                buf += chunk
        line = buf.split(b"\n", 1)[0].decode(errors="replace").strip()
        if not line.startswith(_READY_PREFIX):
            raise TransportError(
                f"loopback transport: expected '{_READY_PREFIX} <host> <port>', got {line!r}"
            )
        host, port = line[len(_READY_PREFIX) :].split()
        if host != self.host:
            raise TransportError(f"loopback transport: expected to bind {self.host}, got {host}")
        return int(port)

    def _wait_accepts(self) -> None:
        deadline = time.monotonic() + self.startup_timeout
        while True:
            try:
                with socket.create_connection((self.host, self.port), timeout=0.5):
                    return
            except OSError as err:
                if time.monotonic() > deadline:
                    raise HilTimeoutError(
                        f"loopback transport: {self.host}:{self.port} does not accept "
                        f"connections after {self.startup_timeout} s"
                    ) from err
                time.sleep(0.02)

    def close(self) -> None:
        """Stop the child by PID: stdin EOF + SIGTERM, then SIGKILL after ``stop_timeout``.

        Idempotent. Only ever signals the PID this object started.
        """
        if self._closed:
            return
        self._closed = True
        proc = self._proc
        if proc is not None:
            if proc.stdin is not None:
                try:
                    proc.stdin.close()
                except OSError:
                    pass
            if proc.poll() is None:
                try:
                    os.kill(proc.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
                try:
                    proc.wait(timeout=self.stop_timeout)
                except subprocess.TimeoutExpired:
                    logger.warning(
                        "loopback transport pid %d ignored SIGTERM for %.1f s; SIGKILL",
                        proc.pid,
                        self.stop_timeout,
                    )
                    self.killed = True
                    try:
                        os.kill(proc.pid, signal.SIGKILL)
                    except ProcessLookupError:
                        pass
                    proc.wait(timeout=10.0)
            self.returncode = proc.returncode
            if proc.stdout is not None:
                proc.stdout.close()
        if self._log is not None:
            self._log.close()
            self._log = None

    stop = close

    def __enter__(self) -> LoopbackTransport:
        if self._proc is None:
            self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def __del__(self) -> None:
        proc = getattr(self, "_proc", None)  # __init__ may have failed before setting it
        if proc is not None and not getattr(self, "_closed", True):
            warnings.warn(
                f"LoopbackTransport pid {proc.pid} was not properly shut down",
                ResourceWarning,
                stacklevel=1,
            )

    def __repr__(self) -> str:
        return f"LoopbackTransport({self.url!r}, pid={self.pid})"


# ---------------------------------------------------------------------------- client side
#: default bound on connecting, the websocket handshake and the bus request [s]
CONNECT_TIMEOUT_S = 5.0
#: bound on one blocking send, or the rest of a frame once its first byte arrived [s]
IO_TIMEOUT_S = 2.0
#: bound on the closing handshake when the bus shuts down [s]
SHUTDOWN_TIMEOUT_S = 1.0


class _BoundedWebSocket(WebSocket):
    """python-can-remote's client websocket with a bounded connect and handshake.

    Upstream 0.3 opens ``HTTPConnection`` without a timeout and waits for the response forever:
    a peer that accepts TCP and never answers hangs the caller. Here the connection and the
    upgrade response are bounded by ``timeout``; afterwards the socket keeps ``io_timeout`` so
    a send into a frozen peer, or a frame cut half-way, ends in ``TimeoutError`` too.
    """

    def __init__(self, url: str, protocols: list[str], *, timeout: float,
                 io_timeout: float) -> None:
        self._timeout = timeout
        self._io_timeout = io_timeout
        super().__init__(url, protocols)

    def connect(self, protocols: list[str], headers: dict[str, str] | None = None,
                ssl_context: Any = None) -> None:
        parts = urllib.parse.urlsplit(self.url)
        if parts.scheme != "ws":
            raise BusConfigError(f"remote bus {self.url!r}: expected a ws:// URL", spec=self.url)
        key = base64.b64encode(os.urandom(16)).decode()
        conn = http.client.HTTPConnection(parts.netloc, timeout=self._timeout)
        try:
            conn.request("GET", parts.path or "/", headers={
                "Upgrade": "websocket", "Connection": "Upgrade", "Sec-WebSocket-Key": key,
                "Sec-WebSocket-Version": "13", "Sec-WebSocket-Protocol": ",".join(protocols),
            })
            res = conn.getresponse()
        except BaseException:
            conn.close()
            raise
        if res.status != 101 or res.getheader("Sec-WebSocket-Accept") != get_accept_key(key):
            conn.close()
            raise TransportError(
                f"remote bus {self.url}: websocket upgrade refused (HTTP {res.status} {res.reason})"
            )
        self.protocol = res.getheader("Sec-WebSocket-Protocol")
        self.socket = conn.sock
        self.socket.settimeout(self._io_timeout)


class RemoteBus(can_remote.RemoteBus):
    """A python-can-remote client whose connect, handshake, sends and shutdown are all bounded.

    Parameters
    ----------
    channel : str
        ``ws://HOST:PORT/`` of a :class:`BusRelay` (or any python-can-remote 0.3 server).
    timeout : float
        Bound on TCP connect, websocket upgrade and the bus request/response [s].
    io_timeout : float
        Bound on one send and on the rest of a frame once it started arriving [s].
    shutdown_timeout : float
        Bound on the closing handshake [s]; then the socket is closed regardless.
    **config
        Forwarded in the bus request (the project's relay ignores it).

    Raises
    ------
    TimeoutError
        The peer did not answer within ``timeout``.
    TransportError
        The peer refused the upgrade or answered something else than a bus response.
    """

    def __init__(self, channel: str, *, timeout: float = CONNECT_TIMEOUT_S,
                 io_timeout: float = IO_TIMEOUT_S, shutdown_timeout: float = SHUTDOWN_TIMEOUT_S,
                 **config: Any) -> None:
        url = channel if "://" in channel else "ws://" + channel
        self.shutdown_timeout = shutdown_timeout
        websocket = _BoundedWebSocket(url, [_BINARY_PROTOCOL, _JSON_PROTOCOL],
                                      timeout=timeout, io_timeout=io_timeout)
        try:
            self.remote_protocol = _BoundedClientProtocol(config, websocket, timeout)
        except BaseException:
            websocket.socket.close()
            raise
        self.socket = websocket.socket
        self.channel_info = self.remote_protocol.channel_info
        self.channel = channel
        can.BusABC.__init__(self, channel)

    def shutdown(self) -> None:
        """Close within ``shutdown_timeout`` even if the server is frozen or already gone."""
        if self._is_shutdown:
            return
        deadline = time.monotonic() + self.shutdown_timeout
        try:
            self.remote_protocol.close()
            while (left := deadline - time.monotonic()) > 0:
                self.remote_protocol.recv(left)
        except (WebsocketClosed, OSError, can_remote.protocol.RemoteError):
            pass  # closed, gone, or answered with an error: nothing more to wait for
        finally:
            self.socket.close()
            can.BusABC.shutdown(self)


class _BoundedClientProtocol(can_remote.client.RemoteClientProtocol):
    """The client side of the bus request, waiting ``timeout`` (upstream: a fixed 5 s)."""

    def __init__(self, config: dict[str, Any], websocket: WebSocket, timeout: float) -> None:
        can_remote.protocol.RemoteProtocolBase.__init__(self, websocket)
        self.send_bus_request(config)
        event = self.recv(timeout)
        if not isinstance(event, dict) or event.get("type") != "bus_response":
            raise TransportError(
                f"remote bus {websocket.url}: no bus response within {timeout} s (got {event!r})"
            )
        self.channel_info = f"{event['payload']['channel_info']} on {websocket.url}"


# ---------------------------------------------------------------------------- child process
#: websocket sub-protocols of python-can-remote 0.3 (binary preferred, as its server does)
_BINARY_PROTOCOL = Subprotocol("can.binary+json.v1")
_JSON_PROTOCOL = Subprotocol("can.json.v1")
#: python-can-remote binary frame: type byte 1, then ">dIBB" (timestamp, id, dlc, flags), data
_BINARY_HEADER = struct.Struct(">BdIBB")
_BINARY_MESSAGE_TYPE = 1
_IS_EXTENDED, _IS_FD = 0x1, 0x8
#: CAN FD carries at most 64 data bytes; nothing larger is a frame
_MAX_FRAME_DATA = 64
#: a client must complete the websocket handshake and its bus request within this [s]
HANDSHAKE_TIMEOUT_S = 5.0
#: closing handshake budget per connection [s]
CLOSE_TIMEOUT_S = 1.0
#: a client that stops reading is dropped once this much is queued for it [bytes]
#: (about 40 s of 1 kHz traffic: far above any stall, far below memory trouble)
MAX_CLIENT_BACKLOG = 1 << 20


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


def _frame_to_binary(event: dict[str, Any]) -> bytes | None:
    """A python-can-remote JSON ``message`` event as the binary frame, or None if malformed."""
    try:
        payload = event["payload"]
        data = bytes(payload.get("data", ()))
        flags = (_IS_EXTENDED if payload.get("is_extended_id") else 0) | (
            _IS_FD if payload.get("is_fd") else 0
        )
        header = _BINARY_HEADER.pack(
            _BINARY_MESSAGE_TYPE,
            float(payload.get("timestamp", 0.0)),
            int(payload["arbitration_id"]),
            len(data),
            flags,
        )
    except (KeyError, TypeError, ValueError, AttributeError, struct.error):
        return None
    return header + data if len(data) <= _MAX_FRAME_DATA else None


def _binary_to_json(frame: bytes) -> str:
    _, timestamp, arb_id, dlc, flags = _BINARY_HEADER.unpack_from(frame)
    payload: dict[str, Any] = {
        "timestamp": timestamp,
        "arbitration_id": arb_id,
        "is_extended_id": bool(flags & _IS_EXTENDED),
        "is_remote_frame": False,
        "is_error_frame": False,
        "dlc": dlc,
        "data": list(frame[_BINARY_HEADER.size :]),
    }
    if flags & _IS_FD:
        payload["is_fd"] = True
    return json.dumps({"type": "message", "payload": payload})


def _valid_binary(frame: bytes) -> bool:
    if len(frame) < _BINARY_HEADER.size or frame[0] != _BINARY_MESSAGE_TYPE:
        return False
    dlc = _BINARY_HEADER.unpack_from(frame)[3]
    data_len = len(frame) - _BINARY_HEADER.size
    return data_len <= _MAX_FRAME_DATA and dlc == data_len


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
        return _BINARY_PROTOCOL if _BINARY_PROTOCOL in offered else _JSON_PROTOCOL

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
        self.clients[connection] = connection.subprotocol or _JSON_PROTOCOL
        try:
            async for message in connection:
                await self._on_message(connection, message)
        except websockets.ConnectionClosed:
            pass
        finally:
            self.clients.pop(connection, None)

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
        binary = [c for c, p in self.clients.items() if c is not sender and p == _BINARY_PROTOCOL]
        text = [c for c, p in self.clients.items() if c is not sender and p != _BINARY_PROTOCOL]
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
        subprotocols=[_BINARY_PROTOCOL, _JSON_PROTOCOL],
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
        sys.stdout.write(f"{_READY_PREFIX} {bound_host} {bound_port}\n")
        sys.stdout.flush()
        await stop.wait()
        # stopping already: a SIGTERM that arrives now (the parent's, after closing our stdin)
        # must not kill the shutdown half-way once the event loop drops its handler
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        server.close(close_connections=True)
        async with asyncio.timeout(CLOSE_TIMEOUT_S * 2):
            await server.wait_closed()
    return 0


def _serve(host: str, port: int, ignore_sigterm: bool) -> int:
    """Child main: relay the bus on host:port until stdin EOF or SIGTERM/SIGINT."""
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
        # right after it closed our stdin) would kill a clean exit half-way (exit -15, seen in CI
        # when the parent was late by a VM stall)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)


_USAGE = "usage: python -m hil.link.transport [--host 127.0.0.1] [--port 0]"


def _parse_child_args(argv: list[str]) -> tuple[str, int, bool]:
    """``--host H --port P [--ignore-sigterm]``: the child's argv (argparse is for the CLI)."""
    host, port, ignore_sigterm = "127.0.0.1", 0, False
    args = iter(argv)
    for arg in args:
        if arg == "--ignore-sigterm":
            ignore_sigterm = True
        elif arg in ("--host", "--port"):
            value = next(args, None)
            if value is None:
                raise ValueError(f"{arg}: expected a value")
            if arg == "--host":
                host = value
            elif not value.isdigit() or not 0 <= int(value) <= 65535:
                raise ValueError(f"--port: expected 0..65535 (0: any free port), got {value!r}")
            else:
                port = int(value)
        else:
            raise ValueError(f"unknown argument {arg!r}")
    _check_loopback(host)
    return host, port, ignore_sigterm


def main(argv: list[str] | None = None) -> int:
    """``python -m hil.link.transport [--host 127.0.0.1] [--port 0]``: run the bus relay."""
    try:
        host, port, ignore_sigterm = _parse_child_args(sys.argv[1:] if argv is None else argv)
    except ValueError as err:  # BusConfigError included
        sys.stderr.write(f"{_USAGE}\nerror: {err}\n")
        return 2
    return _serve(host, port, ignore_sigterm)


if __name__ == "__main__":
    sys.exit(main())
