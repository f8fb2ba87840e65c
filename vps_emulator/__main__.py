"""`vps-emulator`: the eCVT bench emulator, its own process and clock, behind a CAN bus."""

from __future__ import annotations

import argparse
import gc
import json
import logging
import signal
import sys
import time
from collections.abc import Sequence
from contextlib import nullcontext
from pathlib import Path
from typing import TYPE_CHECKING, Any

import can

from hil.link.auth import Authenticator, AuthKeyError, load_key
from hil.link.bus import auto_spec, open_bus, parse_bus_spec
from hil.link.clock import RealtimeClock, realtime_io
from hil.link.contract import State, load_contract
from vps_emulator.node import EcvtNode
from vps_emulator.phase import PhaseLock, arrival_ns

if TYPE_CHECKING:
    from hil.link.faults import FaultInjector

logger = logging.getLogger("vps_emulator")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="vps-emulator", description=__doc__)
    parser.add_argument("--bus", default="auto",
                        help="INTERFACE:CHANNEL[,key=value...] or auto (vcan0 if present, else "
                             "udp_multicast on the interface-local group ff01::7079:7468:6f6e; "
                             "socketcan:vcan0, remote:ws://127.0.0.1:PORT/, ...)")
    parser.add_argument("--mode", choices=("lockstep", "free"), default="lockstep",
                        help="lockstep: one step per command (deterministic); free: own clock")
    parser.add_argument("--pacing", choices=("realtime", "fast"), default="realtime",
                        help="free mode clock pacing")
    parser.add_argument("--lockstep-timeout", type=float, default=1.0,
                        help="lockstep watchdog: seconds without a command before safe stop")
    parser.add_argument("--exit-on-stop", action="store_true",
                        help="exit when the host sends STOP (used by hil-host --spawn-vps)")
    parser.add_argument("--idle-timeout", type=float, default=0.0,
                        help="exit after this many seconds without any valid frame (0: never)")
    parser.add_argument("--inject", default="", help="fault injection, e.g. drop=0.01,crash@12s")
    parser.add_argument("--seed", type=int, default=0,
                        help="seed of the fault injection, in [0, 2**63 - 1]")
    parser.add_argument("--auth", type=Path, default=None, metavar="KEYFILE",
                        help="authenticated mode (SecOC-like MAC + freshness on CAN FD frames; "
                             "docs/security.md): the key file the host uses too, mode 0600")
    parser.add_argument("--ramp-periods", type=int, default=2,
                        help="safe stop: periods over which the output torque ramps to zero")
    parser.add_argument("--json", action="store_true", help="print a JSON summary on exit")
    parser.add_argument("--verbose", "-v", action="count", default=0)
    return parser


class _Stop:
    def __init__(self) -> None:
        self.requested = False

    def __call__(self, signum: int, frame: object) -> None:
        self.requested = True


def run(node: EcvtNode, *, pacing: str, lockstep_timeout: float, exit_on_stop: bool,
        idle_timeout: float, stop: _Stop, phase_out: list[PhaseLock] | None = None) -> None:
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
    serve = _Serving(node, pacing)
    try:
        while not stop.requested:
            if node.stop_requested and exit_on_stop:
                return
            if node.mode == "free" and node.state in (State.RUNNING, State.SAFE_STOP):
                serve.free_period()
                continue
            serve.close_clock()
            serve.bus_wait()
            if idle_timeout > 0 and time.monotonic() - serve.last_valid > idle_timeout:
                logger.info("bench: idle for %.1f s, exiting", idle_timeout)
                return
    finally:
        serve.close_clock()
        if phase_out is not None and serve.last_phase is not None:
            phase_out.append(serve.last_phase)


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
        self.next_tick = 0.0
        self.last_valid = time.monotonic()

    def take(self, msg: can.Message | None, due_ns: int | None = None) -> None:
        """Hand a received frame to the node; note when a valid one arrived (idle timeout) and,
        in free mode, when an applied command arrived (the phase lock; ``due_ns``: the tick
        consuming it)."""
        if msg is None:
            return
        counters = self.node.counters
        rejected, applied = counters.rejected, counters.applied
        self.node.on_message(msg)
        if counters.rejected == rejected:
            self.last_valid = time.monotonic()
        if counters.applied != applied and self.node.mode == "free":
            arrived = arrival_ns(msg.timestamp)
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
                self.take(node.bus.recv(min(0.05, node.period_s)))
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
        self.clock.wait()
        msg = node.bus.recv(0.0)
        while msg is not None:
            self.take(msg, due)
            msg = node.bus.recv(0.0)
        shift = self.phase.correction() if self.phase is not None else 0
        if shift:
            self.clock.shift(shift)
        node.free_tick()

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
        self.take(node.bus.recv(timeout))
        if node.check_watchdog():
            self.next_tick = 0.0

    def close_clock(self) -> None:
        if self.clock is not None:
            self.clock.close()
            self.clock = None
        self.phase = None
        self.first_arrival_ns = 0


def summary(node: EcvtNode, injector: FaultInjector | None = None) -> dict[str, Any]:
    """The ``--json`` object: state, counters, watchdog figures, injected faults."""
    c = node.counters
    out: dict[str, Any] = {
        "state": node.state.name.lower(), "reason": node.reason.name.lower(),
        "received": c.received, "rejected": c.rejected, "applied": c.applied,
        "sent": c.sent, "steps": c.steps, "safe_stops": c.safe_stops,
        "safe_stop_periods": c.safe_stop_periods,
        "safe_stop_silence_ms": round(c.safe_stop_silence_ms, 3),
        "ramp_done_periods": c.ramp_done_periods,
        "torque_scale": node.output_torque_scale,
        "feedback_sent": c.feedback_sent, "commands_received": c.commands_received,
        "commands_rejected": c.commands_rejected,
        "lost": node.rx.lost, "checks": c.checks}
    if injector is not None:
        out["faults"] = injector.summary()
    return out


def _validate(args: argparse.Namespace) -> list[str]:
    problems = []
    if not 0.0 < args.lockstep_timeout <= 60.0:
        problems.append(f"--lockstep-timeout: expected (0, 60] s, got {args.lockstep_timeout}")
    if not 0.0 <= args.idle_timeout <= 86400.0:
        problems.append(f"--idle-timeout: expected [0, 86400] s (0: never), got "
                        f"{args.idle_timeout}")
    if not 1 <= args.ramp_periods <= 1000:
        problems.append(f"--ramp-periods: expected [1, 1000] periods, got {args.ramp_periods}")
    if not 0 <= args.seed <= 2**63 - 1:
        problems.append(f"--seed: expected an integer in [0, 2**63 - 1], got {args.seed}")
    return problems


def _authenticator(args: argparse.Namespace, problems: list[str]) -> Authenticator | None:
    """The authenticated mode's verifier/signer from ``--auth KEYFILE`` (or None)."""
    if args.auth is None:
        return None
    try:
        return Authenticator(load_key(args.auth), load_contract())
    except AuthKeyError as err:
        problems.append(str(err))
        return None


def main(argv: Sequence[str] | None = None) -> int:
    """Exit codes: 0 stopped normally; 1 the bus failed during the run; 2 configuration error."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING - 10 * args.verbose, stream=sys.stderr,
                        format="%(asctime)s vps-emulator %(levelname)s %(message)s")
    problems = _validate(args)
    auth = _authenticator(args, problems)
    injector = None
    if args.inject and not problems:
        from hil.link.faults import FaultInjector

        try:
            injector = FaultInjector.from_spec(args.inject, seed=args.seed)
        except ValueError as err:
            problems.append(f"--inject: {err}")
    if problems:
        sys.stderr.write(f"vps-emulator: error: {'; '.join(problems)}\n")
        if args.json:
            _emit({"state": "init", "error": "; ".join(problems), "exit_code": 2})
        return 2
    stop = _Stop()
    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    try:
        parsed = parse_bus_spec(args.bus)
        spec = str(auto_spec() if parsed.interface == "auto" else parsed)
        # the bus client's reader threads inherit RT priority (hil.link.clock.realtime_io)
        with realtime_io() if args.pacing == "realtime" else nullcontext():
            bus = open_bus(spec)
    except Exception as err:  # python-can's own errors name the interface; keep them
        sys.stderr.write(f"vps-emulator: error: --bus {args.bus}: "
                         f"{' '.join(str(err).split())}\n")
        if args.json:
            _emit({"state": "init", "error": f"--bus: {err}", "exit_code": 2})
        return 2
    sys.stderr.write(f"vps-emulator: bus {spec} (mode {args.mode})\n")
    sys.stderr.flush()
    with bus:
        node = EcvtNode(bus, mode=args.mode, injector=injector, ramp_periods=args.ramp_periods,
                        lockstep_timeout=args.lockstep_timeout, auth=auth)
        node.warm_up()  # compiled and exercised before the bench reports anything
        # as in the host loop: keep the collector off everything allocated at start-up
        gc.collect()
        gc.freeze()
        phase: list[PhaseLock] = []
        code = _serve(node, args, spec, stop, phase)
        if args.json:
            extra = {"phase_lock": phase[-1].summary()} if phase else {}
            _emit({**summary(node, injector), **extra, "exit_code": code})
    return code


def _serve(node: EcvtNode, args: argparse.Namespace, spec: str, stop: _Stop,
           phase: list[PhaseLock]) -> int:
    try:
        node.send_status()
        run(node, pacing=args.pacing, lockstep_timeout=args.lockstep_timeout,
            exit_on_stop=args.exit_on_stop, idle_timeout=args.idle_timeout, stop=stop,
            phase_out=phase)
    except Exception as err:  # the bus went away under us: report it in one line
        sys.stderr.write(f"vps-emulator: error: bus {spec} lost in state "
                         f"{node.state.name.lower()}: {type(err).__name__}: "
                         f"{' '.join(str(err).split())}\n")
        return 1
    return 0


def _emit(obj: dict[str, Any]) -> None:
    sys.stdout.write(json.dumps(obj) + "\n")
    sys.stdout.flush()


if __name__ == "__main__":
    raise SystemExit(main())
