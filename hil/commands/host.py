"""`hil-host`: engine, body and brakes on a fixed clock, exchanging with the eCVT bench over CAN.

Exit codes: 0 complete; 1 the run ended early (bench lost, bus lost, numerical fault; outputs
flushed and marked incomplete, one-line reason on stderr); 2 configuration error before anything
started (the message names the option and what is allowed); 130 interrupted (SIGINT/SIGTERM).
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
from collections.abc import Sequence
from pathlib import Path

from hil.commands._common import (
    BRAKE_CONFIGS,
    DEFAULT_ROMS_DIR,
    add_scenario_arguments,
    check_writable,
    emit,
    positive_float,
    scenario_and_duration,
)
from hil.link.errors import ConfigError, HilError
from models.errors import ModelError, ParameterError


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hil-host", description=__doc__.splitlines()[0])
    p.add_argument("--bus", default="auto",
                   help="INTERFACE:CHANNEL[,key=value...] or auto (vcan0 if present, else a "
                        "loopback transport on 127.0.0.1 started on demand)")
    p.add_argument("--brakes", choices=BRAKE_CONFIGS, default="fom")
    p.add_argument("--prototype", default="nominal")
    p.add_argument("--seed", type=int, default=0, help="seed of the prototype LHS and injection")
    add_scenario_arguments(p)
    p.add_argument("--rate", type=positive_float("--rate", 0.0, 10000.0), default=1000.0,
                   help="exchange rate [Hz] (substructures integrated at 0.1 ms inside)")
    p.add_argument("--pacing", choices=("realtime", "fast"), default="realtime")
    p.add_argument("--sync", choices=("lockstep", "free"), default=None,
                   help="default: free with realtime pacing, lockstep with fast")
    p.add_argument("--spawn-vps", action="store_true",
                   help="start vps-emulator as a child process on the same bus")
    p.add_argument("--roms", type=Path, default=DEFAULT_ROMS_DIR)
    p.add_argument("--out", type=Path, default=None, help="HDF5 recording")
    p.add_argument("--rerun", dest="rerun_file", type=Path, default=None,
                   help="write a Rerun recording (.rrd)")
    p.add_argument("--rerun-connect", default=None,
                   help="stream to a Rerun viewer, e.g. rerun+http://127.0.0.1:9876/proxy")
    p.add_argument("--log-frames", type=Path, default=None,
                   help="record every frame (.blf or .asc, python-can loggers)")
    p.add_argument("--max-feedback-loss", type=int, default=3,
                   help="N: the run stops at the N-th exchange in a row without fresh valid "
                        "feedback (the last valid value is held over the first N-1; free sync)")
    p.add_argument("--watchdog-periods", type=int, default=3,
                   help="the bench's watchdog: N of its periods without a valid command -> "
                        "safe stop (sent in HostControl)")
    p.add_argument("--lockstep-timeout", type=float, default=1.0,
                   help="lockstep sync: seconds to wait for the bench's reply before stopping")
    p.add_argument("--inject", default="",
                   help="fault injection on the host side, e.g. drop=0.01,corrupt=0.001 "
                        "(docs/faults.md); seeded by --seed")
    p.add_argument("--inject-vps", default="",
                   help="fault injection passed to the spawned bench (with --spawn-vps)")
    p.add_argument("--json", action="store_true")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--verbose", "-v", action="count", default=0)
    return p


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
        except ConfigError:
            raise ConfigError(f"{missing[0].name} is missing and {roms} is not writable (a "
                              f"missing ROM is built there; build it with `hil rom build`)",
                              field="--roms")


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING - 10 * args.verbose, stream=sys.stderr,
                        format="%(asctime)s hil-host %(levelname)s %(message)s")
    from hil.host.loop import Host, HostConfig
    from hil.offline.roms import brake_slots
    from models.parameters import resolve_prototype

    # SIGTERM ends the run like Ctrl-C: outputs flushed and marked incomplete.
    signal.signal(signal.SIGTERM, signal.default_int_handler)
    try:
        try:
            prototype = resolve_prototype(args.prototype, seed=args.seed)
        except ParameterError as err:
            raise ConfigError(str(err), field="--prototype") from err
        scenario, duration = scenario_and_duration(args)
        config = HostConfig(
            bus=args.bus, brakes=args.brakes, prototype=prototype, duration=duration,
            scenario=scenario, duration_limit=max(45.0, scenario.duration),
            rate_hz=args.rate, pacing=args.pacing, sync=args.sync, spawn_vps=args.spawn_vps,
            out=args.out, rerun_file=args.rerun_file, rerun_connect=args.rerun_connect,
            log_frames=args.log_frames, roms_dir=args.roms,
            max_feedback_loss=args.max_feedback_loss, watchdog_periods=args.watchdog_periods,
            lockstep_timeout=args.lockstep_timeout, inject=args.inject,
            inject_bench=args.inject_vps, seed=args.seed,
            progress=not args.quiet and sys.stderr.isatty())
        config.validate()
        if args.brakes != "fom":
            _check_roms_dir(args.roms, args.brakes)
        try:
            slots = brake_slots(args.brakes, args.roms, progress=config.progress)
        except (ModelError, OSError) as err:  # missing/corrupt artifact that cannot be rebuilt
            raise ConfigError(f"cannot load the {args.brakes} brake ROMs from {args.roms}: "
                              f"{err}", field="--roms") from err
        host = Host(config, slots)
    except ConfigError as err:
        sys.stderr.write(f"hil-host: error: {' '.join(str(err).split())}\n")
        return 2
    try:
        with host:
            result = host.run()
    except KeyboardInterrupt:
        sys.stderr.write("hil-host: interrupted; outputs flushed and marked incomplete\n")
        return 130
    except HilError as err:  # before the loop: bench absent or faulted during the handshake
        sys.stderr.write(f"hil-host: error: {' '.join(str(err).split())}\n")
        return 1
    if args.json:
        emit(result.summary())
    elif not args.quiet:
        s = result.summary()
        print(f"{s['steps']} exchanges, complete={s['complete']}, misses={s['deadline_misses']}, "
              f"rtt p50/p99 {s['rtt_us']['p50']}/{s['rtt_us']['p99']} us, "
              f"compute p99 {s['compute_us']['p99']} us")
    if not result.complete:
        sys.stderr.write(f"hil-host: run incomplete: {result.reason}\n")
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
