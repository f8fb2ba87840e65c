"""Streams recorded series to Rerun from a logger thread, batched with ``send_columns``.

Layout: one unit per plot panel, every recorded entity in a panel, the run metadata as a text
document (``run/metadata``), the streamed rate stated (``run/stream_rate_hz`` and the metadata's
``rerun_decimate``), ``run/status`` and ``run/reason`` in a text-log view. Two timelines:
``sim_time`` (simulated) and ``wall_time`` (wall clock of the exchange on the real-time clock: the
loop's start plus the simulated time, so it lines up with the frame log's timestamps; the actual
wake-up lateness is ``delays/lateness_us``).

One ``rr.log`` per sample costs ~0.1 ms, far too much for a 1 ms loop. The loop therefore only
writes into its preallocated record arrays and moves a watermark (:meth:`RerunStreamer.publish`);
a named background loop (:class:`hil.link.threads.BackgroundLoop`) sends the new rows as columns
every ``interval_s`` (one call per entity per batch). Errors in that thread are kept in
``.exception`` and re-raised by :meth:`close`.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType

import numpy as np

from hil.host.recording.metadata import as_text
from hil.link.threads import BackgroundLoop
from models._typing import FloatArray

#: plot panels of the default blueprint: title (with its one unit) -> entity paths shown in it
DEFAULT_PANELS: dict[str, tuple[str, ...]] = {
    "Vehicle speed [m/s]": ("vehicle/v",),
    "Distance [m]": ("vehicle/x",),
    "Wheel speeds [rad/s]": ("wheels/w_rw", "wheels/w_fw"),
    "Engine and driveline speeds [rad/s]": ("engine/w_en", "driveline/w_vd"),
    "Engine and driveline torques [N m]": ("engine/tau_en", "driveline/tau_vd"),
    "Brake torques [N m]": ("brakes/tau_rw", "brakes/tau_fw"),
    "Throttle [-]": ("inputs/thr",),
    "Brake force [N]": ("inputs/F_br",),
    "Round trip [us]": ("delays/rtt_us",),
    "Compute and lateness [us]": ("delays/compute_us", "delays/lateness_us"),
    "Feedback age [periods]": ("delays/feedback_age",),
    "Rerun stream rate [Hz]": ("run/stream_rate_hz",),
}
#: the logger thread flushes the recording every this many batches (~1 s), to surface sink errors
FLUSH_EVERY_BATCHES = 10
FLUSH_TIMEOUT_S = 10.0
#: entity of the run metadata document and of the end-of-run marks
METADATA_ENTITY = "run/metadata"
STATUS_ENTITIES = ("run/status", "run/reason")

#: entity path of every recorded signal
ENTITY_OF: dict[str, str] = {
    "v": "vehicle/v", "x": "vehicle/x",
    "w_rw": "wheels/w_rw", "w_fw": "wheels/w_fw",
    "w_en": "engine/w_en", "tau_en": "engine/tau_en",
    "w_vd": "driveline/w_vd", "tau_vd": "driveline/tau_vd",
    "tau_rw": "brakes/tau_rw", "tau_fw": "brakes/tau_fw",
    "thr": "inputs/thr", "F_br": "inputs/F_br",
    "rtt_us": "delays/rtt_us", "compute_us": "delays/compute_us",
    "lateness_us": "delays/lateness_us", "feedback_age": "delays/feedback_age",
}


@dataclass
class Source:
    """A block of columns written by the loop: ``array[k, j]`` is series ``names[j]`` at row k."""

    array: FloatArray
    names: Sequence[str]


def default_blueprint():  # -> rrb.Blueprint
    """A grid of time-series plots: vehicle, wheels, engine, driveline, brakes, inputs, delays."""
    import rerun.blueprint as rrb  # noqa: PLC0415  (rerun costs ~0.5 s to import: only when streaming)

    views: list = [rrb.TimeSeriesView(name=title, origin="/", contents=list(paths))
                   for title, paths in DEFAULT_PANELS.items()]
    views.append(rrb.TextDocumentView(name="Run metadata", origin=METADATA_ENTITY))
    views.append(rrb.TextLogView(name="Run status", origin="/",
                                 contents=list(STATUS_ENTITIES)))
    return rrb.Blueprint(rrb.Grid(*views), collapse_panels=True)


class RerunStreamer:
    """Send rows ``[sent, published)`` of every source to a Rerun recording from a thread.

    Parameters
    ----------
    time : shape (n,), [s] — the simulated time of each row (the ``sim_time`` timeline).
    sources : the column blocks to stream, aligned with ``time``.
    path : write a ``.rrd`` file; and/or
    connect_url : stream to a running viewer (``rerun+http://127.0.0.1:9876/proxy``).
    decimate : send every ``decimate``-th row (1 = all); stated in the recording.
    interval_s : how often the thread sends what was published.
    metadata : the run metadata (hil.host.recording.metadata), logged as a text document.
    spawn : open a Rerun viewer and stream to it.
    gate : called before each ``send_columns`` (the real-time loop's quiet window,
        :class:`hil.host.quiet.QuietWindow`: each call holds the GIL 0.1-0.7 ms); None: at once.
    """

    def __init__(self, time: FloatArray, sources: Sequence[Source], *,
                 path: str | Path | None = None, connect_url: str | None = None,
                 application_id: str = "rths-motorcycle",
                 recording_id: str | None = None, decimate: int = 1, interval_s: float = 0.1,
                 entity_of: Mapping[str, str] | None = None,
                 metadata: Mapping[str, object] | None = None, spawn: bool = False,
                 gate: Callable[[], None] | None = None) -> None:
        import rerun as rr  # noqa: PLC0415  (costs ~0.5 s to import: only when streaming)

        if path is None and connect_url is None and not spawn:
            raise ValueError("RerunStreamer: expected a path, a connect_url or spawn, got none")
        if decimate < 1:
            raise ValueError(f"RerunStreamer: decimate must be >= 1, got {decimate}")
        self._rr = rr
        self._gate = gate
        self._time = time
        self._sources = list(sources)
        self._entity_of = dict(ENTITY_OF if entity_of is None else entity_of)
        self._decimate = int(decimate)
        self.rec = rr.RecordingStream(application_id, recording_id=recording_id)
        self._open_sinks(path, connect_url, spawn)
        #: wall clock [s since the epoch] at sim_time 0 (set by the loop when it starts)
        self.wall_start_s: float | None = None
        self._log_header({**(metadata or {}), "rerun_decimate": self._decimate})
        self._published = 0
        self._batches = 0
        self._sent = 0
        self._closed = False
        self._loop = BackgroundLoop("rerun-streamer", self._send_published, interval_s,
                                    final=self._send_published)

    def _open_sinks(self, path: str | Path | None, connect_url: str | None,
                    spawn: bool) -> None:
        blueprint = default_blueprint()
        if path is not None:
            Path(path).parent.mkdir(parents=True, exist_ok=True)
            self.rec.save(str(path), default_blueprint=blueprint)
        if connect_url is not None:
            self.rec.connect_grpc(connect_url, default_blueprint=blueprint)
        if spawn:
            self.rec.spawn(default_blueprint=blueprint)

    def _log_header(self, meta: Mapping[str, object]) -> None:
        """The metadata document and the stream rate, before the logger thread starts."""
        rr, time = self._rr, self._time
        rr.log(METADATA_ENTITY, rr.TextDocument(as_text(meta), media_type="text/markdown"),
               recording=self.rec, static=True)
        # First use of the column path (lazy imports, arrow conversion) here, not in the
        # logger thread while the loop runs: on a fresh install it took ~100 ms with the GIL.
        rate = 1.0 / (float(time[1] - time[0]) * self._decimate) if len(time) > 1 else 0.0
        rr.send_columns("run/stream_rate_hz", indexes=[rr.TimeColumn("sim_time", duration=[0.0])],
                        columns=rr.Scalars.columns(scalars=[rate]), recording=self.rec)

    def publish(self, rows: int) -> None:
        """Rows ``[0, rows)`` are final and may be sent (cheap: one integer store)."""
        self._published = rows

    def _send(self, upto: int) -> None:
        start = self._sent
        # Keep the decimation grid global so batches join seamlessly.
        first = start + (-start) % self._decimate
        if upto <= first:
            return
        index = np.arange(first, upto, self._decimate)
        for source in self._sources:
            rows = index[index < source.array.shape[0]]  # sources may be shorter (n vs n + 1)
            if rows.size == 0:
                continue
            if self._gate is not None:
                self._gate()
            indexes = [self._rr.TimeColumn("sim_time", duration=self._time[rows])]
            if self.wall_start_s is not None:
                indexes.append(self._rr.TimeColumn(
                    "wall_time", timestamp=self.wall_start_s + self._time[rows]))
            for j, name in enumerate(source.names):
                entity = self._entity_of.get(name)
                if entity is None:
                    continue
                if self._gate is not None:
                    self._gate()
                self._rr.send_columns(entity, indexes=indexes,
                                      columns=self._rr.Scalars.columns(
                                          scalars=source.array[rows, j]),
                                      recording=self.rec)
        self._sent = upto

    def _send_published(self) -> None:
        self._send(self._published)
        self._batches += 1
        if self._batches % FLUSH_EVERY_BATCHES == 0:
            # The file sink reports a write error (ENOSPC, EIO) only on stderr and by failing
            # the next flush: flush now and then so the error ends the run, not just the close.
            self.rec.flush(timeout_sec=FLUSH_TIMEOUT_S)

    @property
    def exception(self) -> BaseException | None:
        """The exception raised in the logger thread, if any (re-raised by :meth:`close`)."""
        return self._loop.exception

    def close(self, *, complete: bool = True, reason: str = "") -> None:
        """Send what is left, mark the run (``run/status``, and ``run/reason`` when it ended
        early), flush the recording and stop the thread. Idempotent."""
        if self._closed:
            return
        self._closed = True
        error = None
        try:
            self._loop.close()  # sends what is left, in the thread
        except BaseException as err:
            error = err
        try:
            self._rr.log("run/status", self._rr.TextLog(
                "complete" if complete else "incomplete: run ended early"), recording=self.rec,
                static=True)
            if not complete:
                self._rr.log("run/reason", self._rr.TextLog(
                    reason or "run ended before its end time"), recording=self.rec, static=True)
            self.rec.flush(timeout_sec=30.0)
        finally:
            self.rec.disconnect()
        if error is not None:
            raise error

    def __enter__(self) -> RerunStreamer:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close(complete=exc is None)

    def __del__(self) -> None:
        if not getattr(self, "_closed", True):
            warnings.warn("RerunStreamer was not properly shut down", ResourceWarning,
                          stacklevel=1)
