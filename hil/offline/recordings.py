"""A recording given to `hil plot`, `hil view` or `hil export`, checked before any of it is used.

Refused with one :class:`~hil.link.errors.ConfigError` naming the file and what is wrong: a file
that is not HDF5, one without the root time scale ``t`` [s] (a foreign or empty file), one whose
``t`` holds no row, and one whose signals do not all have as many rows as their ``t`` (a
recording cut or edited by hand). The layout checked is the one docs/recording.md describes.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from hil.host.recording.hdf5 import decode_attrs
from hil.link.errors import ConfigError
from models._typing import FloatArray

__all__ = ["Recording", "load_recording"]


@dataclass(frozen=True)
class Recording:
    """The checked content of one HDF5 recording.

    Attributes
    ----------
    signals : {name: ndarray, shape (n,)}, SI units; ``t`` [s] among them
    attrs : root attributes, decoded (:func:`hil.host.recording.hdf5.decode_attrs`)
    groups : {group: {name: ndarray, shape (m,)}} for every group with its own ``t`` (delays)
    """

    signals: dict[str, FloatArray]
    attrs: dict[str, Any]
    groups: dict[str, dict[str, FloatArray]]


def load_recording(path: Path, field: str = "run") -> Recording:
    """Read and check the recording ``path``; ConfigError (``field``) when it is not one."""
    try:
        with h5py.File(path, "r", locking=False) as f:
            signals = _table(f, path, "the root", field)
            attrs = decode_attrs(f.attrs)
            groups = {name: _table(f[name], path, f"group {name!r}", field) for name in f
                      if isinstance(f[name], h5py.Group) and "t" in f[name]}
    except OSError as err:
        raise ConfigError(f"{path} is not a readable HDF5 file ({_reason(err)}); expected a "
                          f"recording of hil simulate or hil-host --out", field=field) from err
    return Recording(signals, attrs, groups)


def _table(group: h5py.Group, path: Path, where: str, field: str) -> dict[str, FloatArray]:
    """The 1-D numeric datasets of ``group``, each as long as its ``t``."""
    if "t" not in group or not isinstance(group["t"], h5py.Dataset):
        raise ConfigError(f"{path}: no dataset 't' [s] in {where}: not a recording of this "
                          f"project (hil simulate or hil-host --out)", field=field)
    columns: dict[str, FloatArray] = {}
    for name in group:
        ds = group[name]
        if not isinstance(ds, h5py.Dataset):
            continue
        if ds.ndim != 1 or not np.issubdtype(ds.dtype, np.number):
            raise ConfigError(f"{path}: dataset {name!r} in {where}: expected a 1-D numeric "
                              f"series, got {ds.dtype} of shape {ds.shape}", field=field)
        columns[name] = np.asarray(ds[()], dtype=np.float64)
    rows = columns["t"].shape[0]
    if rows == 0:
        raise ConfigError(f"{path}: 't' in {where} holds no row: an empty recording",
                          field=field)
    uneven = {name: v.shape[0] for name, v in columns.items() if v.shape[0] != rows}
    if uneven:
        name, n = next(iter(uneven.items()))
        raise ConfigError(f"{path}: dataset {name!r} in {where} has {n} rows, 't' has {rows}"
                          f"{f' (and {len(uneven) - 1} more)' if len(uneven) > 1 else ''}: "
                          f"every signal must have one row per time", field=field)
    return columns


def _reason(err: OSError) -> str:
    text = str(err).split("(", 1)[-1].rstrip(")") if "(" in str(err) else str(err)
    return " ".join(text.split()) or type(err).__name__
