"""`hil fmu` (export-model, info); the FMU/Python options of `hil rom build`; `hil rom export`."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hil.commands._common import emit, int_at_least, positive_float
from hil.link.errors import ConfigError

EXPORTABLE_MODELS = ("brake-front", "brake-rear", "ecvt")


def add_parser(sub: argparse._SubParsersAction) -> None:
    fmu = sub.add_parser("fmu", help="FMUs: the project's models as FMUs, what an FMU exposes")
    fmu_sub = fmu.add_subparsers(dest="fmu_command", required=True)
    export = fmu_sub.add_parser(
        "export-model", help="pack one of the project's models as an FMI 2.0 co-simulation FMU",
        description="Built with pythonfmu: the FMU runs the project's own kernels, so it needs "
                    "Python with this package installed where it runs.")
    export.add_argument("model", choices=EXPORTABLE_MODELS, help="which model")
    export.add_argument("--to", type=Path, required=True, help="the .fmu file to write")
    export.add_argument("--json", action="store_true", help="print one JSON summary on stdout")
    info = fmu_sub.add_parser("info", help="identity and variables of an FMU")
    info.add_argument("file", type=Path, help="an .fmu file")
    info.add_argument("--json", action="store_true", help="print one JSON document on stdout")


def run(args: argparse.Namespace) -> int:
    from hil.substructures.base import SubstructureError
    from hil.substructures.fmu import read_fmu_info

    if args.fmu_command == "export-model":
        from hil.offline.model_fmus import export_model

        path = export_model(args.model, args.to)
        summary = {"model": args.model, "path": str(path), **read_fmu_info(path).as_dict()}
        if args.json:
            emit(summary)
        else:
            print(f"{args.model} -> {path} (GUID {summary['guid']})")
        return 0
    try:
        info = read_fmu_info(args.file).as_dict()
    except SubstructureError as err:
        raise ConfigError(str(err), field="FILE") from err
    if args.json:
        emit(info)
        return 0
    print(f"{info['file']}: {info['model_name']} (FMI {info['fmi_version']}, GUID "
          f"{info['guid']})")
    for var in info["variables"]:
        print(f"  {var['causality']:<10}{var['name']:<20}{var['unit']}")
    return 0


# -- hil rom build --fmu / --python ------------------------------------------------------------
def add_blackbox_build_arguments(build: argparse.ArgumentParser) -> None:
    """The options of `hil rom build` for a ROM of any black box."""
    source = build.add_mutually_exclusive_group()
    source.add_argument("--fmu", type=Path, help="a co-simulation FMU (FMI 2.0 or 3.0) "
                        "treated as a black box")
    source.add_argument("--python", metavar="MODULE:CALLABLE",
                        help="a Python model treated as a black box (docs/fmi.md)")
    build.add_argument("--input", action="append", default=[], metavar="NAME=LO:HI",
                       help="a model input and its design range (repeat per input)")
    build.add_argument("--output", action="append", default=[], metavar="NAME",
                       help="a model output to reduce (repeat; one ROM per output)")
    build.add_argument("--settle-s", type=positive_float("--settle-s", 0.0, 60.0),
                       default=0.5, help="static design: settled once every output stayed "
                       "within 1e-9 relative over the last T seconds (T longer than any dead "
                       "time of the model; default 0.5)")
    build.add_argument("--step-s", type=positive_float("--step-s", 0.0, 1.0), default=1e-4,
                       help="co-simulation step [s] (dynamic designs: the ROM's step)")
    build.add_argument("--start", action="append", default=[], metavar="NAME=VALUE",
                       help="FMU parameter set before initialisation (repeat)")
    build.add_argument("--jobs", type=int_at_least("--jobs", 1), default=None,
                       help="worker processes of the static design (default: every core)")


def is_blackbox_build(args: argparse.Namespace) -> bool:
    """True when `hil rom build` was given --fmu or --python."""
    return getattr(args, "fmu", None) is not None or getattr(args, "python", None) is not None


def run_blackbox_build(args: argparse.Namespace) -> int:
    from hil.offline.blackbox import build_blackbox_rom
    from hil.offline.blackbox_design import BlackBox, SettleCriterion, parse_inputs, parse_starts
    from hil.substructures.base import SubstructureError

    if args.brake is not None:
        raise ConfigError("--brake builds a project brake ROM; leave it out with --fmu/--python",
                          field="--brake")
    box = parse_inputs(args.input)
    if not args.output:
        raise ConfigError("expected at least one --output NAME", field="--output")
    if args.fmu is not None:
        model = BlackBox("fmu", str(args.fmu), parse_starts(args.start))
    else:
        model = BlackBox("python", args.python, parse_starts(args.start))
    crit = SettleCriterion(step_s=args.step_s, span_s=args.settle_s)
    try:
        summary = build_blackbox_rom(model, box, list(args.output), args.method,
                                     points=args.points, seed=args.seed, criterion=crit,
                                     out_dir=args.out, rebuild=args.rebuild,
                                     progress=not args.quiet, jobs=args.jobs)
    except SubstructureError as err:
        raise ConfigError(str(err), field="--fmu" if args.fmu is not None else "--python"
                          ) from err
    if args.json:
        emit(summary)
        return 0
    for rom in summary["roms"]:
        print(f"{rom['output']} {rom['method']}: test NRMSE {rom['test_nrmse_pct']:.3f} %, "
              f"fit {rom['fit_s']:.2f} s -> {rom['path']}")
    return 0


# -- hil rom export ----------------------------------------------------------------------------
def add_export_parser(rom_sub: argparse._SubParsersAction) -> None:
    """`hil rom export ARTIFACT --to ROM.fmu`."""
    export = rom_sub.add_parser(
        "export", help="a ROM artifact as an FMI 2.0 co-simulation FMU (generated C, sources "
                       "included)",
        description="Generates C from the artifact, compiles it with the system C compiler "
                    "against the FMI headers FMPy ships and packs sources + "
                    "buildDescription.xml so the FMU rebuilds on another platform.")
    export.add_argument("artifact", type=Path, help="a ROM artifact (.rom.npz)")
    export.add_argument("--to", type=Path, required=True, help="the .fmu file to write")
    export.add_argument("--json", action="store_true", help="print one JSON summary on stdout")


def run_export(args: argparse.Namespace) -> int:
    from hil.offline.rom_fmu import export_rom_fmu

    summary = export_rom_fmu(args.artifact, args.to)
    if args.json:
        emit(summary)
    else:
        sys.stdout.write(f"{args.artifact} -> {summary['path']} ({summary['kind']}, "
                         f"{summary['inputs']} -> {summary['outputs']})\n")
    return 0


def run_blackbox_sobol(args: argparse.Namespace) -> int:
    """`hil rom sobol` of a black-box PCE artifact."""
    from hil.substructures.artifact import load_blackbox_rom
    from models.errors import ArtifactError

    try:
        rom = load_blackbox_rom(args.file, expect_method="pce")
    except ArtifactError as err:
        raise ConfigError(str(err), field="FILE") from err
    est, names = rom.estimator, list(rom.input_names)
    result = {"file": str(args.file), "output": rom.output_name, "inputs": names,
              "source": rom.metadata["source"].get("file",
                                                   rom.metadata["source"].get("callable")),
              "mean": float(est.mean_), "variance": float(est.variance_),
              "sobol_first": dict(zip(names, map(float, est.sobol_first_), strict=True)),
              "sobol_total": dict(zip(names, map(float, est.sobol_total_), strict=True))}
    if args.json:
        emit(result)
        return 0
    print(f"{result['source']} {rom.output_name} PCE: mean {result['mean']:.4g}, variance "
          f"{result['variance']:.4g}")
    print(f"{'input':<12}{'first':>10}{'total':>10}")
    for name in names:
        print(f"{name:<12}{result['sobol_first'][name]:>10.4f}{result['sobol_total'][name]:>10.4f}")
    return 0
