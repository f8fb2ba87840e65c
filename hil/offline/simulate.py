"""The offline coupled simulator: all five substructures in one process (`hil simulate`).

The eCVT model is called directly where the bench will later be, with the same exchange scheme
(zero-order hold every exchange period, Jacobi: both sides advance on the other's values at t_k),
so an offline run is the exact reference of a lockstep run over the bus.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hil.host.recording.outputs import open_recorder
from hil.host.signals import SIGNAL_DESCRIPTIONS, SIGNAL_UNITS
from hil.link.errors import ConfigError
from hil.offline.roms import DEFAULT_ROMS_DIR, brake_slots
from models._typing import FloatArray
from models._validation import whole_steps
from models.errors import NumericalFault
from models.parameters import PrototypeParameters
from models.progress import progress_bar
from models.scenario import SCENARIO_DURATION_S

#: simulated time per compiled chunk: bounds the progress-bar and flush granularity [s]
CHUNK_S = 0.5
HOST_STEP_S = 1e-4


@dataclass
class SimulationResult:
    """One coupled run: signals at the exchange rate, SI units (see :data:`SIGNAL_UNITS`)."""

    brakes: str
    prototype: PrototypeParameters
    duration_s: float
    exchange_period_s: float
    signals: dict[str, FloatArray]
    steps: int
    compute_s: float
    complete: bool
    reason: str = ""
    counters: dict[str, int] = field(default_factory=dict)
    #: mean cost per exchange of each substructure [us] (models.hybrid.HybridModel.substructure_us)
    substructure_us: dict[str, float] = field(default_factory=dict)
    #: what made the run (hil.host.recording.metadata), as stored in the recording
    metadata: dict[str, Any] = field(default_factory=dict)

    @property
    def realtime_factor(self) -> float:
        """compute_s / simulated time (< 1 means faster than real time)."""
        simulated = self.steps * self.exchange_period_s
        return self.compute_s / simulated if simulated > 0 else math.nan

    def summary(self) -> dict[str, Any]:
        """The `hil simulate --json` object."""
        return {
            "brakes": self.brakes,
            "duration_s": self.duration_s,
            "steps": self.steps,
            "compute_s": self.compute_s,
            "realtime_factor": self.realtime_factor,
            "complete": self.complete,
            **({"reason": self.reason} if self.reason else {}),
            "counters": self.counters,
            "substructure_us": self.substructure_us,
            "metadata": self.metadata,
            "signals": {
                name: {"min": float(np.min(v)), "max": float(np.max(v)), "final": float(v[-1])}
                for name, v in self.signals.items() if name != "t" and v.size
            },
        }


def check_exchange_period(exchange_period: float, host_step: float = HOST_STEP_S) -> int:
    """Host steps per exchange period; the period must be a whole multiple of the host step."""
    n = whole_steps(exchange_period, host_step)
    if n == 0:
        raise ConfigError(
            f"expected a whole multiple of the {host_step * 1e3:g} ms host step "
            f"(e.g. 0.0001, 0.0005, 0.001), got {exchange_period:g} s",
            field="--exchange-period",
        )
    return n


def simulate(prototype: PrototypeParameters, brakes: str, *,
             duration: float = SCENARIO_DURATION_S, exchange_period: float = 1e-3,
             roms_dir: Path = DEFAULT_ROMS_DIR, out: Path | None = None, progress: bool = False,
             slots: tuple[tuple[str, Any], tuple[str, Any]] | None = None,
             attrs: dict[str, Any] | None = None, profile: bool = True,
             rebuild: bool = False, scenario: Any = None) -> SimulationResult:
    """Run the hybrid model of ``prototype`` (a Table 2 set) offline; optionally record it.

    Parameters
    ----------
    brakes : one of :data:`hil.offline.roms.BRAKE_CONFIGS`: "fom" (efficient FOM),
        "fom-reference" (1 us all-RK4 FOM), "pce", "ffnn" or "mixed" (FFNN front, PCE rear).
    duration, exchange_period : simulated time and host <-> eCVT zero-order-hold period [s].
    slots : prebuilt (front, rear) brake slots (skips ROM loading, e.g. in study workers).
    out : recording to write, .h5 or .mf4 (``complete`` set only at the end).
    rebuild : rebuild a ROM artifact that does not match (else a ConfigError names it).
    profile : measure ``substructure_us`` (replays each substructure: ~1 more brake run).
    scenario : driving inputs (:class:`models.scenario.Scenario`); None: the paper scenario.
    """
    from models.hybrid import SIGNALS, HybridModel  # noqa: PLC0415  numba kernels: 1.3 s start-up, only a model run needs them

    check_exchange_period(exchange_period)
    if slots is None:
        slots = brake_slots(brakes, roms_dir, progress=progress, rebuild=rebuild)
    if any(kind == "fmu" and isinstance(value, str | Path) for kind, value in slots):
        from hil.substructures.brake_fmu import opened_slots  # noqa: PLC0415  (FMPy: FMU runs only)

        with opened_slots(slots) as live:
            return simulate(prototype, brakes, duration=duration, exchange_period=exchange_period,
                            roms_dir=roms_dir, out=out, progress=progress, slots=live,
                            attrs=attrs, profile=profile, rebuild=rebuild, scenario=scenario)
    model = HybridModel(prototype, brakes_front=slots[0], brakes_rear=slots[1],
                        exchange_period=exchange_period, host_step=HOST_STEP_S,
                        scenario=scenario)
    n_steps = round(duration / exchange_period)
    record = np.full((n_steps + 1, len(SIGNALS)), np.nan)
    recorder = None if out is None else open_recorder(
        out, {name: SIGNAL_UNITS[name] for name in SIGNALS},
        {"brakes": brakes, "prototype": prototype.to_json(), "duration_s": duration,
         "scenario": model.scenario.name, "exchange_period_s": exchange_period,
         "host_step_s": HOST_STEP_S, **(attrs or {})},
        descriptions=SIGNAL_DESCRIPTIONS)
    chunks = _Chunks(recorder, _progress(n_steps, progress, f"simulate {brakes}"))
    reason, done = _run_in_chunks(model, record, n_steps * exchange_period, chunks)
    compute_s, counters = chunks.compute_s, model.counter_dict()
    complete, reason = chunks.finish(record, done, reason, compute_s=compute_s, counters=counters)
    # profiled after the recording is closed: a signal while profiling leaves it as the run was
    exchanges = record[:max(done - 1, 0)] if not reason else record[:done]  # last: end state
    substructure_us = model.substructure_us(exchanges, ecvt=True) if profile else {}
    signals = {name: record[:done, j].copy() for j, name in enumerate(SIGNALS)}
    return SimulationResult(brakes=brakes, prototype=prototype, duration_s=duration,
                            exchange_period_s=exchange_period, signals=signals,
                            steps=max(done - 1, 0), compute_s=compute_s, complete=complete,
                            reason=reason, counters=counters, substructure_us=substructure_us,
                            metadata=dict(attrs or {}))


def _run_in_chunks(model: Any, record: np.ndarray, duration: float,
                   chunks: _Chunks) -> tuple[str | None, int]:
    """Run ``model`` for ``duration`` in the kernel's bounded chunks (a signal lands between
    two of them); ``(reason or None, rows done)``. A numerical fault keeps every row before it;
    any other exception flushes the rows done, marks the recording incomplete and is raised."""
    n_rows = record.shape[0]
    try:
        chunks.start()
        model.run(duration, record, chunk=CHUNK_S, on_chunk=chunks.on_chunk)
        chunks.stop()
        return chunks.write_error, model.k if chunks.write_error else n_rows
    except NumericalFault as err:
        return f"NumericalFault: {err}", model.k
    except BaseException as err:
        chunks.abort(record, model.k, f"{type(err).__name__}: {err}")
        raise
    finally:
        chunks.close_bar()


class _Chunks:
    """What happens between the kernel's chunks: append to the recorder, progress, timing.

    A recording that cannot be written stops the run (``write_error``); the rows already
    handed over stay with the recorder, which leaves them marked incomplete. What is appended next
    starts at the recorder's own row count (``recorder.rows``), not at a copy kept here: a signal
    that lands between an append and our bookkeeping cannot write a block twice.
    """

    def __init__(self, recorder: Any, bar: Any) -> None:
        self.recorder = recorder
        self.bar = bar
        self.write_error = ""
        self.compute_s = 0.0  # accumulated loop time, without the recording
        self._t0 = time.perf_counter()

    def start(self) -> None:
        self._t0 = time.perf_counter()

    def stop(self) -> None:
        self.compute_s += time.perf_counter() - self._t0

    def on_chunk(self, rows_done: int, rec: FloatArray) -> bool:
        self.stop()
        if self.recorder is not None:
            try:
                self.recorder.append(rec[self.recorder.rows:rows_done])
            except OSError as err:
                self.write_error = f"recording failed: {err}"
                return True
        if self.bar is not None:
            self.bar.update(rows_done - self.bar.n)
        self.start()
        return False

    def abort(self, record: FloatArray, rows: int, reason: str) -> None:
        if self.recorder is not None:
            if self.recorder.error is None:
                self.recorder.append(record[self.recorder.rows:rows])
            self.recorder.close(complete=False, reason=reason)

    def close_bar(self) -> None:
        if self.bar is not None:
            self.bar.close()

    def finish(self, record: FloatArray, done: int, reason: str, **attrs: Any
               ) -> tuple[bool, str]:
        """Append the rest, mark the file; returns (complete, reason) as recorded.
        RecorderError when not even the rows kept could be written (no file left)."""
        complete = not reason
        if self.recorder is None:
            return complete, reason
        try:
            if self.recorder.error is None:
                self.recorder.append(record[self.recorder.rows:done])
                self.recorder.set_attrs(**attrs)
        except OSError as err:
            complete, reason = False, reason or f"recording failed: {err}"
        self.recorder.close(complete=complete, reason=reason)
        return complete, reason


def _progress(total: int, enabled: bool, desc: str):
    return progress_bar(total, enabled, desc, unit="step", unit_scale=True, leave=False)
