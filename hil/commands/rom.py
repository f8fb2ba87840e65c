"""`hil rom build` and `hil rom sobol`: one brake ROM on its experimental design; Sobol' indices."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hil.commands._common import DEFAULT_ROMS_DIR, emit, int_at_least, seed_int
from hil.link.errors import ConfigError
from hil.offline.roms import BRAKES, METHODS


def add_parser(sub: argparse._SubParsersAction) -> None:
    rom = sub.add_parser("rom", help="reduced-order brake models")
    rom_sub = rom.add_subparsers(dest="rom_command", required=True)
    build = rom_sub.add_parser("build", help="build a brake ROM on its experimental design")
    build.add_argument("--brake", choices=BRAKES, required=True)
    build.add_argument("--method", choices=METHODS, required=True)
    build.add_argument("--points", type=int_at_least("--points", 20), default=200,
                       help="experimental-design size (Latin hypercube)")
    build.add_argument("--seed", type=seed_int(), default=0,
                       help="seed of the design and of training, in [0, 2**63 - 1]")
    build.add_argument("--out", type=Path, default=DEFAULT_ROMS_DIR, help="artifact directory")
    build.add_argument("--json", action="store_true")
    build.add_argument("--quiet", action="store_true")
    sobol = rom_sub.add_parser("sobol", help="Sobol' indices of a PCE artifact")
    sobol.add_argument("file", type=Path)
    sobol.add_argument("--json", action="store_true")


def run(args: argparse.Namespace) -> int:
    if args.rom_command == "build":
        return _build(args)
    if args.rom_command == "sobol":
        return _sobol(args)
    raise ConfigError(f"unknown rom command {args.rom_command!r}", field="rom")


def _build(args: argparse.Namespace) -> int:
    from hil.offline.roms import build_rom

    built = build_rom(args.brake, args.method, points=args.points, seed=args.seed,
                      roms_dir=args.out, progress=not args.quiet and sys.stderr.isatty())
    if args.json:
        emit(built.summary)
    else:
        s = built.summary
        print(f"{s['brake']} {s['method']}: test NRMSE {s['test_nrmse_pct']:.3f} %, "
              f"fit {s['fit_s']:.2f} s, evaluator {s['eval_us']:.3f} us/call -> {built.path}")
    return 0


def _sobol(args: argparse.Namespace) -> int:
    from models.errors import ArtifactError
    from models.rom.store import load_rom

    try:
        artifact = load_rom(args.file, expect_method="pce")
    except ArtifactError as err:
        raise ConfigError(str(err), field="FILE") from err
    est = artifact.estimator
    names = artifact.metadata.get("input_names", ["F_br", "omega"])
    result = {"file": str(args.file), "brake": artifact.brake, "inputs": list(names),
              "mean": float(est.mean_), "variance": float(est.variance_),
              "sobol_first": dict(zip(names, map(float, est.sobol_first_), strict=True)),
              "sobol_total": dict(zip(names, map(float, est.sobol_total_), strict=True))}
    if args.json:
        emit(result)
        return 0
    print(f"{artifact.brake} brake PCE: mean {result['mean']:.4g} N m, "
          f"variance {result['variance']:.4g} (N m)^2")
    print(f"{'input':<10}{'first':>10}{'total':>10}")
    for name in names:
        print(f"{name:<10}{result['sobol_first'][name]:>10.4f}"
              f"{result['sobol_total'][name]:>10.4f}")
    return 0
