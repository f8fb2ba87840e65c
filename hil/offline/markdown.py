"""The study report's Markdown: tables beside the source's values, figures with captions,
notes and the reproducibility section."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hil.host.signals import TABLE3_SIGNALS, TABLE4_SIGNALS
from hil.offline.labels import LABELS, ROM_ORDER
from hil.offline.manoeuvres import manoeuvre_markdown
from hil.offline.paper import (
    NRMSE_DEFINITION,
    SOURCE_COMPUTE_S,
    SOURCE_DURATION_S,
    SOURCE_PROTOTYPES,
    SOURCE_TABLE3,
    SOURCE_TABLE4,
)

if TYPE_CHECKING:
    from hil.offline.study import StudyResult

#: the caption of each figure ({models}: the hybrid models compared)
CAPTIONS: dict[str, str] = {
    "fom_histories": "FOM front brake torque and speed of every prototype with the mean "
                     "(source Fig. 4).",
    "brake_torques": "Mean brake torques, {models} (source Fig. 5); right: zoomed braking "
                     "detail (shaded window).",
    "speeds": "Mean wheel, engine and output-shaft speeds of all hybrid models (source "
              "Fig. 6); right: zoomed braking detail (shaded window).",
    "torques_v": "Mean engine and shaft torques and speed of all hybrid models (source "
                 "Fig. 7); right: zoomed braking detail (shaded window).",
    "rom_surfaces": "Experimental-design points and fitted ROM surfaces per brake.",
    "sobol": "First-order and total Sobol' indices of each brake's PCE.",
    "rom_convergence": "Test NRMSE of each ROM against the design size, every seed (dots) "
                       "and the median (line), from `hil rom convergence` (docs/rom.md).",
}


def _fmt(x: float | None, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    if math.isinf(x):
        return "inf"
    return f"{x:.{digits}g}"


def _nrmse_table(result: StudyResult, signals: tuple[str, ...], source: dict[str, dict[str, float]]
                 ) -> list[str]:
    configs = [c for c in ROM_ORDER if c in result.nrmse_pct]
    head = ["signal"]
    for c in configs:
        head += [f"FOM-{LABELS[c]} ours: mean ± std (max)", f"FOM-{LABELS[c]} source"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for s in signals:
        row = [f"{s} [%]"]
        for c in configs:
            st = result.nrmse_pct[c][s]
            row.append(f"{_fmt(st['mean'])} ± {_fmt(st['std'])} ({_fmt(st['max'])})")
            row.append(_fmt(source.get(c, {}).get(s)))
        lines.append("| " + " | ".join(row) + " |")
    return lines


def _variants_table(result: StudyResult, signals: tuple[str, ...]) -> list[str]:
    """A table read both ways (mean of per-run NRMSE; NRMSE of the mean histories), whole run
    and braking window (the ROMs as run)."""
    head = ["model", "signal", "mean of runs, whole", "mean of runs, braking",
            "of mean histories, whole", "of mean histories, braking"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for c in ROM_ORDER:
        for s in signals:
            v = result.nrmse_variants.get(c, {}).get(s)
            if v is None:
                continue
            runs, means = v["mean_of_runs"], v["of_mean_histories"]
            lines.append(f"| {LABELS[c]} | {s} | {_fmt(runs['whole'])} | {_fmt(runs['braking'])}"
                         f" | {_fmt(means['whole'])} | {_fmt(means['braking'])} |")
    return lines


def _timing_table(result: StudyResult) -> list[str]:
    d = result.config.duration
    head = ["model", "compute_s median (ours)", "realtime factor (ours)",
            "speedup vs efficient FOM (ours)", f"compute (source, {SOURCE_DURATION_S:g} s)",
            "realtime factor (source)", "speedup vs FOM (source)"]
    lines = [f"Simulated time per run: {d:g} s (source: {SOURCE_DURATION_S:g} s).", "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for c, row in result.timing.items():
        src = SOURCE_COMPUTE_S.get(c)
        lines.append("| " + " | ".join([
            LABELS.get(c, c), _fmt(row["compute_s_median"]), _fmt(row["realtime_factor"]),
            _fmt(row["speedup_vs_fom"]), _fmt(src),
            _fmt(None if src is None else src / SOURCE_DURATION_S),
            _fmt(None if src is None else SOURCE_COMPUTE_S["fom"] / src)]) + " |")
    return lines


def report_markdown(result: StudyResult, report: dict[str, Any],
                    figures: dict[str, Path | None], out_dir: Path) -> str:
    """The whole report.md: the study's setup, tables, bus cross-check, timing, figures."""
    cfg = result.config
    s = report["runs"]
    lines = [
        f"# Parametric study: {' vs '.join(LABELS.get(c, c) for c in cfg.configs)}", "",
        f"- prototypes: {cfg.prototypes} (seeded Latin hypercube of Table 2, seed {cfg.seed}); "
        f"source: {SOURCE_PROTOTYPES}",
        f"- hybrid models: {', '.join(LABELS.get(c, c) for c in cfg.configs)}",
        f"- simulated time {cfg.duration:g} s per run, exchange period "
        f"{cfg.exchange_period * 1e3:g} ms",
        f"- runs: {s['total']} ({s['run']} run now, {s['reused']} reused from {out_dir}/runs)",
        f"- **complete: {str(result.complete).lower()}**", "",
    ]
    if result.failed:
        lines += ["## Failed or incomplete runs (not in the statistics)", "",
                  "| prototype | model | file | reason |", "|---|---|---|---|"]
        lines += [f"| {f['prototype']} | {f['config']} | {f['path']} | {f['reason']} |"
                  for f in result.failed]
        lines.append("")
    lines += ["## NRMSE definition", "", NRMSE_DEFINITION,
              "Our Table 3 compares the brake torques inside the coupled runs (each hybrid model "
              "with its own wheel speeds). '-' = undefined (e.g. std of one prototype); 'inf' = "
              "the FOM signal is constant over the run while the ROM's is not.", ""]
    lines += _markdown_tables(result, report)
    if result.via_bus is not None:
        lines += _via_bus_section(result.via_bus)
    lines += [*manoeuvre_markdown(report["manoeuvre"]), "## Timing", ""]
    lines += _timing_table(result)
    lines += ["", report["timing_note"], ""]
    lines += _markdown_tail(result, report, figures, out_dir)
    return "\n".join(lines)


def _via_bus_section(vb: dict[str, Any]) -> list[str]:
    """The cross-check over the bus: which runs, where, and the NRMSE against the offline ones."""
    lines = ["## Cross-check over the bus", "",
             f"Prototypes {vb['prototypes']} with the {LABELS.get(vb['config'], vb['config'])}"
             f" model re-run through `hil-host --sync lockstep` against the bench emulator "
             f"process on `{vb['bus']}`; NRMSE against the offline runs (max over the "
             f"subset), limit {vb['limit_pct']} %: "
             f"**{'passed' if vb['passed'] else 'FAILED'}**"
             f" (max {vb['max_nrmse_pct']:.2g} %).", "",
             "| signal | NRMSE bus vs offline [%] |", "|---|---|"]
    lines += [f"| {k} | {v:.2g} |" for k, v in vb["nrmse_pct"].items()]
    lines.append("")
    return lines


def _markdown_tables(result: StudyResult, report: dict[str, Any]) -> list[str]:
    """Tables 3 (both readings) and 4 of the report, or a line saying there are none."""
    lines: list[str] = []
    duration = f"{result.config.duration:g} s"
    if result.nrmse_pct:
        counts = ", ".join(f"{LABELS[c]} n = {report['nrmse_counts'][c]}"
                           for c in result.nrmse_pct)
        lines += ["## Table 3: NRMSE [%] of the brake torques", "", f"Prototypes compared: "
                  f"{counts}; the source's values are means over 30.", ""]
        lines += _nrmse_table(result, TABLE3_SIGNALS, SOURCE_TABLE3)
        lines += ["", f"Variant shown above: mean over prototypes of each run's NRMSE, whole "
                  f"{duration} run, ROMs as run: output floor and input dead zone learned from "
                  f"the design data (black box; docs/rom.md).", "",
                  "### Table 3 read both ways", "",
                  "The source's 'mean values of the 30 HS evaluations' can be the mean of the "
                  "per-run NRMSE or the NRMSE of the mean histories; the 28 s without braking "
                  "(both signals exactly 0) dilute the whole-run figure, so the braking window "
                  "(F_br > 0) is given too. ROMs as run; the nominal run without floor and dead "
                  "zone is in docs/rom.md.", ""]
        lines += _variants_table(result, TABLE3_SIGNALS)
        lines += ["", "## Table 4: NRMSE [%] of the coupled responses", ""]
        lines += _nrmse_table(result, TABLE4_SIGNALS, SOURCE_TABLE4)
        lines += ["", f"Variant shown above: mean over prototypes of each run's NRMSE, whole "
                  f"{duration} run. The source's Table 4 is the NRMSE of the mean histories "
                  f"(the mean over the prototypes of each signal's history, FOM against ROM): "
                  f"that reading, the source's, is the column 'of mean histories, whole' "
                  f"below.", "",
                  "### Table 4 read both ways", ""]
        lines += _variants_table(result, TABLE4_SIGNALS)
        lines.append("")
    else:
        lines += ["No ROM configuration was run: no NRMSE tables.", ""]
    return lines


def _markdown_tail(result: StudyResult, report: dict[str, Any], figures: dict[str, Path | None],
                   out_dir: Path) -> list[str]:
    """Figures, Sobol' indices, notes and the reproducibility section of the report."""
    cfg = result.config
    lines: list[str] = []
    captions = {**CAPTIONS, "brake_torques": CAPTIONS["brake_torques"].format(
        models=" vs ".join(LABELS.get(c, c) for c in cfg.configs))}
    lines += ["## Figures", ""]
    for name, p in figures.items():
        if p is not None:
            lines += [f"![{name}]({p.relative_to(out_dir)})", "", captions[name], ""]
    if report["sobol"]:
        lines += ["Sobol' indices (PCE):", "", "| brake | input | first | total |",
                  "|---|---|---|---|"]
        for brake, row in report["sobol"].items():
            for name, a, b in zip(row["inputs"], row["first"], row["total"], strict=True):
                lines.append(f"| {brake} | {name} | {a:.4f} | {b:.4f} |")
        lines.append("")
    if report["notes"]:
        lines += ["Notes:", ""] + [f"- {n}" for n in report["notes"]] + [""]
    m = report["machine"]
    lines += ["## Reproducibility", "",
              f"- seeds: prototypes LHS {cfg.seed}; ROM design {report['seeds']['rom_design']}",
              f"- executor: {result.executor}",
              f"- machine: {m['platform']}, {m['cpu']}, {m['cpu_count']} logical CPUs, "
              f"{m.get('memory_gb', '?')} GB, Python {m['python']}",
              "- packages: " + ", ".join(f"{k} {v}" for k, v in report["versions"].items()),
              f"- git revision: {report.get('git_revision') or 'unknown (not a git checkout)'}",
              f"- command: `{_study_command(cfg, report['manoeuvre']['scenario'])}`", ""]
    return lines


def _study_command(cfg: Any, scenario: str) -> str:
    """The `hil study` command line that reproduces the study (every option that shapes it)."""
    words = [f"hil study --prototypes {cfg.prototypes} --seed {cfg.seed}",
             f"--configs {','.join(cfg.configs)} --scenario {scenario}",
             f"--duration {cfg.duration:g}",
             f"--executor {cfg.executor}"]
    if cfg.jobs is not None:
        words.append(f"--jobs {cfg.jobs}")
    if cfg.scheduler:
        words.append(f"--scheduler {cfg.scheduler}")
    words.append(f"--out {cfg.out}")
    return " ".join(words)
