"""HDF5 time-series recorder: one dataset per signal, appended in blocks, never silently lost.

The file is valid at every moment: datasets are chunked and resizable, blocks are flushed as they
arrive, and the root attribute ``complete`` is written ``False`` at open and turned ``True`` only by
``close(complete=True)``. A run that ends early (error, Ctrl-C, fault) keeps everything recorded so
far and says why in ``incomplete_reason``.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import Any

import h5py
import numpy as np

from models._typing import FloatArray


class Hdf5Recorder:
    """Append-only recorder of named float64 series with units.

    Parameters
    ----------
    path : path of the ``.h5`` file (parent directories are created).
    units : ``{signal name: unit}`` in column order of the blocks passed to :meth:`append`.
    attrs : root attributes (JSON-encoded when not a scalar or string).
    flush_every : flush the file after this many appended rows.
    """

    def __init__(self, path: str | Path, units: Mapping[str, str], attrs: Mapping[str, Any],
                 *, flush_every: int = 5000) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._names = list(units)
        self._file: h5py.File | None = h5py.File(self.path, "w", locking=False)
        self._file.attrs["complete"] = False
        for key, value in attrs.items():
            self._file.attrs[key] = _attr(value)
        self._datasets = {}
        for name, unit in units.items():
            ds = self._file.create_dataset(name, shape=(0,), maxshape=(None,), dtype="f8",
                                           chunks=(4096,))
            ds.attrs["units"] = unit
            self._datasets[name] = ds
        self._groups: dict[str, dict[str, h5py.Dataset]] = {}
        self.rows = 0
        self._since_flush = 0
        self._flush_every = flush_every
        self._file.flush()

    def add_group(self, group: str, units: Mapping[str, str]) -> None:
        """Create a group of extra series (e.g. per-exchange delay statistics)."""
        assert self._file is not None
        g = self._file.require_group(group)
        table = {}
        for name, unit in units.items():
            ds = g.create_dataset(name, shape=(0,), maxshape=(None,), dtype="f8", chunks=(4096,))
            ds.attrs["units"] = unit
            table[name] = ds
        self._groups[group] = table

    def append(self, block: FloatArray) -> None:
        """Append rows, ``block`` shape (n_rows, n_signals) in the ``units`` order."""
        block = np.asarray(block, dtype=np.float64)
        if block.ndim != 2 or block.shape[1] != len(self._names):
            raise ValueError(
                f"recorder {self.path}: expected a block of shape (n, {len(self._names)}), "
                f"got {block.shape}"
            )
        if self._file is None:
            raise ValueError(f"recorder {self.path}: already closed")
        n = block.shape[0]
        if n == 0:
            return
        for j, name in enumerate(self._names):
            ds = self._datasets[name]
            ds.resize((self.rows + n,))
            ds[self.rows:] = block[:, j]
        self.rows += n
        self._since_flush += n
        if self._since_flush >= self._flush_every:
            self.flush()

    def append_group(self, group: str, columns: Mapping[str, FloatArray]) -> None:
        """Append equal-length columns to a group made by :meth:`add_group`."""
        table = self._groups[group]
        for name, values in columns.items():
            ds = table[name]
            values = np.asarray(values, dtype=np.float64)
            start = ds.shape[0]
            ds.resize((start + values.shape[0],))
            ds[start:] = values

    def flush(self) -> None:
        """Push everything appended so far to disk."""
        if self._file is not None:
            self._file.flush()
            self._since_flush = 0

    def set_attrs(self, **attrs: Any) -> None:
        """Set (or overwrite) root attributes."""
        if self._file is not None:
            for key, value in attrs.items():
                self._file.attrs[key] = _attr(value)

    def close(self, *, complete: bool = False, reason: str = "") -> None:
        """Mark the file complete or not (with the reason) and close it. Idempotent."""
        if self._file is None:
            return
        self._file.attrs["complete"] = bool(complete)
        if not complete:
            self._file.attrs["incomplete_reason"] = reason or "run ended before its end time"
        self._file.flush()
        self._file.close()
        self._file = None

    def __enter__(self) -> Hdf5Recorder:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        # An exception leaves the recording readable and marked incomplete, with its reason.
        if exc is not None:
            self.close(complete=False, reason=f"{type(exc).__name__}: {exc}")
        else:
            self.close(complete=False)

    def __del__(self) -> None:
        if getattr(self, "_file", None) is not None:
            warnings.warn(f"Hdf5Recorder {self.path} was not properly closed", ResourceWarning,
                          stacklevel=1)
            self.close(complete=False, reason="recorder not properly closed")


def _attr(value: Any) -> Any:
    if isinstance(value, (str, bool, int, float, np.integer, np.floating)):
        return value
    return json.dumps(value, sort_keys=True)


def read_recording(path: str | Path) -> tuple[dict[str, FloatArray], dict[str, Any]]:
    """Read every root dataset and root attribute of a recording (attributes JSON-decoded)."""
    with h5py.File(path, "r") as f:
        data = {name: f[name][()] for name in f if isinstance(f[name], h5py.Dataset)}
        attrs: dict[str, Any] = {}
        for key, value in f.attrs.items():
            if isinstance(value, bytes):
                value = value.decode()
            if isinstance(value, str):
                try:
                    value = json.loads(value)
                except json.JSONDecodeError:
                    pass
            elif isinstance(value, np.bool_):
                value = bool(value)
            attrs[key] = value
    return data, attrs
