"""`hil simulate`: an offline coupled run, all five substructures in one process."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hil.commands._common import (
    add_run_arguments,
    check_writable,
    emit,
    positive_float,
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
    sim.add_argument("--out", type=Path, default=None, help="HDF5 recording to write")


def run(args: argparse.Namespace) -> int:
    from hil.offline.simulate import check_exchange_period, simulate
    from models.errors import ParameterError
    from models.parameters import resolve_prototype

    try:
        prototype = resolve_prototype(args.prototype, seed=args.seed)
    except ParameterError as err:
        raise ConfigError(str(err), field="--prototype") from err
    scenario, duration = scenario_and_duration(args)
    check_exchange_period(args.exchange_period)
    check_writable(args.out, "--out")
    show = not args.quiet and sys.stderr.isatty()
    result = simulate(prototype, args.brakes, duration=duration,
                      exchange_period=args.exchange_period, roms_dir=args.roms, out=args.out,
                      progress=show, scenario=scenario)
    if args.json:
        emit(result.summary())
    else:
        s = result.summary()
        print(f"{args.brakes} brakes, {result.steps} exchanges of {args.exchange_period * 1e3:g} "
              f"ms: compute {result.compute_s:.2f} s, realtime factor {result.realtime_factor:.3f}"
              f", complete={result.complete}")
        v = s["signals"]["v"]
        print(f"v [m/s]: max {v['max']:.2f}, final {v['final']:.2f}")
        if args.out:
            print(f"recording: {args.out}")
    if not result.complete:
        sys.stderr.write(f"hil: run incomplete: {result.reason}\n")
        return 1
    return 0
