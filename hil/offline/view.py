"""Re-log an HDF5 recording into Rerun with the live layout (`hil view`)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

from hil.host.recording.rerun import RerunStreamer, Source
from hil.offline.recordings import load_recording


def display_missing() -> str:
    """Why no viewer window can open here ("" when one can): on Linux and the BSDs a window
    needs an X11 or Wayland display; elsewhere the platform's own is assumed."""
    if not sys.platform.startswith(("linux", "freebsd", "openbsd", "netbsd")):
        return ""
    if os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
        return ""
    return "DISPLAY and WAYLAND_DISPLAY are not set"


def view_recording(run: Path, *, save: Path | None = None, connect: str | None = None) -> int:
    """Send every row of ``run`` (signals and delays) to a .rrd, a viewer URL or a new viewer.

    Returns the number of signal rows sent. No decimation: the file is not real time. A file
    that is not a recording is a ConfigError naming it (:mod:`hil.offline.recordings`).
    """
    recording = load_recording(run)
    data, attrs = recording.signals, recording.attrs
    delays = recording.groups.get("delays", {})
    names = [n for n in data if n != "t"]
    sources = [Source(np.column_stack([data[n] for n in names]), names)]
    delay_names = [n for n in delays if n != "t"]
    if delay_names:
        sources.append(Source(np.column_stack([delays[n] for n in delay_names]), delay_names))
    streamer = RerunStreamer(data["t"], sources, path=save, connect_url=connect,
                             spawn=save is None and connect is None, decimate=1,
                             metadata={**attrs, "viewed_from": str(run)})
    streamer.publish(len(data["t"]))
    complete = bool(attrs.get("complete"))
    streamer.close(complete=complete, reason=str(attrs.get("incomplete_reason", "")))
    return len(data["t"])
