"""Re-log an HDF5 recording into Rerun with the live layout (`hil view`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hil.host.recording.hdf5 import read_group, read_recording
from hil.host.recording.rerun import RerunStreamer, Source


def view_recording(run: Path, *, save: Path | None = None, connect: str | None = None) -> int:
    """Send every row of ``run`` (signals and delays) to a .rrd, a viewer URL or a new viewer.

    Returns the number of signal rows sent. No decimation: the file is not real time.
    """
    data, attrs = read_recording(run)
    delays = read_group(run, "delays")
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
