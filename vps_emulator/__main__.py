"""`vps-emulator`: the eCVT bench emulator, its own process and clock, behind a CAN bus."""

from __future__ import annotations

import argparse
import contextlib
import gc
import json
import logging
import os
import signal
import sys
from collections.abc import Sequence
from contextlib import nullcontext
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hil.link.affinity import allowed_cpus, pin_process
from hil.link.auth import Authenticator, AuthKeyError, load_key
from hil.link.bus import auto_spec, open_bus, parse_bus_spec
from hil.link.clock import realtime_io
from hil.link.contract import load_contract
from vps_emulator.node import EcvtNode
from vps_emulator.phase import PhaseLock
from vps_emulator.serve import StopFlag, serve

if TYPE_CHECKING:
    import can

    from hil.link.faults import FaultInjector

logger = logging.getLogger("vps_emulator")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="vps-emulator", description=__doc__,
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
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
    parser.add_argument("--fmu", type=Path, default=None,
                        help="the eCVT as a co-simulation FMU (tau_en, w_vd [, thr] in; w_en, "
                             "tau_vd out, matched by name; docs/fmi.md)")
    parser.add_argument("--map", type=Path, default=None, metavar="FILE",
                        help="JSON object renaming contract signals to the FMU's variables")
    parser.add_argument("--cpus", default=None, metavar="LIST",
                        help="run on these CPUs only, e.g. 0 or 0,2 (off the host loop's core "
                             "on a shared machine; hil-host --cpu auto passes it)")
    parser.add_argument("--json", action="store_true", help="print a JSON summary on exit")
    parser.add_argument("--verbose", "-v", action="count", default=0)
    return parser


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
        "lost": node.rx.lost, "checks": c.checks,
        "containers": {"sent": c.containers_sent, "received": node.receive.containers},
        "phases_us": node.phases.summary()}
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


def _cpus(args: argparse.Namespace, problems: list[str]) -> frozenset[int]:
    """The CPUs of ``--cpus`` (empty: not given, or a problem noted)."""
    if args.cpus is None:
        return frozenset()
    allowed = allowed_cpus()
    try:
        cpus = frozenset(int(c) for c in args.cpus.split(","))
    except ValueError:
        cpus = frozenset({-1})
    if not cpus or not cpus <= allowed:
        problems.append(f"--cpus: expected a comma-separated list of the CPUs this process may "
                        f"use ({','.join(map(str, sorted(allowed)))}), got {args.cpus!r}")
        return frozenset()
    return cpus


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
    """Exit codes: 0 stopped normally; 1 the bus failed during the run; 2 configuration error;
    130 / 143 stopped by its operator (SIGINT / SIGTERM: safe state, announced on the bus)."""
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING - 10 * args.verbose, stream=sys.stderr,
                        format="%(asctime)s vps-emulator %(levelname)s %(message)s")
    problems = _validate(args)
    cpus = _cpus(args, problems)
    auth = _authenticator(args, problems)
    injector = _injector(args, problems)
    factory = _ecvt_factory(args, problems)
    if problems:
        return _refuse(args, "; ".join(problems), "; ".join(problems))
    placement = pin_process(cpus) if cpus else "not pinned"
    stop = StopFlag()
    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    try:
        spec, bus = _open_bus(args)
    except Exception as err:  # python-can's own errors name the interface; keep them
        return _refuse(args, f"--bus {args.bus}: {' '.join(str(err).split())}", f"--bus: {err}")
    sys.stderr.write(f"vps-emulator: bus {spec} (mode {args.mode})\n")
    sys.stderr.flush()
    with bus:
        node = EcvtNode(bus, mode=args.mode, injector=injector, ramp_periods=args.ramp_periods,
                        lockstep_timeout=args.lockstep_timeout, auth=auth,
                        ecvt_factory=factory)
        node.warm_up()  # compiled and exercised before the bench reports anything
        # as in the host loop: keep the collector off everything allocated at start-up
        gc.collect()
        gc.freeze()
        phase: list[PhaseLock] = []
        code = _serve(node, args, spec, stop, phase)
        if code == 0 and stop.signum:  # stopped by its operator: 128 + N, as a shell reports
            code = 128 + stop.signum
        if args.json:
            extra = {"phase_lock": phase[-1].summary()} if phase else {}
            _emit({**summary(node, injector), **extra, "cpu": placement, "exit_code": code})
    return code


def _ecvt_factory(args: argparse.Namespace, problems: list[str]) -> Any:
    """The eCVT FMU behind ``--fmu`` (None: the built-in eCVT, or a problem noted)."""
    if args.fmu is None:
        if args.map is not None:
            problems.append("--map: renames the variables of an --fmu; give --fmu too")
        return None
    from hil.link.errors import ConfigError
    from hil.substructures.ecvt_fmu import FmuEcvtFactory

    try:
        return FmuEcvtFactory(args.fmu, args.map)
    except ConfigError as err:
        problems.append(str(err))
        return None


def _injector(args: argparse.Namespace, problems: list[str]) -> FaultInjector | None:
    """The bench side's fault injection from ``--inject`` (None: none, or a problem noted)."""
    if not args.inject or problems:
        return None
    from hil.link.faults import FaultInjector  # only with --inject

    try:
        return FaultInjector.from_spec(args.inject, seed=args.seed)
    except ValueError as err:
        problems.append(f"--inject: {err}")
        return None


def _open_bus(args: argparse.Namespace) -> tuple[str, can.BusABC]:
    parsed = parse_bus_spec(args.bus)
    spec = str(auto_spec() if parsed.interface == "auto" else parsed)
    # the bus client's reader threads inherit RT priority (hil.link.clock.realtime_io)
    with realtime_io() if args.pacing == "realtime" else nullcontext():
        return spec, open_bus(spec, can_filters=load_contract().can_filters())


def _refuse(args: argparse.Namespace, message: str, json_error: str) -> int:
    """A configuration error before anything ran: one line on stderr (and --json), exit 2."""
    sys.stderr.write(f"vps-emulator: error: {message}\n")
    if args.json:
        _emit({"state": "init", "error": json_error, "exit_code": 2})
    return 2


def _serve(node: EcvtNode, args: argparse.Namespace, spec: str, stop: StopFlag,
           phase: list[PhaseLock]) -> int:
    try:
        node.send_status()
        serve(node, pacing=args.pacing, lockstep_timeout=args.lockstep_timeout,
            exit_on_stop=args.exit_on_stop, idle_timeout=args.idle_timeout, stop=stop,
            phase_out=phase)
    except Exception as err:  # the bus went away under us: report it in one line
        sys.stderr.write(f"vps-emulator: error: bus {spec} lost in state "
                         f"{node.state.name.lower()}: {type(err).__name__}: "
                         f"{' '.join(str(err).split())}\n")
        return 1
    return 0


def _emit(obj: dict[str, Any]) -> None:
    try:
        sys.stdout.write(json.dumps(obj) + "\n")
        sys.stdout.flush()
    except BrokenPipeError:  # the reader (a host that spawned us) is gone: nobody to tell
        with contextlib.suppress(OSError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())


if __name__ == "__main__":
    raise SystemExit(main())
