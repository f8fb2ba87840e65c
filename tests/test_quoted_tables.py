"""The numeric tables the docs quote are what the project's commands wrote: each is rendered
again from its committed JSON and must appear in the document as it is."""

from __future__ import annotations

import json
import statistics
from pathlib import Path
from typing import Any

import pytest

from hil.offline.sensitivity import sensitivity_markdown

ROOT = Path(__file__).resolve().parent.parent


def _convergence_rows(result: dict[str, Any]) -> str:
    """docs/rom.md's FFNN rows: test NRMSE per seed, the median and the hidden units chosen."""
    by_size: dict[int, dict[int, dict[str, Any]]] = {}
    for record in result["records"]:
        by_size.setdefault(record["points"], {})[record["seed"]] = record
    lines = []
    for points, seeds in sorted(by_size.items()):
        runs = [seeds[s] for s in sorted(seeds)]
        errors = [r["test_nrmse_pct"] for r in runs]
        lines.append(f"| {result['brake']} | {points} | "
                     + " | ".join(f"{e:.2f}" for e in errors)
                     + f" | {statistics.median(errors):.2f} | "
                     + ", ".join(str(r["hidden"]) for r in runs) + " |")
    return "\n".join(lines)


def _timing_rows(result: dict[str, Any]) -> str:
    """README's offline timing rows: median compute and the cost of each substructure."""
    labels = {"fom": "fom (efficient)"}
    lines = []
    for config in ("fom", "pce", "ffnn", "mixed", "fom-reference"):
        row = result["results"]["configs"][config]
        compute = row["compute_s_median"]
        us = row["substructure_us_median"]
        brakes = f"{us['brakes']:.0f}" if us["brakes"] >= 100 else f"{us['brakes']:.2f}"
        lines.append(f"| {labels.get(config, config)} | "
                     + (f"{compute:.1f} s" if compute >= 10 else f"{compute:.3f} s")
                     + f" | {brakes} | {us['engine']:.2f} | {us['body']:.2f} | "
                       f"{us['ecvt']:.2f} |")
    return "\n".join(lines)


def _selection_rows(result: dict[str, Any]) -> str:
    """docs/rom.md's held-out NARX selection: validation NRMSE per brake and seed, the mean,
    the fit seconds and the choice, per candidate."""
    lines = []
    for family, res in result["results"]["families"].items():
        for c in res["candidates"]:
            setting = ", ".join(f"{k} {v}" for k, v in c["params"].items()
                                if k != "time_constants")
            if "bank" in c:
                setting += f", {c['bank']}"
            errs = [" ".join(f"{e:.2f}" for e in c["nrmse_pct"][b].values())
                    for b in ("front", "rear")]
            chosen = "**chosen**" if c["params"] == res["selected"] else ""
            lines.append(f"| {family} | {setting} | {errs[0]} | {errs[1]} | "
                         f"{c['mean_nrmse_pct']:.2f} | {c['fit_s']['front']:.1f} / "
                         f"{c['fit_s']['rear']:.1f} | {chosen} |")
    return "\n".join(lines)


def _narx_accuracy_rows(result: dict[str, Any]) -> str:
    """The NARX accuracy rows of docs/rom.md and README: NRMSE front / rear per scenario, the
    configurations in the JSON's order."""
    return "\n".join(f"| {scenario} | " + " | ".join(f"{f:.2f} / {r:.2f}"
                                                     for f, r in row.values()) + " |"
                     for scenario, row in result["nrmse_pct"].items())


def _narx_design_test_rows(result: dict[str, Any]) -> str:
    """docs/rom.md's rows of every NARX ROM on the dynamic-design test sequence."""
    return "\n".join(f"| {name} | {f:.2f} / {r:.2f} |"
                     for name, (f, r) in result["design_test"]["nrmse_pct"].items())


def _revision(result: dict[str, Any]) -> tuple[str, bool]:
    """The git revision a result was made at, and whether its tree was dirty."""
    meta = result.get("meta", result)
    revision = meta.get("git_revision") or meta.get("git_commit") or ""
    return revision, bool(meta.get("git_dirty")) or revision.endswith("-dirty")


QUOTED = [
    ("docs/study.md", "bench/results/exchange_periods.json", sensitivity_markdown),
    ("docs/rom.md", "bench/results/convergence/front-ffnn.json", _convergence_rows),
    ("docs/rom.md", "bench/results/convergence/rear-ffnn.json", _convergence_rows),
    ("README.md", "bench/results/runs.json", _timing_rows),
    ("docs/rom.md", "bench/results/narx_selection.json", _selection_rows),
    ("docs/rom.md", "bench/results/narx_accuracy.json", _narx_accuracy_rows),
    ("docs/rom.md", "bench/results/narx_accuracy.json", _narx_design_test_rows),
    ("README.md", "bench/results/narx_accuracy.json", _narx_accuracy_rows),
]


@pytest.mark.parametrize(("document", "source", "render"), QUOTED,
                         ids=[f"{d}<-{s}" for d, s, _ in QUOTED])
def test_a_quoted_table_is_its_json(document, source, render) -> None:
    result = json.loads((ROOT / source).read_text())
    revision, dirty = _revision(result)
    assert revision and not dirty, f"{source} was made from a dirty tree or names no revision"
    assert render(result) in (ROOT / document).read_text(), \
        f"{document} quotes another table than {source} gives"
