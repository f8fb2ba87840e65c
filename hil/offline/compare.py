"""Comparing two runs signal by signal (`hil compare`), and splitting a hybrid run's error into the
ROM's error and the real-time coupling's error (`hil compare RUN.h5 --split`).

NRMSE is the project's single definition (:func:`models.rom.metrics.nrmse_pct`):
``RMSE(reference, other) / (max - min of the reference) x 100`` on the common grid. The common
grid is the reference's samples inside the time span both runs cover (and inside ``window``); the
other run is interpolated linearly onto it (exact when both share the exchange grid).

The split of a hybrid run (real-time, brakes B) against the offline FOM:

* *coupling error*: the run against the offline run with the same brakes B (same prototype,
  scenario, duration and exchange period): what the bus, the clock and the delays changed;
* *ROM error*: that offline run against the offline FOM run: what the ROMs changed;
* *total*: the run against the offline FOM.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hil.host.recording.hdf5 import read_recording
from hil.host.signals import SIGNAL_UNITS, TABLE3_SIGNALS, TABLE4_SIGNALS
from hil.link.errors import ConfigError
from hil.offline.provenance import prototype_of, scenario_of
from models._typing import FloatArray
from models.rom.metrics import nrmse_pct

#: signals compared by default: the source's Table 4 (coupled responses) and Table 3 (brakes)
DEFAULT_SIGNALS: tuple[str, ...] = (*TABLE4_SIGNALS, *TABLE3_SIGNALS)


@dataclass(frozen=True)
class SignalError:
    """How one signal of ``other`` differs from the reference's."""

    name: str
    unit: str
    #: the project's NRMSE [%] (nan: no sample; inf: constant reference, other differs)
    nrmse_pct: float
    #: largest |other - reference| [unit] and when [s]
    max_error: float
    t_max_error: float

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "unit": self.unit, "nrmse_pct": _finite(self.nrmse_pct),
                "max_error": _finite(self.max_error), "t_max_error": _finite(self.t_max_error)}


@dataclass(frozen=True)
class Comparison:
    """Two runs on their common grid.

    Attributes
    ----------
    t : ndarray, shape (n,), [s]
        The common grid.
    difference : dict of ndarray, shape (n,)
        ``other - reference`` per signal, in the signal's unit.
    """

    reference: str
    other: str
    window: tuple[float, float]
    signals: tuple[SignalError, ...]
    t: FloatArray = field(repr=False)
    difference: dict[str, FloatArray] = field(repr=False)

    def nrmse(self) -> dict[str, float]:
        """``{signal: NRMSE [%]}``."""
        return {s.name: s.nrmse_pct for s in self.signals}

    def to_dict(self) -> dict[str, Any]:
        """The `hil compare --json` object."""
        return {"reference": self.reference, "other": self.other,
                "window_s": list(self.window), "samples": int(self.t.size),
                "nrmse_definition": "RMSE(reference, other) / (max - min of the reference) x "
                                    "100 on the common grid",
                "signals": [s.to_dict() for s in self.signals]}

    def lines(self) -> list[str]:
        head = (f"{self.other} against {self.reference}: {self.t.size} samples, "
                f"t in [{self.window[0]:g}, {self.window[1]:g}] s")
        rows = [f"  {'signal':<8} {'NRMSE [%]':>10} {'max error':>12}  unit      at t [s]"]
        for s in self.signals:
            rows.append(f"  {s.name:<8} {_pct(s.nrmse_pct):>10} {s.max_error:>12.4g}  "
                        f"{s.unit:<8} {s.t_max_error:>9.3f}")
        return [head, *rows]


def parse_window(text: str) -> tuple[float, float]:
    """``T0:T1`` [s] (either side may be empty: from the start / to the end)."""
    lo, sep, hi = text.partition(":")
    try:
        if not sep:
            raise ValueError
        window = (float(lo) if lo.strip() else -math.inf, float(hi) if hi.strip() else math.inf)
    except ValueError:
        raise ConfigError(f"expected T0:T1 in seconds (e.g. 20:37, or 20: to the end), got "
                          f"{text!r}", field="--window") from None
    if not window[0] < window[1]:
        raise ConfigError(f"expected T0 < T1, got {text!r}", field="--window")
    return window


def compare_signals(reference: Mapping[str, FloatArray], other: Mapping[str, FloatArray], *,
                    signals: Sequence[str] | None = None,
                    window: tuple[float, float] = (-math.inf, math.inf),
                    names: tuple[str, str] = ("reference", "other")) -> Comparison:
    """Compare two runs given as ``{signal: samples}`` with a time column ``t`` [s].

    Examples
    --------
    >>> t = np.arange(5) * 0.1
    >>> c = compare_signals({"t": t, "v": t}, {"t": t, "v": t + 0.01}, signals=["v"])
    >>> round(c.nrmse()["v"], 3), round(c.signals[0].max_error, 3)
    (2.5, 0.01)
    """
    wanted = list(signals) if signals else [s for s in DEFAULT_SIGNALS
                                            if s in reference and s in other]
    missing = [s for s in wanted if s not in reference or s not in other or s == "t"]
    if missing:
        common = sorted((set(reference) & set(other)) - {"t"})
        raise ConfigError(f"signal(s) {missing} not in both runs; expected some of {common}",
                          field="--signals")
    t_ref, t_oth = np.asarray(reference["t"]), np.asarray(other["t"])
    lo = max(window[0], t_ref[0] if t_ref.size else math.inf, t_oth[0] if t_oth.size else math.inf)
    hi = min(window[1], t_ref[-1] if t_ref.size else -math.inf,
             t_oth[-1] if t_oth.size else -math.inf)
    keep = (t_ref >= lo - 1e-12) & (t_ref <= hi + 1e-12)
    t = t_ref[keep]
    if t.size == 0:
        raise ConfigError(f"the runs share no sample in the window [{window[0]:g}, "
                          f"{window[1]:g}] s", field="--window")
    errors, diffs = [], {}
    for name in wanted:
        ref = np.asarray(reference[name], dtype=np.float64)[keep]
        oth = np.interp(t, t_oth, np.asarray(other[name], dtype=np.float64))
        diff = oth - ref
        i = int(np.nanargmax(np.abs(diff))) if np.isfinite(diff).any() else 0
        errors.append(SignalError(name, SIGNAL_UNITS.get(name, ""), nrmse_pct(ref, oth),
                                  float(abs(diff[i])), float(t[i])))
        diffs[name] = diff
    return Comparison(names[0], names[1], (float(t[0]), float(t[-1])), tuple(errors), t, diffs)


def compare_recordings(reference: Path, other: Path, *, signals: Sequence[str] | None = None,
                       window: tuple[float, float] = (-math.inf, math.inf)) -> Comparison:
    """Compare two HDF5 recordings (``other`` against ``reference``)."""
    return compare_signals(_read(reference), _read(other), signals=signals, window=window,
                           names=(str(reference), str(other)))


@dataclass(frozen=True)
class Split:
    """A hybrid run's error against the offline FOM, split into coupling and ROM error."""

    run: str
    brakes: str
    #: run vs offline run with the same brakes / that offline run vs offline FOM / run vs FOM
    coupling: Comparison
    rom: Comparison
    total: Comparison

    def to_dict(self) -> dict[str, Any]:
        return {"run": self.run, "brakes": self.brakes,
                "coupling": self.coupling.to_dict(), "rom": self.rom.to_dict(),
                "total": self.total.to_dict()}

    def lines(self) -> list[str]:
        names = [s.name for s in self.total.signals]
        c, r, t = self.coupling.nrmse(), self.rom.nrmse(), self.total.nrmse()
        out = [f"NRMSE [%] of {self.run} ({self.brakes} brakes) split against the offline runs "
               f"(t in [{self.total.window[0]:g}, {self.total.window[1]:g}] s):",
               f"  {'signal':<8} {'coupling':>10} {'ROM':>10} {'total':>10}",
               f"  {'':<8} {'run-vs-' + self.brakes:>10} {self.brakes + '-vs-fom':>10} "
               f"{'run-vs-fom':>10}"]
        out += [f"  {n:<8} {_pct(c[n]):>10} {_pct(r[n]):>10} {_pct(t[n]):>10}" for n in names]
        return out


def split_errors(run: Path, *, roms_dir: Path | None = None,
                 signals: Sequence[str] | None = None,
                 window: tuple[float, float] = (-math.inf, math.inf),
                 fom_reference: Path | None = None, progress: bool = False) -> Split:
    """Split the error of the hybrid run ``run`` (see the module docstring).

    The two offline runs are computed with `hil simulate`'s machinery
    (:func:`hil.offline.simulate.simulate`) for the run's prototype, scenario, duration and
    exchange period, read from its metadata; ``fom_reference`` reuses a stored offline FOM run of
    the same run (e.g. the demo's reference-fom.h5) instead of computing it.
    """
    from hil.offline.roms import DEFAULT_ROMS_DIR, FOM_CONFIGS  # noqa: PLC0415  offline runs only
    from hil.offline.simulate import simulate  # noqa: PLC0415  offline runs only

    data, attrs = read_recording(run)
    brakes = str(attrs.get("brakes", ""))
    if brakes in FOM_CONFIGS or not brakes:
        raise ConfigError(f"{run}: brakes {brakes or '?'!r} has no ROM: there is no ROM error "
                          "to split off (compare it with `hil compare REF.h5 RUN.h5`)",
                          field="--split")
    common: dict[str, Any] = {"duration": float(attrs["duration_s"]),
              "exchange_period": float(attrs["exchange_period_s"]),
              "scenario": scenario_of(attrs, str(run)), "profile": False,
              "progress": progress, "roms_dir": Path(roms_dir or DEFAULT_ROMS_DIR)}
    prototype = prototype_of(attrs)
    same = simulate(prototype, brakes, **common).signals
    fom = (_read(fom_reference) if fom_reference is not None
           else simulate(prototype, "fom", **common).signals)
    kw: dict[str, Any] = {"signals": signals, "window": window}
    return Split(str(run), brakes,
                 coupling=compare_signals(same, data, names=(f"offline {brakes}", str(run)), **kw),
                 rom=compare_signals(fom, same, names=("offline fom", f"offline {brakes}"), **kw),
                 total=compare_signals(fom, data, names=("offline fom", str(run)), **kw))


def _read(path: Path) -> dict[str, FloatArray]:
    try:
        return read_recording(path)[0]
    except OSError as err:
        raise ConfigError(f"cannot read the recording {path}: {err}", field="RUN.h5") from err


def _pct(value: float) -> str:
    return "n/a" if not math.isfinite(value) else f"{value:.3f}"


def _finite(value: float) -> float | None:
    return value if math.isfinite(value) else None
