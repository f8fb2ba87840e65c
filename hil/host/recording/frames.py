"""CAN frame logs (``--log-frames``): python-can's writers, direction kept, errors never silent.

The loop marks the frames it sends ``is_rx = False``; BLF, ASC and MF4 store that as Tx, so CANoe
and asammdf show the host's sends as Tx and the bench's frames as Rx. An MF4 log carries the DBC
(python-can's MF4 writer attaches it), so asammdf decodes the frames to physical signals.

A write error stops the log: the first error is kept in :attr:`FrameLog.error`, every later call
raises :class:`hil.host.recording.hdf5.RecorderError`, and :meth:`stop` closes what can be
closed. The loop checks :attr:`error` and ends the run with that reason.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import can

import hil.link.contract
from hil.host.recording.hdf5 import RecorderError

#: the packaged CAN contract, attached to MF4 frame logs
CONTRACT_DBC = Path(hil.link.contract.__file__).with_name("motorcycle.dbc")

#: frame-log formats by suffix (python-can writers)
FRAME_LOG_SUFFIXES: tuple[str, ...] = (".blf", ".asc", ".mf4", ".log", ".csv", ".trc")


def check_frame_log_suffix(path: Path) -> str:
    """"" when python-can can write ``path``, else a message naming the formats allowed."""
    if Path(path).suffix.lower() in FRAME_LOG_SUFFIXES:
        return ""
    return f"expected a {', '.join(FRAME_LOG_SUFFIXES)} file, got {path}"


class FrameLog:
    """A can.Listener-like frame logger: ``log(msg)`` per frame, :meth:`stop` at the end.

    Parameters
    ----------
    path : the log file; its suffix picks the format (:data:`FRAME_LOG_SUFFIXES`).
    database : DBC to attach (MF4 only: other formats have no place for it).
    """

    def __init__(self, path: str | Path, *, database: str | Path | None = CONTRACT_DBC) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        kwargs: dict[str, Any] = {}
        if self.path.suffix.lower() == ".mf4" and database is not None:
            kwargs["database"] = str(database)
        self.error: BaseException | None = None
        self.frames = 0
        self._stopped = False
        self._writer = can.Logger(str(self.path), **kwargs)

    def __call__(self, msg: can.Message) -> None:
        if self.error is not None:
            raise self._stopped_error()
        try:
            self._writer.on_message_received(msg)
        except Exception as err:
            self.error = err
            raise self._stopped_error() from err
        self.frames += 1

    on_message_received = __call__

    def _stopped_error(self) -> RecorderError:
        return RecorderError(f"frame log {self.path}: write failed after {self.frames} frames: "
                             f"{type(self.error).__name__}: {self.error}")

    def stop(self) -> None:
        """Close the log (idempotent); raises :class:`RecorderError` when it could not be
        written completely (what python-can managed to write stays on disk)."""
        if self._stopped:
            return
        self._stopped = True
        try:
            self._writer.stop()
        except Exception as err:
            self.error = self.error or err
        if self.error is not None:
            raise self._stopped_error()
