"""A run's outputs: which recorder writes a recording (by suffix), the checks every output path
passes before anything starts, and :class:`OutputSet`, the writers of one host run.

The checks leave nothing behind: an output is refused when it is an existing directory, when
two outputs name the same file, when it exists and ``--overwrite`` was not given, or when its
nearest existing parent is not a directory one can create in (tried with a probe directory,
removed at once); a parent still to be created is created only when the run starts.

:class:`OutputSet` owns every writer of a host run (recording, Rerun stream, frame log) and the
``host-outputs`` thread that writes recording blocks and logged frames off the loop's ticks. It
closes them honestly: whatever failed, each output is finished with the rows it holds and
marked incomplete with the reason.
"""

from __future__ import annotations

import collections
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from hil.host.recording.frames import FrameLog
from hil.host.recording.hdf5 import Hdf5Recorder
from hil.host.recording.mf4 import Mf4Recorder
from hil.host.signals import DELAY_DESCRIPTIONS, DELAY_UNITS, SIGNAL_DESCRIPTIONS, SIGNAL_UNITS
from hil.link.threads import BackgroundLoop
from models._typing import FloatArray

if TYPE_CHECKING:
    import can

    from hil.host.recording.rerun import RerunStreamer

#: recorder class by file suffix (lower case) of ``--out``
RECORDERS: dict[str, type] = {".h5": Hdf5Recorder, ".hdf5": Hdf5Recorder, ".mf4": Mf4Recorder}


def recorder_for(path: Path) -> type:
    """The recorder class of an ``--out`` path; ValueError naming the suffixes allowed."""
    try:
        return RECORDERS[Path(path).suffix.lower()]
    except KeyError:
        raise ValueError(f"expected a {', '.join(sorted(RECORDERS))} file, got {path}") from None


def open_recorder(path: Path, units: Mapping[str, str], attrs: Mapping[str, Any], *,
                  descriptions: Mapping[str, str] | None = None,
                  gate: Callable[[], None] | None = None) -> Any:
    """Open the recorder its suffix names (HDF5 or MF4), same interface either way
    (``gate``: the loop's quiet window, :class:`hil.host.quiet.QuietWindow`)."""
    return recorder_for(path)(path, units, attrs, descriptions=descriptions, gate=gate)


def output_path_problems(outputs: Mapping[str, Path | None], *, overwrite: bool = False
                         ) -> list[tuple[str, str]]:
    """``[(option, message)]`` for every output path that cannot be used; creates nothing.

    Parameters
    ----------
    outputs : ``{name: path or None}``, e.g. ``{"out": ..., "rerun_file": ...}``.
    overwrite : an existing file may be replaced.
    """
    problems: list[tuple[str, str]] = []
    seen: dict[Path, str] = {}
    for option, path in outputs.items():
        if path is None:
            continue
        path = Path(path)
        resolved = path.resolve()
        if resolved in seen:
            problems.append((option, f"{path} is also the {seen[resolved]} file; give each "
                                     f"output its own path"))
            continue
        seen[resolved] = option
        problem = _path_problem(path, overwrite)
        if problem:
            problems.append((option, problem))
    return problems


def _path_problem(path: Path, overwrite: bool) -> str:
    if path.is_dir():
        return f"{path} is an existing directory; expected a file path"
    if path.exists() and not overwrite:
        return f"{path} exists; pass --overwrite to replace it, or choose another path"
    parent = path.resolve().parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        return f"cannot create {path}: {parent} is a file, not a directory"
    return _probe(parent, path)


def _probe(directory: Path, path: Path) -> str:
    """Can a directory (hence a file) be made in ``directory``? Tried, then removed at once:
    access() says yes to root on /proc or a read-only mount."""
    probe = directory / f".hil-probe-{os.getpid()}-{id(path)}"
    try:
        probe.mkdir()
        probe.rmdir()
    except OSError as err:
        return f"cannot create {path}: {directory} is not writable ({err.strerror})"
    return ""


#: recording rows are written in blocks of this many exchanges, by the output thread
RECORDING_BLOCK = 1000
#: the output thread wakes this often [s]
OUTPUT_INTERVAL_S = 0.1
#: frames the output thread logs between two looks at the loop's quiet window
FRAMES_PER_GATE = 64


@dataclass(frozen=True)
class OutputPaths:
    """Where a host run writes (None: not written)."""

    #: the recording (.h5, .hdf5 or .mf4)
    out: Path | None = None
    #: a Rerun recording (.rrd), and a viewer to stream to
    rerun_file: Path | None = None
    rerun_connect: str | None = None
    #: every frame, Tx/Rx marked (python-can's formats)
    log_frames: Path | None = None
    #: stream every n-th exchange to Rerun (the recording keeps all)
    rerun_decimate: int = 4


def _discard(msg: can.Message) -> None:
    """The frame sink when no frame log is kept."""


class OutputSet:
    """Every writer of one host run, and the thread that writes off the loop's ticks.

    The loop fills ``signals`` and ``delays`` row by row and hands frames to :attr:`log_frame`;
    ``final_rows()`` says how many rows are final (the output thread writes those in blocks of
    :data:`RECORDING_BLOCK`). :meth:`close` writes the rest and marks every output.

    Parameters
    ----------
    paths : what to write.
    signals : ndarray, shape (n + 1, len(signal_names)), SI units (hil.host.signals)
        The run's signal rows (row n: the state at the end).
    signal_names : the columns of ``signals``, in order.
    delays : ndarray, shape (n, len(DELAY_UNITS))
        The per-exchange delay series (:class:`hil.host.delays.DelayStats.series`).
    period_s : the exchange period [s].
    metadata : what made the run (hil.host.recording.metadata).
    recording_attrs : further attributes of the recording (the prototype's parameters).
    final_rows : how many rows of ``signals`` are final (read by the output thread).
    gate : called before each GIL-holding write (the loop's quiet window; None: write at once).
    """

    def __init__(self, paths: OutputPaths, *, signals: FloatArray, signal_names: Sequence[str],
                 delays: FloatArray, period_s: float, metadata: Mapping[str, Any],
                 recording_attrs: Mapping[str, Any], final_rows: Callable[[], int],
                 gate: Callable[[], None] | None = None) -> None:
        self._signals = signals
        self._signal_names = list(signal_names)
        self._delays = delays
        self._final_rows = final_rows
        self._gate = gate
        #: rows of ``signals`` already handed to the recorder
        self._flushed = 0
        self._closed = False
        #: frames to log, appended by the loop and written by the output thread
        self._frame_queue: collections.deque[can.Message] = collections.deque()
        self.recorder: Any = None
        self.streamer: RerunStreamer | None = None
        self.frame_log: FrameLog | None = None
        self._writer: BackgroundLoop | None = None
        #: the loop's frame sink: queued for the frame log, or dropped when none is kept
        self.log_frame: Callable[[can.Message], None] = _discard
        self.progress: Callable[[int], None] | None = None
        try:
            self._open(paths, period_s, metadata, recording_attrs)
        except BaseException:
            self.close(rows=0)
            raise

    def _open(self, paths: OutputPaths, period_s: float, metadata: Mapping[str, Any],
              recording_attrs: Mapping[str, Any]) -> None:
        if paths.out is not None:
            self.recorder = open_recorder(
                paths.out, {s: SIGNAL_UNITS[s] for s in self._signal_names},
                {**metadata, **recording_attrs}, descriptions=SIGNAL_DESCRIPTIONS, gate=self._gate)
            self.recorder.add_group("delays", {"t": "s", **DELAY_UNITS}, DELAY_DESCRIPTIONS)
        if paths.rerun_file is not None or paths.rerun_connect is not None:
            from hil.host.recording.rerun import RerunStreamer, Source  # noqa: PLC0415  optional dependency rerun (0.5 s import)

            t = np.arange(len(self._signals)) * period_s
            self.streamer = RerunStreamer(
                t, [Source(self._signals, self._signal_names),
                    Source(self._delays, list(DELAY_UNITS))],
                path=paths.rerun_file, connect_url=paths.rerun_connect,
                decimate=paths.rerun_decimate, metadata=dict(metadata), gate=self._gate)
        #: the loop's watermark after each exchange k (None: nothing follows it)
        self.progress = self.streamer.publish if self.streamer is not None else None
        if paths.log_frames is not None:
            self.frame_log = FrameLog(paths.log_frames)
            self.log_frame = self._frame_queue.append
        if self.recorder is not None or self.frame_log is not None:
            # One recording append costs ~4 ms (a resize and a write per dataset), four periods
            # at 1 kHz: written from this thread, each call in the loop's quiet window.
            self._writer = BackgroundLoop("host-outputs", self._write_block, OUTPUT_INTERVAL_S)

    @property
    def records(self) -> bool:
        """A recording is written (the host adds its final attributes at close)."""
        return self.recorder is not None

    def start_clock(self, wall_s: float) -> None:
        """The loop starts now (wall clock [s]): the Rerun recording's ``wall_time`` origin."""
        if self.streamer is not None:
            self.streamer.wall_start_s = wall_s

    def problem(self) -> str:
        """What failed in a writer or its thread ("" while all are healthy)."""
        for name, writer in (("recording", self.recorder), ("frame log", self.frame_log)):
            error = None if writer is None else writer.error
            if error is not None:
                return f"{name} writer failed: {error}"
        for name, thread in (("output writer", self._writer), ("rerun logger", self.streamer)):
            error = None if thread is None else thread.exception
            if error is not None:
                return f"{name} failed: {type(error).__name__}: {error}"
        return ""

    def _write_block(self) -> None:
        """The output thread's step: logged frames, then a block of final rows when one is full."""
        self._write_frames()
        rows = self._final_rows()
        if self.recorder is not None and rows - self._flushed >= RECORDING_BLOCK:
            self._write_rows(rows)

    def _write_frames(self) -> None:
        queue, log, gate = self._frame_queue, self.frame_log, self._gate
        written = 0
        while queue:
            if gate is not None and written % FRAMES_PER_GATE == 0:
                gate()
            msg = queue.popleft()
            if log is not None:
                log(msg)
            written += 1

    def _write_rows(self, rows: int) -> None:
        recorder = self.recorder
        if recorder is None or rows <= self._flushed or recorder.error is not None:
            return
        recorder.append(self._signals[self._flushed:rows])
        delay_rows = slice(self._flushed, min(rows, len(self._delays)))
        recorder.append_group("delays", {"t": self._signals[delay_rows, 0], **{
            name: self._delays[delay_rows, j] for j, name in enumerate(DELAY_UNITS)}})
        recorder.flush()
        self._flushed = rows

    def close(self, *, rows: int, complete: bool = False, reason: str = "",
              attrs: Mapping[str, Any] | None = None) -> None:
        """Write the first ``rows`` rows, mark every output (complete or not, with ``reason``)
        and close it; each is finished whatever failed before. Raises the first error.

        ``attrs``: final attributes of the recording (delay summary, frame counts).
        """
        if self._closed:
            return
        self._closed = True
        errors: list[BaseException] = []
        _collect(errors, self._writer.close if self._writer is not None else None)
        if self.recorder is not None:
            self._close_recorder(rows, complete, reason, attrs or {}, errors)
        streamer = self.streamer
        if streamer is not None:
            streamer.publish(rows)
            _collect(errors, lambda: streamer.close(complete=complete, reason=reason))
        if self.frame_log is not None:
            _collect(errors, self._write_frames)
            _collect(errors, self.frame_log.stop)  # stop() even after an error
        if errors:
            raise errors[0]

    def _close_recorder(self, rows: int, complete: bool, reason: str, attrs: Mapping[str, Any],
                        errors: list[BaseException]) -> None:
        def finish_rows() -> None:
            self._write_rows(rows)
            self.recorder.set_attrs(**attrs)

        _collect(errors, finish_rows)
        # after a write error: rewrites the rows kept, marked incomplete
        complete = complete and not errors
        _collect(errors, lambda: self.recorder.close(complete=complete, reason=reason))


def _collect(errors: list[BaseException], finish: Callable[[], Any] | None) -> None:
    """Run one finishing step; keep its error and go on with the next."""
    if finish is None:
        return
    try:
        finish()
    except Exception as err:
        errors.append(err)
