"""The Python API for notebooks and scripts: run, load and compare hybrid simulations.

Every function here is what a command does, without the command line: :func:`simulate` is
`hil simulate`, :func:`run_hybrid` is `hil-host` (with a bench it spawns or one already on the
bus), :func:`build_rom` is `hil rom build`, :func:`compare` is `hil compare`. Runs come back as
:class:`Recording` objects: signals as numpy arrays, or as a pandas DataFrame
(:meth:`Recording.to_dataframe`), with the run's metadata, summary and verdict (docs/api.md).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from hil.host.loop import Host, HostConfig
from hil.host.recording.hdf5 import read_group, read_recording
from hil.host.recording.metadata import run_metadata, utc_now
from hil.host.signals import DELAY_UNITS, SIGNAL_UNITS
from hil.link.errors import ConfigError
from hil.offline.compare import Comparison, compare_signals
from hil.offline.provenance import scenario_from_spec
from hil.offline.roms import CONFIG_METHODS, DEFAULT_ROMS_DIR, artifact_path, brake_slots
from hil.offline.roms import build_rom as roms_build
from hil.offline.simulate import check_exchange_period
from hil.offline.simulate import simulate as offline_run
from hil.offline.verdict import Verdict, judge_run, stamp_recording
from models._typing import FloatArray
from models.errors import ParameterError
from models.parameters import PrototypeParameters, resolve_prototype
from models.scenario import Scenario

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["Recording", "build_rom", "compare", "load", "run_hybrid", "simulate"]


@dataclass
class Recording:
    """One run: its signals at the exchange rate and what is known about it.

    Attributes
    ----------
    signals : dict of ndarray, shape (n,)
        Every recorded signal by name, SI units (:data:`hil.host.signals.SIGNAL_UNITS`), the
        time ``t`` [s] first.
    metadata : dict
        What made the run (source, brakes, prototype, ROM artifacts, resolved ``config``, ...).
    summary : dict
        The run's ``--json`` summary (empty for a recording loaded from a file).
    verdict : Verdict or None
        The verdict on the run as a real-time hybrid test (hil.offline.verdict).
    delays : dict of ndarray
        Per-exchange delays of a real-time run (round trip [us], feedback age [periods],
        compute [us], lateness [us]); empty offline.
    path : Path or None
        The file it was read from or written to.
    """

    signals: dict[str, FloatArray]
    metadata: dict[str, Any] = field(default_factory=dict)
    summary: dict[str, Any] = field(default_factory=dict)
    verdict: Verdict | None = None
    delays: dict[str, FloatArray] = field(default_factory=dict)
    path: Path | None = None

    @property
    def complete(self) -> bool:
        """Did the run reach its end time?"""
        if self.summary:
            return bool(self.summary.get("complete"))
        return bool(self.metadata.get("complete"))

    def to_dataframe(self) -> pd.DataFrame:
        """The signals as a DataFrame indexed by ``t`` [s]; units in ``df.attrs["units"]``."""
        import pandas as pd  # noqa: PLC0415  pandas 0.5 s, only a DataFrame needs it

        columns = {k: v for k, v in self.signals.items() if k != "t"}
        frame = pd.DataFrame(columns, index=pd.Index(self.signals["t"], name="t"))
        frame.attrs["units"] = {k: SIGNAL_UNITS.get(k, "") for k in self.signals}
        return frame

    def delays_dataframe(self) -> pd.DataFrame:
        """The per-exchange delays as a DataFrame indexed by ``t`` [s] (empty offline)."""
        import pandas as pd  # noqa: PLC0415  pandas 0.5 s, only a DataFrame needs it

        if not self.delays:
            return pd.DataFrame()
        columns = {k: v for k, v in self.delays.items() if k != "t"}
        frame = pd.DataFrame(columns, index=pd.Index(self.delays["t"], name="t"))
        frame.attrs["units"] = {k: DELAY_UNITS.get(k, "") for k in columns}
        return frame


def load(path: str | Path) -> Recording:
    """Read an HDF5 recording (signals, metadata, delays and the stored verdict)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"no such recording: {path}", field="path")
    data, attrs = read_recording(path)
    stored = attrs.get("verdict")
    verdict = Verdict.from_dict(stored) if isinstance(stored, Mapping) else None
    return Recording(signals=data, metadata=attrs, verdict=verdict,
                     delays=read_group(path, "delays"), path=path)


def simulate(brakes: str = "fom", *, prototype: str | int = "nominal", seed: int = 0,
             scenario: str | Path | Scenario = "paper", duration: float | None = None,
             exchange_period: float = 1e-3, roms: str | Path = DEFAULT_ROMS_DIR,
             out: str | Path | None = None, progress: bool = False,
             verdict: Mapping[str, Any] | None = None) -> Recording:
    """An offline coupled run, all substructures in one process (`hil simulate`).

    Parameters
    ----------
    brakes : fom, fom-reference, pce, ffnn, mixed, narx-pce, narx-ffnn or narx-mixed.
    prototype : "nominal" or an index into the seeded 30-prototype LHS (``seed``).
    scenario : a scenario name, a CSV file or a :class:`models.scenario.Scenario`.
    duration : simulated time [s] (default: the scenario's own duration).
    exchange_period : host <-> eCVT zero-order-hold period [s].
    roms : directory of ROM artifacts (missing ones are built there).
    out : recording to write (.h5 or .mf4).
    verdict : limits of the verdict (hil.offline.verdict.VerdictLimits fields).
    """
    params, sc, duration = _resolve(prototype, seed, scenario, duration)
    check_exchange_period(exchange_period)
    artifacts = _artifacts(brakes, Path(roms))
    config = {"brakes": brakes, "prototype": str(prototype), "seed": int(seed),
              "scenario": _scenario_spec(scenario, sc), "duration": duration,
              "exchange_period": exchange_period, "roms": str(roms),
              "out": None if out is None else str(out)}
    attrs = run_metadata(source="hil.api.simulate", scenario=sc.name, brakes=brakes, seed=seed,
                         prototype=str(prototype), duration_s=duration,
                         exchange_period_s=exchange_period, rom_artifacts=artifacts,
                         started_utc=utc_now(), config=_flat(config))
    result = offline_run(params, brakes, duration=duration, exchange_period=exchange_period,
                 roms_dir=Path(roms), out=None if out is None else Path(out),
                 progress=progress, scenario=sc, attrs=attrs)
    summary = result.summary()
    judged = judge_run(summary, result.signals, sc, artifacts, verdict)
    if out is not None:
        stamp_recording(Path(out), judged)
    return Recording(result.signals, attrs, summary, judged,
                     path=None if out is None else Path(out))


def run_hybrid(brakes: str = "fom", *, prototype: str | int = "nominal", seed: int = 0,
               scenario: str | Path | Scenario = "paper", duration: float | None = None,
               rate_hz: float = 1000.0, pacing: str = "realtime", sync: str | None = None,
               bus: str | None = None, roms: str | Path = DEFAULT_ROMS_DIR,
               out: str | Path | None = None, verdict: Mapping[str, Any] | None = None,
               **host_options: Any) -> Recording:
    """A real-time hybrid run over CAN (`hil-host`): the host here, the eCVT on a bench.

    ``bus=None`` spawns a `vps-emulator` on a private bus and stops it after the run; a bus
    spec (``udp_multicast:ff01::...,port=N``, ``virtual:NAME``) talks to a bench already on
    it. ``host_options`` are further :class:`hil.host.loop.HostConfig` fields
    (``feedback_timeout_ms``, ``compensate``, ``inject``, ``rerun_file``, ...); an unknown one
    raises ``TypeError``. Other parameters as :func:`simulate`.
    """
    known = {f.name for f in fields(HostConfig)}
    unknown = sorted(set(host_options) - known)
    if unknown:
        raise TypeError(f"unrecognized keyword: {', '.join(unknown)}")
    params, sc, duration = _resolve(prototype, seed, scenario, duration)
    artifacts = _artifacts(brakes, Path(roms))
    config = HostConfig(bus=bus or "auto", brakes=brakes, prototype=params, duration=duration,
                        scenario=sc, duration_limit=max(45.0, sc.duration), rate_hz=rate_hz,
                        pacing=pacing, sync=sync, spawn_vps=bus is None,
                        out=None if out is None else Path(out), rom_artifacts=artifacts,
                        prototype_label=str(prototype), seed=seed, **host_options)
    slots = brake_slots(brakes, Path(roms), progress=False)
    with Host(config, slots) as host:
        result = host.run()
    summary = result.summary()
    judged = judge_run(summary, result.signals, sc, artifacts, verdict)
    if out is not None:
        stamp_recording(Path(out), judged)
    delays = read_group(Path(out), "delays") if out is not None and Path(out).is_file() else {}
    return Recording(result.signals, dict(result.metadata), summary, judged, delays,
                     None if out is None else Path(out))


def build_rom(brake: str, method: str = "pce", *, points: int = 200, seed: int = 0,
              roms: str | Path = DEFAULT_ROMS_DIR, progress: bool = False) -> dict[str, Any]:
    """Build one brake ROM on its seeded design (`hil rom build`); returns its summary
    (``path``, test NRMSE, ...), the artifact saved under ``roms``."""
    built = roms_build(brake, method, points=points, seed=seed, roms_dir=Path(roms),
                  progress=progress)
    return {"path": built.path, **built.summary}


def compare(reference: Recording | str | Path, other: Recording | str | Path, *,
            signals: Sequence[str] | None = None,
            window: tuple[float, float] = (-math.inf, math.inf)) -> Comparison:
    """``other`` against ``reference`` per signal (`hil compare`): the project's NRMSE,
    max error and its time; recordings or paths."""
    ref, oth = (r if isinstance(r, Recording) else load(r) for r in (reference, other))
    return compare_signals(ref.signals, oth.signals, signals=signals, window=window,
                           names=(_name(reference), _name(other)))


def _resolve(prototype: str | int, seed: int, scenario: str | Path | Scenario,
             duration: float | None) -> tuple[PrototypeParameters, Scenario, float]:
    try:
        params = resolve_prototype(prototype, seed=seed)
    except ParameterError as err:
        raise ConfigError(str(err), field="prototype") from err
    sc = scenario_from_spec(scenario)
    if duration is None:
        return params, sc, sc.duration
    if not 0.0 < duration <= sc.duration + 1e-9:
        raise ConfigError(f"expected a value in (0, {sc.duration:g}] (the {sc.name} "
                          f"scenario's duration), got {duration:g}", field="duration")
    return params, sc, float(duration)


def _artifacts(brakes: str, roms: Path) -> dict[str, Path]:
    return {brake: artifact_path(roms, brake, method)
            for brake, method in CONFIG_METHODS.get(brakes, {}).items()}


def _scenario_spec(given: str | Path | Scenario, resolved: Scenario) -> str:
    return resolved.name if isinstance(given, Scenario) else str(given)


def _flat(config: Mapping[str, Any]) -> dict[str, Any]:
    """JSON-ready: None dropped (TOML has no null), paths as text."""
    return {k: (str(v) if isinstance(v, Path) else v) for k, v in config.items()
            if v is not None and not (isinstance(v, float) and not np.isfinite(v))}


def _name(run: Recording | str | Path) -> str:
    if isinstance(run, Recording):
        return str(run.path) if run.path is not None else str(run.metadata.get("source", "run"))
    return str(run)
