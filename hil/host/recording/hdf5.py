"""HDF5 time-series recorder: one dataset per signal, appended in blocks, never silently lost.

Layout (docs/recording.md): root dataset ``t`` [s] is an HDF5 dimension scale attached to every
root signal; each dataset carries ``units`` and ``description``; a group (``delays``) has its own
``t`` scale. Root attributes are native HDF5 types: strings, numbers, and booleans as ``uint8``
0/1 (h5py's bool is an HDF5 enum that MATLAB and other readers do not map); nested values are
JSON strings under a ``*_json`` name.

The file is valid at every moment: datasets are chunked and resizable, blocks are flushed as they
arrive, and the root attribute ``complete`` is 0 at open and turned 1 only by
``close(complete=True)``. A run that ends early keeps everything recorded so far and says why in
``incomplete_reason``.

A write error (ENOSPC, EIO, quota) leaves HDF5's metadata cache inconsistent: the file on disk is
unreadable and the handle cannot be closed (H5Fclose fails half-way), and the library working on
(at exit: flushing) such a half-closed file crashes the process: a failed flush, a close, exit ->
SIGSEGV, without any thread, so not a race (h5py serialises every call).
After the first error the recorder therefore never touches that handle again: its descriptor is
pointed at /dev/null and the handle is parked open until exit (pending flushes succeed harmlessly
there), the broken file is removed, and :meth:`close` rewrites it, compressed, from the copy it
kept: exactly the rows appended before the error, ``complete`` 0, the error in
``incomplete_reason``. If even that cannot be written, no file is left that could claim anything,
and :meth:`close` raises :class:`RecorderError`.
"""

from __future__ import annotations

import ctypes
import json
import os
import re
import warnings
from collections.abc import Callable, Mapping
from pathlib import Path
from types import TracebackType
from typing import Any

import h5py
import numpy as np

from models._typing import FloatArray

#: rows per chunk of the resizable datasets (32 KiB of float64)
CHUNK_ROWS = 4096


class RecorderError(OSError):
    """A recording could not be written; ``reason`` says what failed and how many rows are kept."""


class Hdf5Recorder:
    """Append-only recorder of named float64 series with units.

    Parameters
    ----------
    path : path of the ``.h5`` file (parent directories are created).
    units : ``{signal name: unit}`` in column order of the blocks passed to :meth:`append`;
        a ``t`` column [s] becomes the dimension scale of the others.
    attrs : root attributes (native types; nested values stored as JSON under ``NAME_json``).
    descriptions : ``{signal name: one line}`` stored as each dataset's ``description``.
    flush_every : flush the file after this many appended rows.
    gate : called before each library call that writes (one per dataset extension, per flush):
        the real-time loop's quiet window (:class:`hil.host.quiet.QuietWindow`), since h5py
        holds the GIL through every call; None: write at once.
    """

    def __init__(self, path: str | Path, units: Mapping[str, str], attrs: Mapping[str, Any],
                 *, descriptions: Mapping[str, str] | None = None,
                 flush_every: int = 5000, gate: Callable[[], None] | None = None) -> None:
        self._gate = gate or _open_gate
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._units = dict(units)
        self._names = list(units)
        self._descriptions = dict(descriptions or {})
        self._attrs: dict[str, Any] = {"complete": False, **attrs}
        #: every block appended (kept to rewrite the file after a write error)
        self._kept: list[FloatArray] = []
        self._groups: dict[str, dict[str, str]] = {}
        self._group_kept: dict[str, dict[str, list[FloatArray]]] = {}
        self._group_ds: dict[str, dict[str, h5py.Dataset]] = {}
        self.rows = 0
        #: the first write error (None while the file is healthy)
        self.error: BaseException | None = None
        self._since_flush = 0
        self._flush_every = flush_every
        self._file: h5py.File | None = h5py.File(self.path, "w", locking=False)
        self._fd = self._file.id.get_vfd_handle()
        self._held_fd: int | None = None
        try:
            _set_attrs(self._file, self._attrs)
            self._datasets = _create_table(self._file, self._units, self._descriptions, None)
            self._file.flush()
        except Exception as err:
            self._fail(err)
            self.path.unlink(missing_ok=True)
            raise RecorderError(f"recorder {self.path}: cannot create the file: {err}") from err

    # -- writing ------------------------------------------------------------------------------
    def add_group(self, group: str, units: Mapping[str, str],
                  descriptions: Mapping[str, str] | None = None) -> None:
        """Create a group of extra series (e.g. per-exchange delays), with its own ``t``."""
        self._check_open()
        self._groups[group] = dict(units)
        self._group_kept[group] = {name: [] for name in units}
        self._descriptions.update({f"{group}/{k}": v for k, v in (descriptions or {}).items()})
        try:
            g = self._file.require_group(group)  # type: ignore[union-attr]
            self._group_ds[group] = _create_table(g, units, descriptions or {}, None)
        except Exception as err:
            raise self._fail(err) from err

    def append(self, block: FloatArray) -> None:
        """Append rows, ``block`` shape (n_rows, n_signals) in the ``units`` order.

        Raises :class:`RecorderError` on a write error, and on every call after one. The block
        is kept by reference until :meth:`close` (for a rewrite after an error): its rows must
        not change once appended.
        """
        # kept for a rewrite by reference, not copied (the loop's preallocated record): rows
        # once appended must not change (they are final for every caller here)
        block = np.asarray(block, dtype=np.float64)
        if block.ndim != 2 or block.shape[1] != len(self._names):
            raise ValueError(
                f"recorder {self.path}: expected a block of shape (n, {len(self._names)}), "
                f"got {block.shape}"
            )
        self._check_open()
        n = block.shape[0]
        if n == 0:
            return
        start = self.rows
        self._kept.append(block)
        self.rows += n
        try:
            self._write_rows(start, block)
            self._since_flush += n
            if self._since_flush >= self._flush_every:
                self._gate()
                self._file.flush()  # type: ignore[union-attr]
                self._since_flush = 0
        except Exception as err:
            raise self._fail(err) from err
        except BaseException:
            # a signal (Ctrl-C; SIGTERM as KeyboardInterrupt) between two columns: the rows are
            # counted, so finish writing them before it goes on (the file closes incomplete with
            # every counted row whole, never with zeros in the columns not yet written)
            self._write_rows(start, block)
            raise

    def _write_rows(self, start: int, block: FloatArray) -> None:
        """Rows ``start ..`` of every column from ``block`` (again after an interruption: it
        writes at the rows' place, not at each dataset's end)."""
        for j, name in enumerate(self._names):
            self._gate()
            _put(self._datasets[name], start, block[:, j])

    def append_group(self, group: str, columns: Mapping[str, FloatArray]) -> None:
        """Append equal-length columns to a group made by :meth:`add_group`."""
        self._check_open()
        kept = self._group_kept[group]
        values = {name: np.asarray(columns[name], dtype=np.float64) for name in kept}
        for name, column in values.items():
            kept[name].append(column)
        try:
            for name, column in values.items():
                self._gate()
                _extend(self._group_ds[group][name], column)
        except Exception as err:
            raise self._fail(err) from err

    def flush(self) -> None:
        """Push everything appended so far to disk."""
        if self._file is not None and self.error is None:
            try:
                self._gate()
                self._file.flush()
                self._since_flush = 0
            except Exception as err:
                raise self._fail(err) from err

    def set_attrs(self, **attrs: Any) -> None:
        """Set (or overwrite) root attributes (kept for a rewrite too)."""
        self._attrs.update(attrs)
        if self._file is not None and self.error is None:
            try:
                _set_attrs(self._file, attrs)
            except Exception as err:
                raise self._fail(err) from err

    # -- closing ------------------------------------------------------------------------------
    def close(self, *, complete: bool = False, reason: str = "") -> None:
        """Mark the file complete or not (with the reason) and close it. Idempotent.

        After a write error the file is rewritten with the rows kept, ``complete`` 0 and the
        error in ``incomplete_reason``; :class:`RecorderError` if that fails too (no file left).
        """
        if self._file is None and self.error is None:
            return
        marks: dict[str, Any] = {"complete": bool(complete) and self.error is None}
        if not marks["complete"]:
            marks["incomplete_reason"] = self._reason(reason)
        self._attrs.update(marks)
        if self.error is None:
            try:
                _set_attrs(self._file, marks)
                self._file.close()  # type: ignore[union-attr]
                self._file = None
                return
            except Exception as err:
                self._fail(err)
        self._rewrite()

    def _reason(self, reason: str) -> str:
        if self.error is None:
            return reason or "run ended before its end time"
        text = f"recording failed after {self.rows} rows: {describe(self.error)}"
        return f"{reason}; {text}" if reason and text not in reason else text

    def _rewrite(self) -> None:
        """Write the kept rows to a fresh file in one go; leave no file if that fails.

        The file is built in memory (HDF5 core driver) and written with plain file I/O, so a
        second write error cannot leave another half-closed HDF5 file behind.
        """
        self._file = None
        self.error = self.error or RuntimeError("unknown write error")
        try:
            image = self._image()
            if self._held_fd is not None:  # the failed file: emptied (frees its space), kept
                os.ftruncate(self._held_fd, 0)
            self.path.unlink(missing_ok=True)
            with open(self.path, "wb") as fh:
                fh.write(image)
        except Exception as err:
            self.path.unlink(missing_ok=True)
            raise RecorderError(f"recording {self.path} could not be written "
                                f"({self._reason('')}); rewriting it failed too "
                                f"({describe(err)}): no file left") from err

    def _image(self) -> bytes:
        """The whole recording (kept rows, attributes, ``rewritten_after``) as file bytes."""
        with h5py.File(f"rewrite-{id(self)}.h5", "w", driver="core", backing_store=False) as f:
            # says the file was rewritten; `complete` stays 1 only if every row had been handed
            # over and just the final flush failed (then the rewrite holds them all)
            _set_attrs(f, {**self._attrs, "rewritten_after": self._reason("")})
            data = np.concatenate(self._kept) if self._kept else np.empty((0, len(self._names)))
            _create_table(f, self._units, self._descriptions,
                          {name: data[:, j] for j, name in enumerate(self._names)})
            for group, units in self._groups.items():
                kept = self._group_kept[group]
                _create_table(f.require_group(group), units, self._group_descriptions(group),
                              {k: np.concatenate(v) if v else np.empty(0)
                               for k, v in kept.items()})
            f.flush()
            return f.id.get_file_image()

    def _group_descriptions(self, group: str) -> dict[str, str]:
        prefix = f"{group}/"
        return {k[len(prefix):]: v for k, v in self._descriptions.items() if k.startswith(prefix)}

    def _fail(self, err: BaseException) -> RecorderError:
        """Remember the first write error and detach the broken handle from the disk."""
        if self.error is None:
            self.error = err
            handle, self._file = self._file, None
            if handle is not None:
                self._held_fd = _detach(handle, self._fd)
                # this recorder too, with its datasets, groups and the error's traceback (whose
                # frames hold the failed call's h5py objects): freeing any of them later (the
                # collector, inside another run's write) closes it in the broken file, and the
                # library segfaults there (seen in a study worker on a full disk)
                _immortal(self)
        return RecorderError(f"recorder {self.path}: write failed after {self.rows} rows: "
                             f"{describe(self.error)}")

    def _check_open(self) -> None:
        if self.error is not None:
            raise RecorderError(f"recorder {self.path}: stopped by an earlier write error: "
                                f"{describe(self.error)}")
        if self._file is None:
            raise ValueError(f"recorder {self.path}: already closed")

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


def describe(err: BaseException) -> str:
    """One short line for a write error: HDF5's long messages reduced to the OS error they carry."""
    text = " ".join(str(err).split())
    found = re.search(r"errno = (\d+), error message = '([^']*)'", text)
    if found:
        head = text.split(" (", 1)[0]
        return f"[Errno {found.group(1)}] {found.group(2)} (HDF5: {head})"
    return f"{type(err).__name__}: {text[:300]}"


def _detach(handle: h5py.File, fd: int) -> int | None:
    """Point a failed file's descriptor at /dev/null and park the handle until exit; returns a
    descriptor still open on the failed file.

    Closing it is not safe: H5Fclose fails half-way on the dirty cache, releases the descriptor
    but keeps the file open inside the library, whose exit-time flush then writes through that
    number into whatever file reuses it (here: the rewrite) and crashed the interpreter. Parked,
    the descriptor stays /dev/null's, and every pending flush, now or at exit, succeeds there.
    The returned descriptor keeps the failed file's inode alive: the library still knows the
    file by its inode and would refuse a new file that reused the number ("already open").
    """
    try:
        held: int | None = os.dup(fd)
    except OSError:  # a failed close already let go of it: take the number before anyone else
        held = None
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, fd)
    finally:
        os.close(devnull)
    _PARKED.append((handle, held))
    _immortal(handle)
    return held


def _immortal(obj: object) -> None:
    """One reference never given back: not even the interpreter's finalisation frees ``obj``
    (clearing ``_PARKED`` at exit would close the broken file in the library: a segfault at exit,
    exit code -11 instead of 1)."""
    ctypes.pythonapi.Py_IncRef(ctypes.py_object(obj))


#: failed files and a descriptor on each, kept open until the interpreter exits (see _detach)
_PARKED: list[tuple[h5py.File, int | None]] = []


def _create_table(parent: h5py.Group, units: Mapping[str, str], descriptions: Mapping[str, str],
                  data: Mapping[str, FloatArray] | None) -> dict[str, h5py.Dataset]:
    """One dataset per series (resizable when ``data`` is None), ``t`` as their scale."""
    table: dict[str, h5py.Dataset] = {}
    for name, unit in units.items():
        if data is None:
            ds = parent.create_dataset(name, shape=(0,), maxshape=(None,), dtype="f8",
                                       chunks=(CHUNK_ROWS,))
        else:
            values = np.asarray(data[name], dtype="f8")  # the rewrite: as small as it gets
            ds = parent.create_dataset(name, data=values, **(
                {"compression": "gzip", "shuffle": True} if values.size else {}))
        ds.attrs["units"] = unit
        ds.attrs["description"] = descriptions.get(name, "")
        table[name] = ds
    scale = table.get("t")
    if scale is not None:
        scale.make_scale("t")
        for name, ds in table.items():
            if name != "t":
                ds.dims[0].attach_scale(scale)
                ds.dims[0].label = "t"
    return table


def _open_gate() -> None:
    """No real-time loop to give way to."""


def _put(ds: h5py.Dataset, start: int, values: FloatArray) -> None:
    """``values`` at rows ``start ..`` of ``ds``, grown to hold them."""
    stop = start + values.shape[0]
    if ds.shape[0] < stop:
        ds.resize((stop,))
    ds[start:stop] = values


def _extend(ds: h5py.Dataset, values: FloatArray) -> None:
    _put(ds, ds.shape[0], values)


def _set_attrs(target: h5py.File, attrs: Mapping[str, Any]) -> None:
    for key, value in attrs.items():
        name, native = _native(key, value)
        target.attrs[name] = native


def _native(key: str, value: Any) -> tuple[str, Any]:
    """An attribute in a type every HDF5 reader maps: str, int, float; bool as uint8 0/1."""
    if isinstance(value, (bool, np.bool_)):
        return key, np.uint8(bool(value))
    if isinstance(value, (str, int, float, np.integer, np.floating)):
        return key, value
    if isinstance(value, Path):
        return key, str(value)
    return f"{key}_json", json.dumps(value, sort_keys=True, default=str)


def decode_attrs(raw: Mapping[str, Any]) -> dict[str, Any]:
    """Root attributes back in Python types: uint8 -> bool, ``NAME_json`` -> NAME (decoded);
    the ``prototype`` attribute (JSON since the first recordings) decoded as well."""
    attrs: dict[str, Any] = {}
    for key, value in raw.items():
        if isinstance(value, bytes):
            value = value.decode()
        if isinstance(value, (np.bool_, np.uint8)):
            value = bool(value)
        elif isinstance(value, np.generic):
            value = value.item()
        if key.endswith("_json") and isinstance(value, str):
            key, value = key[:-len("_json")], json.loads(value)
        elif key == "prototype" and isinstance(value, str) and value.startswith("{"):
            value = json.loads(value)
        attrs[key] = value
    return attrs


def read_recording(path: str | Path) -> tuple[dict[str, FloatArray], dict[str, Any]]:
    """Read every root dataset and root attribute of a recording (see :func:`decode_attrs`)."""
    with h5py.File(path, "r", locking=False) as f:
        data = {name: f[name][()] for name in f if isinstance(f[name], h5py.Dataset)}
        attrs = decode_attrs(f.attrs)
    return data, attrs


def read_group(path: str | Path, group: str) -> dict[str, FloatArray]:
    """Every dataset of one group (e.g. ``delays``); empty when the recording has none."""
    with h5py.File(path, "r", locking=False) as f:
        if group not in f:
            return {}
        g = f[group]
        return {name: g[name][()] for name in g if isinstance(g[name], h5py.Dataset)}


def read_table(group: h5py.Group) -> tuple[dict[str, str], dict[str, str], dict[str, FloatArray]]:
    """``(units, descriptions, values)`` of the 1-D datasets of an open group, ``t`` first."""
    names = [n for n in group if isinstance(group[n], h5py.Dataset) and group[n].ndim == 1]
    names.sort(key=lambda n: n != "t")
    units = {n: _text(group[n].attrs.get("units", "")) for n in names}
    descriptions = {n: _text(group[n].attrs.get("description", "")) for n in names}
    return units, descriptions, {n: group[n][()] for n in names}


def _text(value: Any) -> str:
    return value.decode() if isinstance(value, bytes) else str(value)
