"""The bench as a child process of the host: the emulator spawned on the host's bus, stopped
with it."""

from __future__ import annotations

import json
import logging
import subprocess
import sys
from pathlib import Path
from types import TracebackType

logger = logging.getLogger(__name__)

#: the spawned bench exits after this long without a valid frame [s] (an orphan never lingers)
IDLE_TIMEOUT_S = 30.0
#: how long the bench gets to exit on its own after the host's STOP [s], then after SIGTERM
EXIT_WAIT_S = 5.0
TERMINATE_WAIT_S = 2.0


class BenchProcess:
    """``vps-emulator`` running as a child on ``bus_spec`` (a context manager).

    It exits by itself on the host's STOP (``--exit-on-stop``); :meth:`close` waits for that,
    then terminates, then kills it, and keeps the bench's ``--json`` summary (:attr:`summary`).

    Parameters
    ----------
    bus_spec : the concrete bus the host opened.
    sync : lockstep | free (the bench's mode).
    pacing : realtime | fast.
    lockstep_timeout : the bench's lockstep watchdog [s].
    inject : the bench side's fault injection spec ("" none), seeded by ``seed``.
    auth : the key file of the authenticated mode (None: plain).
    cpus : the CPUs the bench runs on (None: any).
    """

    def __init__(self, bus_spec: str, *, sync: str, pacing: str, lockstep_timeout: float,
                 inject: str = "", seed: int = 0, auth: Path | None = None,
                 cpus: frozenset[int] | None = None) -> None:
        #: the command line the bench was started with
        self.command = [sys.executable, "-m", "vps_emulator", "--bus", bus_spec,
                        "--mode", "lockstep" if sync == "lockstep" else "free",
                        "--exit-on-stop", "--idle-timeout", f"{IDLE_TIMEOUT_S:g}",
                        "--lockstep-timeout", str(lockstep_timeout), "--json"]
        if pacing == "fast":
            self.command += ["--pacing", "fast"]
        if inject:
            self.command += ["--inject", inject, "--seed", str(seed)]
        if auth is not None:
            self.command += ["--auth", str(auth)]
        if cpus:
            self.command += ["--cpus", ",".join(map(str, sorted(cpus)))]
        # its stdout carries one line, the summary, at exit: a pipe never fills
        self._process = subprocess.Popen(self.command, stdin=subprocess.DEVNULL,
                                         stdout=subprocess.PIPE, text=True)
        self._closed = False
        #: the bench's ``--json`` summary once it exited (empty if it printed none)
        self.summary: dict = {}
        logger.info("spawned vps-emulator pid %d on %s", self._process.pid, bus_spec)

    @property
    def pid(self) -> int:
        return self._process.pid

    @property
    def exit_code(self) -> int | None:
        """The bench's exit status, None while it runs."""
        return self._process.poll()

    def close(self) -> None:
        """Wait for the bench to exit (it does on STOP), else terminate, else kill it."""
        if self._closed:
            return
        self._closed = True
        process = self._process
        try:
            self._keep_summary(process.communicate(timeout=EXIT_WAIT_S)[0])
            return
        except subprocess.TimeoutExpired:
            process.terminate()
        try:
            self._keep_summary(process.communicate(timeout=TERMINATE_WAIT_S)[0])
        except subprocess.TimeoutExpired:
            process.kill()
            self._keep_summary(process.communicate()[0])

    def _keep_summary(self, stdout: str | None) -> None:
        for line in reversed((stdout or "").strip().splitlines()):
            try:
                found = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(found, dict):
                self.summary = found
                return

    def __enter__(self) -> BenchProcess:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
