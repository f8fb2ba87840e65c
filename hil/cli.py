"""The `hil` command line: simulate, rom, study, demo.

Configuration errors end before any run starts with exit code 2 and a one-line message naming the
field and what is allowed; a run that fails part-way exits 1 and leaves its outputs flushed and
marked incomplete.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hil.errors import ConfigError
from hil.roms import DEFAULT_ROMS_DIR

BRAKE_CONFIGS = ("fom", "pce", "ffnn", "mixed")


def _positive_float(name: str, low: float = 0.0, high: float = float("inf")):
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: expected a number, got {text!r}") from None
        if not (low < value <= high):
            raise argparse.ArgumentTypeError(
                f"{name}: expected a value in ({low:g}, {high:g}], got {text}")
        return value
    return parse


def _int_at_least(name: str, low: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: expected an integer, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"{name}: expected an integer >= {low}, got {value}")
        return value
    return parse


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments shared by `hil simulate` and `hil-host`: what to run."""
    parser.add_argument("--brakes", choices=BRAKE_CONFIGS, default="fom",
                        help="brake substructures: full-order, PCE, FFNN, or mixed "
                             "(FFNN front + PCE rear)")
    parser.add_argument("--prototype", default="nominal",
                        help='"nominal" (Table 2 means) or INDEX into the seeded 30-prototype LHS')
    parser.add_argument("--seed", type=int, default=0, help="seed of the prototype LHS")
    parser.add_argument("--duration", type=_positive_float("--duration", 0.0, 45.0), default=45.0,
                        help="simulated time [s], at most the 45 s scenario")
    parser.add_argument("--exchange-period", type=_positive_float("--exchange-period", 0.0, 0.1),
                        default=1e-3,
                        help="host <-> eCVT exchange period [s], a multiple of the 0.1 ms step")
    parser.add_argument("--roms", type=Path, default=DEFAULT_ROMS_DIR,
                        help="directory of ROM artifacts (missing ones are built and cached)")
    parser.add_argument("--out", type=Path, default=None, help="HDF5 recording to write")
    parser.add_argument("--json", action="store_true", help="print one JSON summary on stdout")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="hil", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    sim = sub.add_parser("simulate", help="offline coupled simulation, all substructures in one "
                                          "process")
    add_run_arguments(sim)

    rom = sub.add_parser("rom", help="reduced-order brake models")
    rom_sub = rom.add_subparsers(dest="rom_command", required=True)
    build = rom_sub.add_parser("build", help="build a brake ROM on its experimental design")
    build.add_argument("--brake", choices=("front", "rear"), required=True)
    build.add_argument("--method", choices=("pce", "ffnn"), required=True)
    build.add_argument("--points", type=_int_at_least("--points", 20), default=200,
                       help="experimental-design size (Latin hypercube)")
    build.add_argument("--seed", type=int, default=0, help="seed of the design and of training")
    build.add_argument("--out", type=Path, default=DEFAULT_ROMS_DIR, help="artifact directory")
    build.add_argument("--json", action="store_true")
    build.add_argument("--quiet", action="store_true")
    sobol = rom_sub.add_parser("sobol", help="Sobol' indices of a PCE artifact")
    sobol.add_argument("file", type=Path)
    sobol.add_argument("--json", action="store_true")

    study = sub.add_parser("study", help="parametric study: prototypes x hybrid models")
    study.add_argument("--prototypes", type=_int_at_least("--prototypes", 1), default=30)
    study.add_argument("--seed", type=int, default=0)
    study.add_argument("--configs", default="fom,pce,ffnn,mixed")
    study.add_argument("--out", type=Path, default=Path("results") / "study")
    study.add_argument("--jobs", type=_int_at_least("--jobs", 1), default=None)
    study.add_argument("--executor", choices=("local", "dask"), default="local")
    study.add_argument("--scheduler", default=None, help="Dask scheduler address (tcp://...)")
    study.add_argument("--duration", type=_positive_float("--duration", 0.0, 45.0), default=45.0)
    study.add_argument("--roms", type=Path, default=DEFAULT_ROMS_DIR)
    study.add_argument("--via-bus", action="store_true",
                       help="also cross-check a subset over the bus (hil-host --sync lockstep)")
    study.add_argument("--json", action="store_true")
    study.add_argument("--quiet", action="store_true")

    demo = sub.add_parser("demo", help="the main job on the embedded defaults")
    demo.add_argument("--out", type=Path, default=Path("results") / "demo")
    demo.add_argument("--duration", type=_positive_float("--duration", 0.0, 45.0), default=45.0)
    return parser


def _emit(obj: dict[str, Any]) -> None:
    sys.stdout.write(json.dumps(obj, indent=None, sort_keys=False) + "\n")
    sys.stdout.flush()


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        if args.command == "simulate":
            from hil.simulate import simulate_command

            return simulate_command(args, _emit)
        if args.command == "rom":
            from hil.roms import rom_command

            return rom_command(args, _emit)
        if args.command == "study":
            from hil.study import study_command

            return study_command(args, _emit)
        if args.command == "demo":
            from hil.demo import demo_command

            return demo_command(args, _emit)
    except ConfigError as err:
        sys.stderr.write(f"hil: error: {err}\n")
        return 2
    except KeyboardInterrupt:
        sys.stderr.write("hil: interrupted; outputs flushed and marked incomplete\n")
        return 130
    parser.error(f"unknown command {args.command!r}")
    return 2


if __name__ == "__main__":
    raise SystemExit(main())
