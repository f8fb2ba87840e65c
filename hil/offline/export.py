"""`hil export`: an HDF5 recording as ASAM MDF 4, the same samples, units, descriptions and
metadata (the MF4 recorder of hil.host.recording writes it)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from hil.host.recording.hdf5 import decode_attrs, read_table
from hil.host.recording.mf4 import Mf4Recorder
from hil.offline.recordings import load_recording


def export_mf4(src: Path, dst: Path) -> dict[str, Any]:
    """Write the HDF5 recording ``src`` as the MF4 ``dst``; returns what was written.

    Root datasets become one channel group on the master ``t``; each group with its own ``t``
    (``delays``) becomes a channel group on that master. ``complete`` and ``incomplete_reason``
    are carried over, never upgraded. ``src`` is checked first
    (:func:`hil.offline.recordings.load_recording`: ConfigError naming it); the MF4 is written
    under a temporary name and renamed at the end, so a failed export leaves no file behind
    and an existing ``dst`` untouched.
    """
    load_recording(src)
    with h5py.File(src, "r", locking=False) as f:
        attrs = decode_attrs(f.attrs)
        root = read_table(f)
        groups = {name: read_table(f[name]) for name in f
                  if isinstance(f[name], h5py.Group) and "t" in f[name]}
    complete = bool(attrs.pop("complete", False))
    reason = str(attrs.pop("incomplete_reason", ""))
    units, descriptions, columns = root
    partial = Path(dst).with_name(f".{Path(dst).stem}.partial{Path(dst).suffix}")
    try:
        rec = Mf4Recorder(partial, units, {**attrs, "exported_from": str(src)},
                          descriptions=descriptions)
        rec.append(np.column_stack([columns[name] for name in units]))
        for name, (g_units, g_desc, g_cols) in groups.items():
            rec.add_group(name, g_units, g_desc)
            rec.append_group(name, g_cols)
        rec.close(complete=complete, reason=reason)
        os.replace(partial, dst)
    finally:
        partial.unlink(missing_ok=True)
    return {"source": str(src), "mf4": str(dst), "rows": int(columns["t"].shape[0]),
            "channels": len(units) - 1 + sum(len(g[0]) - 1 for g in groups.values()),
            "complete": complete}
