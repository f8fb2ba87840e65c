"""`hil study`: the parametric study (prototypes x hybrid models), resumable, with its report."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hil.commands._common import (
    DEFAULT_ROMS_DIR,
    add_scenario_arguments,
    check_outputs,
    emit,
    int_at_least,
    run_inputs,
    scenario_and_duration,
    seed_int,
)
from hil.link.errors import ConfigError


def add_parser(sub: argparse._SubParsersAction) -> None:
    study = sub.add_parser("study", help="parametric study: prototypes x hybrid models")
    study.add_argument("--prototypes", type=int_at_least("--prototypes", 1), default=30,
                       help="number of prototypes drawn by the seeded Latin hypercube (Table 2)")
    study.add_argument("--seed", type=seed_int(), default=0, help="seed of the prototype LHS")
    study.add_argument("--configs", default="fom,pce,ffnn,mixed",
                       help="comma-separated brake configurations to run (fom is the reference)")
    study.add_argument("--out", type=Path, default=Path("results") / "study",
                       help="study directory: runs/, report.md, report.json, figures (resumable)")
    study.add_argument("--jobs", type=int_at_least("--jobs", 1), default=None,
                       help="parallel runs (None: the executor's own choice)")
    study.add_argument("--executor", choices=("local", "dask"), default="local",
                       help="local process pool or a Dask cluster (--scheduler)")
    study.add_argument("--scheduler", default=None, help="Dask scheduler address (tcp://...)")
    add_scenario_arguments(study)  # --scenario NAME|FILE (one manoeuvre per study), --duration
    study.add_argument("--roms", type=Path, default=DEFAULT_ROMS_DIR,
                       help="directory of ROM artifacts (missing ones are built there)")
    study.add_argument("--via-bus", action="store_true",
                       help="also cross-check a subset over the bus (hil-host --sync lockstep)")
    study.add_argument("--rebuild", action="store_true",
                       help="rebuild ROM artifacts in --roms that do not match (else refused)")
    study.add_argument("--json", action="store_true",
                       help="print one JSON summary on stdout (full precision)")
    study.add_argument("--overwrite", action="store_true",
                       help="replace the runs and report of a study of another configuration "
                            "(seed, prototypes, duration, manoeuvre) in --out; without it such a "
                            "directory is refused and kept")
    study.add_argument("--exchange-periods", default=None, metavar="T1,T2,...",
                       help="instead of the study: the exchange-period sensitivity of the "
                            "nominal prototype, each of --configs run at every period [s] and "
                            "compared with its run at the smallest (sensitivity.md and .json "
                            "in --out)")
    study.add_argument("--quiet", action="store_true", help="no progress")


def _validate(args: argparse.Namespace) -> tuple[str, ...]:
    """Every problem of the options at once (one ConfigError naming the first option)."""
    from hil.offline.study import parse_configs

    problems: list[tuple[str, str]] = []
    configs: tuple[str, ...] = ()
    try:
        configs = parse_configs(args.configs)
    except ConfigError as err:
        problems.append(("--configs", str(err).removeprefix("--configs: ")))
    if args.scheduler is not None and args.executor != "dask":
        problems.append(("--scheduler", f"only used with --executor dask, got --executor "
                                        f"{args.executor}"))
    if args.scheduler is not None and "://" not in args.scheduler:
        problems.append(("--scheduler", f"expected an address like tcp://HOST:PORT, got "
                                        f"{args.scheduler!r}"))
    try:
        (Path(args.out) / "runs").mkdir(parents=True, exist_ok=True)
    except OSError as err:
        problems.append(("--out", f"cannot create {args.out}/runs ({err.strerror})"))
    if problems:
        raise ConfigError(problems[0][1] + "".join(f"; {f}: {m}" for f, m in problems[1:]),
                          field=problems[0][0])
    return configs


def run(args: argparse.Namespace) -> int:
    from hil.offline.study import StudyConfig
    from hil.offline.study_store import StudyStore, store_identity

    configs = _validate(args)
    scenario, duration = scenario_and_duration(args)
    if args.exchange_periods is not None:
        return _sensitivity(args, configs, scenario, duration)
    out = Path(args.out)
    for name in ("report.md", "report.json", "study.json"):  # replaced by every study
        check_outputs({"--out": out / name}, overwrite=True, inputs=run_inputs(args))
    cfg = StudyConfig(prototypes=args.prototypes, seed=args.seed, configs=configs, out=out,
                      jobs=args.jobs, executor=args.executor, scheduler=args.scheduler,
                      duration=duration, roms_dir=args.roms, progress=not args.quiet,
                      rebuild=args.rebuild, scenario=scenario)
    with StudyStore(out, store_identity(cfg), overwrite=args.overwrite) as store:
        if store.removed:
            sys.stderr.write(f"hil: --overwrite: removed {len(store.removed)} run(s) of the "
                             f"other study in {out / 'runs'}\n")
        return _run_locked(args, cfg)


def _sensitivity(args: argparse.Namespace, configs: tuple[str, ...], scenario,
                 duration: float) -> int:
    """`hil study --exchange-periods`: the table of docs/study.md, from the project."""
    from hil.host.recording.metadata import git_revision
    from hil.offline.roms import brake_slots
    from hil.offline.sensitivity import (
        SensitivityConfig,
        exchange_period_sensitivity,
        parse_periods,
        sensitivity_markdown,
        write_sensitivity,
    )

    periods = parse_periods(args.exchange_periods)
    out = Path(args.out)
    for name in ("sensitivity.md", "sensitivity.json"):
        check_outputs({"--out": out / name}, overwrite=True, inputs=run_inputs(args))
    cfg = SensitivityConfig(periods=periods, configs=configs, duration=duration,
                            scenario=scenario, progress=not args.quiet)
    result = exchange_period_sensitivity(
        cfg, lambda config: brake_slots(config, args.roms, progress=not args.quiet,
                                        rebuild=args.rebuild))
    periods_text = ",".join(f"{p:g}" for p in periods)
    result["git_revision"] = git_revision()
    result["command"] = (f"hil study --exchange-periods {periods_text} --configs "
                         f"{','.join(configs)} --scenario {result['scenario']} "
                         f"--duration {duration:g}")
    paths = write_sensitivity(result, out)
    if args.json:
        emit({**result, "report": {k: str(v) for k, v in paths.items()}})
    else:
        sys.stdout.write(sensitivity_markdown(result))
        sys.stdout.write(f"hil: written {paths['markdown']} and {paths['json']}\n")
    return 0 if result["complete"] else 1


def _run_locked(args: argparse.Namespace, cfg) -> int:
    from hil.offline.report import write_report
    from hil.offline.study import cross_check_via_bus, run_study

    result = run_study(cfg)
    if args.via_bus:
        result.via_bus = cross_check_via_bus(cfg, result)
    try:
        paths: dict[str, Path] | None = write_report(result, cfg.out)
    except OSError as err:  # the runs are stored; only the report is missing
        paths, reason = None, f"cannot write the report into {cfg.out}: {err.strerror or err}"
    if args.json:
        emit({**result.summary(), "report": None if paths is None else
              {k: str(v) for k, v in paths.items()}})
    else:
        _print_summary(result, paths)
    if paths is None:
        sys.stderr.write(f"hil: study incomplete: {reason}\n")
        return 1
    if not result.complete:
        sys.stderr.write(f"hil: study incomplete: {len(result.failed)} run(s) failed, see "
                         f"{paths['markdown']}\n")
        return 1
    return 0


def _print_summary(result, paths: dict[str, Path] | None) -> None:
    s = result.summary()
    runs = s["runs"]
    print(f"study: {s['prototypes']} prototypes x {len(s['configs'])} configs: "
          f"{runs['run']} {'run' if runs['run'] == 1 else 'runs'} computed, "
          f"{runs['reused']} reused, complete={s['complete']}")
    for c, row in result.timing.items():
        m, speedup = row["compute_s_median"], row["speedup_vs_fom"]
        print(f"{c:>6}: compute median {'-' if m is None else f'{m:.2f} s'}, "
              f"speedup vs FOM {'-' if speedup is None else f'{speedup:.2f}'}")
    for c, sig in result.nrmse_pct.items():
        print(f"{c:>6}: NRMSE mean [%] " + ", ".join(
            f"{k} {v['mean']:.3g}" if v["mean"] is not None else f"{k} -" for k, v in sig.items()))
    if paths is not None:
        print(f"report: {paths['markdown']}")
