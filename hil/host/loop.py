"""The host's exchange loop: read feedback, step the numerical substructures, send the command.

One exchange k (time t_k = k T) in the loop thread::

    wait for the clock (realtime) -> drain received frames (E2E-check each; newest valid
    feedback wins) -> command_k = host outputs at t_k -> send it -> advance engine, body and
    brakes over [t_k, t_k+1] on the held feedback -> record -> (lockstep: wait for the reply)

The bench answers command k with its outputs after one period (echoing seq k), which the host
uses at exchange k+1: the Jacobi scheme of the offline simulator, so a lockstep run over the bus
reproduces `hil simulate` up to the contract's quantisation.

Nothing in the tick allocates, logs or touches a file: recorders read the preallocated arrays
behind a watermark (Rerun from its own thread; HDF5 blocks and the frame log from the
``host-outputs`` thread), and make each GIL-holding library call in the loop's quiet window
(:mod:`hil.host.quiet`: from the end of an exchange to the next tick, in real-time pacing).

Fault handling (docs/faults.md): invalid frames are rejected and counted, never applied; in free
sync a missing feedback is held and aged (or extrapolated, ``compensate``), and the run ends
before integrating an exchange at which the oldest unanswered command has waited longer than
``feedback_timeout_ms`` (supervision starts with the first accepted feedback); a bus error ends it
at once (:class:`BusLostError`); a NaN in the host state ends it
(``NumericalFault``). Every way out closes the outputs marked ``complete = False`` with the reason.
"""

from __future__ import annotations

import collections
import gc
import logging
import math
import subprocess
import sys
import time
from collections.abc import Callable
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, NamedTuple

import can
import numpy as np
from tqdm import tqdm

from hil.host.compensation import COMPENSATION_ORDERS, DelayLine, FeedbackPredictor
from hil.host.delays import DelayStats
from hil.host.quiet import QuietWindow
from hil.host.recording.frames import FrameLog, check_frame_log_suffix
from hil.host.recording.metadata import run_metadata
from hil.host.recording.outputs import open_recorder, output_path_problems, recorder_for
from hil.host.signals import DELAY_DESCRIPTIONS, DELAY_UNITS, SIGNAL_DESCRIPTIONS, SIGNAL_UNITS
from hil.link.auth import Authenticator, AuthKeyError, load_key
from hil.link.clock import RealtimeClock, realtime_io
from hil.link.contract import (
    NO_SESSION,
    Check,
    Reason,
    Request,
    State,
    load_contract,
    new_session_id,
)
from hil.link.contract.plausibility import Plausibility
from hil.link.errors import ConfigError, HilError, HilTimeoutError
from hil.link.faults import FaultInjector
from hil.link.session import SessionLink, offer_stamp
from hil.link.threads import BackgroundLoop
from models.errors import NumericalFault
from models.parameters import PrototypeParameters
from models.rom.configs import BRAKE_CONFIGS

logger = logging.getLogger(__name__)

#: default host feedback timeout [ms]: above the 6-8 ms stalls `hil latency` measures on the
#: 2-core VMs this ships for (docs/faults.md, "Supervision in time")
FEEDBACK_TIMEOUT_MS = 50.0
#: default bench watchdog [ms] (sent as a period count in HostControl, at most 255 periods)
WATCHDOG_MS = 50.0
#: the host sends HostStatus every this many exchanges (DBC GenMsgCycleTime, docs/can.md)
STATUS_EVERY = 10
#: output health (recorder writer errors) is checked every this many exchanges
OUTPUT_CHECK_EVERY = 50
#: a bench reporting READY/INIT mid-run is believed after this long [ns]: a second bench's late
#: READY (answering our CONFIGURE) reads the same for a moment, until the benches, who see each
#: other's status frames at once, report second_node (a CI run stopped "left running" at exchange 1)
LEFT_RUNNING_CONFIRM_NS = 20_000_000
#: how long the host listens for another host's frames before it configures the bench [s]
BUSY_LISTEN_S = 0.1
#: GIL hand-over interval while the loop runs [s] (Python's default is 5 ms)
GIL_SWITCH_INTERVAL_S = 1e-4
#: HDF5 rows are written in blocks of this many exchanges, by the output thread
HDF5_BLOCK = 1000
#: frames the output thread logs between two looks at the loop's quiet window
FRAMES_PER_GATE = 64
#: the output thread wakes this often [s]
OUTPUT_INTERVAL_S = 0.1


class Intake(NamedTuple):
    """What :meth:`Host._receive` got: one frame's verdict, in one type.

    ``arrived`` is False when no frame came within the timeout; ``j`` is the command an accepted
    feedback answers (-1: the bench's outputs at t_0) and below -1 for every other frame.
    """

    arrived: bool
    j: int
    w_en: float = math.nan
    tau_vd: float = math.nan


#: no frame within the timeout
NOTHING = Intake(False, -2)
#: a frame that is not an accepted feedback (status, rejected, foreign)
OTHER = Intake(True, -2)


@dataclass
class _LoopState:
    """What the exchange loop carries from one exchange to the next."""

    w_en: float
    tau_vd: float
    #: exchange index being worked on (n once complete)
    k: int = 0
    #: newest command answered by an accepted feedback (-1: only the outputs at t_0)
    answered: int = -1
    #: command answered by the feedback in use (lags ``answered`` by an emulated delay)
    fb_j: int = -1
    age: int = 1
    reason: str = ""
    detection: int = 0
    #: at a feedback-timeout stop: how long the oldest unanswered command had waited, the host's
    #: own stalls excused [ns], and the stall time excused from that wait [ns]
    overdue_ns: int = 0
    excused_ns: int = 0
    #: the host's previous wake-up [perf_counter_ns] (0: none yet)
    woke_ns: int = 0


def feedback_overdue_ns(send_ns: np.ndarray, answered: int, k: int, now_ns: int) -> int:
    """How long the oldest unanswered command has waited at exchange ``k`` [ns] (0: none).

    Commands ``0 .. k-1`` are out; ``answered`` is the newest one answered. Measured from a
    send, a stall of the host itself (no commands sent) is never taken for a silent bench.

    Examples
    --------
    >>> sent = np.array([0, 1_000_000, 2_000_000, 3_000_000])
    >>> feedback_overdue_ns(sent, 0, 3, 3_100_000)  # command 1 sent 2.1 ms ago, unanswered
    2100000
    >>> feedback_overdue_ns(sent, 2, 3, 3_100_000)
    0
    """
    oldest = answered + 1
    if oldest >= k:
        return 0
    return int(now_ns - send_ns[oldest])


class BusLostError(HilError, ConnectionError):
    """A bus operation failed (server gone, interface down): the run cannot go on."""


class BenchLostError(HilError, RuntimeError):
    """The bench stopped answering, left RUNNING, or its feedback was invalid for too long."""

    def __init__(self, message: str, *, k: int, periods: int = 0) -> None:
        super().__init__(message)
        #: exchange index at which the loss was detected
        self.k = k
        #: periods between the last valid feedback and the detection
        self.periods = periods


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
    #: alias in exchanges (``--max-feedback-loss N``): the run ends at the N-th exchange without
    #: fresh feedback, i.e. a timeout of N - 1/2 periods; overrides ``feedback_timeout_ms``
    max_feedback_loss: int | None = None
    #: the bench's watchdog [ms]: that long without a fresh valid command -> safe stop
    watchdog_ms: float = WATCHDOG_MS
    #: alias in bench periods (``--watchdog-periods N``); overrides ``watchdog_ms``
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
    #: upper bound of ``duration`` [s]: the 45 s scenario; only the soak (bench/soak.py) raises
    #: it (after 45 s the scenario idles: no throttle, no brake); the CLI keeps --duration <= 45
    duration_limit: float = 45.0
    #: driving inputs (models.scenario.Scenario); None: the paper scenario
    scenario: Any = None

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

    def validate(self) -> None:
        """Check every field; raise one :class:`ConfigError` listing all problems."""
        problems: list[tuple[str, str]] = []
        if self.brakes not in BRAKE_CONFIGS:
            problems.append(("--brakes", f"expected {'|'.join(BRAKE_CONFIGS)}, got "
                                         f"{self.brakes!r}"))
        if not 0.0 < self.duration <= self.duration_limit:
            problems.append(("--duration", f"expected (0, {self.duration_limit:g}] s, got "
                                           f"{self.duration}"))
        low, high = rate_range_hz(self.host_step)
        if not low <= self.rate_hz <= high:
            problems.append(("--rate", f"expected [{low:g}, {high:g}] Hz (HostControl period_us "
                                       f"and the {self.host_step * 1e3:g} ms host step), got "
                                       f"{self.rate_hz}"))
        else:
            ratio = self.period_s / self.host_step
            if abs(ratio - round(ratio)) > 1e-9 * ratio or round(ratio) < 1:
                problems.append(("--rate", f"the period 1/rate must be a whole multiple of the "
                                           f"{self.host_step * 1e3:g} ms host step, got "
                                           f"{self.rate_hz} Hz"))
        if self.pacing not in ("realtime", "fast"):
            problems.append(("--pacing", f"expected realtime|fast, got {self.pacing!r}"))
        if self.sync not in (None, "lockstep", "free"):
            problems.append(("--sync", f"expected lockstep|free, got {self.sync!r}"))
        if self.sync == "free" and self.pacing == "fast":
            problems.append(("--sync", "free sync needs --pacing realtime (a free-running bench "
                                       "keeps wall-clock time)"))
        if self.spawn_vps and self.bus.startswith("virtual"):
            problems.append(("--spawn-vps", "a virtual bus links one process only; use auto, "
                                            "remote:... or socketcan:..."))
        problems += self._supervision_problems()
        if not 0.0 < self.lockstep_timeout <= 60.0:
            problems.append(("--lockstep-timeout", f"expected (0, 60] s, got "
                                                   f"{self.lockstep_timeout}"))
        if not 0.0 < self.start_timeout <= 600.0:
            problems.append(("start_timeout", f"expected (0, 600] s, got {self.start_timeout}"))
        for name, spec in (("--inject", self.inject), ("--inject-vps", self.inject_bench)):
            if spec:

                try:
                    FaultInjector.from_spec(spec, seed=self.seed)
                except ValueError as err:
                    problems.append((name, str(err)))
        if self.inject_bench and not self.spawn_vps:
            problems.append(("--inject-vps", "needs --spawn-vps (pass --inject to your own "
                                             "vps-emulator instead)"))
        problems += _output_problems(self)
        if self.auth is not None:

            try:
                load_key(self.auth)
            except AuthKeyError as err:
                problems.append(("--auth", str(err).removeprefix("--auth: ")))
        if problems:
            message = "; ".join(f"{f}: {m}" for f, m in problems)
            err = ConfigError(message)
            err.field = problems[0][0]
            raise err

    def _supervision_problems(self) -> list[tuple[str, str]]:
        problems = []
        if self.max_feedback_loss is not None and not 1 <= self.max_feedback_loss <= 1000:
            problems.append(("--max-feedback-loss", f"expected [1, 1000] periods, got "
                                                    f"{self.max_feedback_loss}"))
        if not 1.0 <= self.feedback_timeout_ms <= 10_000.0:
            problems.append(("--feedback-timeout-ms", f"expected [1, 10000] ms, got "
                                                      f"{self.feedback_timeout_ms}"))
        if self.watchdog_periods is not None and not 1 <= self.watchdog_periods <= 255:
            problems.append(("--watchdog-periods", f"expected [1, 255] periods, got "
                                                   f"{self.watchdog_periods}"))
        top_ms = 255e3 / self.rate_hz
        if not 0.0 < self.watchdog_ms <= max(top_ms, WATCHDOG_MS):
            problems.append(("--watchdog-ms", f"expected (0, {top_ms:g}] ms (255 periods at "
                                              f"{self.rate_hz:g} Hz), got {self.watchdog_ms}"))
        if self.compensate not in COMPENSATION_ORDERS:
            problems.append(("--compensate", f"expected none|linear|quadratic, got "
                                             f"{self.compensate!r}"))
        if not 0 <= self.feedback_delay_periods <= 100:
            problems.append(("feedback_delay_periods", f"expected [0, 100] exchanges, got "
                                                       f"{self.feedback_delay_periods}"))
        return problems


def _output_problems(cfg: HostConfig) -> list[tuple[str, str]]:
    """Output paths and formats (hil.host.recording.outputs): checked, nothing created."""

    problems = output_path_problems({"--out": cfg.out, "--rerun": cfg.rerun_file,
                                     "--log-frames": cfg.log_frames}, overwrite=cfg.overwrite)
    if cfg.out is not None:
        try:
            recorder_for(cfg.out)
        except ValueError as err:
            problems.append(("--out", str(err)))
    if cfg.log_frames is not None and check_frame_log_suffix(cfg.log_frames):
        problems.append(("--log-frames", check_frame_log_suffix(cfg.log_frames)))
    return problems


def rate_range_hz(host_step: float) -> tuple[float, float]:
    """Exchange rates [Hz] the contract can carry (HostControl ``period_us``, 16 bit, its DBC
    range) and the host step can divide (a period of at least one step)."""
    period_us = load_contract().control.layouts["period_us"]
    return 1e6 / period_us.maximum, min(1e6 / period_us.minimum, 1.0 / host_step)


@dataclass
class HostResult:
    """What a host run produced (the `hil-host --json` object is :meth:`summary`)."""

    steps: int
    complete: bool
    reason: str
    delays: dict[str, Any]
    frames_sent: int
    frames_received: int
    frames_rejected: int
    #: frames that never arrived: E2E counter gaps seen by either node (the bench reports its
    #: count in BenchStatus every 10 periods, so losses after its last status are not in it)
    frames_lost: int
    sched: str
    sync: str
    pacing: str
    brakes: str
    counters: dict[str, int]
    signals: dict[str, np.ndarray]
    #: ``frames_lost`` by direction: ``host_to_bench`` (the bench's count), ``bench_to_host``
    frames_lost_by_direction: dict[str, int] = field(default_factory=dict)
    #: commands the bench never echoed: lost, or (free sync) overtaken by a newer command before
    #: the bench's tick, as after a stall; the last command of the run excluded
    commands_unanswered: int = 0
    detection_periods: int = 0
    #: at a feedback-timeout stop: the oldest unanswered command's wait the rule measured (the
    #: host's own stalls excused) [ms], and the stall time it excused [ms]; 0 otherwise
    detection_ms: float = 0.0
    stall_excused_ms: float = 0.0
    bench_state: str = ""
    #: last exchange whose command got a valid feedback (-1: none)
    last_answered: int = -1
    #: exchange at which the loop stopped (n when complete)
    stop_exchange: int = 0
    #: the feedback stream as the host saw it: received (after host-side injection), accepted,
    #: rejected (by E2E verdict), plus injected faults
    feedback: dict[str, int] = field(default_factory=dict)
    faults: dict[str, Any] = field(default_factory=dict)
    #: the supervision limits in force (feedback timeout, bench watchdog, compensation)
    supervision: dict[str, Any] = field(default_factory=dict)
    #: mean cost per exchange of each host substructure [us] (HybridModel.substructure_us)
    substructure_us: dict[str, float] = field(default_factory=dict)
    #: what made the run (hil.host.recording.metadata), the same as in every recording
    metadata: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        d = self.delays
        return {
            "steps": self.steps,
            "complete": self.complete,
            **({"reason": self.reason} if self.reason else {}),
            "brakes": self.brakes,
            "sync": self.sync,
            "pacing": self.pacing,
            "sched": self.sched,
            "deadline_misses": d["deadline_misses"],
            "frames_sent": self.frames_sent,
            "frames_received": self.frames_received,
            "frames_lost": self.frames_lost,
            "frames_lost_by_direction": self.frames_lost_by_direction,
            "commands_unanswered": self.commands_unanswered,
            "frames_rejected": self.frames_rejected,
            "frames_late": d["late"],
            "rtt_us": d["rtt_us"],
            "feedback_age_periods": d["feedback_age_periods"],
            "compute_us": d["compute_us"],
            "lateness_us": d["lateness_us"],
            "counters": self.counters,
            "substructure_us": self.substructure_us,
            "bench_state": self.bench_state,
            "detection_periods": self.detection_periods,
            "detection_ms": self.detection_ms,
            "stall_excused_ms": self.stall_excused_ms,
            "last_answered_exchange": self.last_answered,
            "stop_exchange": self.stop_exchange,
            "feedback": self.feedback,
            "checks": d["checks"],
            "supervision": self.supervision,
            **({"faults": self.faults} if self.faults else {}),
            "metadata": self.metadata,
        }


class Host:
    """The numerical side of the hybrid model behind a CAN bus (a context manager).

    ``Host(config, slots)`` opens the bus (and the loopback transport, and the emulator child
    with ``spawn_vps``), ``run()`` does the handshake and the exchange loop, ``close()`` stops the
    bench and releases everything, whatever happened.
    """

    def __init__(self, config: HostConfig, slots: tuple[tuple[str, Any], tuple[str, Any]],
                 *, bus: can.BusABC | None = None, injector: Any = None,
                 notify: Callable[[str], None] | None = None) -> None:
        from models.hybrid import SIGNALS, HybridModel  # noqa: PLC0415  numba kernels: 1.3 s start-up, only a model run needs them

        config.validate()
        self.config = config
        self._init_contract()
        self._init_session(config)
        #: where start-up messages go ("waiting for the bench on ..."); the CLI prints them
        self.notify: Callable[[str], None] = notify or logger.info
        self._heartbeat = 0
        self.foreign_host_frames = 0
        self._lockstep_timeout = max(config.lockstep_timeout, 3 * config.period_s)
        self._compensating = config.compensate != "none"
        self._predictor = FeedbackPredictor(COMPENSATION_ORDERS[config.compensate])
        self._delay_line = DelayLine(config.feedback_delay_periods)
        if injector is None and config.inject:

            injector = FaultInjector.from_spec(config.inject, seed=config.seed)
        self.injector = injector
        self.n = round(config.duration * config.rate_hz)
        self.period_ns = round(1e9 / config.rate_hz)
        self.model = HybridModel(config.prototype, brakes_front=slots[0], brakes_rear=slots[1],
                                 exchange_period=config.period_s, host_step=config.host_step,
                                 scenario=config.scenario)
        # Compile the per-exchange path now, not in the first tick (then back to t = 0).
        self.model.host_command(0.0)
        self.model.advance_host(0.0, 0.0, 0)
        self.model.reset()
        self.signals = SIGNALS
        self.record = np.full((self.n + 1, len(SIGNALS)), np.nan)
        self.stats = DelayStats(self.n, self.period_ns, seq_modulus=self._seq_mod)
        #: when each command's wait for its reply began [perf_counter_ns]: its send, moved on by
        #: any stall of the host itself since (see Host._excuse_own_stall)
        self._wait_from_ns = np.full(self.n, 0, dtype=np.int64)  # np.full: pages touched now
        self._init_counters()
        self._closed = False
        self._child: subprocess.Popen[bytes] | None = None
        self._own_bus = bus is None
        self._frame_log: can.Listener | None = None
        #: frames to log, appended by the loop and written by the output thread
        self._frame_queue: collections.deque[can.Message] = collections.deque()
        self._writer: BackgroundLoop | None = None
        self._published = 0
        self._flushed = 0
        self.recorder = None
        self.streamer = None
        #: when the loop will not need the GIL: the recorders' threads write then (realtime only)
        self.quiet = QuietWindow() if config.pacing == "realtime" else None
        self.metadata: dict[str, Any] = {}
        try:
            self.bus_spec = "<given>" if bus is not None else self._resolve_spec()
            self.bus = bus if bus is not None else self._open_bus()
            if config.spawn_vps:
                self._spawn_emulator()
            self._open_outputs()
        except BaseException:
            self.close()
            raise

    def _init_contract(self) -> None:
        self.contract = load_contract()
        self._seq_mod = 1 << self.contract.command.layouts["seq"].length
        self._fb_id = self.contract.feedback.frame_id
        self._cmd_id = self.contract.command.frame_id
        #: frames only a host sends: received, they come from another host on this bus
        self._host_ids = frozenset(self.contract[name].frame_id
                                   for name in self.contract.frames_of("Host"))

    def _init_counters(self) -> None:
        self.frames_sent = 0
        self.frames_received = 0
        #: feedback frames received (after host-side injection), accepted, rejected
        self.fb_received = 0
        self.fb_accepted = 0
        self.fb_rejected = 0
        #: feedback frames that arrived corrupted and were then dropped/corrupted by our injector
        self.fb_refaulted = 0
        self.bench_state = State.INIT
        self.bench_reason = Reason.NONE
        #: when the bench was last seen leaving RUNNING [perf_counter_ns]
        self._left_running_ns = 0
        #: host frames the bench found missing (counter gaps; unwrapped from its BenchStatus)
        self.bench_reported_lost = 0
        self._bench_lost_raw = 0

    def _resolve_spec(self) -> str:
        """The concrete bus: ``auto`` is the shared group, or a port of the pair's own with
        ``spawn_vps`` (a spawned pair must meet nobody else); other specs as given."""
        from hil.link.bus import auto_spec, parse_bus_spec, private_spec  # noqa: PLC0415  python-can interface set-up: 1.1 s

        try:
            parsed = parse_bus_spec(self.config.bus)
            if parsed.interface == "auto":
                parsed = private_spec() if self.config.spawn_vps else auto_spec()
        except Exception as err:
            raise ConfigError(f"cannot open bus {self.config.bus!r}: {err}",
                              field="--bus") from err
        return str(parsed)

    def _open_bus(self) -> can.BusABC:
        from hil.link.bus import open_bus  # noqa: PLC0415  python-can interface set-up: 1.1 s

        try:
            # the bus client's reader threads inherit RT priority (hil.link.clock)
            with realtime_io() if self.config.pacing == "realtime" else nullcontext():
                return open_bus(self.bus_spec)
        except Exception as err:  # python-can's message names the cause; keep it
            raise ConfigError(f"cannot open bus {self.config.bus!r}: {err}",
                              field="--bus") from err

    def _init_session(self, config: HostConfig) -> None:
        """This run's session (random identifier), its senders, receiver, MAC and plausibility."""
        contract = self.contract
        self.rx = contract.host_receiver()
        self._tx_cmd = contract.command.sender_state()
        self._tx_ctl = contract.control.sender_state()
        self._tx_status = contract.host_status.sender_state()
        self._tx_offer = contract.session_offer.sender_state()
        auth = None
        if config.auth is not None:

            auth = Authenticator(load_key(config.auth), contract)
        self.link = SessionLink(self.rx, (self._tx_cmd, self._tx_ctl, self._tx_status), auth)
        self.link.set_session(new_session_id(contract.frames.values()))
        self._fb_crc = contract.feedback.crc_start(self.link.session)
        self._plausible = Plausibility(contract.feedback, config.period_s)
        #: feedback/status frames found sent by a second bench, and implausible feedback
        self.second_bench_frames = 0
        self.fb_implausible = 0
        #: host frames of another session (harmless to this run: the bench ignores them)
        self.other_session_frames = 0
        self._offered = False
        #: a bench outside any session announced itself (its power-on BenchStatus): offer now
        self._bench_announced = False

    # -- lifecycle --------------------------------------------------------------------------
    def _spawn_emulator(self) -> None:
        mode = "lockstep" if self.config.sync_mode == "lockstep" else "free"
        cmd = [sys.executable, "-m", "vps_emulator", "--bus", self.bus_spec, "--mode", mode,
               "--exit-on-stop", "--idle-timeout", "30",
               "--lockstep-timeout", str(self.config.lockstep_timeout)]
        if self.config.pacing == "fast":
            cmd += ["--pacing", "fast"]
        if self.config.inject_bench:
            cmd += ["--inject", self.config.inject_bench, "--seed", str(self.config.seed)]
        if self.config.auth is not None:
            cmd += ["--auth", str(self.config.auth)]
        self._child = subprocess.Popen(cmd, stdin=subprocess.DEVNULL)
        logger.info("spawned vps-emulator pid %d on %s", self._child.pid, self.bus_spec)

    @property
    def _gate(self) -> Any:
        """What the recorders call before each GIL-holding write (None: write at once)."""
        return self.quiet.wait if self.quiet is not None else None

    def _open_outputs(self) -> None:

        cfg = self.config
        self.metadata = run_metadata(
            source="hil-host", brakes=cfg.brakes, seed=cfg.seed, prototype=cfg.prototype_label,
            duration_s=cfg.duration, exchange_period_s=cfg.period_s, bus=self.bus_spec,
            rom_artifacts=cfg.rom_artifacts, host_step_s=cfg.host_step, sync=cfg.sync_mode,
            pacing=cfg.pacing, rerun_decimate=cfg.rerun_decimate)
        if cfg.out is not None:

            self.recorder = open_recorder(
                cfg.out, {s: SIGNAL_UNITS[s] for s in self.signals},
                {**self.metadata, "prototype": cfg.prototype.to_json()},
                descriptions=SIGNAL_DESCRIPTIONS, gate=self._gate)
            self.recorder.add_group("delays", {"t": "s", **DELAY_UNITS}, DELAY_DESCRIPTIONS)
        if cfg.rerun_file is not None or cfg.rerun_connect is not None:
            from hil.host.recording.rerun import RerunStreamer, Source  # noqa: PLC0415  optional dependency rerun (0.5 s import)

            t = np.arange(self.n + 1) * cfg.period_s
            self.streamer = RerunStreamer(
                t, [Source(self.record, self.signals), Source(self.stats.series,
                                                              list(DELAY_UNITS))],
                path=cfg.rerun_file, connect_url=cfg.rerun_connect,
                decimate=cfg.rerun_decimate, metadata=self.metadata, gate=self._gate)
        if cfg.log_frames is not None:

            self._frame_log = FrameLog(cfg.log_frames)
        if self.recorder is not None or self._frame_log is not None:
            self._writer = _output_writer(self)

    def close(self, *, complete: bool = False, reason: str = "",
              delays: dict[str, Any] | None = None) -> None:
        """Stop the bench, flush and mark every output, release bus, child and transport."""
        if self._closed:
            return
        self._closed = True
        bus = getattr(self, "bus", None)
        self._stop_bench()
        rows = getattr(self, "_rows_done", 0)
        errors: list[BaseException] = []
        if self._writer is not None:
            try:
                self._writer.close()
            except Exception as err:
                errors.append(err)
        if self.recorder is not None:
            try:
                self._flush_hdf5(rows)
                self.recorder.set_attrs(delays=delays or self.stats.summary(),
                                        frames_sent=self.frames_sent,
                                        frames_received=self.frames_received)
            except Exception as err:
                errors.append(err)
            try:  # after a write error: rewrites the rows kept, marked incomplete
                self.recorder.close(complete=complete and not errors, reason=reason)
            except Exception as err:
                errors.append(err)
        if self.streamer is not None:
            self.streamer.publish(rows)
            try:
                self.streamer.close(complete=complete, reason=reason)
            except Exception as err:
                errors.append(err)
        if self._frame_log is not None:
            for finish in (self._drain_frames, self._frame_log.stop):  # stop() even after an error
                try:
                    finish()
                except Exception as err:
                    errors.append(err)
        if self._child is not None:
            try:
                self._child.wait(timeout=5.0)
            except subprocess.TimeoutExpired:
                self._child.terminate()
                try:
                    self._child.wait(timeout=2.0)
                except subprocess.TimeoutExpired:
                    self._child.kill()
                    self._child.wait()
        if bus is not None and self._own_bus:
            bus.shutdown()
        if errors:
            raise errors[0]

    def _stop_bench(self) -> None:
        """STOP to the bench, once: as soon as the loop ends, before any summary is computed
        (over a long run those take tens of ms, periods the bench would run on unheard)."""
        if getattr(self, "_stop_sent", False) or getattr(self, "bus", None) is None:
            return
        self._stop_sent = True
        try:
            self._send_control(Request.STOP)
        except Exception as err:  # the bus may be what failed
            logger.debug("STOP not sent: %s", err)

    def __enter__(self) -> Host:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close(complete=False, reason=f"{type(exc).__name__}: {exc}" if exc else "")

    # -- frames -----------------------------------------------------------------------------
    def _send(self, frame_id: int, data: bytes, t_sim: float) -> None:
        msg = self.link.message(frame_id, data, timestamp=time.time(),
                                is_rx=False)  # logged as Tx
        try:
            if self.injector is not None:
                for m in self.injector.outgoing(msg, t_sim):
                    self.bus.send(m)
            else:
                self.bus.send(msg)
        except Exception as err:  # python-can, socket or websocket error: the bus is gone
            raise BusLostError(f"bus {self.bus_spec}: send failed: "
                               f"{type(err).__name__}: {err}") from err
        self.frames_sent += 1
        self._log_frame(msg)

    def _send_control(self, request: Request) -> None:
        cfg = self.config
        if request == Request.CONFIGURE:  # the session offer goes first, with every CONFIGURE
            self._offered = True
            offer = self._tx_offer.pack(self.link.session, offer_stamp())
            self._send(self.contract.session_offer.frame_id, offer, 0.0)
        data = self._tx_ctl.pack(int(request), cfg.prototype.J, round(cfg.period_s * 1e6),
                                 cfg.bench_watchdog_periods, self.contract.version)
        self._send(self.contract.control.frame_id, data, 0.0)

    def _send_status(self, k: int) -> None:
        """HostStatus (0x710): the host's heartbeat, as the DBC promises every 10 exchanges."""
        stats = self.stats
        self._heartbeat = (self._heartbeat + 1) & 0xFFFF
        data = self._tx_status.pack(int(State.RUNNING), int(Reason.NONE), self._heartbeat,
                                    self.fb_rejected & 0xFF, stats.deadline_misses & 0xFF,
                                    self.rx.lost & 0xFF)
        self._send(self.contract.host_status.frame_id, data, k * self.config.period_s)

    def _receive(self, timeout: float, k_now: int) -> Intake:
        """Receive and check one frame within ``timeout`` (the feedback intake, in one place).

        Returns :data:`NOTHING` when no frame arrived, an :class:`Intake` with ``j >= -1`` for an
        accepted feedback answering command ``j``, and :data:`OTHER` for any other frame.
        """
        try:
            msg = self.bus.recv(timeout)
        except Exception as err:  # python-can, socket or websocket error: the bus is gone
            raise BusLostError(f"bus {self.bus_spec}: receive failed: "
                               f"{type(err).__name__}: {err}") from err
        if msg is None:
            return NOTHING
        if self.injector is not None:
            msg = self._inject_incoming(msg, k_now)
            if msg is None:
                return OTHER
        now = time.perf_counter_ns()
        self.frames_received += 1
        self._log_frame(msg)
        if msg.arbitration_id in self._host_ids:  # our own never come back (hil.link.bus)
            if self._in_our_session(msg):
                self.foreign_host_frames += 1  # a node that sends host frames in this session
            else:
                self.other_session_frames += 1  # an old log replayed, or another host's run
            return OTHER
        check, codec, values = self.link.check(msg.arbitration_id, bytes(msg.data))
        if check in (Check.BAD_CRC, Check.WRONG_SESSION) and self.bench_state == State.INIT \
                and self._announces_power_on(msg):
            self._bench_announced = True  # not an invalid frame: a bench that just started
            return OTHER
        if check == Check.SECOND_SENDER:
            self.second_bench_frames += 1
        elif codec is self.contract.feedback and check <= Check.SKIPPED_COUNTER and \
                self._plausible.check(values)[0] == Check.IMPLAUSIBLE:
            check = Check.IMPLAUSIBLE
            self.fb_implausible += 1
            self.rx.revert(self._fb_id)
        self.stats.on_check(check)
        is_feedback = msg.arbitration_id == self._fb_id
        self.fb_received += is_feedback
        if check > Check.SKIPPED_COUNTER:
            self.fb_rejected += is_feedback
            return OTHER
        if codec is self.contract.feedback:
            return self._accept_feedback(values, now, k_now)
        if codec is self.contract.bench_status:
            state = State(int(values[0]))
            if state != State.RUNNING and self.bench_state == State.RUNNING:
                self._left_running_ns = now
            self.bench_state = state
            self.bench_reason = Reason(int(values[1]))
            raw = int(values[5])  # the bench's lost count, modulo 256, every 10 periods
            self.bench_reported_lost += (raw - self._bench_lost_raw) & 0xFF
            self._bench_lost_raw = raw
        return OTHER

    def _announces_power_on(self, msg: can.Message) -> bool:
        """A BenchStatus of no session (plain mode) before the bench answered: a bench that
        started after our offer. Later, such a frame is a forgery and counted as rejected."""
        codec = self.contract.bench_status
        if msg.arbitration_id != codec.frame_id or self.link.auth is not None:
            return False
        return codec.decode(bytes(msg.data), codec.crc_start(NO_SESSION))[0] < Check.BAD_CRC

    def _in_our_session(self, msg: can.Message) -> bool:
        """True if a host frame from another node passes this run's session checks (CRC under
        our session, and the MAC in authenticated mode): someone commands *our* bench."""
        if not self._offered:
            # before our offer (the busy-bus check) any host frame counts, authenticated or not:
            # another host's run under another session's MACs is still another host, and a bench
            # in authenticated mode cannot answer our offer with a refusal we could verify
            return True
        codec = self.contract.by_id[msg.arbitration_id]
        data = bytes(msg.data)
        if self.link.auth is not None:
            verdict, pdu = self.link.auth.verify(msg.arbitration_id, data)
            if verdict != Check.OK or pdu is None:
                return False
            data = pdu
        return codec.decode(data, codec.crc_start(self.link.session))[0] < Check.BAD_CRC

    def _accept_feedback(self, values: tuple[Any, ...], now: int, k_now: int) -> Intake:
        self.fb_accepted += 1
        seq, w_en, tau_vd = values
        j = self.stats.on_feedback(int(seq), now, k_now)
        if j == -1 and int(seq) == self._seq_mod - 1 and k_now == 0:
            return Intake(True, -1, w_en, tau_vd)  # the bench's outputs at t_0
        return Intake(True, j, w_en, tau_vd) if j >= 0 else OTHER

    def _inject_incoming(self, msg: can.Message, k_now: int) -> can.Message | None:
        orig = msg
        msg = self.injector.incoming(msg, k_now * self.config.period_s)
        if msg is not orig and orig.arbitration_id == self._fb_id and \
                self.contract.feedback.decode(bytes(orig.data)[:8], self._fb_crc)[0] \
                == Check.BAD_CRC:
            # dropped or corrupted again here after the bench's injector corrupted it:
            # keeps the soak's stream accounting exact (only decoded on a fault event)
            self.fb_refaulted += 1
        return msg

    def _log_frame(self, msg: can.Message) -> None:
        """The one place frames reach the frame log (written by the output thread)."""
        if self._frame_log is not None:
            self._frame_queue.append(msg)

    # -- handshake ----------------------------------------------------------------------------
    def _refuse_busy_bus(self) -> None:
        """Listen briefly; another host's commands on this bus refuse the run (nothing sent)."""
        deadline = time.monotonic() + BUSY_LISTEN_S
        while time.monotonic() < deadline:
            self._receive(0.02, 0)
        if self.foreign_host_frames:
            raise ConfigError(f"bus {self.bus_spec} is in use by another host "
                              f"({self.foreign_host_frames} HostCommand/HostControl frames "
                              f"from another node in {BUSY_LISTEN_S:g} s); stop it or choose "
                              f"another --bus", field="--bus")

    def _await_state(self, request: Request, wanted: State, timeout: float) -> Intake:
        start = time.monotonic()
        next_send = 0.0
        initial = NOTHING
        waiting_said = False
        while time.monotonic() - start < timeout:
            if time.monotonic() >= next_send:
                self._send_control(request)
                next_send = time.monotonic() + 0.2
            got = self._receive(0.05, 0)
            if self._bench_announced:  # it missed our offer: repeat it now, not in 0.2 s
                self._bench_announced = False
                next_send = 0.0
            if got.j == -1:
                initial = got
            if self.bench_reason == Reason.SESSION_INVALID:
                raise BenchLostError(self._refusal(), k=0)
            if self.bench_state == State.FAULT:
                second = (f"a second bench is on bus {self.bus_spec}: "
                          if self.bench_reason == Reason.SECOND_NODE or self.second_bench_frames
                          else "")
                raise BenchLostError(f"{second}bench reports fault "
                                     f"({self.bench_reason.name.lower()}) during "
                                     f"{request.name.lower()}", k=0)
            if self.bench_state == wanted and (wanted != State.RUNNING or initial.arrived):
                return initial
            if self._child is not None and self._child.poll() is not None:
                raise BenchLostError(f"vps-emulator exited with code {self._child.returncode} "
                                     f"before {wanted.name.lower()}", k=0)
            if not waiting_said and time.monotonic() - start > 1.0:
                self.notify(f"waiting for the bench on {self.bus_spec} ...")
                waiting_said = True
        raise HilTimeoutError(f"bench did not reach {wanted.name.lower()} within {timeout:g} s "
                              f"on {self.bus_spec} (is vps-emulator running on that bus?)")

    def _refusal(self) -> str:
        """Why the bench refused this run's session offer (its answer names its state)."""
        if self.bench_state == State.RUNNING:
            why = "it is running another host's session (stop that host, or use another --bus)"
        else:
            why = (f"the offer was stale to it (bench in {self.bench_state.name.lower()}; host "
                   f"and bench clocks more than 30 s apart?)")
        return f"bench refused the session on {self.bus_spec}: {why}"

    def _handshake(self) -> Intake:
        """Configure and start the bench; returns its outputs at t_0 (the first feedback)."""
        cfg = self.config
        self._refuse_busy_bus()
        self._await_state(Request.CONFIGURE, State.READY, cfg.start_timeout)
        return self._await_state(Request.START, State.RUNNING, cfg.start_timeout)

    # -- the loop -----------------------------------------------------------------------------
    def run(self) -> HostResult:
        """Handshake, then the exchange loop; never leaves the bench running on return."""
        self._rows_done = 0
        initial = self._handshake()
        loop = _LoopState(w_en=initial.w_en, tau_vd=initial.tau_vd)
        self._predictor.push(-1, initial.w_en, initial.tau_vd)
        clock = RealtimeClock(self.period_ns, pacing=self.config.pacing,
                              realtime=self.config.pacing == "realtime")
        bar = _progress(self.n, self.config.progress)
        # Other threads (Rerun logger, an in-process bench) may hold the GIL; the default 5 ms
        # switch interval would let them delay a tick by that much.
        switch_interval = sys.getswitchinterval()
        sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
        # Everything allocated so far (torch, numba, rerun, ...) moves out of the collector's
        # reach: a full collection over it would stall a tick by tens of milliseconds.
        gc.collect()
        gc.freeze()
        if self.streamer is not None:  # the wall_time timeline of the Rerun recording
            self.streamer.wall_start_s = time.time()
        try:
            with clock:
                self._exchanges(loop, clock, bar)
        except NumericalFault as err:
            loop.reason = f"NumericalFault: {err}"
        except BusLostError as err:
            loop.reason = f"{err} at exchange {loop.k}: bus lost"
            loop.detection = loop.k - 1 - loop.answered  # as last_answered reports it
        finally:
            self._stop_bench()
            if self.quiet is not None:
                self.quiet.release()
            sys.setswitchinterval(switch_interval)
            gc.unfreeze()
            if bar is not None:
                bar.close()
        return self._result(loop, clock)

    def _exchanges(self, loop: _LoopState, clock: RealtimeClock, bar: Any) -> None:
        """Exchange after exchange until the end or a stop reason (``loop.reason``)."""
        free = self.config.sync_mode == "free"
        quiet = self.quiet
        for k in range(self.n):
            loop.k = k
            if quiet is not None:  # the recorders' threads may hold the GIL until the tick
                quiet.quiet_until(clock.due_ns - clock.spin_ns)
            if free:
                self._intake_until_tick(loop, clock, k)
            clock.wait()
            if quiet is not None:
                quiet.busy()
            t_start = time.perf_counter_ns()
            self._excuse_own_stall(loop, k, t_start)
            self._drain(loop, k)
            loop.reason = self._supervise(loop, k, clock.lateness_ns)
            if loop.reason:
                return
            wait_ns = self._step(loop, k)
            if loop.reason:
                return
            self._bookkeeping(loop, k, clock.lateness_ns,
                              time.perf_counter_ns() - t_start - wait_ns)
            if bar is not None and k % 500 == 0:
                bar.update(k - bar.n)
        loop.k = self.n

    def _take(self, loop: _LoopState, got: Intake) -> None:
        """Newest valid feedback wins (through the emulated delay line, if any)."""
        if got.j > loop.answered:
            loop.answered = got.j
            self._delay_line.put(got.j, got.w_en, got.tau_vd)

    def _release(self, loop: _LoopState, k: int) -> None:
        """The feedback usable at exchange k: the newest the delay line lets through."""
        released = self._delay_line.release(k)
        if released is not None and released[0] > loop.fb_j:
            loop.fb_j, w_en, tau_vd = released
            self._predictor.push(loop.fb_j, w_en, tau_vd)
            loop.w_en, loop.tau_vd = w_en, tau_vd

    def _intake_until_tick(self, loop: _LoopState, clock: RealtimeClock, k: int) -> None:
        """Free sync: wait for the tick on the bus, not in sleep, so feedback is read (and its
        arrival timed) the moment it lands; the clock spins the rest."""
        while True:
            remaining = clock.due_ns - clock.spin_ns - time.perf_counter_ns()
            if remaining <= 0:
                return
            self._take(loop, self._receive(remaining * 1e-9, k))

    def _drain(self, loop: _LoopState, k: int) -> None:
        """Everything queued is checked and counted; the newest valid feedback wins."""
        while True:
            got = self._receive(0.0, k)
            if not got.arrived:
                break
            self._take(loop, got)
        self._release(loop, k)

    def _excuse_own_stall(self, loop: _LoopState, k: int, now_ns: int) -> None:
        """A wake-up more than two periods after the last: the host did not run meanwhile, and in
        a stall of the whole machine neither did the bench, so that time (less the one period
        that is the host's own) is not the bench's silence (the bench's watchdog does the same:
        vps_emulator.watchdog)."""
        gap = now_ns - loop.woke_ns if loop.woke_ns else 0
        loop.woke_ns = now_ns
        if gap > 2 * self.period_ns:
            self._wait_from_ns[loop.answered + 1:k] += gap - self.period_ns

    def _supervise(self, loop: _LoopState, k: int, lateness_ns: int) -> str:
        """A stop reason, or "" to go on: other nodes, the bench's own state, then the feedback
        timeout."""
        problem = self._other_nodes(k) or self._bench_left_running(k)
        if problem:
            loop.detection = k - 1 - loop.answered
            return problem
        if k % OUTPUT_CHECK_EVERY == 0:
            problem = self._check_outputs()
            if problem:
                return problem
        # measured at this exchange's wake-up, which _excuse_own_stall saw: a stall after it
        # (in the drain) is excused at the next exchange instead of counting here unexcused, so
        # the wait measured grows by at most two periods per exchange
        overdue = feedback_overdue_ns(self._wait_from_ns, loop.answered, k, loop.woke_ns)
        if overdue <= self.config.feedback_timeout_ns:
            return ""
        loop.detection = k - 1 - loop.answered
        left = self._bench_left_running(k, final=True)  # what the bench said it did, if it did
        if left:
            return left
        loop.overdue_ns = overdue
        oldest = loop.answered + 1
        loop.excused_ns = int(self._wait_from_ns[oldest] - self.stats.send_ns[oldest])
        return (f"no valid feedback for {overdue / 1e6:.1f} ms ({loop.detection} periods) at "
                f"exchange {k} (t = {k * self.config.period_s:.3f} s): bench lost")

    def _other_nodes(self, k: int) -> str:
        """A second bench answering, or another host sending, on this bus (issue 14)."""
        if self.second_bench_frames:
            ids = ", ".join(f"0x{i:03X}" for i in sorted(self.rx.second_sender))
            return (f"a second bench is on bus {self.bus_spec}: {self.second_bench_frames} "
                    f"frames of conflicting counter streams ({ids}) at exchange {k}")
        if self.foreign_host_frames:
            return (f"another node sends host frames in this run's session on bus "
                    f"{self.bus_spec}: {self.foreign_host_frames} frames at exchange {k}")
        return ""

    def _bench_out_of_running(self) -> bool:
        """The bench reports a state other than RUNNING, and it is believed: a safe stop or a
        fault at once, READY/INIT after LEFT_RUNNING_CONFIRM_NS."""
        state = self.bench_state
        return state != State.RUNNING and (
            state in (State.SAFE_STOP, State.FAULT)
            or time.perf_counter_ns() - self._left_running_ns >= LEFT_RUNNING_CONFIRM_NS)

    def _bench_left_running(self, k: int, *, final: bool = False) -> str:
        """The bench reports a state other than RUNNING: say which and why, not 'bench lost'.
        ``final``: the run ends anyway (no reply, no feedback): report it unconfirmed too."""
        if self.bench_state == State.RUNNING:  # every exchange: nothing to format
            return ""
        if not (final or self._bench_out_of_running()):
            return ""
        state, reason = self.bench_state.name.lower(), self.bench_reason.name.lower()
        if self.bench_state in (State.SAFE_STOP, State.FAULT):
            if self.bench_reason == Reason.SECOND_NODE:
                return (f"bench entered {state} (second_node: a second bench is on bus "
                        f"{self.bus_spec}) at exchange {k}")
            return f"bench entered {state} ({reason}) at exchange {k}"
        return (f"bench left running at exchange {k}: it reports {state} ({reason}); this "
                f"host sent no stop (a STOP/CONFIGURE/RESET from another node?)")

    def _check_outputs(self) -> str:
        """The one place the loop looks at its writers' health (an ``error`` attribute)."""
        for option, writer in (("--out", self.recorder), ("--rerun", self.streamer),
                               ("--log-frames", self._frame_log)):
            error = getattr(writer, "error", None)
            if error is not None:
                return f"{option} writer failed: {error}"
        for name, thread in (("output writer", self._writer), ("rerun logger", self.streamer)):
            error = getattr(thread, "exception", None)  # a BackgroundLoop that died
            if error is not None:
                return f"{name} failed: {type(error).__name__}: {error}"
        return ""

    def _step(self, loop: _LoopState, k: int) -> int:
        """Command k out, the host substructures over [t_k, t_k+1]; returns the lockstep wait."""
        cfg = self.config
        w_en, tau_vd = self._predictor.predict(k) if self._compensating else (loop.w_en,
                                                                             loop.tau_vd)
        tau_en, w_vd, thr = self.model.host_command(w_en)
        t_send = time.perf_counter_ns()
        self._send(self._cmd_id, self._tx_cmd.pack(k % self._seq_mod, tau_en, w_vd, thr),
                   k * cfg.period_s)
        self.stats.on_send(k, t_send)
        self._wait_from_ns[k] = t_send
        if k % STATUS_EVERY == 0:
            self._send_status(k)
        wait_ns = 0
        reply = NOTHING
        if cfg.sync_mode == "lockstep":
            # Serialised on purpose: the reply's arrival is timed exactly; lockstep is for
            # validation, where determinism matters more than overlap.
            reply = self._await_reply(k, self._lockstep_timeout)
            wait_ns = time.perf_counter_ns() - t_send
            if not reply.arrived:
                # what the bench or another node did, if anything; else it is gone
                loop.reason = self._other_nodes(k) or self._bench_left_running(k, final=True) or (
                    f"bench did not answer command {k} within {self._lockstep_timeout:g} s: "
                    f"bench lost")
                loop.detection = 1
                return wait_ns
        loop.age = k - loop.fb_j
        self.record[k] = self.model.advance_host(w_en, tau_vd, k)
        if reply.arrived:
            self._take(loop, reply)
        return wait_ns

    def _bookkeeping(self, loop: _LoopState, k: int, lateness_ns: int, compute_ns: int) -> None:
        self.stats.on_exchange(k, lateness_ns=lateness_ns, compute_ns=compute_ns, age=loop.age)
        self._rows_done = k + 1
        # rows < k are final (row k - 1's round trip arrives during exchange k)
        self._published = k
        if self.streamer is not None:
            self.streamer.publish(k)

    def _result(self, loop: _LoopState, clock: RealtimeClock) -> HostResult:
        cfg = self.config
        reason = " ".join(loop.reason.split())  # one line
        complete = not reason and self._rows_done == self.n
        if complete:
            self._final_row()
        delays = self.stats.summary()  # once: the HDF5 attributes and the result share it
        try:
            self.close(complete=complete, reason=reason, delays=delays)
        except Exception as err:  # an output could not be finished: say so, keep the result
            complete = False
            failure = " ".join(f"output failed: {type(err).__name__}: {err}".split())
            if str(err) not in reason:  # not already the reason the loop stopped
                reason = "; ".join(filter(None, (reason, failure)))
        rows = self._rows_done + (1 if complete else 0)
        return HostResult(
            steps=self._rows_done, complete=complete, reason=reason, delays=delays,
            frames_sent=self.frames_sent, frames_received=self.frames_received,
            frames_rejected=int(delays["rejected"]),
            frames_lost=self.rx.lost + self.bench_reported_lost,
            frames_lost_by_direction={"host_to_bench": self.bench_reported_lost,
                                      "bench_to_host": self.rx.lost},
            commands_unanswered=int(delays["unanswered"]),
            sched=clock.sched, sync=cfg.sync_mode, pacing=cfg.pacing, brakes=cfg.brakes,
            counters=self.model.counter_dict(),
            signals={s: self.record[:rows, j].copy() for j, s in enumerate(self.signals)},
            detection_periods=int(loop.detection), detection_ms=loop.overdue_ns / 1e6,
            stall_excused_ms=loop.excused_ns / 1e6, bench_state=self.bench_state.name.lower(),
            last_answered=int(loop.answered), stop_exchange=int(loop.k),
            feedback={"received": self.fb_received, "accepted": self.fb_accepted,
                      "rejected": self.fb_rejected, "refaulted": self.fb_refaulted},
            faults=_fault_summary(self.injector),
            supervision={"feedback_timeout_ms": cfg.feedback_timeout_ns / 1e6,
                         "bench_watchdog_periods": cfg.bench_watchdog_periods,
                         "compensate": cfg.compensate},
            substructure_us=self.model.substructure_us(self.record[:self._rows_done]),
            metadata=self.metadata)

    def _await_reply(self, k: int, timeout: float) -> Intake:
        deadline = time.perf_counter() + timeout
        while True:
            remaining = deadline - time.perf_counter()
            if remaining <= 0:
                return NOTHING
            if self.bench_state != State.RUNNING:  # until it is believed (_bench_out_of_running)
                remaining = min(remaining, LEFT_RUNNING_CONFIRM_NS * 1e-9)
            got = self._receive(remaining, k + 1)
            if got.j == k:
                return got
            if self._bench_out_of_running() or self.second_bench_frames \
                    or self.foreign_host_frames:
                return NOTHING

    def _final_row(self) -> None:
        """Row n: the state at the end, like the offline run's last row."""
        from models.hybrid import SIGNALS  # noqa: PLC0415  numba kernels: 1.3 s start-up, only a model run needs them

        model = self.model
        last = self.record[self.n]
        prev = self.record[self.n - 1]
        last[:] = prev
        out = model.host_outputs()
        idx = {s: i for i, s in enumerate(SIGNALS)}
        last[idx["t"]] = model.time
        for name in ("v", "x", "w_vd", "w_rw", "w_fw"):
            last[idx[name]] = out[name]
        self._rows_done = self.n + 1

    def _drain_frames(self) -> None:
        queue = self._frame_queue
        log = self._frame_log
        gate = self._gate
        written = 0
        while queue:
            if gate is not None and written % FRAMES_PER_GATE == 0:
                gate()
            msg = queue.popleft()
            if log is not None:
                log(msg)
            written += 1

    def _flush_hdf5(self, rows: int) -> None:
        if self.recorder is None or rows <= self._flushed or self.recorder.error is not None:
            return
        self.recorder.append(self.record[self._flushed:rows])
        delay_rows = slice(self._flushed, min(rows, self.n))
        self.recorder.append_group("delays", {"t": self.record[delay_rows, 0], **{
            name: self.stats.series[delay_rows, j] for j, name in enumerate(DELAY_UNITS)}})
        self.recorder.flush()
        self._flushed = rows


def _output_writer(host: Host) -> BackgroundLoop:
    """HDF5 blocks and logged frames, written from a named thread, off the loop's ticks.

    One HDF5 append costs ~4 ms here (a resize and a write per dataset), four periods at 1 kHz:
    done in the tick it made the bench's watchdog fire. h5py holds the GIL inside each call
    (~0.2 ms): each starts only in the loop's quiet window (the recorder's ``gate``).
    """

    def step() -> None:
        host._drain_frames()
        if host.recorder is not None and host._published - host._flushed >= HDF5_BLOCK:
            host._flush_hdf5(host._published)

    return BackgroundLoop("host-outputs", step, OUTPUT_INTERVAL_S)


def _fault_summary(injector: Any) -> dict[str, Any]:
    """The injector's counts (any object with ``outgoing``/``incoming`` may be an injector)."""
    summary = getattr(injector, "summary", None)
    return summary() if callable(summary) else {}


def _progress(total: int, enabled: bool):
    if not enabled:
        return None

    return tqdm(total=total, desc="hil-host", unit="exch", unit_scale=True, file=sys.stderr,
                leave=False)
