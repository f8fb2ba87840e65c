"""`hil simulate`: an offline coupled run, all five substructures in one process."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hil.commands._common import (
    add_overwrite_argument,
    add_run_arguments,
    check_exchanges,
    check_outputs,
    emit,
    positive_float,
    rom_artifacts,
    run_inputs,
    scenario_and_duration,
)
from hil.link.errors import ConfigError


def add_parser(sub: argparse._SubParsersAction) -> None:
    sim = sub.add_parser("simulate", help="offline coupled simulation, all substructures in one "
                                          "process")
    add_run_arguments(sim)
    sim.add_argument("--exchange-period", type=positive_float("--exchange-period", 0.0, 0.1),
                     default=1e-3,
                     help="host <-> eCVT exchange period [s], a multiple of the 0.1 ms step")
    sim.add_argument("--out", type=Path, default=None,
                     help="recording to write: RUN.h5 (HDF5) or RUN.mf4 (ASAM MDF 4)")
    add_overwrite_argument(sim)
    sim.add_argument("--rebuild", action="store_true",
                     help="rebuild a ROM artifact in --roms that does not match (truncated, other "
                          "version, other brake, other --points); without it such an artifact "
                          "is refused, never overwritten")


def run(args: argparse.Namespace) -> int:
    from hil.host.recording.hdf5 import RecorderError
    from hil.host.recording.outputs import recorder_for
    from hil.offline.simulate import check_exchange_period
    from models.errors import ParameterError
    from models.parameters import resolve_prototype

    try:
        prototype = resolve_prototype(args.prototype, seed=args.seed)
    except ParameterError as err:
        raise ConfigError(str(err), field="--prototype") from err
    scenario, args.duration = scenario_and_duration(args)
    check_exchange_period(args.exchange_period)
    check_exchanges(args.duration, args.exchange_period)
    if args.roms.exists() and not args.roms.is_dir():
        raise ConfigError(f"expected a directory of ROM artifacts, got the file {args.roms}",
                          field="--roms")
    check_outputs({"--out": args.out}, overwrite=args.overwrite, inputs=run_inputs(args))
    if args.out is not None:
        try:
            recorder_for(args.out)
        except ValueError as err:
            raise ConfigError(str(err), field="--out") from None
    try:
        result = _simulate(args, prototype, scenario)
    except RecorderError as err:  # not even the rows kept could be written
        sys.stderr.write(f"hil: run incomplete: {err}\n")
        return 1
    if args.json:
        emit(result.summary())
    else:
        s = result.summary()
        print(f"{args.brakes} brakes, {result.steps} exchanges of {args.exchange_period * 1e3:g} "
              f"ms: compute {result.compute_s:.2f} s, realtime factor {result.realtime_factor:.3f}"
              f", complete={result.complete}")
        v = s["signals"]["v"]
        print(f"v [m/s]: max {v['max']:.2f}, final {v['final']:.2f}")
        if result.substructure_us:
            print("cost per exchange [us]: " + ", ".join(
                f"{name} {us:.1f}" for name, us in result.substructure_us.items()))
        if args.out:
            print(f"recording: {args.out}")
    if not result.complete:
        sys.stderr.write(f"hil: run incomplete: {result.reason}\n")
        return 1
    return 0


def _simulate(args: argparse.Namespace, prototype, scenario):  # -> SimulationResult
    from hil.host.recording.metadata import run_metadata, utc_now
    from hil.offline.simulate import simulate

    started = utc_now()
    return simulate(prototype, args.brakes, duration=args.duration,
                    exchange_period=args.exchange_period, roms_dir=args.roms, out=args.out,
                    progress=not args.quiet, rebuild=args.rebuild,
                    scenario=scenario,
                    attrs=run_metadata(source="hil simulate",
                                       scenario="paper" if scenario is None else scenario.name,
                                       brakes=args.brakes, seed=args.seed,
                                       prototype=args.prototype, duration_s=args.duration,
                                       exchange_period_s=args.exchange_period,
                                       rom_artifacts=rom_artifacts(args.brakes, args.roms),
                                       started_utc=started))
