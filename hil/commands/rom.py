"""`hil rom build | convergence | sobol | trust | export`: brake ROMs on their designs (or on any
black box, hil.commands.fmu), their convergence, Sobol' indices computed from a PCE's
coefficients, trusting an artifact built elsewhere, exporting one as an FMU.

Each sub-command is one ``(add, run)`` pair in :data:`SUBCOMMANDS`; one that lives in another
module sits there the same way (``"export"`` from :mod:`hil.commands.fmu`).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from hil.commands import fmu as fmu_commands
from hil.commands._common import DEFAULT_ROMS_DIR, emit, int_at_least, seed_int
from hil.link.errors import ConfigError
from hil.offline.roms import BRAKES, METHODS

Adder = Callable[[argparse._SubParsersAction], None]
Runner = Callable[[argparse.Namespace], int]


def add_parser(sub: argparse._SubParsersAction) -> None:
    rom = sub.add_parser("rom", help="reduced-order brake models")
    rom_sub = rom.add_subparsers(dest="rom_command", required=True)
    for add, _ in SUBCOMMANDS.values():
        add(rom_sub)


def run(args: argparse.Namespace) -> int:
    if args.rom_command not in SUBCOMMANDS:
        raise ConfigError(f"unknown rom command {args.rom_command!r}; expected one of "
                          f"{sorted(SUBCOMMANDS)}", field="rom")
    return SUBCOMMANDS[args.rom_command][1](args)


# ---------------------------------------------------------------------------------------------
# build
# ---------------------------------------------------------------------------------------------
def _add_build(rom_sub: argparse._SubParsersAction) -> None:
    build = rom_sub.add_parser(
        "build", help="build a brake ROM on its experimental design",
        description="Fits a ROM on the design's inputs and outputs only (the dead zone, floor "
                    "and output limits are learned from them), saves it and records its hash "
                    "in the directory's lock file.")
    build.add_argument("--brake", choices=BRAKES,
                       help="which brake substructure the ROM replaces (or --fmu/--python)")
    build.add_argument("--method", choices=METHODS, required=True,
                       help="polynomial chaos expansion, feed-forward neural network, or their "
                            "dynamic (NARX) forms")
    build.add_argument("--points", type=int_at_least("--points", 20), default=200,
                       help="experimental-design size (Latin hypercube)")
    build.add_argument("--seed", type=seed_int(), default=0,
                       help="seed of the design and of training, in [0, 2**63 - 1]")
    build.add_argument("--out", type=Path, default=DEFAULT_ROMS_DIR, help="artifact directory")
    build.add_argument("--rebuild", action="store_true",
                       help="overwrite an existing artifact (without it an existing one is kept "
                            "and the command refuses)")
    build.add_argument("--json", action="store_true",
                       help="print one JSON summary on stdout (full precision)")
    build.add_argument("--quiet", action="store_true", help="no progress bar")
    fmu_commands.add_blackbox_build_arguments(build)


def _build(args: argparse.Namespace) -> int:
    from hil.offline.roms import artifact_path, build_rom

    if fmu_commands.is_blackbox_build(args):
        return fmu_commands.run_blackbox_build(args)
    if args.brake is None:
        raise ConfigError("expected --brake front|rear, --fmu FILE or --python MODULE:CALLABLE",
                          field="--brake")
    existing = artifact_path(args.out, args.brake, args.method)
    if existing.exists() and not args.rebuild:
        raise ConfigError(f"{existing} exists; pass --rebuild to overwrite it", field="--rebuild")
    if existing.exists():
        sys.stderr.write(f"hil: warning: overwriting {existing}\n")

    built = build_rom(args.brake, args.method, points=args.points, seed=args.seed,
                      roms_dir=args.out, progress=not args.quiet and sys.stderr.isatty())
    if args.json:
        emit(built.summary)
    else:
        s = built.summary
        print(f"{s['brake']} {s['method']}: test NRMSE {s['test_nrmse_pct']:.3f} %, "
              f"fit {s['fit_s']:.2f} s, evaluator {s['eval_us']:.3f} us/call -> {built.path}")
    return 0


# ---------------------------------------------------------------------------------------------
# convergence
# ---------------------------------------------------------------------------------------------
def _add_convergence(rom_sub: argparse._SubParsersAction) -> None:
    conv = rom_sub.add_parser(
        "convergence", help="ROM test error against the design size and the seed",
        description="Builds seeded designs of each size, fits one ROM on each and tests all on "
                    "one independent design (seed 1000, 200 points).")
    conv.add_argument("--brake", choices=BRAKES, required=True,
                      help="which brake substructure the ROM replaces")
    conv.add_argument("--method", choices=METHODS[:2], required=True,
                      help="polynomial chaos expansion or feed-forward neural network")
    conv.add_argument("--points", type=_point_list, default=[50, 100, 200, 400],
                      help="comma-separated design sizes (default: 50,100,200,400)")
    conv.add_argument("--seeds", type=int_at_least("--seeds", 1), default=3,
                      help="seeds per design size: 0 .. N-1 (default: 3)")
    conv.add_argument("--roms", type=Path, default=DEFAULT_ROMS_DIR,
                      help="directory whose designs/ caches the designs")
    conv.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    conv.add_argument("--quiet", action="store_true", help="no progress bar")


def _point_list(text: str) -> list[int]:
    """``"50,100,200"`` -> ``[50, 100, 200]``; every size an integer >= 20."""
    parse = int_at_least("--points", 20)
    try:
        sizes = [parse(part.strip()) for part in text.split(",") if part.strip()]
    except argparse.ArgumentTypeError as err:
        raise argparse.ArgumentTypeError(f"{err} (a comma-separated list)") from None
    if not sizes:
        raise argparse.ArgumentTypeError(f"--points: expected sizes like 50,100,200, got {text!r}")
    return sizes


def _convergence(args: argparse.Namespace) -> int:
    from hil.offline.roms import convergence

    result = convergence(args.brake, args.method, args.points, args.seeds, roms_dir=args.roms,
                         progress=not args.quiet and sys.stderr.isatty())
    if args.json:
        emit(result)
        return 0
    estimate = "loo_error" if args.method == "pce" else "log_evidence"
    print(f"{args.brake} {args.method}: test NRMSE [%] on {result['test_points']} independent "
          f"points")
    print(f"{'points':>7}{'seed':>6}{'test %':>10}{estimate:>14}")
    for rec in result["records"]:
        print(f"{rec['points']:>7}{rec['seed']:>6}{rec['test_nrmse_pct']:>10.3f}"
              f"{rec[estimate]:>14.4g}")
    for n, med in result["median_test_nrmse_pct"].items():
        print(f"median at {n} points: {med:.3f} %")
    return 0


# ---------------------------------------------------------------------------------------------
# sobol
# ---------------------------------------------------------------------------------------------
def _add_sobol(rom_sub: argparse._SubParsersAction) -> None:
    sobol = rom_sub.add_parser(
        "sobol", help="Sobol' indices of a PCE artifact, from its coefficients",
        description="Mean, variance and first-order / total Sobol' indices computed from the "
                    "artifact's orthonormal coefficients (not read from stored indices).")
    sobol.add_argument("file", type=Path, help="a PCE artifact (hil rom build --method pce)")
    sobol.add_argument("--json", action="store_true",
                       help="print one JSON summary on stdout (full precision)")


def _load(path: Path, **expect: str) -> Any:
    from models.errors import ArtifactError
    from models.rom.store import load_rom

    try:
        return load_rom(path, **expect)
    except ArtifactError as err:
        raise ConfigError(str(err), field="FILE") from err


def _sobol(args: argparse.Namespace) -> int:
    from hil.substructures.artifact import is_blackbox_rom
    from models.rom.pce import sobol_indices

    if is_blackbox_rom(args.file):
        return fmu_commands.run_blackbox_sobol(args)
    artifact = _load(args.file, expect_method="pce")
    est = artifact.estimator
    mean, variance, first, total = sobol_indices(est.coef_, est.multi_indices_)
    names = list(artifact.metadata["input_names"])
    result = {"file": str(args.file), "brake": artifact.brake,
              "inputs": names, "mean": mean, "variance": variance,
              "sobol_first": dict(zip(names, map(float, first), strict=True)),
              "sobol_total": dict(zip(names, map(float, total), strict=True))}
    if args.json:
        emit(result)
        return 0
    print(f"{result['brake']} brake PCE: mean {mean:.4g} N m, variance {variance:.4g} (N m)^2")
    print(f"{'input':<10}{'first':>10}{'total':>10}")
    for name in names:
        print(f"{name:<10}{result['sobol_first'][name]:>10.4f}"
              f"{result['sobol_total'][name]:>10.4f}")
    return 0


# ---------------------------------------------------------------------------------------------
# trust
# ---------------------------------------------------------------------------------------------
def _add_trust(rom_sub: argparse._SubParsersAction) -> None:
    trust = rom_sub.add_parser(
        "trust", help="record an artifact built elsewhere in its directory's lock file",
        description="Validates FILE completely, then records its sha256 in the lock file beside "
                    "it so that runs load it. Only trust a file whose origin you know.")
    trust.add_argument("file", type=Path,
                       help="a ROM artifact (*.rom.npz), brake or black-box")
    trust.add_argument("--json", action="store_true", help="print one JSON summary on stdout")


def _trust(args: argparse.Namespace) -> int:
    from hil.substructures.artifact import is_blackbox_rom, trust_blackbox_rom
    from models.errors import ArtifactError
    from models.rom.store import lock_path, trust_rom

    try:
        if is_blackbox_rom(args.file):
            bb = trust_blackbox_rom(args.file)
            summary = {"file": str(args.file), "method": bb.method, "brake": None,
                       "output": bb.output_name}
            what = f"black-box {bb.output_name} {bb.method}"
        else:
            artifact = trust_rom(args.file)
            summary = {"file": str(args.file), "method": artifact.method,
                       "brake": artifact.brake}
            what = f"{artifact.brake} {artifact.method}"
    except ArtifactError as err:
        raise ConfigError(str(err), field="FILE") from err
    summary["lock"] = str(lock_path(args.file))
    if args.json:
        emit(summary)
    else:
        print(f"trusted {args.file} ({what}) in {summary['lock']}")
    return 0


#: sub-command -> (add its parser, run it)
SUBCOMMANDS: dict[str, tuple[Adder, Runner]] = {
    "build": (_add_build, _build),
    "convergence": (_add_convergence, _convergence),
    "sobol": (_add_sobol, _sobol),
    "trust": (_add_trust, _trust),
    "export": (fmu_commands.add_export_parser, fmu_commands.run_export),
}
