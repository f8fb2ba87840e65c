"""`hil export`: an HDF5 recording as ASAM MDF 4, the same samples, units, descriptions and
metadata (the MF4 recorder of hil.host.recording writes it)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import h5py
import numpy as np

from hil.host.recording.hdf5 import decode_attrs, read_table
from hil.host.recording.mf4 import Mf4Recorder


def export_mf4(src: Path, dst: Path) -> dict[str, Any]:
    """Write the HDF5 recording ``src`` as the MF4 ``dst``; returns what was written.

    Root datasets become one channel group on the master ``t``; each group with its own ``t``
    (``delays``) becomes a channel group on that master. ``complete`` and ``incomplete_reason``
    are carried over, never upgraded.
    """
    with h5py.File(src, "r", locking=False) as f:
        attrs = decode_attrs(f.attrs)
        root = read_table(f)
        groups = {name: read_table(f[name]) for name in f if isinstance(f[name], h5py.Group)}
    if "t" not in root[0]:
        raise ValueError(f"{src}: no root dataset 't' [s]: not a recording of this project")
    complete = bool(attrs.pop("complete", False))
    reason = str(attrs.pop("incomplete_reason", ""))
    units, descriptions, columns = root
    rec = Mf4Recorder(dst, units, {**attrs, "exported_from": str(src)},
                      descriptions=descriptions)
    rec.append(np.column_stack([columns[name] for name in units]))
    for name, (g_units, g_desc, g_cols) in groups.items():
        if "t" in g_units:
            rec.add_group(name, g_units, g_desc)
            rec.append_group(name, g_cols)
    rec.close(complete=complete, reason=reason)
    return {"source": str(src), "mf4": str(dst), "rows": int(columns["t"].shape[0]),
            "channels": len(units) - 1 + sum(len(g[0]) - 1 for g in groups.values()
                                                 if "t" in g[0]),
            "complete": complete}
