"""`vps-emulator`: the eCVT bench emulator, its own process and clock, behind a CAN bus."""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import time
from collections.abc import Sequence

from hil.bus import open_bus
from hil.clock import RealtimeClock
from hil.contract import State
from vps_emulator.node import EcvtNode

logger = logging.getLogger("vps_emulator")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="vps-emulator", description=__doc__)
    parser.add_argument("--bus", default="virtual:hil",
                        help="INTERFACE:CHANNEL[,key=value...] (socketcan:vcan0, "
                             "remote:ws://127.0.0.1:PORT/, virtual:NAME in-process only)")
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
    parser.add_argument("--seed", type=int, default=0, help="seed of the fault injection")
    parser.add_argument("--json", action="store_true", help="print a JSON summary on exit")
    parser.add_argument("--verbose", "-v", action="count", default=0)
    return parser


class _Stop:
    def __init__(self) -> None:
        self.requested = False

    def __call__(self, signum: int, frame: object) -> None:
        self.requested = True


def run(node: EcvtNode, *, pacing: str, lockstep_timeout: float, exit_on_stop: bool,
        idle_timeout: float, stop: _Stop) -> None:
    """Serve until stopped (signal, host STOP with ``exit_on_stop``, or idle timeout)."""
    last_valid = time.monotonic()
    clock: RealtimeClock | None = None
    try:
        while not stop.requested:
            if node.stop_requested and exit_on_stop:
                return
            running = node.state == State.RUNNING
            if node.mode == "free" and running:
                if clock is None:
                    clock = RealtimeClock(round(node.period_s * 1e9),
                                          pacing=pacing, realtime=pacing == "realtime").start()
                clock.wait()
                msg = node.bus.recv(0.0)
                while msg is not None:
                    node.on_message(msg)
                    msg = node.bus.recv(0.0)
                if node.check_watchdog():
                    continue
                if node.state == State.RUNNING:
                    node.step()
                continue
            if clock is not None:
                clock.close()
                clock = None
            if node.state == State.SAFE_STOP:
                node.safe_stop_tick()
                timeout = node.period_s
            else:
                timeout = 0.05
            if node.mode == "lockstep" and running and node.watchdog is not None:
                node.watchdog.timeout_ns = int(lockstep_timeout * 1e9)
            msg = node.bus.recv(timeout)
            if msg is not None:
                before = node.counters.rejected
                node.on_message(msg)
                if node.counters.rejected == before:
                    last_valid = time.monotonic()
            else:
                node.check_watchdog()
            if idle_timeout > 0 and time.monotonic() - last_valid > idle_timeout:
                logger.info("bench: idle for %.1f s, exiting", idle_timeout)
                return
    finally:
        if clock is not None:
            clock.close()


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING - 10 * args.verbose, stream=sys.stderr,
                        format="%(asctime)s vps-emulator %(levelname)s %(message)s")
    injector = None
    if args.inject:
        from hil.faults import FaultInjector

        try:
            injector = FaultInjector.from_spec(args.inject, seed=args.seed)
        except ValueError as err:
            sys.stderr.write(f"vps-emulator: error: --inject: {err}\n")
            return 2
    stop = _Stop()
    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    try:
        bus = open_bus(args.bus)
    except Exception as err:  # python-can's own errors name the interface; keep them
        sys.stderr.write(f"vps-emulator: error: --bus {args.bus}: {err}\n")
        return 2
    with bus:
        node = EcvtNode(bus, mode=args.mode, injector=injector)
        node.send_status()
        run(node, pacing=args.pacing, lockstep_timeout=args.lockstep_timeout,
            exit_on_stop=args.exit_on_stop, idle_timeout=args.idle_timeout, stop=stop)
        c = node.counters
        if args.json:
            sys.stdout.write(json.dumps({
                "state": node.state.name.lower(), "reason": node.reason.name.lower(),
                "received": c.received, "rejected": c.rejected, "applied": c.applied,
                "sent": c.sent, "steps": c.steps, "safe_stops": c.safe_stops,
                "lost": node.rx.lost, "checks": c.checks}) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
