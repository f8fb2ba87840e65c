"""The study report: report.md (hil.offline.markdown), report.json and the figures
(hil.offline.figures), side by side with the source's values (hil.offline.paper)."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from hil.host.recording.metadata import git_revision
from hil.offline import paper
from hil.offline.figures import draw_figures
from hil.offline.machine import machine_info, package_versions
from hil.offline.manoeuvres import manoeuvre_table
from hil.offline.markdown import report_markdown

if TYPE_CHECKING:
    from hil.offline.study import StudyResult

__all__ = ["json_safe", "write_report"]

def json_safe(obj: Any) -> Any:
    """Recursively replace nan/inf by None and numpy scalars by Python ones (strict JSON)."""
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, Path):
        return str(obj)
    return obj


def write_report(result: StudyResult, out_dir: Path) -> dict[str, Path]:
    """Write ``report.md``, ``report.json`` and ``figures/*.png`` under ``out_dir``.

    Returns
    -------
    dict
        ``{"markdown": path, "json": path, "figures": figures directory}``.
    """
    out_dir = Path(out_dir)
    fig_dir = out_dir / "figures"
    figures, notes, sobol = draw_figures(result, out_dir)
    report = {
        **result.summary(),
        **_study_facts(result, out_dir),
        "sobol": sobol,
        "figures": {k: (None if v is None else str(v.relative_to(out_dir)))
                    for k, v in figures.items()},
        "notes": notes, "manoeuvre": manoeuvre_table(result),
        "versions": package_versions(),
        "machine": machine_info(),
        "git_revision": git_revision(),
    }
    json_path = out_dir / "report.json"
    json_path.write_text(json.dumps(json_safe(report), indent=2, allow_nan=False) + "\n",
                         encoding="utf-8")
    md_path = out_dir / "report.md"
    md_path.write_text(report_markdown(result, report, figures, out_dir), encoding="utf-8")
    return {"markdown": md_path, "json": json_path, "figures": fig_dir}


def _relative(path: Path, out_dir: Path) -> str:
    try:
        return str(Path(path).resolve().relative_to(out_dir.resolve()))
    except ValueError:  # a run store outside the study directory: its own name only
        return Path(path).name


def _study_facts(result: StudyResult, out_dir: Path) -> dict[str, Any]:
    """What the study measured and how: NRMSE, the source's values, timing conditions, seeds,
    prototypes and every run (its recording relative to the report, so the report moves with
    its directory and names no path of the machine it was made on)."""
    cfg = result.config
    return {
        "nrmse_definition": paper.NRMSE_DEFINITION,
        "nrmse_counts": {c: result.counts.get(c, 0) for c in result.nrmse_pct},
        "nrmse_runs": result.nrmse_runs,
        "source": {"table3": paper.SOURCE_TABLE3, "table4": paper.SOURCE_TABLE4,
                   "compute_s": paper.SOURCE_COMPUTE_S, "duration_s": paper.SOURCE_DURATION_S,
                   "prototypes": paper.SOURCE_PROTOTYPES},
        "timing_conditions": result.conditions, "timing_note": _timing_note(result.conditions),
        "exchange_period_s": cfg.exchange_period,
        "seeds": {"prototypes_lhs": cfg.seed,
                  "rom_design": "hil.offline.roms defaults (200 LHS points per brake, seed 0)"},
        "prototype_parameters": result.prototypes,
        "run_list": [{"prototype": r.index, "config": r.config, "path": _relative(r.path, out_dir),
                      "complete": r.complete, "reason": r.reason, "compute_s": r.compute_s,
                      "reused": r.reused, "executor": r.executor, "jobs": r.jobs,
                      "measured_at": r.measured_at} for r in result.runs],
    }


def _timing_note(conditions: list[dict[str, Any]]) -> str:
    cpu = os.cpu_count() or 1
    return (
        "compute_s is the simulation loop only (hil.offline.simulate), per run, median over "
        "prototypes. "
        + "; ".join(f"runs measured with executor={c['executor']}, jobs={c['jobs']} "
                    f"(up to {c['jobs']} runs sharing {cpu} CPU cores)" for c in conditions)
        + ("." if len(conditions) <= 1 else
           ". WARNING: the timings mix runs measured under different conditions (resumed study)."))
