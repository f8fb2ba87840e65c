"""Loopback CAN transport for machines without SocketCAN: a python-can-remote server child process.

The child (``python -m hil.link.transport``) runs ``can_remote.RemoteServer`` bound to a loopback
address only, on a free port chosen by the kernel (port 0, no race), with a python-can
``virtual`` bus inside: every client connected to it shares that one bus, across processes.
Clients open it with ``open_bus("remote:ws://127.0.0.1:PORT/")``.

The parent stops it by PID only: it closes the child's stdin (the child exits on EOF, so it also
dies with its parent), sends SIGTERM, and SIGKILL after ``stop_timeout``. The stock
``python -m can_remote`` logs every frame at DEBUG level, listens on 0.0.0.0 by default and was
seen ignoring SIGTERM here; this launcher avoids all three.
"""

from __future__ import annotations

import argparse
import ipaddress
import logging
import os
import select
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import warnings
from pathlib import Path
from types import TracebackType
from typing import IO

from hil.link.errors import BusConfigError, HilTimeoutError, TransportError

__all__ = ["LoopbackTransport", "main"]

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
    """A python-can-remote server on loopback, as a child process (context manager).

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
        cmd = [sys.executable, "-m", "hil.link.transport", "--host", self.host, "--port", str(self.port)]
        if self.ignore_sigterm:
            cmd.append("--ignore-sigterm")
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(
            p for p in (_PROJECT_ROOT, env.get("PYTHONPATH", "")) if p
        )
        self._log = tempfile.TemporaryFile(prefix="hil-transport-")  # noqa: SIM115
        self._proc = subprocess.Popen(  # noqa: S603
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
        assert self._proc is not None and self._proc.stdout is not None  # noqa: S101 (internal)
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
        if getattr(self, "_proc", None) is not None and not getattr(self, "_closed", True):
            warnings.warn(
                f"LoopbackTransport pid {self._proc.pid} was not properly shut down",
                ResourceWarning,
                stacklevel=1,
            )

    def __repr__(self) -> str:
        return f"LoopbackTransport({self.url!r}, pid={self.pid})"


# ---------------------------------------------------------------------------- child process
def _serve(host: str, port: int, ignore_sigterm: bool) -> int:
    """Child main: serve a shared virtual bus on host:port until stdin EOF or SIGTERM/SIGINT."""
    import can_remote  # imported only in the child

    logging.basicConfig(format="%(asctime)s transport %(levelname)s %(message)s")
    logging.getLogger().setLevel(logging.WARNING)
    logging.getLogger("can").setLevel(logging.WARNING)

    from hil.link.clock import request_realtime_io

    # every connection thread the server starts inherits this: frames are relayed at RT priority
    sched = request_realtime_io()
    logging.getLogger(__name__).info("transport: %s", sched)
    server = can_remote.RemoteServer(host, port, interface="virtual", channel="hil-loopback")
    bound_host, bound_port = server.server_address[:2]
    if not ipaddress.ip_address(bound_host).is_loopback:  # defensive: never serve elsewhere
        server.server_close()
        return 2

    def request_stop() -> None:
        # serve_forever runs in the main thread: shut it down from another one
        threading.Thread(target=server.shutdown, name="hil-transport-stop", daemon=True).start()

    def on_signal(signum: int, frame: object) -> None:
        request_stop()

    signal.signal(signal.SIGTERM, signal.SIG_IGN if ignore_sigterm else on_signal)
    signal.signal(signal.SIGINT, on_signal)

    def watch_stdin() -> None:
        # EOF on stdin: the parent closed it or died -> stop serving
        try:
            while sys.stdin.buffer.read(4096):
                pass
        except (OSError, ValueError):
            pass
        if not ignore_sigterm:
            request_stop()

    threading.Thread(target=watch_stdin, name="hil-transport-stdin", daemon=True).start()
    sys.stdout.write(f"{_READY_PREFIX} {bound_host} {bound_port}\n")
    sys.stdout.flush()
    try:
        server.serve_forever(poll_interval=0.1)
    finally:
        server.server_close()
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m hil.link.transport [--host 127.0.0.1] [--port 0]``: run the loopback server."""
    parser = argparse.ArgumentParser(
        "python -m hil.link.transport", description="Loopback CAN transport (python-can-remote)"
    )
    parser.add_argument("--host", default="127.0.0.1", help="loopback address to bind")
    parser.add_argument("--port", type=int, default=0, help="TCP port (0 = any free port)")
    parser.add_argument("--ignore-sigterm", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    try:
        _check_loopback(args.host)
    except BusConfigError as err:
        parser.error(str(err))
    return _serve(args.host, args.port, args.ignore_sigterm)


if __name__ == "__main__":
    sys.exit(main())
