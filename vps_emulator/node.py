"""The bench node: receive commands, step the eCVT, send feedback, guard with a watchdog.

State machine (carried in the BenchStatus frame)::

    INIT --configure--> READY --start--> RUNNING --stop--> READY
                          ^                 | watchdog / invalid commands
                          +-----reset-------+--> SAFE_STOP (output torque ramped to zero)

``lockstep`` mode steps once per valid command and replies at once (deterministic, for
validation). ``free`` mode steps on its own fixed-rate clock like a bench controller, always on the
newest valid command. Every received frame is checked (length, CRC, alive counter, ranges, NaN
code) and a rejected frame is counted and never applied.

Watchdog (the policy: :mod:`vps_emulator.watchdog`): when it trips the bench enters SAFE_STOP
(reason ``watchdog``) and ramps the output torque to zero over ``ramp_periods`` periods, the first
ramp step in the detecting period. CONFIGURE is answered in every state but RUNNING (a bench
serves host session after session); in RUNNING it is refused with a status frame.

Sessions: a ``HostSession`` offer switches the bench to the host's session (every
later frame carries it in its CRC, and in its MAC with ``--auth``) unless it is RUNNING or the
offer is stale; frames of any other session are rejected, so a STOP replayed from an old frame
log does nothing. Commands are checked for plausibility (range, rate of change) before they are
applied. A frame with one of the bench's own IDs (BenchFeedback, BenchStatus) comes from a second
bench on the bus: FAULT with reason ``second_node``.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import can

from hil.link.auth import Authenticator
from hil.link.container import BENCH_CONTAINER_ID, ContainerReceiver
from hil.link.contract import Check, Reason, Request, State, load_contract
from hil.link.contract.codec import alive_counter
from hil.link.contract.plausibility import Plausibility
from hil.link.contract.repetition import REQUEST_REPEATS, STATE_CHANGE_REPEATS, Agreement
from hil.link.datagram import direct_sender, frame_receiver
from hil.link.faults import FaultInjectingBus
from hil.link.phases import PhaseTimes
from hil.link.session import SessionLink, offer_is_fresh
from models.ecvt import Ecvt, EcvtParameters
from vps_emulator.watchdog import START_GRACE_S, Watchdog

logger = logging.getLogger(__name__)
#: below DEBUG: per-frame logging must cost nothing unless asked for
FRAME_LOGGING_LEVEL = 9

#: the feedback sent on start answers "command -1" (seq = modulus - 1)
INITIAL_SEQ = -1
#: the phases of one free-mode period that steps (:class:`~hil.link.phases.PhaseTimes`): the
#: received frames checked and applied, the eCVT advanced, the feedback (and status) sent
BENCH_PHASES = ("receive", "model", "send")
#: periods whose phases are kept (the latest: 52 s at 5 kHz)
PHASE_CAPACITY = 1 << 18
#: the name each check is counted under (looked up per received frame)
_CHECK_NAMES = tuple(check.name.lower() for check in Check)
#: commands a run may start on (more lost at the start of a run and the bench waits for the
#: sequence number to wrap, 256 periods)
OPENING_COMMANDS = 16


def _opens_a_run(values: tuple, alive: int) -> bool:
    """Whether a command can be one of the host's first of a run: command k carries seq k and
    alive counter k mod 16 from its fresh sender, so the first :data:`OPENING_COMMANDS` have
    alive == seq. A stray that passed E2E while the bench waits for its host (the handshake's
    last tens of ms) reads so 1 time in 256; applied, it would end the start grace and let the
    watchdog stop the bench before the host's first command."""
    seq = int(values[0])
    return seq < OPENING_COMMANDS and alive == seq


@dataclass
class NodeCounters:
    """What the bench saw and did (also summarised in its status frames)."""

    received: int = 0
    rejected: int = 0
    applied: int = 0
    sent: int = 0
    steps: int = 0
    checks: dict[str, int] = field(default_factory=dict)
    safe_stops: int = 0
    #: feedback frames produced (before any injection) and commands received (checked)
    feedback_sent: int = 0
    commands_received: int = 0
    commands_rejected: int = 0
    #: the silence that tripped the watchdog, in whole bench periods and in ms
    safe_stop_periods: int = 0
    safe_stop_silence_ms: float = 0.0
    #: periods from entering safe stop until the output torque was zero
    ramp_done_periods: int = -1
    #: session offers refused (while running, or stale)
    offers_refused: int = 0
    #: container frames sent (an exchange's feedback and status in one: hil.link.container)
    containers_sent: int = 0


class EcvtNode:
    """The eCVT behind the bus.

    Parameters
    ----------
    bus : an open python-can bus.
    mode : "lockstep" or "free".
    ecvt_params : eCVT constants (the bench hardware).
    ramp_periods : periods over which the output torque ramps to zero in safe stop.
    status_every : periods between two status frames.
    ecvt_factory : ``crank_inertia -> model`` with the :class:`models.ecvt.Ecvt` interface
        (``advance``, ``outputs``, ``reset``); None: the built-in eCVT.
    """

    def __init__(self, bus: can.BusABC, *, mode: str = "lockstep",
                 ecvt_params: EcvtParameters | None = None, ramp_periods: int = 2,
                 status_every: int = 10, injector=None, lockstep_timeout: float = 1.0,
                 start_grace_s: float = START_GRACE_S, auth: Authenticator | None = None,
                 ecvt_factory=None) -> None:
        if mode not in ("lockstep", "free"):
            raise ValueError(f"mode: expected 'lockstep' or 'free', got {mode!r}")
        #: the bus the node uses: with ``injector``, the fault-injecting wrapper around ``bus``
        #: (faults on what the bench sends; what it receives is the host's, faulted there)
        self.bus: can.BusABC = bus if injector is None else \
            FaultInjectingBus(bus, injector, self.sim_time, incoming=False)
        self._raw_bus = bus
        #: frames sent without a can.Message where the bus can (hil.link.datagram)
        self._send_frame = direct_sender(self.bus)
        #: a frame's ID, data and receive timestamp within a timeout (or None), received
        #: without a can.Message where the bus can, the frames in a container handed over one
        #: by one
        self.receive = ContainerReceiver(frame_receiver(self.bus))
        self.mode = mode
        self._init_contract(auth)
        self.ecvt_params = ecvt_params or EcvtParameters()
        #: crank_inertia -> the eCVT model (default the built-in one; an FMU: vps-emulator --fmu)
        self._make_ecvt = ecvt_factory or (lambda j: Ecvt(self.ecvt_params, crank_inertia=j))
        self.ecvt: Ecvt | None = None
        self.state = State.INIT
        self.reason = Reason.POWER_ON
        self.period_s = 1e-3
        self.watchdog_periods = 3
        self.lockstep_timeout = lockstep_timeout
        self.start_grace_s = start_grace_s
        self.watchdog: Watchdog | None = None
        self.ramp_periods = max(1, int(ramp_periods))
        self.status_every = max(1, int(status_every))
        self.counters = NodeCounters()
        self.injector = injector
        self._heartbeat = 0
        self._torque_scale = 1.0
        self._latest: tuple[int, float, float, float] | None = None  # seq, tau_en, w_vd, thr
        self._periods = 0
        self._ramp_ticks = 0
        self.stop_requested = False
        self.safe_stop_ns = 0
        #: where the free-mode periods' time went (the serving loop marks them)
        self.phases = PhaseTimes(BENCH_PHASES, PHASE_CAPACITY)
        #: when the last :meth:`step` had advanced the eCVT [perf_counter_ns] (0: no step)
        self.model_done_ns = 0
        #: verdicts already told in the log (the first refusal of each kind is)
        self._told: set[Check] = set()
        self._mode_told = ""
        self._mode_answered = 0.0

    def _init_contract(self, auth: Authenticator | None) -> None:
        """The contract's codecs, this node's receiver and senders, its session link."""
        self.contract = load_contract()
        self.rx = self.contract.bench_receiver()
        self._tx_feedback = self.contract.feedback.sender_state()
        self._tx_status = self.contract.bench_status.sender_state()
        self.link = SessionLink(self.rx, (self._tx_feedback, self._tx_status), auth)
        self._offer = self.contract.session_offer
        self._plausible = Plausibility(self.contract.command, 1e-3)
        self._seq_mod = 1 << self.contract.command.layouts["seq"].length
        self._cmd_id = self.contract.command.frame_id
        self._fb_id = self.contract.feedback.frame_id
        self._status_id = self.contract.bench_status.frame_id
        self._exchange_container = self.link.container_layout((self._fb_id, self._status_id))
        #: a control request is acted on when two of its repeated frames agree
        self._requests = Agreement(REQUEST_REPEATS)

    # -- frames -----------------------------------------------------------------------------
    def _send(self, frame_id: int, data: bytes) -> None:
        if self._send_frame is not None:
            payload, is_fd = self.link.frame_data(frame_id, data)
            self._send_frame(frame_id, payload, 0.0, is_fd=is_fd)
        else:
            self.bus.send(self.link.message(frame_id, data))
        self.counters.sent += 1

    def sim_time(self) -> float:
        """Bench time [s] from its step counter."""
        return self.counters.steps * self.period_s

    def _send_contained(self, feedback: bytes, status: bytes) -> None:
        """The feedback and the status of one exchange in one container frame
        (hil.link.container)."""
        data = self.link.container_data(self._exchange_container, feedback, status)
        if self._send_frame is not None:
            self._send_frame(BENCH_CONTAINER_ID, data, 0.0, is_fd=True)
        else:
            self.bus.send(can.Message(arbitration_id=BENCH_CONTAINER_ID, data=data, is_fd=True,
                                      is_extended_id=False))
        self.counters.sent += 2
        self.counters.containers_sent += 1

    def send_status(self) -> None:
        """Heartbeat/status frame (state, reason, counters modulo 256)."""
        self._send(self.contract.bench_status.frame_id, self._status_data())

    def _status_data(self) -> bytes:
        self._heartbeat = (self._heartbeat + 1) & 0xFFFF
        return self._tx_status.pack(int(self.state), int(self.reason), self._heartbeat,
                                    self.counters.rejected & 0xFF, 0, self.rx.lost & 0xFF)

    def _set_state(self, state: State, reason: Reason) -> None:
        if state != self.state or reason != self.reason:
            logger.info("bench: %s -> %s (%s)", self.state.name, state.name, reason.name)
            self.state, self.reason = state, reason
            # told in STATE_CHANGE_REPEATS frames in a row: the host believes a change when two
            # agree (hil.link.contract.repetition), so one lost or refused frame loses nothing
            for _ in range(STATE_CHANGE_REPEATS):
                self.send_status()

    def on_message(self, msg: can.Message) -> None:
        """Check one received frame and act on it (rejected frames are only counted)."""
        self.on_frame(msg.arbitration_id, bytes(msg.data))

    def on_frame(self, frame_id: int, data: bytes) -> None:
        """:meth:`on_message` of a frame's ID and data (the bus's direct receive)."""
        self.counters.received += 1
        check, codec, values = self.link.check(frame_id, data)
        if codec is self.contract.command and check <= Check.SKIPPED_COUNTER \
                and self.state == State.RUNNING:
            if self._latest is None and not _opens_a_run(values, alive_counter(data)):
                check = Check.IMPLAUSIBLE
                self.rx.forget(self._cmd_id)  # the host's first command starts the stream
            elif self._plausible.check(values)[0] == Check.IMPLAUSIBLE:
                check = Check.IMPLAUSIBLE
                self.rx.revert(self._cmd_id)  # the genuine command keeps its counter slot
        name = _CHECK_NAMES[check]
        self.counters.checks[name] = self.counters.checks.get(name, 0) + 1
        is_command = frame_id == self._cmd_id
        if is_command:
            self.counters.commands_received += 1
        if check > Check.SKIPPED_COUNTER:
            self._on_rejected(frame_id, check, is_command)
            return
        if codec is self._offer:
            self._on_session_offer(*values)
        elif codec is self.contract.command:
            self._on_command(values)
        elif codec is self.contract.control:
            if self._requests.agrees(alive_counter(data), tuple(values)):
                self._on_control(values)
        # HostStatus: informative (the host's own view); nothing to apply.

    def _on_rejected(self, frame_id: int, check: Check, is_command: bool) -> None:
        """Count a refused frame; the first of each kind is logged, a mode mismatch is logged
        and answered, a confirmed second bench faults the node."""
        self.counters.rejected += 1
        if is_command:
            self.counters.commands_rejected += 1
        level = logging.INFO if check not in self._told else FRAME_LOGGING_LEVEL
        self._told.add(check)
        logger.log(level, "bench: refused frame 0x%03X (%s); later refusals are counted",
                   frame_id, check.name.lower())
        self._answer_other_mode()
        if check == Check.SECOND_SENDER and self.state != State.FAULT:
            logger.warning("bench: frame 0x%03X from another bench on this bus", frame_id)
            self._set_state(State.FAULT, Reason.SECOND_NODE)

    def _answer_other_mode(self) -> None:
        """The host's frames are refused for their mode (--auth on one side only, other keys):
        say so in the log, and answer with a status (in this bench's mode, at most every
        0.2 s) so the host can say so too."""
        why = self.link.mismatch()
        if not why:
            return
        if why != self._mode_told:
            logger.warning("bench: refusing the host's frames: %s", why)
            self._mode_told = why
        now = time.monotonic()
        if self.state != State.RUNNING and now - self._mode_answered >= 0.2:
            self._mode_answered = now
            self.send_status()

    def _on_session_offer(self, session: int, issued_s: int) -> None:
        """Adopt the host's session unless running (another host's) or the offer is stale; a
        refusal is answered to the offering host (:meth:`_refuse_session`)."""
        if int(session) == self.link.session:
            return  # the same offer repeated with every CONFIGURE
        if self.state == State.RUNNING:
            logger.warning("bench: session offer refused while running (another host?)")
            self._refuse_session(int(session))
            return
        if not offer_is_fresh(int(issued_s)):
            logger.warning("bench: stale session offer refused (issued_s %d; a replay, or host "
                           "and bench clocks more than 30 s apart)", issued_s)
            self._refuse_session(int(session))
            return
        self.link.set_session(int(session))
        self._requests.reset()
        logger.info("bench: session %08x", int(session))

    def _refuse_session(self, session: int) -> None:
        """Tell the offering host, in *its* session (the only one it checks), that its offer was
        refused: a BenchStatus with this bench's state and reason ``session_invalid``. Plain
        mode only: in authenticated mode the bench holds no MAC state for that session."""
        self.counters.offers_refused += 1
        if self.link.auth is not None:
            return
        sender = self.contract.bench_status.sender_state(session)
        for _ in range(STATE_CHANGE_REPEATS):  # believed when two agree, as any state change
            data = sender.pack(int(self.state), int(Reason.SESSION_INVALID), self._heartbeat,
                               0, 0, 0)
            self._raw_bus.send(can.Message(arbitration_id=self.contract.bench_status.frame_id,
                                           data=data, is_extended_id=False))
            self.counters.sent += 1

    def _on_control(self, values) -> None:
        request, inertia, period_us, watchdog_periods, version = values
        request = Request(int(request))
        if request == Request.CONFIGURE:
            self._configure(inertia, period_us, watchdog_periods, version)
        elif request == Request.START:
            if self.state == State.READY and self.ecvt is not None:
                self.watchdog = Watchdog(self.mode, limit_periods=self.watchdog_periods,
                                         lockstep_timeout_s=self.lockstep_timeout,
                                         period_s=self.period_s,
                                         start_grace_s=self.start_grace_s)
                self._set_state(State.RUNNING, Reason.HOST_REQUEST)
                self._send_feedback(INITIAL_SEQ)  # outputs at t_0 answer "command -1"
            else:
                self.send_status()
        elif request == Request.STOP:
            if self.state == State.RUNNING:
                self._set_state(State.READY, Reason.HOST_REQUEST)
            self.stop_requested = True
            self.send_status()
        elif request == Request.RESET:
            if self.ecvt is not None:
                self._reset_run()
                self._set_state(State.READY, Reason.HOST_REQUEST)
            else:
                self._set_state(State.INIT, Reason.HOST_REQUEST)

    def _configure(self, inertia: float, period_us: float, watchdog_periods: float,
                   version: float) -> None:
        if self.state == State.RUNNING:  # another host's session is under way: refuse
            self.send_status()
            return
        if int(version) != self.contract.version:
            self._set_state(State.FAULT, Reason.CONTRACT_MISMATCH)
            return
        if not (math.isfinite(inertia) and inertia > 0 and period_us > 0):
            self._set_state(State.FAULT, Reason.CONFIG_INVALID)
            return
        self.period_s = period_us * 1e-6
        self._plausible = Plausibility(self.contract.command, self.period_s)
        self.watchdog_periods = max(1, int(watchdog_periods))
        self.ecvt = self._make_ecvt(float(inertia))
        self._reset_run()
        self._set_state(State.READY, Reason.HOST_REQUEST)
        self.send_status()  # answered even when already READY (a new session)

    def _reset_run(self) -> None:
        assert self.ecvt is not None
        self.ecvt.reset()
        self.rx.reset()
        self._plausible.reset()
        self._tx_feedback.reset()
        self._torque_scale = 1.0
        self._latest = None
        self.watchdog = None
        self._ramp_ticks = 0
        self.counters.steps = 0
        self.stop_requested = False

    def _on_command(self, values) -> None:
        if self.state != State.RUNNING:
            return
        seq, tau_en, w_vd, thr = values
        self.counters.applied += 1
        self._latest = (int(seq), float(tau_en), float(w_vd), float(thr))
        if self.watchdog is not None:
            self.watchdog.feed()
        if self.mode == "lockstep":
            self.step()

    # -- stepping ---------------------------------------------------------------------------
    def step(self) -> None:
        """Advance the eCVT one period on the newest valid command and send the feedback."""
        if self._latest is None or self.ecvt is None:
            return
        seq, tau_en, w_vd, thr = self._latest
        w_en, tau_vd = self.ecvt.advance(tau_en, w_vd, min(max(thr, 0.0), 1.0), self.period_s)
        self.model_done_ns = time.perf_counter_ns()
        self.counters.steps += 1
        self._periods += 1
        if self._periods % self.status_every:
            self._send_feedback(seq, w_en, tau_vd)
        elif self.receive.containers and self.bus is self._raw_bus:
            # the host sends containers: its bus carries FD frames, so this one does too (the
            # fault injector faults the contract's frames one by one: faulted, they go apart)
            self._send_contained(self._feedback_data(seq, w_en, tau_vd), self._status_data())
            self._feedback_sent()
        else:
            self._send_feedback(seq, w_en, tau_vd)
            self.send_status()

    def _feedback_data(self, seq: int, w_en: float | None = None,
                       tau_vd: float | None = None) -> bytes:
        assert self.ecvt is not None
        if w_en is None or tau_vd is None:
            w_en, tau_vd = self.ecvt.outputs()
        return self._tx_feedback.pack(seq % self._seq_mod, w_en, tau_vd * self._torque_scale)

    def _send_feedback(self, seq: int, w_en: float | None = None,
                       tau_vd: float | None = None) -> None:
        self._send(self._fb_id, self._feedback_data(seq, w_en, tau_vd))
        self._feedback_sent()

    def _feedback_sent(self) -> None:
        self.counters.feedback_sent += 1
        if self.watchdog is not None:
            self.watchdog.sent()  # the watchdog's silence starts at the first reply

    def check_watchdog(self) -> bool:
        """Enter safe stop when commands stopped while running; True if it fired now.

        Called after the received frames were handled (:mod:`vps_emulator.watchdog`).
        """
        if self.state != State.RUNNING or self.watchdog is None:
            return False
        if self.watchdog.expired():
            self._enter_safe_stop()
            return True
        return False

    def free_tick(self) -> None:
        """One period of free mode, after the received frames were handled.

        When the watchdog trips (:mod:`vps_emulator.watchdog`: ``watchdog_periods`` periods of
        time without a valid command, counted from the bench's first feedback after it), safe
        stop starts in this period (first ramp step included); otherwise steps on the newest
        command.
        """
        if self.state == State.SAFE_STOP:
            self.safe_stop_tick()
            return
        if self.state != State.RUNNING:
            return
        if self.watchdog is not None:
            self.watchdog.woke()
        if self.check_watchdog():
            self.safe_stop_tick()
            return
        if self._latest is None:  # start grace: no command yet in this run
            self._periods += 1
            return
        self.step()

    @property
    def awaiting_first_command(self) -> bool:
        """RUNNING, and no command of this run has arrived yet."""
        return self.state == State.RUNNING and self._latest is None

    def warm_up(self) -> None:
        """Compile and exercise the per-period path (eCVT step, frame packing) before the bench
        reports anything, so the first command of a session is not served by the compiler."""
        ecvt = self._make_ecvt(0.003)
        ecvt.advance(10.0, 10.0, 0.5, self.period_s)
        ecvt.outputs()
        self._tx_feedback.pack(0, 0.0, 0.0)
        self._tx_feedback.reset()

    def operator_stop(self) -> None:
        """The bench's operator stops it (SIGINT / SIGTERM): in a session, safe stop with reason
        ``operator_stop`` (the caller ramps it, :meth:`safe_stop_tick` per period); said on the
        bus at once, so that the host names it rather than lose the bench."""
        if self.state == State.RUNNING:
            self._enter_safe_stop(Reason.OPERATOR_STOP)
        elif self.state != State.SAFE_STOP:  # idle: nothing to ramp, but say why it leaves
            self._set_state(self.state, Reason.OPERATOR_STOP)
        self.send_status()

    def _enter_safe_stop(self, reason: Reason = Reason.WATCHDOG) -> None:
        self.safe_stop_ns = time.perf_counter_ns()
        self.counters.safe_stops += 1
        self.counters.safe_stop_periods = self.watchdog.silence_periods if self.watchdog else 0
        self.counters.safe_stop_silence_ms = (self.watchdog.silence_ns / 1e6 if self.watchdog
                                              else 0.0)
        self.counters.ramp_done_periods = -1
        self._ramp_ticks = 0
        self._set_state(State.SAFE_STOP, reason)

    def safe_stop_tick(self) -> None:
        """In safe stop: ramp the output torque to zero over ``ramp_periods`` and report it."""
        if self._torque_scale > 0.0:
            self._torque_scale = max(0.0, self._torque_scale - 1.0 / self.ramp_periods)
            self._ramp_ticks += 1
            if self.ecvt is not None:
                self._send_feedback(self._latest[0] if self._latest else INITIAL_SEQ)
            if self._torque_scale == 0.0:
                self.counters.ramp_done_periods = self._ramp_ticks
                self.send_status()  # torque is zero now: say so at once
        elif self._periods % self.status_every == 0:
            self.send_status()
        self._periods += 1

    @property
    def output_torque_scale(self) -> float:
        """1 while running normally, ramping to 0 in safe stop."""
        return self._torque_scale
