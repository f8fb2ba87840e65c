"""ASAM MDF 4 recorder (``--out RUN.mf4``): the HDF5 recorder's interface, written with asammdf.

One channel group per table: the signals on their master ``t`` [s], the delays on theirs. Every
channel has its unit and its description as comment; the run metadata goes into the header
comment (``<HDcomment>`` with one ``common_properties`` entry per key), the header's start time
is the run's wall-clock start.

MDF files are written whole: at open an empty file with ``complete = false`` stands in for the
run, :meth:`close` replaces it (write to a temporary name, then rename) with all rows and the
final marks. A crash before that leaves the stand-in, which claims nothing; a write error leaves
the stand-in or nothing, and :meth:`close` raises :class:`RecorderError`.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET
from xml.sax.saxutils import escape

import numpy as np

from hil.host.recording.hdf5 import RecorderError
from models._typing import FloatArray


class Mf4Recorder:
    """Collect named float64 series with units; write them as one MF4 at :meth:`close`.

    Parameters are those of :class:`hil.host.recording.hdf5.Hdf5Recorder`; ``units`` must hold
    a ``t`` column (the master channel).
    """

    def __init__(self, path: str | Path, units: Mapping[str, str], attrs: Mapping[str, Any],
                 *, descriptions: Mapping[str, str] | None = None, flush_every: int = 0,
                 gate: Callable[[], None] | None = None) -> None:
        # gate: accepted for the common recorder interface; MF4 is written whole at close(),
        # after the loop, so nothing here has to give way to it
        if "t" not in units:
            raise ValueError(f"recorder {path}: an MF4 recording needs a 't' column")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._units = dict(units)
        self._descriptions = dict(descriptions or {})
        self._attrs: dict[str, Any] = {"complete": False, **attrs}
        self._blocks: list[FloatArray] = []
        self._groups: dict[str, tuple[dict[str, str], dict[str, str], dict[str, list]]] = {}
        self.rows = 0
        self.error: BaseException | None = None
        self._closed = False
        self._write()  # the stand-in: metadata, no rows, complete = false

    def add_group(self, group: str, units: Mapping[str, str],
                  descriptions: Mapping[str, str] | None = None) -> None:
        """A further channel group with its own master ``t``."""
        self._groups[group] = (dict(units), dict(descriptions or {}),
                               {name: [] for name in units})

    def append(self, block: FloatArray) -> None:
        """Append rows, ``block`` shape (n_rows, n_signals) in the ``units`` order."""
        block = np.array(block, dtype=np.float64)
        if block.ndim != 2 or block.shape[1] != len(self._units):
            raise ValueError(f"recorder {self.path}: expected a block of shape "
                             f"(n, {len(self._units)}), got {block.shape}")
        if self._closed:
            raise ValueError(f"recorder {self.path}: already closed")
        self._blocks.append(block)
        self.rows += block.shape[0]

    def append_group(self, group: str, columns: Mapping[str, FloatArray]) -> None:
        kept = self._groups[group][2]
        for name in kept:
            kept[name].append(np.array(columns[name], dtype=np.float64))

    def flush(self) -> None:
        """Nothing to do: MF4 is written whole at :meth:`close`."""

    def set_attrs(self, **attrs: Any) -> None:
        self._attrs.update(attrs)

    def close(self, *, complete: bool = False, reason: str = "") -> None:
        """Write the file with every row and the marks. Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._attrs["complete"] = bool(complete)
        if not complete:
            self._attrs["incomplete_reason"] = reason or "run ended before its end time"
        self._write()

    def _write(self) -> None:
        from asammdf import MDF  # noqa: PLC0415  (asammdf costs ~1 s to import: only when an .mf4 is asked for)

        mdf = MDF(version="4.10")
        mdf.header.comment = header_comment(self._attrs)
        started = self._attrs.get("started_utc")
        mdf.header.start_time = (datetime.fromisoformat(started) if started
                                 else datetime.now(UTC))
        data = np.concatenate(self._blocks) if self._blocks else np.empty((0, len(self._units)))
        _append_table(mdf, "signals", self._units, self._descriptions,
                      {name: data[:, j] for j, name in enumerate(self._units)})
        for group, (units, descriptions, kept) in self._groups.items():
            _append_table(mdf, group, units, descriptions,
                          {k: np.concatenate(v) if v else np.empty(0) for k, v in kept.items()})
        partial = self.path.with_name(f".{self.path.stem}.partial{self.path.suffix}")
        try:
            partial = Path(mdf.save(partial, overwrite=True))
            os.replace(partial, self.path)
        except Exception as err:
            self.error = err
            partial.unlink(missing_ok=True)
            raise RecorderError(f"recording {self.path} could not be written: "
                                f"{type(err).__name__}: {err}") from err
        finally:
            mdf.close()


def _append_table(mdf: Any, name: str, units: Mapping[str, str],
                  descriptions: Mapping[str, str], columns: Mapping[str, FloatArray]) -> None:
    from asammdf import Signal  # noqa: PLC0415  (asammdf costs ~1 s to import: only when an .mf4 is asked for)

    t = columns["t"]
    signals = [Signal(samples=columns[ch], timestamps=t, name=ch, unit=unit,
                      comment=descriptions.get(ch, ""))
               for ch, unit in units.items() if ch != "t"]
    if signals:
        mdf.append(signals, acq_name=name, comment=f"{name} on their own time base [s]")


def header_comment(attrs: Mapping[str, Any]) -> str:
    """The ``<HDcomment>`` XML of ASAM MDF 4: a text line and one property per metadata key."""
    props = "".join(f'<e name="{escape(str(k))}">{escape(str(v))}</e>' for k, v in attrs.items())
    text = f"{attrs.get('source', 'rths-motorcycle')} recording"
    return (f"<HDcomment><TX>{escape(text)}</TX><common_properties>{props}"
            f"</common_properties></HDcomment>")


def read_mf4_metadata(path: str | Path) -> dict[str, str]:
    """The header properties of an MF4 written by :class:`Mf4Recorder` (all values as text)."""
    from asammdf import MDF  # noqa: PLC0415  (asammdf costs ~1 s to import: only when an .mf4 is asked for)

    with MDF(path) as mdf:
        comment = mdf.header.comment
    try:
        root = ET.fromstring(comment)
    except ET.ParseError:
        return {}
    return {e.get("name", ""): e.text or "" for e in root.iter("e")}
