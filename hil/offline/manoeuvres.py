"""The study's per-manoeuvre brake-torque table: static, perfect static and dynamic ROMs vs FOM.

A study runs one manoeuvre (``hil study --scenario NAME|FILE``). Its table gives, per brake, the
brake-torque NRMSE [%] against the FOM (mean over prototypes of each run's NRMSE, as Table 3) of
every ROM configuration run (static ``pce``/``ffnn``/``mixed``, dynamic ``narx-*``), next to the
*perfect static map*: the FOM's exact settled torque (:func:`models.brake.steady_state_torque`)
fed with the FOM run's own wheel speeds and the scenario's brake forces. That column is the error
floor of any static ROM on the manoeuvre (docs/rom.md, dynamic ROMs).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import h5py
import numpy as np

from models._typing import FloatArray
from models.brake import FRONT_BRAKE, REAR_BRAKE, steady_state_torque
from models.rom.metrics import nrmse_pct
from models.scenario import paper_scenario

#: (signal, brake) pairs of the table, front first
BRAKE_SIGNALS: tuple[tuple[str, str], ...] = (("tau_fw", "front"), ("tau_rw", "rear"))
#: row label of the perfect static map
PERFECT_STATIC = "perfect-static"


def perfect_static_torques(t: FloatArray, w_fw: FloatArray, w_rw: FloatArray,
                           scenario: Any = None) -> tuple[FloatArray, FloatArray]:
    """Settled FOM torques [N m] (front, rear) at the scenario's forces and the given speeds.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Times [s] of the samples.
    w_fw, w_rw : ndarray, shape (n,)
        Front and rear wheel speeds of the FOM run [rad/s].
    scenario : models.scenario.Scenario or None
        Brake forces per brake; None: the ``paper`` scenario.
    """
    sc = paper_scenario() if scenario is None else scenario
    inputs = sc.inputs(t)
    front = np.array([steady_state_torque(FRONT_BRAKE, f, w)
                      for f, w in zip(inputs[:, 1], w_fw, strict=True)])
    rear = np.array([steady_state_torque(REAR_BRAKE, f, w)
                     for f, w in zip(inputs[:, 2], w_rw, strict=True)])
    return front, rear


def _perfect_static_nrmse(fom_paths: list[Path], scenario: Any) -> dict[str, float | None]:
    """Mean over the FOM runs of the perfect static map's NRMSE [%] per brake."""
    errors: dict[str, list[float]] = {brake: [] for _, brake in BRAKE_SIGNALS}
    for path in fom_paths:
        with h5py.File(path, "r", locking=False) as f:
            run = {k: f[k][()] for k in ("t", "w_fw", "w_rw", "tau_fw", "tau_rw")}
        front, rear = perfect_static_torques(run["t"], run["w_fw"], run["w_rw"], scenario)
        errors["front"].append(nrmse_pct(run["tau_fw"], front))
        errors["rear"].append(nrmse_pct(run["tau_rw"], rear))
    return {b: (float(np.mean(v)) if v else None) for b, v in errors.items()}


def manoeuvre_table(result: Any) -> dict[str, Any]:
    """The brake-torque table of a :class:`hil.offline.study.StudyResult`.

    Returns
    -------
    dict
        ``{"scenario": name, "nrmse_pct": {row: {"front": %, "rear": %}}}`` with the row
        :data:`PERFECT_STATIC` first, then every ROM configuration of the study (None where no
        prototype was compared).
    """
    cfg = result.config
    scenario = getattr(cfg, "scenario", None)
    fom_paths = [r.path for r in result.runs if r.config == "fom" and r.complete]
    rows: dict[str, dict[str, float | None]] = {
        PERFECT_STATIC: _perfect_static_nrmse(fom_paths, scenario)}
    for config, signals in result.nrmse_pct.items():
        rows[config] = {brake: signals[signal]["mean"] for signal, brake in BRAKE_SIGNALS}
    return {"scenario": "paper" if scenario is None else scenario.name, "nrmse_pct": rows}


def manoeuvre_markdown(table: dict[str, Any]) -> list[str]:
    """Markdown lines of :func:`manoeuvre_table` (a section of the study report)."""

    def fmt(x: float | None) -> str:
        return "-" if x is None else f"{x:.2f}"

    lines = [f"## Brake torques on the manoeuvre `{table['scenario']}`", "",
             "NRMSE [%] against the FOM, mean over prototypes; perfect-static = the FOM's exact "
             "settled map fed with the FOM run's own inputs (the error floor of any static "
             "ROM on this manoeuvre).", "", "| model | front | rear |", "|---|---|---|"]
    lines += [f"| {row} | {fmt(v['front'])} | {fmt(v['rear'])} |"
              for row, v in table["nrmse_pct"].items()]
    return [*lines, ""]
