"""The loopback CAN transport for machines without SocketCAN: the bus relay as a child process.

:class:`LoopbackTransport` starts ``python -m hil.link.relay`` (:class:`~hil.link.relay.BusRelay`)
bound to a loopback address only, on a free port chosen by the kernel (port 0, no race), and
stops it by PID only: it closes the child's stdin (the child exits on EOF, so it also dies with
its parent), sends SIGTERM, and SIGKILL after ``stop_timeout``. Clients open the bus with
``open_bus("remote:ws://127.0.0.1:PORT/")`` (:class:`~hil.link.remote.RemoteBus`).

The relay and the client live in :mod:`hil.link.relay` and :mod:`hil.link.remote`; their names
are re-exported here. The child's command line is :mod:`hil.commands.relay`.
"""

from __future__ import annotations

import logging
import os
import select
import signal
import socket
import subprocess
import sys
import tempfile
import time
import warnings
from pathlib import Path
from types import TracebackType
from typing import IO

from hil.link.errors import HilTimeoutError, TransportError
from hil.link.relay import READY_PREFIX, BusRelay, check_loopback, loopback_origin
from hil.link.remote import RemoteBus

__all__ = ["BusRelay", "LoopbackTransport", "RemoteBus", "loopback_origin"]

logger = logging.getLogger(__name__)

_PROJECT_ROOT = str(Path(__file__).resolve().parent.parent.parent)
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
        Test hook: the child ignores SIGTERM (as a hung server would), so that the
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
        check_loopback(host)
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
        cmd = [sys.executable, "-m", "hil.commands.relay", "--host", self.host,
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
        if not line.startswith(READY_PREFIX):
            raise TransportError(
                f"loopback transport: expected '{READY_PREFIX} <host> <port>', got {line!r}"
            )
        host, port = line[len(READY_PREFIX) :].split()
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
