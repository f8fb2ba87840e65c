"""`hil-host`: engine, body and brakes on a fixed clock, exchanging with the eCVT bench over CAN.

Exit codes: 0 complete; 1 the run ended early (bench lost, bus lost, numerical fault; outputs
flushed and marked incomplete, one-line reason on stderr); 2 configuration error before anything
started (the message names the option and what is allowed); 129 / 130 / 143 ended by SIGHUP /
SIGINT / SIGTERM (outputs flushed and marked incomplete).
"""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hil.commands import _signals
from hil.commands._common import (
    add_overwrite_argument,
    add_run_arguments,
    add_version_argument,
    check_exchanges,
    check_outputs,
    check_writable,
    emit,
    float_in_range,
    positive_float,
    rom_artifacts,
    run_inputs,
    scenario_and_duration,
)
from hil.commands.runfile import add_config_argument, parse_with_run_file
from hil.host.compensation import COMPENSATION_ORDERS
from hil.host.config import (
    FEEDBACK_TIMEOUT_MS,
    WATCHDOG_MS,
    HostConfig,
    HostConfigError,
    rate_range_hz,
)
from hil.host.loop import Host
from hil.host.result import HostResult
from hil.link.errors import ConfigError, HilError
from models.errors import ModelError, ParameterError

#: the flag of each HostConfig field (problems are reported in the flags' words)
FLAGS: dict[str, str] = {
    "bus": "--bus", "brakes": "--brakes", "duration": "--duration", "rate_hz": "--exchange-rate",
    "pacing": "--pacing", "sync": "--sync", "spawn_vps": "--spawn-vps", "out": "--out",
    "rerun_file": "--rerun", "rerun_connect": "--rerun-connect", "log_frames": "--log-frames",
    "feedback_timeout_ms": "--feedback-timeout-ms", "max_feedback_loss": "--max-feedback-loss",
    "watchdog_ms": "--watchdog-ms", "watchdog_periods": "--watchdog-periods",
    "compensate": "--compensate", "lockstep_timeout": "--lockstep-timeout",
    "inject": "--inject", "inject_bench": "--inject-vps", "seed": "--seed", "auth": "--auth",
    "cpu": "--cpu",
}

_AUTH_HELP = ("authenticated mode (SecOC-like MAC + freshness on CAN FD frames; docs/security.md):"
              " key file of 16..64 bytes, mode 0600, the same as vps-emulator --auth")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hil-host", description=__doc__.splitlines()[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    add_version_argument(p)
    p.add_argument("--bus", default="auto",
                   help="INTERFACE:CHANNEL[,key=value...] or auto (vcan0 if present, else "
                        "udp_multicast on the interface-local group ff01::7079:7468:6f6e; "
                        "with --spawn-vps on a port of the pair's own)")
    add_run_arguments(p)  # --brakes, --prototype, --seed, --scenario, --duration, --roms, ...
    p.add_argument("--exchange-rate", "--rate", dest="rate", default=1000.0,
                   type=float_in_range("--exchange-rate", *rate_range_hz(HostConfig.host_step)),
                   help="host <-> bench exchange rate [Hz], [20, 10000] (not a CAN bitrate; "
                        "substructures integrated at 0.1 ms inside); --rate is the old name")
    p.add_argument("--pacing", choices=("realtime", "fast"), default="realtime",
                   help="realtime: one exchange per period on the wall clock (SCHED_FIFO when "
                        "granted); fast: as fast as the bench answers (validation)")
    p.add_argument("--sync", choices=("lockstep", "free"), default=None,
                   help="default: free with realtime pacing, lockstep with fast")
    p.add_argument("--spawn-vps", action="store_true",
                   help="start vps-emulator as a child process on the same bus")
    p.add_argument("--cpu", default="none",
                   help="real-time pacing: auto puts the loop thread on the highest CPU and "
                        "every other thread, and a spawned bench, on the others; N: the loop's "
                        "CPU; none: the scheduler places them")
    _add_output_arguments(p)
    p.add_argument("--feedback-timeout-ms", type=float, default=FEEDBACK_TIMEOUT_MS,
                   help="the run stops when the oldest unanswered command has waited longer "
                        "than this [ms]; shorter gaps are bridged and counted (free sync)")
    p.add_argument("--max-feedback-loss", type=int, default=None,
                   help="alias of --feedback-timeout-ms in exchanges: stop at the N-th exchange "
                        "without fresh feedback")
    p.add_argument("--watchdog-ms", type=float, default=WATCHDOG_MS,
                   help="the bench's watchdog [ms]: that long without a valid command -> safe "
                        "stop (sent in HostControl as periods, at most 255)")
    p.add_argument("--watchdog-periods", type=int, default=None,
                   help="alias of --watchdog-ms in bench periods [1, 255]")
    p.add_argument("--compensate", choices=tuple(COMPENSATION_ORDERS), default="none",
                   help="extrapolate aged feedback over its age: none (hold), linear, quadratic")
    p.add_argument("--lockstep-timeout", type=float, default=1.0,
                   help="lockstep sync: seconds to wait for the bench's reply before stopping")
    p.add_argument("--inject", default="",
                   help="fault injection on the host side, e.g. drop=0.01,corrupt=0.001 "
                        "(docs/faults.md); seeded by --seed")
    p.add_argument("--auth", type=Path, metavar="KEYFILE", help=_AUTH_HELP)
    p.add_argument("--inject-vps", default="",
                   help="fault injection passed to the spawned bench (with --spawn-vps)")
    p.add_argument("--verbose", "-v", action="count", default=0,
                   help="more log lines on stderr (-v info, -vv debug)")
    add_config_argument(p)
    return p


def _add_output_arguments(p: argparse.ArgumentParser) -> None:
    """Recordings: signals, Rerun, frame log (docs/recording.md)."""
    p.add_argument("--out", type=Path, default=None,
                   help="recording: RUN.h5 (HDF5) or RUN.mf4 (ASAM MDF 4)")
    p.add_argument("--rerun", dest="rerun_file", type=Path, default=None,
                   help="write a Rerun recording (.rrd)")
    p.add_argument("--rerun-connect", default=None,
                   help="stream to a Rerun viewer, e.g. rerun+http://127.0.0.1:9876/proxy")
    p.add_argument("--rerun-rate", type=positive_float("--rerun-rate", 0.0, 10000.0),
                   default=250.0,
                   help="rows per second streamed to Rerun [Hz] (every exchange-rate/rerun-rate-"
                        "th exchange; the --out recording keeps all; stated in the recording)")
    p.add_argument("--log-frames", type=Path, default=None,
                   help="record every frame, Tx/Rx marked: .blf, .asc, .mf4 (DBC attached), "
                        ".log, .csv, .trc")
    add_overwrite_argument(p)


def _check_roms_dir(roms: Path, brakes: str) -> None:
    """Fail fast on a --roms that can hold no artifacts (a missing ROM is built there)."""
    from hil.offline.roms import CONFIG_METHODS, artifact_path

    if roms.exists() and not roms.is_dir():
        raise ConfigError(f"expected a directory of ROM artifacts, got the file {roms}",
                          field="--roms")
    missing = [artifact_path(roms, brake, method)
               for brake, method in CONFIG_METHODS[brakes].items()
               if not artifact_path(roms, brake, method).exists()]
    if missing:
        try:
            check_writable(missing[0], "--roms")
        except ConfigError as err:
            raise ConfigError(f"{missing[0].name} is missing and {roms} is not writable (a "
                              f"missing ROM is built there; build it with `hil rom build`)",
                              field="--roms") from err


def _config(args: argparse.Namespace) -> HostConfig:
    from models.parameters import resolve_prototype

    try:
        prototype = resolve_prototype(args.prototype, seed=args.seed)
    except ParameterError as err:
        raise ConfigError(str(err), field="--prototype") from err
    scenario, duration = scenario_and_duration(args)
    check_outputs({"--out": args.out, "--rerun": args.rerun_file,
                   "--log-frames": args.log_frames}, overwrite=True, inputs=run_inputs(args))
    config = HostConfig(
        bus=args.bus, brakes=args.brakes, prototype=prototype, duration=duration,
        scenario=scenario, duration_limit=max(45.0, scenario.duration),
        rate_hz=args.rate, pacing=args.pacing, sync=args.sync, spawn_vps=args.spawn_vps,
        out=args.out, rerun_file=args.rerun_file, rerun_connect=args.rerun_connect,
        log_frames=args.log_frames, overwrite=args.overwrite,
        rom_artifacts=rom_artifacts(args.brakes, args.roms), prototype_label=args.prototype,
        rerun_decimate=_rerun_decimate(args.rate, args.rerun_rate),
        feedback_timeout_ms=args.feedback_timeout_ms,
        max_feedback_loss=args.max_feedback_loss, watchdog_ms=args.watchdog_ms,
        watchdog_periods=args.watchdog_periods, compensate=args.compensate,
        lockstep_timeout=args.lockstep_timeout, inject=args.inject,
        inject_bench=args.inject_vps, seed=args.seed, auth=args.auth, cpu=args.cpu,
        progress=not args.quiet and sys.stderr.isatty())
    config.validate(names=FLAGS)
    check_exchanges(config.duration, config.period_s)
    return config


def _build_host(args: argparse.Namespace) -> Host:
    from hil.offline.roms import FOM_CONFIGS, brake_slots

    config = _config(args)
    if (args.rerun_file or args.rerun_connect) and config.rerun_decimate > 1:
        _say(f"note: Rerun gets every {config.rerun_decimate}-th exchange "
             f"({args.rate / config.rerun_decimate:g} Hz; --rerun-rate {args.rerun_rate:g} "
             f"asked); --out keeps all")
    if args.brakes not in FOM_CONFIGS and not args.brakes.startswith("fmu:"):
        _check_roms_dir(args.roms, args.brakes)
    try:
        slots = brake_slots(args.brakes, args.roms, progress=config.progress)
        if args.brakes.startswith("fmu:"):  # opened for the life of this process
            from hil.substructures.brake_fmu import open_slot

            slots = (open_slot(slots[0], "front"), open_slot(slots[1], "rear"))
    except (ModelError, OSError) as err:  # missing/corrupt artifact that cannot be rebuilt
        raise ConfigError(f"cannot load the {args.brakes} brake ROMs from {args.roms}: "
                          f"{err}", field="--roms") from err
    return Host(config, slots, notify=_say)


def _say(message: str) -> None:
    sys.stderr.write(f"hil-host: {message}\n")
    sys.stderr.flush()


def _fail(args: argparse.Namespace, code: int, message: str) -> int:
    """One-line reason on stderr and, with --json, a summary on stdout: every exit path."""
    _say(message)
    if args.json:
        emit({"complete": False, "reason": message, "steps": 0, "exit_code": code})
    return code


def _report(args: argparse.Namespace, host: Host, result: HostResult, code: int) -> None:
    """The run's summary and verdict (also of a partial run), in JSON or text; the verdict and
    the resolved configuration stored in the --out recording."""
    from hil.commands._verdict import run_verdict, verdict_lines
    from hil.offline.provenance import amend_recording

    s = result.summary()
    verdict = run_verdict(args, s, result.signals, host.config.scenario)
    if args.out is not None and getattr(args, "run_config", None):
        amend_recording(args.out, config=args.run_config)
    if args.json:
        emit({**s, "bus_load": _bus_load(host), "verdict": verdict.to_dict(),
              "exit_code": code})
        return
    if args.quiet:
        return
    print(f"{s['steps']} exchanges, complete={s['complete']}, misses={s['deadline_misses']}, "
          f"rtt p50/p99 {s['rtt_us']['p50']}/{s['rtt_us']['p99']} us, "
          f"compute p99 {s['compute_us']['p99']} us")
    print(verdict_lines(verdict))


def _bus_load(host: Host) -> dict[str, Any] | None:
    """The contract's load on the run's bus (hil.link.busload), for the start line and the
    summary: on a simulated bus, what a real CAN bus would carry."""
    found = host.config.bus_budget()
    if found is None:
        return None
    load, real = found
    return {"load": load.load, "kind": load.kind, "real_can": real, "verdict": load.verdict()}


def _rerun_decimate(rate_hz: float, rerun_rate_hz: float) -> int:
    """Every n-th exchange to Rerun (all when the exchange rate is at most --rerun-rate)."""
    return max(1, round(rate_hz / rerun_rate_hz))


def in_flag_words(err: ConfigError) -> str:
    """The error's message, its field named by its flag (one line)."""
    if err.field in FLAGS and not isinstance(err, HostConfigError):  # those speak our names
        text = f"{FLAGS[err.field]}: {str(err).removeprefix(f'{err.field}: ')}"
    else:
        text = str(err)
    return " ".join(text.split())


def _bus_hint(err: ConfigError) -> str:
    """A socketcan bus on a kernel without AF_CAN: say so and what to use instead."""
    text = str(err)
    if "socketcan" in text and ("Errno 97" in text or "Address family not supported" in text):
        return (" (this kernel has no SocketCAN support, AF_CAN; use --bus auto: udp_multicast "
                "on the interface-local group, between processes)")
    return ""


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = parse_with_run_file(build_parser(), argv)
    except ConfigError as err:
        _say(f"error: {err}")
        return 2
    logging.basicConfig(level=logging.WARNING - 10 * args.verbose, stream=sys.stderr,
                        format="%(asctime)s hil-host %(levelname)s %(message)s")
    # SIGTERM and SIGHUP end the run like Ctrl-C: outputs flushed and marked incomplete.
    _signals.install()
    try:
        host = _build_host(args)  # may build a missing ROM first: long enough to be signalled
    except ConfigError as err:
        return _fail(args, 2, f"error: {in_flag_words(err)}{_bus_hint(err)}")
    except KeyboardInterrupt as err:
        return _fail(args, _signals.exit_code(err),
                     f"{str(err) or 'interrupted'} while setting up; nothing was run")
    _say(f"bus {host.bus_spec}")
    load = _bus_load(host)
    if load is not None:
        _say(load["verdict"] + ("" if load["real_can"] else
                                " (on a real CAN bus; this one is simulated)"))
    try:
        with host:
            result = host.run()
    except KeyboardInterrupt as err:
        what = f"{str(err) or 'interrupted'}; outputs flushed and marked incomplete"
        partial = getattr(err, "result", None)  # the exchanges run before it (Host.run)
        if partial is None:
            return _fail(args, _signals.exit_code(err), what)
        _report(args, host, partial, _signals.exit_code(err))
        _say(what)
        return _signals.exit_code(err)
    except ConfigError as err:  # e.g. another host on the bus: refused before anything ran
        return _fail(args, 2, f"error: {in_flag_words(err)}")
    except HilError as err:  # before the loop: bench absent or faulted during the handshake
        return _fail(args, 1, f"error: {' '.join(str(err).split())}")
    _report(args, host, result, 0 if result.complete else 1)
    for other in result.summary()["bus"].get("other_nodes", ()):  # the run went on; say who
        _say(f"warning: {other} on bus {host.bus_spec}")
    if not result.complete:
        _say(f"run incomplete: {result.reason}")
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
