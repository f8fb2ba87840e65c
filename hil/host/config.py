"""A host run's configuration: one dataclass, validated completely in its own field names.

The problems name the dataclass fields (``rate_hz``, ``out``, ...); a command line passes the
names it uses instead (its flags: ``validate(names=...)``), so the host layer never speaks in
CLI words.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hil.host.compensation import COMPENSATION_ORDERS
from hil.host.recording.frames import check_frame_log_suffix
from hil.host.recording.outputs import output_path_problems, recorder_for
from hil.link.auth import AuthKeyError, load_key
from hil.link.bus import AUTO, auto_spec, parse_bus_spec
from hil.link.busload import BusBudget, bus_budget, is_real_can
from hil.link.contract import load_contract
from hil.link.errors import ConfigError
from hil.link.faults import FaultInjector
from models._validation import whole_steps
from models.parameters import PrototypeParameters
from models.rom.configs import BRAKE_CONFIGS

#: default host feedback timeout [ms]: above the 6-8 ms stalls `hil latency` measures on the
#: 2-core VMs this ships for (docs/faults.md, "Supervision in time")
FEEDBACK_TIMEOUT_MS = 50.0
#: default bench watchdog [ms] (sent as a period count in HostControl, at most 255 periods)
WATCHDOG_MS = 50.0

#: one problem: (field name, what is wrong with it)
Problem = tuple[str, str]


class HostConfigError(ConfigError):
    """Every problem of a :class:`HostConfig`, raised once.

    Attributes
    ----------
    problems : list of (field, message)
        Every problem found, in field order; ``field`` is the first one's field.
    """

    def __init__(self, problems: list[Problem]) -> None:
        super().__init__("; ".join(f"{name}: {message}" for name, message in problems))
        #: every problem found: (field name, message)
        self.problems = problems
        self.field = problems[0][0]


@dataclass
class HostConfig:
    """Everything a host run needs (validated by :meth:`validate`)."""

    bus: str = "auto"
    brakes: str = "fom"
    prototype: PrototypeParameters = field(default_factory=PrototypeParameters.nominal)
    duration: float = 45.0
    rate_hz: float = 1000.0
    pacing: str = "realtime"
    sync: str | None = None  # default: free with realtime pacing, lockstep with fast
    spawn_vps: bool = False
    out: Path | None = None
    rerun_file: Path | None = None
    rerun_connect: str | None = None
    log_frames: Path | None = None
    #: replace existing output files (else they are refused)
    overwrite: bool = False
    #: {brake: ROM artifact} used, and how the prototype was given: for the run metadata
    rom_artifacts: dict[str, Path] = field(default_factory=dict)
    prototype_label: str = "nominal"
    #: stream every n-th exchange to Rerun (the HDF5 keeps all): 4 -> 250 Hz at 1 kHz, light
    #: enough that the logger thread never costs the loop its deadline
    rerun_decimate: int = 4
    #: the run ends at the exchange where the oldest unanswered command has waited longer than
    #: this [ms]; shorter gaps are bridged on the held (or extrapolated) value and counted
    feedback_timeout_ms: float = FEEDBACK_TIMEOUT_MS
    #: alias in exchanges: the run ends at the N-th exchange without fresh feedback, i.e. a
    #: timeout of N - 1/2 periods; overrides ``feedback_timeout_ms``
    max_feedback_loss: int | None = None
    #: the bench's watchdog [ms]: that long without a fresh valid command -> safe stop
    watchdog_ms: float = WATCHDOG_MS
    #: alias in bench periods; overrides ``watchdog_ms``
    watchdog_periods: int | None = None
    #: none | linear | quadratic: extrapolation of aged feedback (hil.host.compensation)
    compensate: str = "none"
    #: emulated transport delay of the feedback [exchanges] (the compensation table)
    feedback_delay_periods: int = 0
    lockstep_timeout: float = 1.0
    start_timeout: float = 30.0
    host_step: float = 1e-4
    inject: str = ""
    inject_bench: str = ""
    seed: int = 0
    #: authenticated mode: the key file (hil.link.auth), the bench must use the same
    auth: Path | None = None
    progress: bool = False
    #: upper bound of ``duration`` [s]: the scenario's length (after its end the scenario
    #: idles: no throttle, no brake); the soak (bench/soak.py) raises it
    duration_limit: float = 45.0
    #: driving inputs (models.scenario.Scenario); None: the paper scenario
    scenario: Any = None
    #: CPU placement (hil.link.affinity): "auto" puts the loop thread on the highest allowed
    #: CPU and every other thread (recorders, a spawned bench) on the rest; "none" leaves the
    #: scheduler to it; a number is the loop's CPU
    cpu: str = "none"

    def loop_cpus(self) -> tuple[int, frozenset[int]] | None:
        """The loop's CPU and the other threads' CPUs (None: not pinned)."""
        from hil.link.affinity import allowed_cpus, pick_cpus  # noqa: PLC0415

        if self.cpu == "none" or self.pacing != "realtime":
            return None
        if self.cpu == "auto":
            return pick_cpus()
        loop = int(self.cpu)
        return loop, allowed_cpus() - {loop}

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def feedback_timeout_ns(self) -> int:
        """The host's feedback timeout [ns] (from the period alias when given)."""
        if self.max_feedback_loss is not None:
            return round((self.max_feedback_loss - 0.5) * self.period_s * 1e9)
        return round(self.feedback_timeout_ms * 1e6)

    @property
    def bench_watchdog_periods(self) -> int:
        """The bench watchdog as HostControl carries it: bench periods, 1..255.

        The default (``watchdog_ms``) is capped at 255 periods (25.5 ms at 10 kHz); an explicit
        value that does not fit is a configuration error (:meth:`validate`).
        """
        if self.watchdog_periods is not None:
            return self.watchdog_periods
        return max(1, min(255, math.ceil(self.watchdog_ms * 1e-3 * self.rate_hz - 1e-9)))

    @property
    def sync_mode(self) -> str:
        if self.sync is not None:
            return self.sync
        return "free" if self.pacing == "realtime" else "lockstep"

    def _cpu_problems(self) -> list[tuple[str, str]]:
        from hil.link.affinity import allowed_cpus  # noqa: PLC0415

        if self.cpu in ("auto", "none"):
            return []
        allowed = sorted(allowed_cpus())
        if not self.cpu.isdigit() or int(self.cpu) not in allowed or len(allowed) < 2:
            return [("cpu", f"expected auto|none or one of the CPUs this process may use, with "
                            f"another left for the rest ({allowed}), got {self.cpu!r}")]
        return []

    def validate(self, names: Mapping[str, str] | None = None) -> None:
        """Check every field; raise one :class:`HostConfigError` listing all problems.

        ``names``: what to call the fields in the problems (a command line's flags; a field
        not in it keeps its own name).
        """
        problems = self.problems(names)
        if problems:
            raise HostConfigError(problems)

    def problems(self, names: Mapping[str, str] | None = None) -> list[Problem]:
        """``[(field, message)]`` for every field that cannot be used (empty: valid)."""
        names = names or {}
        problems = [*self._run_problems(), *self._supervision_problems(),
                    *self._injection_problems(), *_output_problems(self, names),
                    *self._auth_problems(), *self._bus_load_problems(),
                    *self._cpu_problems()]
        return [(names.get(name, name), message) for name, message in problems]

    def bus_budget(self) -> tuple[BusBudget, bool] | None:
        """The contract's load on this run's bus at its exchange rate, and whether that bus is
        a real CAN bus (a simulated one is told what a real bus would carry); None when the
        bus spec or the rate is not valid (their own problems name them)."""
        try:
            spec = parse_bus_spec(self.bus)
            if spec.interface == AUTO:
                spec = auto_spec()
            return (bus_budget(load_contract(), self.rate_hz, spec.options,
                               auth=self.auth is not None), is_real_can(spec.interface))
        except (ValueError, TypeError):
            return None

    def _bus_load_problems(self) -> list[Problem]:
        if self._rate_problems():
            return []
        found = self.bus_budget()
        if found is None or not found[1] or found[0].load <= 1.0:
            return []
        load = found[0]
        return [("rate_hz", f"{load.verdict()}; lower the exchange rate, raise the bit rate or "
                            f"use CAN FD (bus options bitrate=, fd=true, data_bitrate=)")]

    def _run_problems(self) -> list[Problem]:
        problems = []
        if self.brakes not in BRAKE_CONFIGS and not self.brakes.startswith("fmu:"):
            problems.append(("brakes", f"expected {'|'.join(BRAKE_CONFIGS)}, got "
                                       f"{self.brakes!r}"))
        if not 0.0 < self.duration <= self.duration_limit:
            problems.append(("duration", f"expected (0, {self.duration_limit:g}] s, got "
                                         f"{self.duration}"))
        problems += self._rate_problems()
        if self.pacing not in ("realtime", "fast"):
            problems.append(("pacing", f"expected realtime|fast, got {self.pacing!r}"))
        if self.sync not in (None, "lockstep", "free"):
            problems.append(("sync", f"expected lockstep|free, got {self.sync!r}"))
        if self.sync == "free" and self.pacing == "fast":
            problems.append(("sync", "free sync needs realtime pacing (a free-running bench "
                                     "keeps wall-clock time)"))
        if self.spawn_vps and self.bus.startswith("virtual"):
            problems.append(("spawn_vps", "a virtual bus links one process only; use auto, "
                                          "remote:... or socketcan:..."))
        return problems

    def _rate_problems(self) -> list[Problem]:
        low, high = rate_range_hz(self.host_step)
        if not low <= self.rate_hz <= high:
            return [("rate_hz", f"expected [{low:g}, {high:g}] Hz (HostControl period_us and "
                                f"the {self.host_step * 1e3:g} ms host step), got "
                                f"{self.rate_hz}")]
        if not whole_steps(self.period_s, self.host_step):
            return [("rate_hz", f"the period 1/rate must be a whole multiple of the "
                                f"{self.host_step * 1e3:g} ms host step, got {self.rate_hz} Hz")]
        return []

    def _supervision_problems(self) -> list[Problem]:
        problems = []
        if self.max_feedback_loss is not None and not 1 <= self.max_feedback_loss <= 1000:
            problems.append(("max_feedback_loss", f"expected [1, 1000] periods, got "
                                                  f"{self.max_feedback_loss}"))
        if not 1.0 <= self.feedback_timeout_ms <= 10_000.0:
            problems.append(("feedback_timeout_ms", f"expected [1, 10000] ms, got "
                                                    f"{self.feedback_timeout_ms}"))
        if self.watchdog_periods is not None and not 1 <= self.watchdog_periods <= 255:
            problems.append(("watchdog_periods", f"expected [1, 255] periods, got "
                                                 f"{self.watchdog_periods}"))
        top_ms = 255e3 / self.rate_hz
        if not 0.0 < self.watchdog_ms <= max(top_ms, WATCHDOG_MS):
            problems.append(("watchdog_ms", f"expected (0, {top_ms:g}] ms (255 periods at "
                                            f"{self.rate_hz:g} Hz), got {self.watchdog_ms}"))
        if self.compensate not in COMPENSATION_ORDERS:
            problems.append(("compensate", f"expected none|linear|quadratic, got "
                                           f"{self.compensate!r}"))
        if not 0 <= self.feedback_delay_periods <= 100:
            problems.append(("feedback_delay_periods", f"expected [0, 100] exchanges, got "
                                                       f"{self.feedback_delay_periods}"))
        if not 0.0 < self.lockstep_timeout <= 60.0:
            problems.append(("lockstep_timeout", f"expected (0, 60] s, got "
                                                 f"{self.lockstep_timeout}"))
        if not 0.0 < self.start_timeout <= 600.0:
            problems.append(("start_timeout", f"expected (0, 600] s, got {self.start_timeout}"))
        return problems

    def _injection_problems(self) -> list[Problem]:
        problems = []
        for name, spec in (("inject", self.inject), ("inject_bench", self.inject_bench)):
            if spec:
                try:
                    FaultInjector.from_spec(spec, seed=self.seed)
                except ValueError as err:
                    problems.append((name, str(err)))
        if self.inject_bench and not self.spawn_vps:
            problems.append(("inject_bench", "only for a spawned bench (give your own "
                                             "vps-emulator its --inject instead)"))
        return problems

    def _auth_problems(self) -> list[Problem]:
        if self.auth is None:
            return []
        try:
            load_key(self.auth)
        except AuthKeyError as err:
            return [("auth", str(err).removeprefix("--auth: "))]
        return []


def _output_problems(cfg: HostConfig, names: Mapping[str, str]) -> list[Problem]:
    """Output paths and formats (hil.host.recording.outputs): checked, nothing created.

    The paths are named as the caller names them: a clash message names the other output."""
    outputs = {"out": cfg.out, "rerun_file": cfg.rerun_file, "log_frames": cfg.log_frames}
    problems = [(next(f for f in outputs if names.get(f, f) == name), message)
                for name, message in output_path_problems(
                    {names.get(f, f): path for f, path in outputs.items()},
                    overwrite=cfg.overwrite)]
    if cfg.out is not None:
        try:
            recorder_for(cfg.out)
        except ValueError as err:
            problems.append(("out", str(err)))
    if cfg.log_frames is not None and check_frame_log_suffix(cfg.log_frames):
        problems.append(("log_frames", check_frame_log_suffix(cfg.log_frames)))
    return problems


def rate_range_hz(host_step: float) -> tuple[float, float]:
    """Exchange rates [Hz] the contract can carry (HostControl ``period_us``, 16 bit, its DBC
    range) and the host step can divide (a period of at least one step)."""
    period_us = load_contract().control.layouts["period_us"]
    return 1e6 / period_us.maximum, min(1e6 / period_us.minimum, 1.0 / host_step)
