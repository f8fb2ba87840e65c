"""The host's exchange loop: read feedback, step the numerical substructures, send the command.

One exchange k (time t_k = k T) in the loop thread::

    wait for the clock (realtime) -> drain received frames (E2E-check each; newest valid
    feedback wins) -> command_k = host outputs at t_k -> send it -> advance engine, body and
    brakes over [t_k, t_k+1] on the held feedback -> record -> (lockstep: wait for the reply)

The bench answers command k with its outputs after one period (echoing seq k), which the host
uses at exchange k+1: the Jacobi scheme of the offline simulator, so a lockstep run over the bus
reproduces `hil simulate` up to the contract's quantisation.

Nothing in the tick allocates, logs or touches a file: recorders read the preallocated arrays
behind a watermark. In real-time pacing the recording and the Rerun stream are written by a
process of their own from shared memory (:mod:`hil.host.recording.process`: no GIL shared with
the loop); the frame log, and every writer of a run without deadlines, from threads
(``host-outputs``, Rerun's), each GIL-holding library call in the loop's quiet window
(:mod:`hil.host.quiet`: from the end of an exchange to the next tick, in real-time pacing).

Fault handling (docs/faults.md): invalid frames are rejected and counted, never applied; in free
sync a missing feedback is held and aged (or extrapolated, ``compensate``), and the run ends
before integrating an exchange at which the oldest unanswered command has waited longer than
``feedback_timeout_ms`` (supervision starts with the first accepted feedback); a bus error ends it
at once (:class:`BusLostError`); a NaN in the host state ends it
(``NumericalFault``). Every way out closes the outputs marked ``complete = False`` with the reason.
"""

from __future__ import annotations

import gc
import logging
import math
import sys
import time
from collections.abc import Callable
from contextlib import nullcontext
from dataclasses import dataclass
from types import TracebackType
from typing import Any, NamedTuple

import can
import numpy as np

from hil.host.bench_process import BenchProcess
from hil.host.compensation import COMPENSATION_ORDERS, DelayLine, FeedbackPredictor
from hil.host.config import (
    FEEDBACK_TIMEOUT_MS,
    WATCHDOG_MS,
    HostConfig,
    HostConfigError,
    rate_range_hz,
)
from hil.host.delays import DelayStats
from hil.host.quiet import QuietWindow
from hil.host.recording.metadata import run_metadata
from hil.host.recording.outputs import OutputPaths, OutputSet
from hil.host.recording.process import OutputProcess, SharedRun
from hil.host.result import HostResult
from hil.link.affinity import LoopCore
from hil.link.auth import Authenticator, load_key
from hil.link.clock import RealtimeClock, realtime_io
from hil.link.container import HOST_CONTAINER_ID, ContainerReceiver
from hil.link.contract import (
    NO_SESSION,
    Check,
    Reason,
    Request,
    State,
    load_contract,
    new_session_id,
)
from hil.link.contract.codec import alive_counter
from hil.link.contract.plausibility import Plausibility
from hil.link.contract.repetition import REQUEST_REPEATS, STATE_CHANGE_REPEATS, Agreement
from hil.link.datagram import direct_sender, frame_receiver
from hil.link.errors import ConfigError, HilError, HilTimeoutError
from hil.link.faults import FaultInjectingBus, FaultInjector
from hil.link.phases import PhaseTimes
from hil.link.session import SessionLink, offer_stamp
from hil.link.steal import cpu_steal_ms, steal_since
from models.errors import NumericalFault
from models.progress import progress_bar

__all__ = [
    "FEEDBACK_TIMEOUT_MS",
    "WATCHDOG_MS",
    "BenchLostError",
    "BusLostError",
    "Host",
    "HostConfig",
    "HostConfigError",
    "HostResult",
    "feedback_overdue_ns",
    "rate_range_hz",
]

logger = logging.getLogger(__name__)

#: the host sends HostStatus every this many exchanges (DBC GenMsgCycleTime, docs/can.md)
STATUS_EVERY = 10
#: output health (recorder writer errors) is checked every this many exchanges
OUTPUT_CHECK_EVERY = 50
#: a bench reporting READY/INIT mid-run is believed after this long [ns]: a second bench's late
#: READY (answering our CONFIGURE) reads the same for a moment, until the benches, who see each
#: other's status frames at once, report second_node
LEFT_RUNNING_CONFIRM_NS = 20_000_000
#: how long the host listens for another host's frames before it configures the bench [s]
BUSY_LISTEN_S = 0.1
#: genuine bench frames in alive-counter sequence refused for their mode (authenticated or not,
#: another key) that name a mode mismatch during the handshake (the bench answers a refused offer
#: with its status, every 0.2 s: named after ~1.2 s). Random frames pass the 8-bit CRC 2 times in
#: 256 with random counters: a run of 6 of n such frames takes ~n * 16**-5, 1e-5 for the ~16 of
#: 2000 random frames on one ID
MODE_EVIDENCE = 6
#: GIL hand-over interval while the loop runs [s] (Python's default is 5 ms)
GIL_SWITCH_INTERVAL_S = 1e-4
#: the phases of one exchange, in the order they run (:class:`~hil.link.phases.PhaseTimes`):
#: received frames checked, supervision, the host's command computed, command (and status)
#: packed and sent, the lockstep reply awaited (0 in free sync), the host substructures
#: advanced over the period, the statistics and the recorders' watermarks
HOST_PHASES = ("drain", "supervise", "command", "send", "reply_wait", "model", "bookkeeping")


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
    #: the host's longest stall of its own (a wake-up gap over two periods) since the bench last
    #: answered [ns], and the exchange that woke from it
    stall_ns: int = 0
    stall_k: int = -1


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


class Host:
    """The numerical side of the hybrid model behind a CAN bus (a context manager).

    ``Host(config, slots)`` opens the bus (and, with ``spawn_vps``, the emulator child, a
    :class:`~hil.host.bench_process.BenchProcess`) and the outputs (an
    :class:`~hil.host.recording.outputs.OutputSet`); ``run()`` does the handshake and the
    exchange loop; ``close()`` stops the bench and releases everything, whatever happened.
    """

    def __init__(self, config: HostConfig, slots: tuple[tuple[str, Any], tuple[str, Any]],
                 *, bus: can.BusABC | None = None, injector: Any = None,
                 notify: Callable[[str], None] | None = None) -> None:
        config.validate()
        self.config = config
        #: where start-up messages go ("waiting for the bench on ..."); the CLI prints them
        self.notify: Callable[[str], None] = notify or logger.info
        self.n = round(config.duration * config.rate_hz)
        self.period_ns = round(1e9 / config.rate_hz)
        self._init_contract()
        self._init_session(config)
        self._init_counters()
        self._init_feedback(config)
        self.injector = injector if injector is not None or not config.inject else \
            FaultInjector.from_spec(config.inject, seed=config.seed)
        self._init_model(config, slots)
        #: rows of ``record`` written by the loop (n + 1 once complete: the final row)
        self.rows_done = 0
        #: where the loop ran (hil.link.affinity.LoopCore.placement), once it ran
        self.cpu_placement = "not pinned"
        #: steal time per CPU over the exchanges [ms] (hil.link.steal)
        self.cpu_steal: dict[str, float] = {}
        self._stop_sent = False
        self._closed = False
        #: when the loop will not need the GIL: the recorders' threads write then (realtime only)
        self.quiet = QuietWindow() if config.pacing == "realtime" else None
        self._own_bus = bus is None
        self.bus_spec = "<given>" if bus is not None else self._resolve_spec()
        self.metadata = self._run_metadata()
        self.bus: can.BusABC = self._with_faults(bus if bus is not None else self._open_bus())
        self.bench: BenchProcess | None = None
        try:
            if config.spawn_vps:
                self.bench = self._spawn_bench()
            self.outputs = self._open_outputs()
        except BaseException:
            self._release_bench_and_bus()
            raise
        # the loop's handles on the outputs, bound once: the one place frames reach the frame
        # log (queued for the output thread), and the watermark (the Rerun streamer's, or the
        # writer process's shared counter)
        self._log_frame: Callable[[can.Message], None] = self.outputs.log_frame
        self._progress = self.outputs.progress
        #: frames sent without a can.Message, where the bus can and no frame log wants one
        self._send_frame = direct_sender(self.bus) if config.log_frames is None else None
        #: and received without one (hil.link.datagram.frame_receiver: the frame log sees each),
        #: the frames in a container frame handed over one by one
        self._receive_frame = ContainerReceiver(frame_receiver(
            self.bus, None if config.log_frames is None else self._log_frame))
        #: an exchange's frames in one container frame (hil.link.container), on an FD bus (the
        #: fault injector's bus is not one: it faults the contract's frames one by one)
        self._contain = self.bus.protocol is can.CanProtocol.CAN_FD
        self.containers_sent = 0

    def _init_contract(self) -> None:
        self.contract = load_contract()
        self._seq_mod = 1 << self.contract.command.layouts["seq"].length
        self._fb_id = self.contract.feedback.frame_id
        self._cmd_id = self.contract.command.frame_id
        self._status_id = self.contract.host_status.frame_id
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
        #: the bench's answer to command -1 arrived (feedback before it is not the bench's)
        self._feedback_started = False
        #: the bench's state and reason are believed when two of its status frames agree
        self._status_agreement = Agreement(STATE_CHANGE_REPEATS)
        #: when the bench was last seen leaving RUNNING [perf_counter_ns]
        self._left_running_ns = 0
        #: host frames the bench found missing (counter gaps; unwrapped from its BenchStatus)
        self.bench_reported_lost = 0
        self._bench_lost_raw = 0
        #: host frames seen from another node in this run's session
        self.foreign_host_frames = 0
        self._heartbeat = 0

    def _init_feedback(self, config: HostConfig) -> None:
        """How feedback is waited for and used: lockstep timeout, emulated delay, compensation;
        the simulated time the frames see."""
        #: the exchange period [s], bound once: the loop's sim times are k * it
        self._period_s = config.period_s
        #: the simulated time the injector's timed faults see [s] (set at each send/receive)
        self._t_sim = 0.0
        self._lockstep_timeout = max(config.lockstep_timeout, 3 * config.period_s)
        self._compensating = config.compensate != "none"
        self._predictor = FeedbackPredictor(COMPENSATION_ORDERS[config.compensate])
        self._delay_line = DelayLine(config.feedback_delay_periods)

    def _init_model(self, config: HostConfig,
                    slots: tuple[tuple[str, Any], tuple[str, Any]]) -> None:
        """The host substructures, compiled, and the arrays the loop fills."""
        from models.hybrid import SIGNALS, HybridModel  # noqa: PLC0415  numba kernels: 1.3 s start-up, only a model run needs them

        self.model = HybridModel(config.prototype, brakes_front=slots[0], brakes_rear=slots[1],
                                 exchange_period=config.period_s, host_step=config.host_step,
                                 scenario=config.scenario)
        # Compile the per-exchange path now, not in the first tick (then back to t = 0).
        self.model.host_command(0.0)
        self.model.advance_host(0.0, 0.0, 0)
        self.model.reset()
        self.signals = SIGNALS
        #: the run's arrays in memory the writer process maps (None: the writers are threads)
        self._shared = SharedRun(self.n + 1, len(SIGNALS), self.n) \
            if self._writes_in_a_process() else None
        if self._shared is None:
            self.record = np.full((self.n + 1, len(SIGNALS)), np.nan)
        else:
            self.record = self._shared.signals
        self.stats = DelayStats(self.n, self.period_ns, seq_modulus=self._seq_mod,
                                series=None if self._shared is None else self._shared.delays)
        self.phases = PhaseTimes(HOST_PHASES, max(self.n, 1))
        #: when each command's wait for its reply began [perf_counter_ns]: its send, moved on by
        #: any stall of the host itself since (see Host._excuse_own_stall)
        self._wait_from_ns = np.full(self.n, 0, dtype=np.int64)  # np.full: pages touched now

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
                              field="bus") from err
        return str(parsed)

    def _open_bus(self) -> can.BusABC:
        from hil.link.bus import open_bus  # noqa: PLC0415  python-can interface set-up: 1.1 s

        try:
            # the bus client's reader threads inherit RT priority (hil.link.clock)
            with realtime_io() if self.config.pacing == "realtime" else nullcontext():
                return open_bus(self.bus_spec, can_filters=self.contract.can_filters())
        except Exception as err:  # python-can's message names the cause; keep it
            raise ConfigError(f"cannot open bus {self.config.bus!r}: {err}",
                              field="bus") from err

    def _with_faults(self, bus: can.BusABC) -> can.BusABC:
        """The bus through the fault-injecting wrapper when faults are asked for."""
        if self.injector is None:
            return bus
        return FaultInjectingBus(bus, self.injector, lambda: self._t_sim,
                                 on_incoming_fault=self._refaulted)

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
        self._exchange_container = self.link.container_layout((self._cmd_id, self._status_id))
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
    def _run_metadata(self) -> dict[str, Any]:
        cfg = self.config
        scenario = "paper" if cfg.scenario is None else cfg.scenario.name
        return run_metadata(
            source="hil-host", scenario=scenario, brakes=cfg.brakes, seed=cfg.seed,
            prototype=cfg.prototype_label, duration_s=cfg.duration,
            exchange_period_s=cfg.period_s, bus=self.bus_spec,
            rom_artifacts=cfg.rom_artifacts, host_step_s=cfg.host_step, sync=cfg.sync_mode,
            pacing=cfg.pacing, rerun_decimate=cfg.rerun_decimate)

    def _spawn_bench(self) -> BenchProcess:
        cfg = self.config
        placement = cfg.loop_cpus()
        return BenchProcess(self.bus_spec, sync=cfg.sync_mode, pacing=cfg.pacing,
                            lockstep_timeout=cfg.lockstep_timeout, inject=cfg.inject_bench,
                            seed=cfg.seed, auth=cfg.auth,
                            cpus=placement[1] if placement else None)

    def _writes_in_a_process(self) -> bool:
        """Real time with a recording or a Rerun stream: those writers hold the GIL for ms per
        call, so they run in a process of their own (hil.host.recording.process); the frame
        log, and every writer of a run without deadlines, run in threads."""
        cfg = self.config
        return cfg.pacing == "realtime" and any(
            p is not None for p in (cfg.out, cfg.rerun_file, cfg.rerun_connect))

    def _open_outputs(self) -> OutputSet | OutputProcess:
        cfg = self.config
        paths = OutputPaths(out=cfg.out, rerun_file=cfg.rerun_file,
                            rerun_connect=cfg.rerun_connect, log_frames=cfg.log_frames,
                            rerun_decimate=cfg.rerun_decimate)
        if self._shared is not None:
            placement = cfg.loop_cpus()
            return OutputProcess(paths, shared=self._shared, signal_names=self.signals,
                                 period_s=cfg.period_s, metadata=self.metadata,
                                 recording_attrs={"prototype": cfg.prototype.to_json()},
                                 gate=self.quiet.wait if self.quiet is not None else None,
                                 cpus=placement[1] if placement else None)
        # rows < rows_done - 1 are final (row k - 1's round trip arrives during exchange k)
        return OutputSet(paths, signals=self.record, signal_names=self.signals,
                         delays=self.stats.series, period_s=cfg.period_s,
                         metadata=self.metadata,
                         recording_attrs={"prototype": cfg.prototype.to_json()},
                         final_rows=lambda: max(0, self.rows_done - 1),
                         gate=self.quiet.wait if self.quiet is not None else None)

    def close(self, *, complete: bool = False, reason: str = "",
              delays: dict[str, Any] | None = None) -> None:
        """Stop the bench, flush and mark every output, release bus and bench process."""
        if self._closed:
            return
        self._closed = True
        self._stop_bench()
        try:
            attrs = None
            if self.outputs.records:
                attrs = {"delays": delays or self.stats.summary(),
                         "frames_sent": self.frames_sent,
                         "frames_received": self.frames_received}
            self.outputs.close(rows=self.rows_done, complete=complete, reason=reason,
                               attrs=attrs)
        finally:
            self._release_bench_and_bus()

    def _release_bench_and_bus(self) -> None:
        """The bench process (it exits on STOP), then the bus if this host opened it."""
        try:
            if self.bench is not None:
                self.bench.close()
        finally:
            if self._own_bus:
                self.bus.shutdown()

    def _stop_bench(self) -> None:
        """STOP to the bench, once: as soon as the loop ends, before any summary is computed
        (over a long run those take tens of ms, periods the bench would run on unheard)."""
        if self._stop_sent:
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
        self._t_sim = t_sim
        send_frame = self._send_frame
        if send_frame is not None:
            payload, is_fd = self.link.frame_data(frame_id, data)
            try:
                send_frame(frame_id, payload, time.time(), is_fd=is_fd)
            except Exception as err:  # socket error: the bus is gone
                raise self._bus_lost("send", err) from err
            self.frames_sent += 1
            return
        msg = self.link.message(frame_id, data, timestamp=time.time(),
                                is_rx=False)  # logged as Tx
        self._send_message(msg)
        self.frames_sent += 1

    def _send_contained(self, command: bytes, status: bytes, t_sim: float) -> None:
        """The command and the status of one exchange in one container frame
        (hil.link.container)."""
        self._t_sim = t_sim
        data = self.link.container_data(self._exchange_container, command, status)
        send_frame = self._send_frame
        if send_frame is not None:
            try:
                send_frame(HOST_CONTAINER_ID, data, time.time(), is_fd=True)
            except Exception as err:  # socket error: the bus is gone
                raise self._bus_lost("send", err) from err
        else:
            self._send_message(can.Message(arbitration_id=HOST_CONTAINER_ID, data=data,
                                           is_fd=True, is_extended_id=False,
                                           timestamp=time.time(), is_rx=False))
        self.frames_sent += 2
        self.containers_sent += 1

    def _send_message(self, msg: can.Message) -> None:
        try:
            self.bus.send(msg)
        except Exception as err:  # python-can, socket or websocket error: the bus is gone
            raise self._bus_lost("send", err) from err
        self._log_frame(msg)

    def _send_control(self, request: Request) -> None:
        cfg = self.config
        if request == Request.CONFIGURE:  # the session offer goes first, with every CONFIGURE
            self._offered = True
            offer = self._tx_offer.pack(self.link.session, offer_stamp())
            self._send(self.contract.session_offer.frame_id, offer, 0.0)
        for _ in range(REQUEST_REPEATS):  # the bench acts on a request when two frames agree
            data = self._tx_ctl.pack(int(request), cfg.prototype.J, round(cfg.period_s * 1e6),
                                     cfg.bench_watchdog_periods, self.contract.version)
            self._send(self.contract.control.frame_id, data, 0.0)

    def _status_data(self) -> bytes:
        """HostStatus (0x710): the host's heartbeat, as the DBC promises every 10 exchanges."""
        stats = self.stats
        self._heartbeat = (self._heartbeat + 1) & 0xFFFF
        return self._tx_status.pack(int(State.RUNNING), int(Reason.NONE), self._heartbeat,
                                    self.fb_rejected & 0xFF, stats.deadline_misses & 0xFF,
                                    self.rx.lost & 0xFF)

    def _receive(self, timeout: float, k_now: int) -> Intake:
        """Receive and check one frame within ``timeout`` (the feedback intake, in one place):
        :data:`NOTHING` when none came, an :class:`Intake` with ``j >= -1`` for an accepted
        feedback answering command ``j``, :data:`OTHER` for any other frame."""
        self._t_sim = k_now * self._period_s
        try:
            frame = self._receive_frame(timeout)
        except Exception as err:  # python-can, socket or websocket error: the bus is gone
            raise self._bus_lost("receive", err) from err
        if frame is None:
            return NOTHING
        frame_id, data, _ = frame
        now = time.perf_counter_ns()
        self.frames_received += 1
        if frame_id in self._host_ids:  # our own never come back (hil.link.bus)
            self._count_host_frame(frame_id, data)
            return OTHER
        check, codec, values = self.link.check(frame_id, data)
        if check in (Check.BAD_CRC, Check.WRONG_SESSION) and \
                self._power_on_announced(frame_id, data):
            return OTHER  # not an invalid frame: a bench that just started
        if check == Check.SECOND_SENDER:
            self.second_bench_frames += 1
        elif codec is self.contract.feedback and check <= Check.SKIPPED_COUNTER and \
                self._plausible.check(values)[0] == Check.IMPLAUSIBLE:
            check = Check.IMPLAUSIBLE
            self.fb_implausible += 1
            self.rx.revert(self._fb_id)
        self.stats.on_check(check)
        is_feedback = frame_id == self._fb_id
        self.fb_received += is_feedback
        if check > Check.SKIPPED_COUNTER:
            self.fb_rejected += is_feedback
            if is_feedback and not self._feedback_started:
                self._forget_feedback()
            return OTHER
        if codec is self.contract.feedback:
            if not self._feedback_started:
                return self._initial_feedback(values, now, k_now)
            return self._accept_feedback(values, now, k_now)
        if codec is self.contract.bench_status:
            self._on_bench_status(values, alive_counter(data), now)
        return OTHER

    def _count_host_frame(self, frame_id: int, data: bytes) -> None:
        """A host frame from another node, weighed as evidence (hil.link.contract.e2e): one that
        passes our session's checks is noise until enough of one sender's say otherwise."""
        verdict = self.link.weigh_own_id(frame_id, data, self._in_our_session(frame_id, data))
        if verdict == Check.SECOND_SENDER:
            self.foreign_host_frames += 1  # a node that sends host frames in the current session
        elif verdict != Check.FOREIGN_FRAME:
            self.other_session_frames += 1  # an old log replayed, or another host's run

    def _on_bench_status(self, values: tuple[Any, ...], alive: int, now: int) -> None:
        """The bench's state as it reports it: believed when two status frames in a row agree
        (it repeats every change, :mod:`hil.link.contract.repetition`), so a random frame that
        passes the checks never moves it."""
        state, reason = State(int(values[0])), Reason(int(values[1]))
        if not self._status_agreement.agrees(alive, (state, reason)):
            return
        if state != State.RUNNING and self.bench_state == State.RUNNING:
            self._left_running_ns = now
        self.bench_state = state
        self.bench_reason = reason
        raw = int(values[5])  # the bench's lost count, modulo 256, every 10 periods
        self.bench_reported_lost += (raw - self._bench_lost_raw) & 0xFF
        self._bench_lost_raw = raw

    def _bus_lost(self, operation: str, err: Exception) -> BusLostError:
        return BusLostError(f"bus {self.bus_spec}: {operation} failed: "
                            f"{type(err).__name__}: {err}")

    def _power_on_announced(self, frame_id: int, data: bytes) -> bool:
        """A BenchStatus of no session (plain mode) before the bench answered: a bench that
        started after our offer (noted: the offer is repeated at once). Later, such a frame is
        a forgery and counted as rejected."""
        codec = self.contract.bench_status
        if self.bench_state != State.INIT or frame_id != codec.frame_id \
                or self.link.auth is not None:
            return False
        if codec.decode(data, codec.crc_start(NO_SESSION))[0] >= Check.BAD_CRC:
            return False
        self._bench_announced = True
        self.rx.outside_session.pop(codec.frame_id, None)  # ours, not a stranger
        return True

    def _in_our_session(self, frame_id: int, data: bytes) -> bool:
        """True if a host frame from another node passes this run's session checks (CRC under
        our session, and the MAC in authenticated mode): someone commands *our* bench."""
        if not self._offered:
            # before our offer (the busy-bus check) any host frame counts, authenticated or not:
            # another host's run under another session's MACs is still another host, and a bench
            # in authenticated mode cannot answer our offer with a refusal we could verify
            return True
        codec = self.contract.by_id[frame_id]
        if self.link.auth is not None:
            verdict, pdu = self.link.auth.verify(frame_id, data)
            if verdict != Check.OK or pdu is None:
                return False
            data = pdu
        return codec.decode(data, codec.crc_start(self.link.session))[0] < Check.BAD_CRC

    def _initial_feedback(self, values: tuple[Any, ...], now: int, k_now: int) -> Intake:
        """Before the run's first feedback only the bench's answer to command -1 (sent once, on
        START) is the bench's: any other frame of the feedback ID is a stray, and the counter and
        plausibility references start again at the genuine frame (a stray first would have the
        genuine answer refused as stale or implausible, and a free-sync bench sends no other
        until it is commanded)."""
        if int(values[0]) != self._seq_mod - 1:
            self._forget_feedback()
            return OTHER
        self._feedback_started = True
        return self._accept_feedback(values, now, k_now)

    def _forget_feedback(self) -> None:
        self.rx.forget(self._fb_id)
        self._plausible.reset()

    def _accept_feedback(self, values: tuple[Any, ...], now: int, k_now: int) -> Intake:
        self.fb_accepted += 1
        seq, w_en, tau_vd = values
        j = self.stats.on_feedback(int(seq), now, k_now)
        if j == -1 and int(seq) == self._seq_mod - 1 and k_now == 0:
            return Intake(True, -1, w_en, tau_vd)  # the bench's outputs at t_0
        return Intake(True, j, w_en, tau_vd) if j >= 0 else OTHER

    def _refaulted(self, original: can.Message, seen: can.Message | None) -> None:
        """Our injector dropped or corrupted a received frame: one the bench's injector had
        corrupted already keeps the soak's stream accounting exact (decoded on a fault only)."""
        if original.arbitration_id == self._fb_id and \
                self.contract.feedback.decode(bytes(original.data)[:8], self._fb_crc)[0] \
                == Check.BAD_CRC:
            self.fb_refaulted += 1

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
                              f"another bus", field="bus")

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
            self._refuse_other_mode()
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
            if self.bench is not None and self.bench.exit_code is not None:
                raise BenchLostError(f"vps-emulator exited with code {self.bench.exit_code} "
                                     f"before {wanted.name.lower()}", k=0)
            if not waiting_said and time.monotonic() - start > 1.0:
                self.notify(f"waiting for the bench on {self.bus_spec} ...")
                waiting_said = True
        mode = self.link.mismatch()
        hint = f"; {mode}" if mode else " (is vps-emulator running on that bus?)"
        raise HilTimeoutError(f"bench did not reach {wanted.name.lower()} within {timeout:g} s "
                              f"on {self.bus_spec}{hint}")

    def _refuse_other_mode(self) -> None:
        """The bench answers in another mode (--auth on one side only, or other keys): said as
        soon as :data:`MODE_EVIDENCE` of its genuine frames in counter sequence were refused for
        it (a stream, not frames whose CRC passed by chance), while it has accepted nothing of
        ours (a bench in our mode answers at once)."""
        if self.bench_state == State.INIT and \
                self.link.mode_evidence >= MODE_EVIDENCE and self.link.mismatch():
            raise ConfigError(f"the bench on {self.bus_spec} runs another mode: "
                              f"{self.link.mismatch()}", field="auth")

    def _refusal(self) -> str:
        """Why the bench refused this run's session offer (its answer names its state)."""
        if self.bench_state == State.RUNNING:
            why = "it is running another host's session (stop that host, or use another bus)"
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
        initial = self._handshake()
        loop = _LoopState(w_en=initial.w_en, tau_vd=initial.tau_vd)
        self._predictor.push(-1, initial.w_en, initial.tau_vd)
        clock = RealtimeClock(self.period_ns, pacing=self.config.pacing,
                              realtime=self.config.pacing == "realtime")
        bar = progress_bar(self.n, self.config.progress, "hil-host", unit="exch",
                           unit_scale=True, leave=False)
        # Other threads (Rerun logger, an in-process bench) may hold the GIL; the default 5 ms
        # switch interval would let them delay a tick by that much.
        switch_interval = sys.getswitchinterval()
        sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
        # Everything allocated so far (torch, numba, rerun, ...) moves out of the collector's
        # reach: a full collection over it would stall a tick by tens of milliseconds.
        gc.collect()
        gc.freeze()
        self.outputs.start_clock(time.time())  # the wall_time timeline of the Rerun recording
        interrupted: KeyboardInterrupt | None = None
        placement = self.config.loop_cpus()
        core = LoopCore(*placement) if placement else LoopCore(None)
        steal_before = cpu_steal_ms()
        try:
            with core, clock:
                self._exchanges(loop, clock, bar)
        except KeyboardInterrupt as err:  # Ctrl-C, SIGTERM: the partial run's result rides on it
            loop.reason, interrupted = str(err) or "interrupted", err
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
        self.cpu_placement = core.placement
        self.cpu_steal = steal_since(steal_before)
        result = self._result(loop, clock)
        if interrupted is not None:
            interrupted.result = result  # type: ignore[attr-defined]
            raise interrupted
        return result

    def _exchanges(self, loop: _LoopState, clock: RealtimeClock, bar: Any) -> None:
        """Exchange after exchange until the end or a stop reason (``loop.reason``)."""
        free = self.config.sync_mode == "free"
        quiet = self.quiet
        marks, row = self.phases.marks, self.phases.row
        now = time.perf_counter_ns
        poll = self._poller(loop) if free else None
        for k in range(self.n):
            loop.k = k
            if quiet is not None:  # the recorders' threads may hold the GIL until the tick
                quiet.quiet_until(clock.due_ns - clock.spin_ns)
            if free:
                self._intake_until_tick(loop, clock, k)
            clock.wait(poll)
            if quiet is not None:
                quiet.busy()
            t_start = now()
            m = row(k)
            marks[m] = t_start
            self._excuse_own_stall(loop, k, t_start)
            self._drain(loop, k)
            marks[m + 1] = now()
            loop.reason = self._supervise(loop, k, clock.lateness_ns)
            if loop.reason:
                return
            marks[m + 2] = now()
            wait_ns = self._step(loop, k, m)
            if loop.reason:
                return
            t_model = now()
            marks[m + 6] = t_model
            self._bookkeeping(loop, k, clock.lateness_ns, t_model - t_start - wait_ns)
            marks[m + 7] = now()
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

    def _poller(self, loop: _LoopState) -> Callable[[], None]:
        """Free sync's look at the bus in the clock's spin window: a feedback that lands there
        is taken (and timed) at once, not after the tick, and the intake's code is warm when
        the exchange runs it (the spin alone keeps nothing warm: docs/realtime.md)."""
        receive, take = self._receive, self._take

        def poll() -> None:
            got = receive(0.0, loop.k)
            if got.arrived:
                take(loop, got)
        return poll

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
            # the longest since the bench last answered: a shorter stall in the catch-up after
            # a long one does not hide it
            if gap > loop.stall_ns or loop.answered >= loop.stall_k:
                loop.stall_ns, loop.stall_k = gap, k
            self._wait_from_ns[loop.answered + 1:k] += gap - self.period_ns

    def _supervise(self, loop: _LoopState, k: int, lateness_ns: int) -> str:
        """A stop reason, or "" to go on: other nodes, the bench's own state, then the feedback
        timeout."""
        problem = self._other_nodes(k) or self._bench_left_running(k)
        if problem:
            loop.detection = k - 1 - loop.answered
            return problem + self._own_stall_note(loop)
        if k % OUTPUT_CHECK_EVERY == 0:
            problem = self.outputs.problem()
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

    def _own_stall_before_stop_ns(self, loop: _LoopState) -> int:
        """The host's own stall a stop followed [ns], when it lasted the bench's watchdog and
        the bench answered none of the commands sent after it (the silence the bench's watchdog
        saw was this host's: a stall of its CPU alone, hil.link.steal); else 0."""
        watchdog_ns = self.config.bench_watchdog_periods * self.period_ns
        if loop.stall_ns >= watchdog_ns and loop.answered < loop.stall_k:
            return loop.stall_ns
        return 0

    def _own_stall_note(self, loop: _LoopState) -> str:
        stall_ns = self._own_stall_before_stop_ns(loop)
        if not stall_ns:
            return ""
        watchdog_ms = self.config.bench_watchdog_periods * self.period_ns / 1e6
        return (f", after this host had not run for {stall_ns / 1e6:.1f} ms (the bench's "
                f"watchdog is {watchdog_ms:g} ms: the silence it saw was this host's)")

    def _other_nodes(self, k: int) -> str:
        """A second bench answering, or another host sending, on this bus."""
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
        if self.bench_reason == Reason.OPERATOR_STOP:
            return f"bench stopped by its operator (it reports {state}) at exchange {k}"
        if self.bench_state in (State.SAFE_STOP, State.FAULT):
            if self.bench_reason == Reason.SECOND_NODE:
                return (f"bench entered {state} (second_node: a second bench is on bus "
                        f"{self.bus_spec}) at exchange {k}")
            return f"bench entered {state} ({reason}) at exchange {k}"
        return (f"bench left running at exchange {k}: it reports {state} ({reason}); this "
                f"host sent no stop (a STOP/CONFIGURE/RESET from another node?)")

    def _step(self, loop: _LoopState, k: int, m: int) -> int:
        """Command k out, the host substructures over [t_k, t_k+1]; returns the lockstep wait.
        ``m``: this exchange's first phase mark (the command, send and reply marks are set
        here)."""
        cfg = self.config
        marks = self.phases.marks
        w_en, tau_vd = self._predictor.predict(k) if self._compensating else (loop.w_en,
                                                                             loop.tau_vd)
        tau_en, w_vd, thr = self.model.host_command(w_en)
        t_send = time.perf_counter_ns()
        marks[m + 3] = t_send
        command = self._tx_cmd.pack(k % self._seq_mod, tau_en, w_vd, thr)
        t_sim = k * self._period_s
        if k % STATUS_EVERY:
            self._send(self._cmd_id, command, t_sim)
        elif self._contain:
            self._send_contained(command, self._status_data(), t_sim)
        else:
            self._send(self._cmd_id, command, t_sim)
            self._send(self._status_id, self._status_data(), t_sim)
        self.stats.on_send(k, t_send)
        self._wait_from_ns[k] = t_send
        marks[m + 4] = time.perf_counter_ns()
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
        marks[m + 5] = time.perf_counter_ns()
        loop.age = k - loop.fb_j
        self.record[k] = self.model.advance_host(w_en, tau_vd, k)
        if reply.arrived:
            self._take(loop, reply)
        return wait_ns

    def _bookkeeping(self, loop: _LoopState, k: int, lateness_ns: int, compute_ns: int) -> None:
        self.stats.on_exchange(k, lateness_ns=lateness_ns, compute_ns=compute_ns, age=loop.age)
        self.rows_done = k + 1
        if self._progress is not None:
            self._progress(k)

    def _result(self, loop: _LoopState, clock: RealtimeClock) -> HostResult:
        reason = " ".join(loop.reason.split())  # one line
        complete = not reason and self.rows_done == self.n
        if complete:
            self._final_row(loop)
        delays = self.stats.summary()  # once: the HDF5 attributes and the result share it
        try:
            self.close(complete=complete, reason=reason, delays=delays)
        except Exception as err:  # an output could not be finished: say so, keep the result
            complete = False
            failure = " ".join(f"output failed: {type(err).__name__}: {err}".split())
            if str(err) not in reason:  # not already the reason the loop stopped
                reason = "; ".join(filter(None, (reason, failure)))
        return self._host_result(loop, clock, complete=complete, reason=reason, delays=delays)

    def _host_result(self, loop: _LoopState, clock: RealtimeClock, *, complete: bool,
                     reason: str, delays: dict[str, Any]) -> HostResult:
        cfg = self.config
        rows = self.rows_done  # n + 1 (the final row) when complete
        return HostResult(
            steps=rows, complete=complete, reason=reason, delays=delays,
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
            stall_excused_ms=loop.excused_ns / 1e6,
            own_stall_ms=0.0 if complete else round(self._own_stall_before_stop_ns(loop) / 1e6,
                                                    3),
            cpu_steal_ms=self.cpu_steal, bench_state=self.bench_state.name.lower(),
            last_answered=int(loop.answered), stop_exchange=int(loop.k),
            feedback={"received": self.fb_received, "accepted": self.fb_accepted,
                      "rejected": self.fb_rejected, "refaulted": self.fb_refaulted},
            faults=_fault_summary(self.injector),
            supervision={"feedback_timeout_ms": cfg.feedback_timeout_ns / 1e6,
                         "bench_watchdog_periods": cfg.bench_watchdog_periods,
                         "compensate": cfg.compensate},
            substructure_us=self.model.substructure_us(self.record[:rows]),
            phases_us=self.phases.summary(), cpu=self.cpu_placement,
            writer_calls_forced=self.quiet.forced if self.quiet is not None else 0,
            bench_summary=self.bench.summary if self.bench is not None else {},
            metadata=self.metadata,
            bus={**self.link.bus_report(),
                 "containers": {"sent": self.containers_sent,
                                "received": self._receive_frame.containers}})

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

    def _final_row(self, loop: _LoopState) -> None:
        """Row n: the state at the end, with the newest feedback (models.hybrid.final_row)."""
        self._release(loop, self.n)
        self.model.final_row(self.record[self.n], loop.w_en, loop.tau_vd, self.record[self.n - 1])
        self.rows_done = self.n + 1


def _fault_summary(injector: Any) -> dict[str, Any]:
    """The injector's counts (any object with ``outgoing``/``incoming`` may be an injector)."""
    summary = getattr(injector, "summary", None)
    return summary() if callable(summary) else {}
