"""Exchange-period sensitivity: the zero-order-hold period T as a numerical parameter.

Host and bench are coupled by a zero-order hold, Jacobi (both advance over [t_k, t_k+1] on the
other's values at t_k), so T acts on the hybrid model like a step size, and its effect must be
set beside the ROM's. Each configuration is run at every period; each run is compared with the
run of the same brakes at the smallest period, sampled on the coarser grid (``t = k T``).
``hil study --exchange-periods`` runs it and writes ``sensitivity.json`` and ``sensitivity.md``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from hil.link.errors import ConfigError
from hil.offline.labels import LABELS
from hil.offline.report import json_safe
from hil.offline.simulate import check_exchange_period, simulate
from models.parameters import PrototypeParameters
from models.scenario import SCENARIO_DURATION_S

__all__ = ["SENSITIVITY_SIGNALS", "SensitivityConfig", "exchange_period_sensitivity",
           "parse_periods", "sensitivity_markdown", "write_sensitivity"]

#: signals compared: the vehicle, the front wheel, the engine, the eCVT torque, the front brake
SENSITIVITY_SIGNALS: tuple[str, ...] = ("v", "w_fw", "w_en", "tau_vd", "tau_fw")

Slots = tuple[tuple[str, Any], tuple[str, Any]]


def parse_periods(text: str) -> tuple[float, ...]:
    """``"0.001,0.002,0.005"`` -> the periods [s], sorted; a ConfigError names
    ``--exchange-periods`` and the rule broken (at least two, each a whole number of 0.1 ms host
    steps, each a whole multiple of the smallest)."""
    field_name = "--exchange-periods"
    try:
        periods = sorted({float(p) for p in text.split(",") if p.strip()})
    except ValueError:
        raise ConfigError(f"expected comma-separated periods in seconds, e.g. "
                          f"0.001,0.002,0.005, got {text!r}", field=field_name) from None
    if len(periods) < 2:
        raise ConfigError(f"expected at least two periods (the smallest is the "
                          f"reference), got {text!r}", field=field_name)
    for period in periods:
        try:
            check_exchange_period(period)
        except ConfigError as err:
            raise ConfigError(f"{period:g} s: {str(err).removeprefix(err.field + ': ')}",
                              field=field_name) from None
    reference = periods[0]
    for period in periods[1:]:
        ratio = period / reference
        if abs(ratio - round(ratio)) > 1e-9:
            raise ConfigError(f"each period must be a whole multiple of the "
                              f"smallest ({reference:g} s), got {period:g} s", field=field_name)
    return tuple(periods)


@dataclass(frozen=True)
class SensitivityConfig:
    """What ``hil study --exchange-periods`` runs."""

    periods: tuple[float, ...]
    configs: tuple[str, ...] = ("fom", "pce")
    duration: float = SCENARIO_DURATION_S
    prototype: PrototypeParameters = field(default_factory=PrototypeParameters.nominal)
    prototype_label: str = "nominal"
    scenario: Any = None
    progress: bool = True


def exchange_period_sensitivity(cfg: SensitivityConfig,
                                build_slots: Callable[[str], Slots]) -> dict[str, Any]:
    """Run every configuration at every period; NRMSE [%] against the smallest period's run.

    Returns the JSON-ready result: ``reference_period_s``, ``signals``, and one row per
    configuration and coarser period with ``nrmse_pct`` per signal and the run's ``compute_s``
    (incomplete runs are rows with ``complete`` false and no NRMSE).
    """
    from models.rom.metrics import nrmse_pct  # noqa: PLC0415  models.rom.* costs 1.5-4 s (chaospy/torch), only ROM work needs it

    reference = cfg.periods[0]
    rows: list[dict[str, Any]] = []
    for config in cfg.configs:
        slots = build_slots(config)
        runs = {period: simulate(cfg.prototype, config, duration=cfg.duration,
                                 exchange_period=period, slots=slots, profile=False,
                                 progress=cfg.progress, scenario=cfg.scenario)
                for period in cfg.periods}
        ref = runs[reference]
        for period in cfg.periods[1:]:
            run = runs[period]
            row: dict[str, Any] = {"config": config, "period_s": period,
                                   "complete": bool(run.complete and ref.complete),
                                   "reason": run.reason or ref.reason,
                                   "compute_s": run.compute_s, "nrmse_pct": {}}
            if row["complete"]:
                step = round(period / reference)
                for name in SENSITIVITY_SIGNALS:
                    expected, got = ref.signals[name][::step], run.signals[name]
                    n = min(expected.size, got.size)
                    row["nrmse_pct"][name] = float(nrmse_pct(expected[:n], got[:n]))
            rows.append(row)
    return {"prototype": cfg.prototype_label, "duration_s": cfg.duration,
            "scenario": getattr(cfg.scenario, "name", "paper"),
            "periods_s": list(cfg.periods), "reference_period_s": reference,
            "signals": list(SENSITIVITY_SIGNALS), "rows": rows,
            "complete": all(r["complete"] for r in rows)}


def _pct(x: float | None) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.3f} %"


def sensitivity_markdown(result: dict[str, Any]) -> str:
    """The table: one row per configuration and coarser period, NRMSE against the reference."""
    signals: Sequence[str] = result["signals"]
    ref_ms = result["reference_period_s"] * 1e3
    lines = [f"Prototype {result['prototype']}, scenario {result['scenario']}, "
             f"{result['duration_s']:g} s; each run against the {ref_ms:g} ms run of the same "
             f"brakes, sampled on the coarser grid; NRMSE as in the study (range of the "
             f"reference).", "",
             "| brakes | T | " + " | ".join(signals) + " |",
             "|---|---|" + "---|" * len(signals)]
    for row in result["rows"]:
        cells = [_pct(row["nrmse_pct"].get(s)) for s in signals] if row["complete"] else \
            [f"incomplete: {row['reason']}"] + [""] * (len(signals) - 1)
        lines.append(f"| {LABELS.get(row['config'], row['config'])} | "
                     f"{np.round(row['period_s'] * 1e3, 6):g} ms | " + " | ".join(cells) + " |")
    revision = result.get("git_revision")
    if revision:
        lines += ["", f"git revision {revision}; `{result.get('command', '')}`"]
    return "\n".join(lines) + "\n"


def write_sensitivity(result: dict[str, Any], out_dir: Path) -> dict[str, Path]:
    """``sensitivity.json`` and ``sensitivity.md`` under ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = {"json": out_dir / "sensitivity.json", "markdown": out_dir / "sensitivity.md"}
    paths["json"].write_text(json.dumps(json_safe(result), indent=1) + "\n")
    paths["markdown"].write_text(sensitivity_markdown(result))
    return paths
