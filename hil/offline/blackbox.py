"""`hil rom build --fmu/--python`: a ROM of any black box, from its inputs and outputs only.

The recipe is the brake ROMs' (:mod:`hil.offline.roms`) with nothing taken from the model but
its interface:

* static methods (``pce``, ``ffnn``): a static design (:func:`hil.offline.blackbox_design.
  static_design`), the project's seeded split (training / validation / test), the PCE fitted on
  training + validation, the FFNN selecting its size on validation, both tested on the test
  points; the **output floor** and the **input dead zone** come from the data
  (:func:`dead_zone_from_data`);
* dynamic methods (``narx-pce``, ``narx-ffnn``): a dynamic design of ``DYNAMIC_DESIGN_S`` and
  an unseen test sequence (seed + 1000, ``DYNAMIC_TEST_S``), a black-box NARX
  (:mod:`models.rom.blackbox_narx`) free-run tested on it.

One artifact per output (:mod:`hil.substructures.artifact`), named
``<model>-<output>-<method>.rom.npz``.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hil.link.errors import ConfigError
from hil.offline.blackbox_design import (
    BlackBox,
    InputBox,
    SettleCriterion,
    dynamic_design,
    static_design,
)
from hil.offline.roms import DYNAMIC_DESIGN_S, DYNAMIC_TEST_S, METHODS, NARX_METHODS
from models._typing import FloatArray

#: a dead zone needs at least this many design points inside it
MIN_DEAD_ZONE_POINTS = 2


@dataclass(frozen=True)
class DeadZone:
    """What the design data show of a floor and a dead zone.

    Attributes
    ----------
    floor : float or None
        The output minimum when at least 2 % of the points (and 2) sit exactly on it.
    input_index : int or None
        The input whose low end holds the output exactly at a zero floor (the largest such
        region over the inputs), or None.
    cutoff : float or None
        Midway between the largest value of that input with the output on the floor below
        every live point and the smallest live value: the ROM's output is exactly 0 at or
        below it.
    points : int
        Design points inside the dead zone.
    """

    floor: float | None
    input_index: int | None
    cutoff: float | None
    points: int


def dead_zone_from_data(X: FloatArray, y: FloatArray) -> DeadZone:
    """The floor and the input dead zone of a static design (:class:`DeadZone`).

    Only a zero floor gives an input dead zone (the estimators hold the dead zone at exactly
    0). Examples: the brake's torque is exactly 0 below the master cylinder's cut-off force, so
    its design shows a zero floor and a dead zone on the force; a smooth map shows neither.
    """
    lo = float(np.min(y))
    on_floor = y == lo
    if int(np.count_nonzero(on_floor)) < max(MIN_DEAD_ZONE_POINTS, math.ceil(0.02 * y.size)):
        return DeadZone(None, None, None, 0)
    best = DeadZone(lo, None, None, 0)
    if lo != 0.0:
        return best
    for i in range(X.shape[1]):
        order = np.argsort(X[:, i], kind="stable")
        flags = on_floor[order]
        first_live = int(np.argmin(flags)) if not flags.all() else flags.size
        if first_live >= MIN_DEAD_ZONE_POINTS and first_live < flags.size \
                and first_live > best.points:
            cut = 0.5 * (X[order[first_live - 1], i] + X[order[first_live], i])
            best = DeadZone(lo, i, float(cut), first_live)
    return best


def artifact_name(model: BlackBox, output: str, method: str) -> str:
    """``<model>-<output>-<method>.rom.npz``; the model is the FMU's stem or the callable."""
    stem = Path(model.location).stem if model.kind == "fmu" else \
        model.location.replace(":", "-").replace(".", "_")
    return f"{stem}-{output}-{method}.rom.npz"


def build_blackbox_rom(model: BlackBox, box: InputBox, outputs: list[str], method: str, *,
                       points: int = 200, seed: int = 0,
                       criterion: SettleCriterion | None = None,
                       out_dir: Path = Path("results") / "roms", rebuild: bool = True,
                       progress: bool = True, jobs: int | None = None) -> dict[str, Any]:
    """Build one ROM per output of ``model`` over ``box``; the `--json` summary.

    Raises
    ------
    ConfigError
        Unknown method, no outputs, an existing artifact without ``rebuild``.
    """
    if method not in METHODS:
        raise ConfigError(f"expected one of {list(METHODS)}, got {method!r}", field="--method")
    if not outputs or len(set(outputs)) != len(outputs):
        raise ConfigError(f"expected distinct output names, got {outputs}", field="--output")
    crit = criterion or SettleCriterion()
    out_dir = Path(out_dir)
    paths = [out_dir / artifact_name(model, name, method) for name in outputs]
    existing = [str(p) for p in paths if p.exists()]
    if existing and not rebuild:
        raise ConfigError(f"{existing} exist; pass --rebuild to overwrite", field="--rebuild")
    source = model.identity()
    cache = out_dir / "designs"
    if method in NARX_METHODS:
        roms = _build_dynamic(model, box, outputs, method, seed, crit.step_s, cache, progress,
                              source, paths)
    else:
        design = static_design(model, box, outputs, n=points, seed=seed, criterion=crit,
                               cache_dir=cache, jobs=jobs, progress=progress)
        roms = [_build_static(design.X, design.Y[:, j], box, name, method, seed, source, path,
                              {"kind": "static", "points": int(points), "seed": int(seed),
                               "criterion": asdict(crit), "hash": design.hash,
                               "max_settle_s": float(np.max(design.settle_s))})
                for j, (name, path) in enumerate(zip(outputs, paths, strict=True))]
    return {"source": source, "method": method,
            "inputs": [{"name": n, "lo": b[0], "hi": b[1]}
                       for n, b in zip(box.names, box.bounds, strict=True)],
            "test_nrmse_pct": max(r["test_nrmse_pct"] for r in roms), "roms": roms}


def _fit_static(method: str, X: FloatArray, y: FloatArray, bounds: FloatArray, seed: int,
                dz: DeadZone) -> tuple[Any, dict[str, Any], int, int]:
    from models.rom.builder import TEST_FRACTION as _TEST  # noqa: PLC0415
    from models.rom.builder import VAL_FRACTION as _VAL  # noqa: PLC0415
    from models.rom.design import split_design  # noqa: PLC0415  (chaospy/torch: ROM work only)
    from models.rom.ffnn import BayesianFFNN  # noqa: PLC0415
    from models.rom.pce import PolynomialChaos  # noqa: PLC0415

    train, val, _ = split_design(len(y), seed, _VAL, _TEST)
    if method == "pce":
        fit_idx = np.concatenate([train, val])
        est: Any = PolynomialChaos(bounds=bounds, output_floor=dz.floor, input_cutoff=dz.cutoff)
        est.fit(X[fit_idx], y[fit_idx])
        return est, {"degree": int(est.degree_), "loo_error": float(est.loo_error_),
                     "n_terms": len(est.coef_)}, len(fit_idx), 0
    est = BayesianFFNN(seed=seed, bounds=bounds, output_floor=dz.floor, input_cutoff=dz.cutoff,
                       val_fraction=_VAL, test_fraction=_TEST)
    est.fit(X, y)
    return est, {"hidden": int(est.hidden_), "val_error_pct": float(est.val_error_)}, \
        len(train), len(val)


def _build_static(X: FloatArray, y: FloatArray, box: InputBox, output: str, method: str,
                  seed: int, source: dict[str, Any], path: Path,
                  design: dict[str, Any]) -> dict[str, Any]:
    from hil.substructures.artifact import save_blackbox_rom  # noqa: PLC0415
    from models.rom.builder import TEST_FRACTION as _TEST  # noqa: PLC0415
    from models.rom.builder import VAL_FRACTION as _VAL  # noqa: PLC0415
    from models.rom.design import split_design  # noqa: PLC0415
    from models.rom.evaluator import time_evaluator_us  # noqa: PLC0415
    from models.rom.metrics import nrmse_pct  # noqa: PLC0415

    dz = dead_zone_from_data(X, y)
    order = list(range(X.shape[1]))
    if dz.input_index is not None:  # the estimators hold the dead zone on their first input
        order = [dz.input_index] + [i for i in order if i != dz.input_index]
    Xo, bounds = X[:, order], box.array[order]
    import models.rom.ffnn  # noqa: F401, PLC0415  (torch's import is not part of the fit time)
    t0 = time.perf_counter()
    est, extra, n_train, n_val = _fit_static(method, Xo, y, bounds, seed, dz)
    fit_s = time.perf_counter() - t0
    _, _, test = split_design(len(y), seed, _VAL, _TEST)
    packed = est.to_packed() if Xo.shape[1] == 2 else None
    summary = {"output": output, "method": method, "n_train": int(n_train), "n_val": int(n_val),
               "n_test": len(test), "test_nrmse_pct": float(nrmse_pct(y[test],
                                                                       est.predict(Xo[test]))),
               "fit_s": float(fit_s), **extra,
               "eval_us": None if packed is None else float(time_evaluator_us(packed)),
               "floor": dz.floor, "dead_zone": None if dz.cutoff is None else {
                   "input": box.names[order[0]], "cutoff": dz.cutoff, "points": dz.points},
               "path": str(path)}
    inputs = [{"name": box.names[i], "lo": box.bounds[i][0], "hi": box.bounds[i][1]}
              for i in order]
    save_blackbox_rom(path, est, method=method, source=source, inputs=inputs,
                      output={"name": output}, dead_zone={"floor": dz.floor,
                                                          "cutoff": dz.cutoff,
                                                          "points": dz.points},
                      design=design, metrics=summary, packed=packed)
    return summary


def _build_dynamic(model: BlackBox, box: InputBox, outputs: list[str], method: str, seed: int,
                   step_s: float, cache: Path, progress: bool, source: dict[str, Any],
                   paths: list[Path]) -> list[dict[str, Any]]:
    from hil.substructures.artifact import save_blackbox_rom  # noqa: PLC0415
    from models.rom.blackbox_narx import BlackBoxNarxFFNN, BlackBoxNarxPCE  # noqa: PLC0415
    from models.rom.metrics import nrmse_pct  # noqa: PLC0415

    design = dynamic_design(model, box, outputs, duration=DYNAMIC_DESIGN_S, seed=seed,
                            step_s=step_s, cache_dir=cache, progress=progress)
    test = dynamic_design(model, box, outputs, duration=DYNAMIC_TEST_S, seed=seed + 1000,
                          step_s=step_s, cache_dir=cache, progress=progress)
    roms = []
    for j, (output, path) in enumerate(zip(outputs, paths, strict=True)):
        est: Any = (BlackBoxNarxPCE(bounds=box.array, step=float(step_s))
                    if method == "narx-pce" else
                    BlackBoxNarxFFNN(bounds=box.array, step=float(step_s), seed=seed))
        t0 = time.perf_counter()
        est.fit(design.U, design.Y[:, j])
        fit_s = time.perf_counter() - t0
        summary = {"output": output, "method": method, "n_train": int(design.U.shape[0]),
                   "n_val": 0, "n_test": int(test.U.shape[0]),
                   "test_nrmse_pct": float(nrmse_pct(test.Y[:, j], est.predict(test.U))),
                   "fit_s": float(fit_s), "design_s": DYNAMIC_DESIGN_S, "step_s": step_s,
                   "floor": None if np.isnan(est.floor_[0]) else float(est.floor_[0]),
                   "path": str(path)}
        inputs = [{"name": n, "lo": b[0], "hi": b[1]}
                  for n, b in zip(box.names, box.bounds, strict=True)]
        save_blackbox_rom(path, est, method=method, source=source, inputs=inputs,
                          output={"name": output}, dead_zone={"floor": summary["floor"]},
                          design={"kind": "dynamic", "duration_s": DYNAMIC_DESIGN_S,
                                  "seed": int(seed), "step_s": float(step_s),
                                  "hash": design.hash, "test_hash": test.hash},
                          metrics=summary, packed=est.to_packed())
        roms.append(summary)
    return roms
