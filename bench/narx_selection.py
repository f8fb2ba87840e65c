"""Held-out selection of the NARX brake ROMs' hyperparameters on validation sequences only.

    PYTHONPATH=. .venv/bin/python bench/narx_selection.py [--roms results/roms] [--out FILE]

Every candidate is fitted on the training design (:mod:`models.rom.dynamic_design`, 60 s, seed
:data:`TRAIN_SEED`, the design ``bench/narx_accuracy.py`` trains on) and scored by the free-run
NRMSE of the brake torque on :data:`VALIDATION_SEEDS` (fresh dynamic sequences of
:data:`VALIDATION_S` seconds through the brake FOM alone, not the coupled model). Those seeds
are disjoint from the training seed, from ``hil rom build``'s test sequence (seed + 1000) and
from the unseen CSV of ``bench/narx_accuracy.py``; no manoeuvre of the results table is read
here, so every figure that script reports is a test figure.

Families and grids (kept small: a narx-ffnn fit costs minutes):

* ``narx-pce`` (grey box: clamp force x friction curve): total degree 2, 3, 4;
* ``narx-ffnn`` (grey box): hidden units 8, 16 x L-BFGS iterations 200, 400;
* ``blackbox-narx-pce`` (force and wheel-speed histories to the torque, nothing else): degree
  2, 3, 4 on its own filter bank (3 filters, 1-100 ms), degree 2, 3 on the grey box's (5
  filters, 0.3-30 ms; degree 4 there is 1820 terms);
* ``blackbox-narx-ffnn`` (the same inputs and output): hidden units 8, 16 x iterations 200, 400.

Per family the setting with the lowest mean validation NRMSE over both brakes and all seeds is
selected; equal means at the reported precision (0.01 %) go to the cheaper setting. Writes
``bench/results/narx_selection.json`` (every candidate's NRMSE per brake and seed, fit seconds,
the selection, and the run's ``meta``).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

import _timing as T  # noqa: N812

#: the training design: its length [s] and seed (bench/narx_accuracy.py trains on it too)
DESIGN_S = 60.0
TRAIN_SEED = 0
#: validation sequences: seeds never used for training, testing or any reported figure
VALIDATION_SEEDS = (101, 102, 103)
VALIDATION_S = 20.0
BRAKES = ("front", "rear")
#: validation means closer than this [%-points] are a tie (the precision the tables report)
TIE_PCT = 0.01

#: the black-box ROM's own filter bank and the grey box's (models.rom.narx) [s]
BB_BANKS: dict[str, tuple[float, ...]] = {
    "3 filters 1-100 ms": (1.0e-3, 1.0e-2, 1.0e-1),
    "5 filters 0.3-30 ms": (3.0e-4, 1.0e-3, 3.0e-3, 1.0e-2, 3.0e-2),
}
#: black-box degrees per bank: degree 4 on the 5-filter bank (12 regressors) is 1820 terms
BB_DEGREES: dict[str, tuple[int, ...]] = {"3 filters 1-100 ms": (2, 3, 4),
                                          "5 filters 0.3-30 ms": (2, 3)}


def _n_terms(n_reg: int, degree: int) -> int:
    return math.comb(n_reg + degree, degree)


def candidates() -> dict[str, list[dict[str, Any]]]:
    """Family -> candidate settings, each with ``params`` (estimator keywords) and ``cost`` (the
    size of the map: PCE terms, or hidden units x iterations), cheapest first."""
    grey_reg = 6  # force + 5 filter states
    return {
        "narx-pce": [{"params": {"degree": d}, "cost": _n_terms(grey_reg, d)}
                     for d in (2, 3, 4)],
        "narx-ffnn": [{"params": {"hidden": h, "max_iter": i}, "cost": h * i}
                      for h in (8, 16) for i in (200, 400)],
        "blackbox-narx-pce": sorted(
            ({"params": {"degree": d, "time_constants": list(bank)}, "bank": name,
              "cost": _n_terms(2 * (len(bank) + 1), d)}
             for name, bank in BB_BANKS.items() for d in BB_DEGREES[name]),
            key=lambda c: c["cost"]),
        "blackbox-narx-ffnn": [{"params": {"hidden": h, "max_iter": i}, "cost": h * i}
                               for h in (8, 16) for i in (200, 400)],
    }


def pick(scored: Sequence[dict[str, Any]], tie: float = TIE_PCT) -> dict[str, Any]:
    """The candidate with the lowest ``mean_nrmse_pct``; within ``tie`` of it, the lowest
    ``cost`` (then the earliest). A candidate without a finite mean never wins."""
    finite = [c for c in scored if math.isfinite(c["mean_nrmse_pct"])]
    if not finite:
        raise ValueError("pick: no candidate with a finite validation NRMSE")
    best = min(c["mean_nrmse_pct"] for c in finite)
    near = [c for c in finite if c["mean_nrmse_pct"] <= best + tie]
    return min(near, key=lambda c: c["cost"])


def estimator(family: str, bounds: np.ndarray, params: dict[str, Any]) -> Any:
    """An unfitted estimator of ``family`` with ``params`` (a JSON list of time constants is
    turned back into the tuple the estimators take)."""
    from models.rom.blackbox_narx import BlackBoxNarxFFNN, BlackBoxNarxPCE
    from models.rom.narx import NarxFFNN, NarxPCE

    kw = dict(params)
    if "time_constants" in kw:
        kw["time_constants"] = tuple(kw["time_constants"])
    cls = {"narx-pce": NarxPCE, "narx-ffnn": NarxFFNN, "blackbox-narx-pce": BlackBoxNarxPCE,
           "blackbox-narx-ffnn": BlackBoxNarxFFNN}[family]
    return cls(bounds, **kw)


def score(family: str, params: dict[str, Any], designs: dict[str, Any],
          validation: dict[str, dict[int, Any]], log: Callable[[str], None]
          ) -> dict[str, Any]:
    """Fit one candidate per brake on its training design; validation NRMSE [%] per seed."""
    from models.rom.dynamic_design import brake_preset
    from models.rom.metrics import nrmse_pct

    out: dict[str, Any] = {"nrmse_pct": {}, "fit_s": {}}
    for brake in BRAKES:
        _, bounds = brake_preset(brake)
        design = designs[brake]
        X = np.column_stack([design.force, design.omega])
        est = estimator(family, bounds, params)
        t0 = time.perf_counter()
        if family.startswith("blackbox-"):
            est.fit(X, design.torque)  # inputs and torque only: no clamp force, no friction curve
        else:
            est.fit(X, design.torque, clamp=design.clamp)
        fit_s = time.perf_counter() - t0
        errs = {}
        for seed, seq in validation[brake].items():
            pred = est.predict(np.column_stack([seq.force, seq.omega]))
            err = nrmse_pct(seq.torque, pred)
            errs[str(seed)] = round(err, 4) if math.isfinite(err) else float("nan")
        out["nrmse_pct"][brake] = errs
        out["fit_s"][brake] = round(fit_s, 2)
        log(f"{family} {params_label(params)} {brake}: fit {fit_s:.1f} s, validation NRMSE "
            + ", ".join(f"seed {s} {e:.3f} %" for s, e in errs.items()))
    values = [e for b in out["nrmse_pct"].values() for e in b.values()]
    out["mean_nrmse_pct"] = round(float(np.mean(values)), 4) if all(
        math.isfinite(v) for v in values) else float("nan")
    return out


def params_label(params: dict[str, Any]) -> str:
    return ", ".join(f"{k}={tuple(v) if isinstance(v, list) else v}" for k, v in params.items())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--roms", type=Path, default=T.ROMS_DIR,
                    help="ROM directory whose design cache holds the FOM runs")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--families", nargs="+", default=list(candidates()),
                    choices=list(candidates()), help="families to select (default: all)")
    args = ap.parse_args(argv)
    meta = T.run_meta(sys.argv if argv is None else [sys.argv[0], *argv])
    from models.rom.dynamic_design import build_dynamic_design
    from models.rom.layout import designs_dir

    def log(msg: str) -> None:
        sys.stderr.write(f"[{time.strftime('%H:%M:%S')}] narx_selection: {msg}\n")
        sys.stderr.flush()

    cache = designs_dir(args.roms)
    log("FOM runs: training designs and validation sequences (cached)")
    designs = {b: build_dynamic_design(b, DESIGN_S, TRAIN_SEED, cache) for b in BRAKES}
    validation = {b: {s: build_dynamic_design(b, VALIDATION_S, s, cache)
                      for s in VALIDATION_SEEDS} for b in BRAKES}
    families: dict[str, Any] = {}
    grids = candidates()
    for family in args.families:
        scored = []
        for cand in grids[family]:
            log(f"{family} {params_label(cand['params'])}: fitting")
            scored.append({**cand, **score(family, cand["params"], designs, validation, log)})
        chosen = pick(scored)
        log(f"{family}: selected {params_label(chosen['params'])} "
            f"(mean validation NRMSE {chosen['mean_nrmse_pct']:.3f} %)")
        families[family] = {"candidates": scored, "selected": chosen["params"],
                            "selected_mean_nrmse_pct": chosen["mean_nrmse_pct"]}
    results = {
        "training": {"design_s": DESIGN_S, "seed": TRAIN_SEED,
                     "design_hash": {b: designs[b].hash for b in BRAKES}},
        "validation": {"seeds": list(VALIDATION_SEEDS), "duration_s": VALIDATION_S,
                       "design_hash": {b: {str(s): v.hash for s, v in validation[b].items()}
                                       for b in BRAKES},
                       "metric": "free-run NRMSE [%] of the brake torque against the brake "
                                 "FOM on each validation sequence; mean over brakes and seeds"},
        "rule": f"lowest mean validation NRMSE; within {TIE_PCT} %-points the lowest cost",
        "families": families,
    }
    T.write_result(T.result_path("narx_selection", False, args.out), meta, results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
