"""The bench's serving loop: session after session on one bus, its own clock in free mode."""

from __future__ import annotations

import logging
import time

from hil.link.clock import RealtimeClock
from hil.link.contract import State
from vps_emulator.node import EcvtNode
from vps_emulator.phase import PhaseLock, arrival_ns

logger = logging.getLogger("vps_emulator")


class StopFlag:
    """A signal handler that asks the serving loop to stop (SIGTERM, SIGINT)."""

    def __init__(self) -> None:
        self.requested = False
        #: the signal that asked (0: none); the exit code is 128 + it
        self.signum = 0

    def __call__(self, signum: int, frame: object) -> None:
        self.requested = True
        self.signum = self.signum or signum


def serve(node: EcvtNode, *, pacing: str, lockstep_timeout: float, exit_on_stop: bool,
          idle_timeout: float, stop: StopFlag, phase_out: list[PhaseLock] | None = None
          ) -> None:
    """Serve session after session until stopped (signal, host STOP with ``exit_on_stop``, or
    idle timeout).

    Free mode keeps its own clock while RUNNING and in SAFE_STOP (one :meth:`EcvtNode.free_tick`
    per period: the watchdog is looked at after the period's frames, the safe-stop ramp advances
    one step per period).
    Lockstep mode waits on the bus; in SAFE_STOP it ramps one step per period on a deadline.
    Bus errors propagate (python-can / socket / websocket exceptions). ``phase_out`` receives
    the phase lock of the last free-mode session (its figures for ``--json``).
    """
    node.lockstep_timeout = lockstep_timeout
    serving = _Serving(node, pacing)
    try:
        while not _stopped_by_operator(node, stop):
            if node.stop_requested and exit_on_stop:
                return
            if node.mode == "free" and node.state in (State.RUNNING, State.SAFE_STOP):
                serving.free_period()
                continue
            serving.close_clock()
            serving.bus_wait()
            if idle_timeout > 0 and time.monotonic() - serving.last_valid > idle_timeout:
                logger.info("bench: idle for %.1f s, exiting", idle_timeout)
                return
    finally:
        serving.close_clock()
        if phase_out is not None and serving.last_phase is not None:
            phase_out.append(serving.last_phase)


def _stopped_by_operator(node: EcvtNode, stop: StopFlag) -> bool:
    """After a signal: safe stop announced on the bus, the torque ramped to zero one period at
    a time (``ramp_periods``, frames no longer served), then True."""
    if not stop.requested:
        return False
    node.operator_stop()
    while node.state == State.SAFE_STOP and node.output_torque_scale > 0.0:
        time.sleep(node.period_s)
        node.safe_stop_tick()
    return True


class _Serving:
    """The emulator's loop pieces: its own clock in free mode, bus waits otherwise."""

    def __init__(self, node: EcvtNode, pacing: str) -> None:
        self.node = node
        self.pacing = pacing
        self.clock: RealtimeClock | None = None
        self.phase: PhaseLock | None = None
        #: the phase lock of the last free-mode session (its figures for --json)
        self.last_phase: PhaseLock | None = None
        self.first_arrival_ns = 0
        #: the host's status, informative only, is checked after the tick's step: in a
        #: container it comes with the command, and it would delay the reply
        self._status_id = node.contract.host_status.frame_id
        #: commands applied when the last free-mode tick stepped (a new one is this tick's)
        self.applied_at_tick = 0
        self.next_tick = 0.0
        self.last_valid = time.monotonic()

    def take(self, frame: tuple[int, bytes, float] | None, due_ns: int | None = None) -> None:
        """Hand a received frame (ID, data, receive timestamp) to the node; note when a valid
        one arrived (idle timeout) and, in free mode, when an applied command arrived (the phase
        lock; ``due_ns``: the tick consuming it)."""
        if frame is None:
            return
        counters = self.node.counters
        rejected, applied = counters.rejected, counters.applied
        self.node.on_frame(frame[0], frame[1])
        if counters.rejected == rejected:
            self.last_valid = time.monotonic()
        if counters.applied != applied and self.node.mode == "free":
            arrived = arrival_ns(frame[2])
            if self.phase is not None and due_ns is not None:
                self.phase.observe(due_ns, arrived)
            elif self.first_arrival_ns == 0:
                self.first_arrival_ns = arrived

    def free_period(self) -> None:
        """One bench period of free mode, phase-locked to the host's commands
        (:mod:`vps_emulator.phase`: each command in before the tick that uses it, the reply back
        before the host's next tick)."""
        node = self.node
        if self.clock is None:
            if node.awaiting_first_command:
                self.take(node.receive(min(0.05, node.period_s)))
                if node.awaiting_first_command:
                    node.check_watchdog()
                    return
            period_ns = round(node.period_s * 1e9)
            self.clock = RealtimeClock(period_ns, pacing=self.pacing,
                                       realtime=self.pacing == "realtime")
            self.phase = self.last_phase = PhaseLock(period_ns)
            self.clock.start(self.phase.first_tick(self.first_arrival_ns
                                                   or time.perf_counter_ns()))
        due = self.clock.due_ns
        receive = node.receive
        # commands landing in the spin window are taken there (hil.link.clock: poll)
        self.clock.wait(lambda: self.take(receive(0.0), due))
        self._await_command(due)  # the wait's end: a late command is still this tick's
        woke = time.perf_counter_ns()
        frame = receive(0.0)
        after_step = []
        while frame is not None:
            if frame[0] == self._status_id:
                after_step.append(frame)
            else:
                self.take(frame, due)
            frame = receive(0.0)
        shift = self.phase.correction() if self.phase is not None else 0
        if shift:
            self.clock.shift(shift)
        received = time.perf_counter_ns()
        self.applied_at_tick = node.counters.applied  # what this tick steps on
        node.model_done_ns = 0
        node.free_tick()
        if node.model_done_ns:  # it stepped: the period's phases
            times = node.phases
            m = times.row(times.periods)
            marks = times.marks
            marks[m], marks[m + 1], marks[m + 2] = woke, received, node.model_done_ns
            marks[m + 3] = time.perf_counter_ns()
        for frame in after_step:
            self.take(frame, due)

    def _await_command(self, due_ns: int) -> None:
        """A running tick whose command is not in yet waits for it on the bus up to the sync
        window past its due time (:mod:`vps_emulator.phase`)."""
        node, phase = self.node, self.phase
        counters = node.counters
        if phase is None or node.state != State.RUNNING or node.awaiting_first_command \
                or counters.applied != self.applied_at_tick:
            return
        until = due_ns + phase.window_ns
        receive, now = node.receive, time.perf_counter_ns
        while counters.applied == self.applied_at_tick:
            remaining = until - now()
            if remaining <= 0:
                break
            # a blocking wait: a spin here would add the window to the bench's CPU time in
            # every period the host is late, under SCHED_FIFO, beside the host's loop
            self.take(receive(remaining * 1e-9), due_ns)
        if counters.applied == self.applied_at_tick:
            phase.window_expired += 1
        else:
            phase.caught_in_window += 1

    def bus_wait(self) -> None:
        """Idle states and lockstep: wait on the bus; in SAFE_STOP ramp once per period."""
        node = self.node
        timeout = 0.05
        if node.state == State.SAFE_STOP:
            now = time.monotonic()
            if now >= self.next_tick:
                node.safe_stop_tick()
                self.next_tick = now + node.period_s
            timeout = max(0.0, self.next_tick - now)
        self.take(node.receive(timeout))
        if node.check_watchdog():
            self.next_tick = 0.0

    def close_clock(self) -> None:
        if self.clock is not None:
            self.clock.close()
            self.clock = None
        self.phase = None
        self.first_arrival_ns = 0
