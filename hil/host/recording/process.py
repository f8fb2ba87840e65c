"""The recorders in a process of their own, reading the run's arrays from shared memory.

h5py and the Rerun SDK hold the GIL through each call (an HDF5 block append ~4 ms, one
``send_columns`` 0.1-0.7 ms). In the host's process they share the interpreter with the
real-time loop, which can only make them wait for its quiet windows (:mod:`hil.host.quiet`); at
high exchange rates a period never leaves a window long enough, and every forced call stalls the
loop. In a process of their own they share nothing with the loop but memory:

* :class:`SharedRun` holds the run's signal rows and per-exchange delays in one shared-memory
  segment, with a header the loop writes (``rows_done``) and the writer answers in (a problem's
  text). The loop fills the arrays as before; publishing a row is one integer store.
* :class:`OutputProcess` is what the host holds: the same interface as
  :class:`~hil.host.recording.outputs.OutputSet` (``log_frame``, ``progress``, ``problem``,
  ``start_clock``, ``close``). It starts :func:`serve_outputs` in a spawned process, which runs
  an ordinary :class:`OutputSet` over the shared arrays, and keeps the frame log at home (its
  frames are Python objects the loop hands over one by one: carried across, each would cost the
  loop a pickle).

Nothing is lost on the way out: ``close`` sends the final rows and attributes and waits for the
writer's verdict; a host that dies without closing leaves the writer an end of file on its pipe,
and the writer finishes every output with the rows published, marked incomplete with the reason.
A writer that fails says so through the header; a writer process that died is reported by
:meth:`OutputProcess.problem` with its exit code.
"""

from __future__ import annotations

import contextlib
import math
import mmap
import multiprocessing
import multiprocessing.connection
import os
import signal
import socket
import subprocess
import sys
import tempfile
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from hil.host.recording.outputs import OutputPaths, OutputSet
from hil.host.signals import DELAY_UNITS
from models._typing import FloatArray

__all__ = ["OutputProcess", "OutputWriterError", "SharedRun", "serve_outputs"]

#: header words: rows the loop has written (rows_done), bytes of the writer's problem text
_ROWS, _PROBLEM = 0, 1
_HEADER_WORDS = 8
#: room for the writer's problem text [bytes]
PROBLEM_BYTES = 1024
#: how long the writer process may take to start and open its outputs [s] (imports h5py and,
#: with a Rerun output, the SDK)
START_TIMEOUT_S = 120.0
#: how long the writer may take to finish its outputs at close [s] (the last block, a rewrite
#: after a write error)
CLOSE_TIMEOUT_S = 300.0
#: the writer publishes the loop's progress to its outputs this often [s]
PUBLISH_INTERVAL_S = 0.02
#: the reason a writer gives when the host ended without closing its outputs
HOST_GONE = "the host process ended without closing its outputs"


class OutputWriterError(OSError):
    """The writer process failed to open or finish an output; the message says which and why."""


@dataclass(frozen=True)
class SharedRunSpec:
    """What a process needs to attach to a :class:`SharedRun` (picklable)."""

    path: str
    rows: int
    signals: int
    exchanges: int


class SharedRun:
    """A run's signal rows (``signals``, shape (rows, n_signals)) and per-exchange delays
    (``delays``, shape (exchanges, len(DELAY_UNITS))) in one shared mapping, NaN-filled when
    created. Create with the shape, attach with :meth:`attach`.

    The mapping is a file in ``/dev/shm`` (a memory file system), mapped by both processes; the
    host removes its name as soon as the writer has mapped it (:meth:`unlink`), so nothing is
    left behind whichever process ends first, and the memory lives as long as an array of
    either process still uses it (an ``mmap`` is unmapped with its last array, never while an
    array points into it).
    """

    def __init__(self, rows: int, n_signals: int, exchanges: int, *, path: str | None = None
                 ) -> None:
        n_delays = len(DELAY_UNITS)
        size = 8 * (_HEADER_WORDS + rows * n_signals + exchanges * n_delays) + PROBLEM_BYTES
        create = path is None
        if create:
            directory = "/dev/shm" if os.path.isdir("/dev/shm") else None
            fd, path = tempfile.mkstemp(prefix="hil-run-", dir=directory)
        else:
            fd = os.open(path, os.O_RDWR)
        try:
            if create:
                os.ftruncate(fd, size)
            mapping = mmap.mmap(fd, size)
        finally:
            os.close(fd)
        self.spec = SharedRunSpec(path, rows, n_signals, exchanges)
        self._linked = create
        offset = 8 * _HEADER_WORDS
        self.header = np.frombuffer(mapping, np.int64, _HEADER_WORDS, 0)
        self.problem_text = np.frombuffer(mapping, np.uint8, PROBLEM_BYTES, offset)
        offset += PROBLEM_BYTES
        self.signals: FloatArray = np.frombuffer(
            mapping, np.float64, rows * n_signals, offset).reshape(rows, n_signals)
        offset += 8 * rows * n_signals
        self.delays: FloatArray = np.frombuffer(
            mapping, np.float64, exchanges * n_delays, offset).reshape(exchanges, n_delays)
        if create:
            self.signals.fill(math.nan)
            self.delays.fill(math.nan)

    @classmethod
    def attach(cls, spec: SharedRunSpec) -> SharedRun:
        return cls(spec.rows, spec.signals, spec.exchanges, path=spec.path)

    def unlink(self) -> None:
        """Remove the mapping's name (the memory stays while mapped)."""
        if self._linked:
            self._linked = False
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self.spec.path)

    @property
    def rows_done(self) -> int:
        return int(self.header[_ROWS])

    def set_problem(self, text: str) -> None:
        """The writer's first problem, for the host to read without a system call."""
        data = text.encode()[:PROBLEM_BYTES]
        self.problem_text[:len(data)] = np.frombuffer(data, np.uint8)
        self.header[_PROBLEM] = len(data)  # after the text: the host reads the length first

    def problem(self) -> str:
        n = int(self.header[_PROBLEM])
        return bytes(self.problem_text[:n]).decode(errors="replace") if n else ""


class OutputProcess:
    """The outputs of one host run written by a process of their own (module docstring).

    Parameters
    ----------
    paths : what to write.
    shared : the run's arrays (the loop fills ``shared.signals`` and ``shared.delays``).
    signal_names, period_s, metadata, recording_attrs : as for :class:`OutputSet`.
    gate : the loop's quiet window, for the frame log kept in this process.
    cpus : the CPUs the writer process may run on (None: any).
    """

    def __init__(self, paths: OutputPaths, *, shared: SharedRun, signal_names: Sequence[str],
                 period_s: float, metadata: Mapping[str, Any],
                 recording_attrs: Mapping[str, Any], gate: Callable[[], None] | None = None,
                 cpus: Iterable[int] | None = None) -> None:
        self._shared = shared
        self._header = shared.header
        self._closed = False
        #: a recording is written (the host adds its final attributes)
        self.records = paths.out is not None
        self._local = OutputSet(OutputPaths(log_frames=paths.log_frames),
                                signals=shared.signals, signal_names=signal_names,
                                delays=shared.delays, period_s=period_s, metadata=metadata,
                                recording_attrs=recording_attrs, final_rows=lambda: 0, gate=gate)
        self.log_frame = self._local.log_frame
        try:
            self._start(paths, signal_names, period_s, metadata, recording_attrs, cpus)
        except BaseException:
            with contextlib.suppress(Exception):  # the frame log's thread and file too
                self._local.close(rows=0)
            raise
        shared.unlink()  # mapped by both now: nothing is left behind, whoever ends first

    def _start(self, paths: OutputPaths, signal_names: Sequence[str], period_s: float,
               metadata: Mapping[str, Any], recording_attrs: Mapping[str, Any],
               cpus: Iterable[int] | None) -> None:
        """The writer process, started and its outputs open (or an error saying why not)."""
        # a plain child interpreter, not multiprocessing's: no re-import of the host's main
        # module, no resource-tracker process left running beside the host
        ours, theirs = socket.socketpair()
        self._conn = multiprocessing.connection.Connection(ours.detach())
        try:
            self._process = subprocess.Popen(
                [sys.executable, "-m", "hil.host.recording.process", str(theirs.fileno())],
                pass_fds=(theirs.fileno(),), stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL)
        except BaseException:
            self._conn.close()
            self._shared.unlink()
            raise
        finally:
            theirs.close()
        try:
            if cpus:
                os.sched_setaffinity(self._process.pid, set(cpus))
            self._conn.send(("open", self._shared.spec, replace(paths, log_frames=None),
                             list(signal_names), period_s, dict(metadata),
                             dict(recording_attrs)))
            self._await_ready()
        except BaseException:
            self._abandon(wait_s=5.0)
            raise

    def _await_ready(self) -> None:
        if not self._conn.poll(START_TIMEOUT_S):
            raise OutputWriterError(f"output writer process did not start within "
                                    f"{START_TIMEOUT_S:g} s")
        try:
            reply = self._conn.recv()
        except EOFError:
            raise OutputWriterError(self._died()) from None
        if reply[0] != "ready":
            raise OutputWriterError(f"{reply[1]}: {reply[2]}")

    def _died(self) -> str:
        with contextlib.suppress(subprocess.TimeoutExpired):
            self._process.wait(5.0)
        return (f"output writer process ended unexpectedly (exit code "
                f"{self._process.returncode})")

    def progress(self, k: int) -> None:
        """Exchange ``k`` is done (its row written): one store into shared memory."""
        self._header[_ROWS] = k + 1

    def problem(self) -> str:
        """What failed in a writer ("" while all are healthy)."""
        problem = self._local.problem() or self._shared.problem()
        if problem or self._closed:
            return problem
        if self._process.poll() is not None:
            return self._died()
        return ""

    def start_clock(self, wall_s: float) -> None:
        """The loop starts now (wall clock [s]): the Rerun recording's ``wall_time`` origin."""
        with contextlib.suppress(OSError):  # a dead writer is reported by problem()
            self._conn.send(("clock", wall_s))

    def close(self, *, rows: int, complete: bool = False, reason: str = "",
              attrs: Mapping[str, Any] | None = None) -> None:
        """Write the first ``rows`` rows, mark every output and close it (as
        :meth:`OutputSet.close`); waits for the writer process. Raises the first error."""
        if self._closed:
            return
        self._closed = True
        errors: list[BaseException] = []
        try:
            self._local.close(rows=rows, complete=complete, reason=reason)
        except Exception as err:
            errors.append(err)
        try:
            errors += self._finish_remote(rows, complete, reason, dict(attrs or {}))
        finally:
            self._abandon()
        if errors:
            raise errors[0]

    def _finish_remote(self, rows: int, complete: bool, reason: str,
                       attrs: dict[str, Any]) -> list[BaseException]:
        try:
            self._conn.send(("close", rows, complete, reason, attrs))
            if not self._conn.poll(CLOSE_TIMEOUT_S):
                return [OutputWriterError(f"output writer process did not finish within "
                                          f"{CLOSE_TIMEOUT_S:g} s")]
            _, failures = self._conn.recv()
        except (OSError, EOFError):
            return [OutputWriterError(self._died())]
        return [OutputWriterError(f"{kind}: {message}") for kind, message in failures]

    def _abandon(self, wait_s: float = CLOSE_TIMEOUT_S) -> None:
        """Release the pipe and the process (which ends on the pipe's end of file, finishing
        its outputs, if it still runs) and the mapping's name."""
        self._closed = True
        self._conn.close()
        self._shared.unlink()
        try:
            self._process.wait(wait_s)
        except subprocess.TimeoutExpired:  # stuck: it cannot be waited for any longer
            self._process.kill()
            self._process.wait(5.0)


def serve_outputs(conn: multiprocessing.connection.Connection) -> None:
    """The writer process: an :class:`OutputSet` over the shared arrays until the host closes
    it, or its pipe ends."""
    # the host ends the run on an operator's Ctrl-C and closes its outputs: not this process
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    try:
        _, spec, paths, signal_names, period_s, metadata, recording_attrs = conn.recv()
    except EOFError:
        return
    shared = SharedRun.attach(spec)
    try:
        _serve(conn, shared, paths, signal_names, period_s, metadata, recording_attrs)
    finally:
        conn.close()


def _serve(conn: multiprocessing.connection.Connection, shared: SharedRun, paths: OutputPaths,
           signal_names: list[str], period_s: float, metadata: dict[str, Any],
           recording_attrs: dict[str, Any]) -> None:
    try:
        outputs = OutputSet(paths, signals=shared.signals, signal_names=signal_names,
                            delays=shared.delays, period_s=period_s, metadata=metadata,
                            recording_attrs=recording_attrs,
                            final_rows=lambda: max(0, shared.rows_done - 1))
    except Exception as err:
        conn.send(("failed", type(err).__name__, str(err)))
        return
    conn.send(("ready",))
    while True:
        if conn.poll(PUBLISH_INTERVAL_S):
            try:
                message = conn.recv()
            except EOFError:
                message = ("close", shared.rows_done, False, HOST_GONE, {})
            if message[0] == "clock":
                outputs.start_clock(message[1])
            elif message[0] == "close":
                _, rows, complete, reason, attrs = message
                failures = []
                try:
                    outputs.close(rows=rows, complete=complete, reason=reason, attrs=attrs)
                except Exception as err:
                    failures.append((type(err).__name__, str(err)))
                with contextlib.suppress(OSError):
                    conn.send(("closed", failures))
                return
        if outputs.progress is not None:
            outputs.progress(max(0, shared.rows_done - 1))
        if not shared.problem():
            problem = outputs.problem()
            if problem:
                shared.set_problem(problem)


if __name__ == "__main__":
    serve_outputs(multiprocessing.connection.Connection(int(sys.argv[1])))
