"""Building, caching and loading the brake ROMs.

One experimental design per brake (Table 1 box, seeded LHS, FOM settled torques) trains,
validates and tests both ROM kinds: a seeded split holds out the same test points for the PCE and
the FFNN. The PCE fits on training + validation points (its validation is the analytic
leave-one-out error); the FFNN trains on the training points and picks its size on the
validation points. Artifacts are cached under ``--roms DIR`` keyed by the design hash, so a
change of the brake FOM, the bounds, the seed or the design size rebuilds them.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hil.link.errors import ConfigError
from models.brake import FRONT_BRAKE, REAR_BRAKE
from models.errors import ArtifactError
from models.rom.configs import BRAKE_CONFIGS, CONFIG_METHODS, FOM_CONFIGS  # re-exported

#: where ROM artifacts (and their experimental designs) are cached by default
DEFAULT_ROMS_DIR = Path("results") / "roms"
METHODS = ("pce", "ffnn", "narx-pce", "narx-ffnn")
#: dynamic ROMs (models.rom.narx): trained on a dynamic design of DYNAMIC_DESIGN_S seconds,
#: tested in free run on an unseen sequence of DYNAMIC_TEST_S seconds (design seed + 1000)
NARX_METHODS = ("narx-pce", "narx-ffnn")
DYNAMIC_DESIGN_S = 60.0
DYNAMIC_TEST_S = 10.0
BRAKES = ("front", "rear")
#: brake torque cannot be negative for omega >= 0: the dead zone below the master cylinder's
#: cut-off is reproduced exactly (models.rom.floor)
OUTPUT_FLOOR_NM = 0.0
#: version of the training recipe below; a cached artifact of another recipe is rebuilt
#: (3: the brake's static cut-off force is an exact input dead zone, ``input_cutoff``)
ROM_RECIPE = 3
#: version of the dynamic (NARX) training recipe; 3: narx-pce of total degree 3 (was 2),
#: narx-ffnn of 16 hidden units and 400 L-BFGS iterations (was 12 and 200)
NARX_RECIPE = 3
VAL_FRACTION = 0.15
TEST_FRACTION = 0.15


@dataclass
class BuiltRom:
    """A fitted ROM with the figures `hil rom build --json` reports."""

    path: Path
    summary: dict[str, Any]


def artifact_path(roms_dir: Path, brake: str, method: str) -> Path:
    """Where the artifact of one brake and method lives."""
    return Path(roms_dir) / f"{brake}-{method}.rom.npz"


def build_rom(brake: str, method: str, *, points: int = 200, seed: int = 0,
              roms_dir: Path = DEFAULT_ROMS_DIR, progress: bool = True) -> BuiltRom:
    """Build (or rebuild) one ROM on the cached experimental design and save its artifact."""
    from models.rom.design import build_design, split_design  # noqa: PLC0415  models.rom.* costs 1.5-4 s (chaospy/torch), only ROM work needs it
    from models.rom.evaluator import time_evaluator_us  # noqa: PLC0415  models.rom.* costs 1.5-4 s (chaospy/torch), only ROM work needs it
    from models.rom.metrics import nrmse_pct  # noqa: PLC0415  models.rom.* costs 1.5-4 s (chaospy/torch), only ROM work needs it
    from models.rom.store import save_rom  # noqa: PLC0415  models.rom.* costs 1.5-4 s (chaospy/torch), only ROM work needs it

    if brake not in BRAKES:
        raise ConfigError(f"expected one of {list(BRAKES)}, got {brake!r}", field="--brake")
    if method not in METHODS:
        raise ConfigError(f"expected one of {list(METHODS)}, got {method!r}", field="--method")
    roms_dir = Path(roms_dir)
    if method in NARX_METHODS:
        return _build_narx(brake, method, seed, roms_dir)
    design = build_design(brake, n=points, seed=seed, cache_dir=roms_dir / "designs",
                          progress=progress)
    train, val, test = split_design(len(design.y), seed, VAL_FRACTION, TEST_FRACTION)
    t0 = time.perf_counter()
    if method == "pce":  # fitted on training + validation; its validation is the LOO error
        fit_idx = np.concatenate([train, val])
        estimator, extra = _fit(method, _subset(design, fit_idx), seed, TEST_FRACTION)
        extra["n_terms"] = len(estimator.coef_)
        n_train, n_val = len(fit_idx), 0
    else:  # splits the whole design itself, with the same seeded split
        estimator, extra = _fit(method, design, seed, TEST_FRACTION)
        extra["val_error_pct"] = float(estimator.val_error_)
        n_train, n_val = len(train), len(val)
    fit_s = time.perf_counter() - t0
    test_nrmse = nrmse_pct(design.y[test], estimator.predict(design.X[test]))
    packed = estimator.to_packed()
    eval_us = time_evaluator_us(packed)
    summary: dict[str, Any] = {
        "method": method, "brake": brake, "n_train": int(n_train), "n_val": int(n_val),
        "n_test": len(test), "test_nrmse_pct": float(test_nrmse), "fit_s": float(fit_s),
        "eval_us": float(eval_us), **extra, "design_hash": design.hash, "points": int(points),
        "seed": int(seed), "recipe": ROM_RECIPE,
    }
    path = artifact_path(roms_dir, brake, method)
    save_rom(path, estimator, brake=brake, design_hash=design.hash, metrics=summary)
    summary["path"] = str(path)
    return BuiltRom(path=path, summary=summary)


def _build_narx(brake: str, method: str, seed: int, roms_dir: Path) -> BuiltRom:
    """One dynamic ROM on its dynamic design, free-run tested on an unseen sequence."""
    from models.rom.dynamic_design import brake_preset, build_dynamic_design  # noqa: PLC0415  models.rom.* costs 1.5-4 s (chaospy/torch), only ROM work needs it
    from models.rom.evaluator import time_narx_us  # noqa: PLC0415  models.rom.* costs 1.5-4 s (chaospy/torch), only ROM work needs it
    from models.rom.metrics import nrmse_pct  # noqa: PLC0415  models.rom.* costs 1.5-4 s (chaospy/torch), only ROM work needs it
    from models.rom.narx import NarxFFNN, NarxPCE  # noqa: PLC0415  models.rom.* costs 1.5-4 s (chaospy/torch), only ROM work needs it
    from models.rom.store import save_rom  # noqa: PLC0415  models.rom.* costs 1.5-4 s (chaospy/torch), only ROM work needs it

    _, bounds = brake_preset(brake)
    design = build_dynamic_design(brake, DYNAMIC_DESIGN_S, seed, roms_dir / "designs")
    test = build_dynamic_design(brake, DYNAMIC_TEST_S, seed + 1000, roms_dir / "designs")
    estimator = NarxPCE(bounds) if method == "narx-pce" else NarxFFNN(bounds, seed=seed)
    t0 = time.perf_counter()
    estimator.fit(np.column_stack([design.force, design.omega]), design.torque,
                  clamp=design.clamp)
    fit_s = time.perf_counter() - t0
    pred = estimator.predict(np.column_stack([test.force, test.omega]))
    summary: dict[str, Any] = {
        "method": method, "brake": brake, "n_train": design.force.size, "n_val": 0,
        "n_test": test.force.size, "test_nrmse_pct": nrmse_pct(test.torque, pred),
        "fit_s": float(fit_s), "eval_us": time_narx_us(estimator.to_packed()),
        "eval_cpu_us": time_narx_us(estimator.to_packed(), cpu=True),
        "design_hash": design.hash, "design_s": DYNAMIC_DESIGN_S, "seed": int(seed),
        "recipe": NARX_RECIPE}
    path = artifact_path(roms_dir, brake, method)
    save_rom(path, estimator, brake=brake, design_hash=design.hash, metrics=summary)
    summary["path"] = str(path)
    return BuiltRom(path=path, summary=summary)


def _expected_design_hash(brake: str, method: str, points: int, seed: int) -> str:
    from models.rom.design import design_hash  # noqa: PLC0415  models.rom.* costs 1.5-4 s (chaospy/torch), only ROM work needs it
    from models.rom.dynamic_design import dynamic_design_hash  # noqa: PLC0415  models.rom.* costs 1.5-4 s (chaospy/torch), only ROM work needs it

    if method in NARX_METHODS:
        return dynamic_design_hash(brake, DYNAMIC_DESIGN_S, seed)
    return design_hash(brake, n=points, seed=seed)
def _subset(design: Any, idx: Any) -> Any:
    """The design restricted to the points ``idx``."""

    return dataclasses.replace(design, X=design.X[idx], y=design.y[idx])


def ensure_rom(brake: str, method: str, roms_dir: Path, *, points: int = 200, seed: int = 0,
               progress: bool = True, rebuild: bool = False):
    """Load the cached artifact when it matches the current FOM, design and recipe.

    A missing artifact is built (a notice on stderr). An artifact that exists but does not match
    (truncated, another version or recipe, NaN coefficients, the other brake's, built with other
    ``--points`` or seed) is the user's: it is named with what is wrong and rebuilt only when
    ``rebuild`` is True (a warning on stderr), never silently overwritten.

    Raises
    ------
    ConfigError
        (field ``--rebuild``) for a bad artifact without ``rebuild``.
    """
    from models.rom.store import load_rom  # noqa: PLC0415  models.rom.* costs 1.5-4 s (chaospy/torch), only ROM work needs it

    expected = _expected_design_hash(brake, method, points, seed)
    path = artifact_path(roms_dir, brake, method)
    if path.exists():
        problem = ""
        try:
            artifact = load_rom(path, expect_brake=brake, expect_method=method,
                                expect_design_hash=expected)
            recipe = artifact.metadata.get("metrics", {}).get("recipe")
            want = NARX_RECIPE if method in NARX_METHODS else ROM_RECIPE
            if recipe == want:
                return artifact
            problem = f"training recipe {recipe}, expected {want}"
        except ArtifactError as err:
            problem = str(err)
        if not rebuild:
            raise ConfigError(f"{path} cannot be used: {problem}; pass --rebuild to rebuild it "
                              f"({points} points, seed {seed}) or point --roms elsewhere",
                              field="--rebuild")
        sys.stderr.write(f"hil: warning: rebuilding {path} ({problem})\n")
    else:
        sys.stderr.write(f"hil: building missing ROM {path} ({points} points, seed {seed})\n")
    build_rom(brake, method, points=points, seed=seed, roms_dir=roms_dir, progress=progress)
    return load_rom(path, expect_brake=brake, expect_method=method, expect_design_hash=expected)


def brake_slots(config: str, roms_dir: Path, *, points: int = 200, progress: bool = True,
                rebuild: bool = False) -> tuple[tuple[str, Any], tuple[str, Any]]:
    """The (front, rear) brake slots of a hybrid configuration: ("fom", None),
    ("fom-reference", None) or ("rom", packed)."""
    if config in FOM_CONFIGS:
        return (config, None), (config, None)
    if config.startswith("fmu:"):  # brake FMUs, opened where the model runs
        from hil.substructures.brake_fmu import parse_fmu_brakes  # noqa: PLC0415

        return parse_fmu_brakes(config)
    if config not in CONFIG_METHODS:
        raise ConfigError(f"expected one of {list(BRAKE_CONFIGS)}, got {config!r}",
                          field="--brakes")
    if Path(roms_dir).exists() and not Path(roms_dir).is_dir():
        raise ConfigError(f"expected a directory of ROM artifacts, got the file {roms_dir}",
                          field="--roms")
    slots = []
    for brake in BRAKES:
        artifact = ensure_rom(brake, CONFIG_METHODS[config][brake], roms_dir, points=points,
                              progress=progress, rebuild=rebuild)
        slots.append(("narx" if artifact.method in NARX_METHODS else "rom", artifact.packed))
    return slots[0], slots[1]


#: independent test design of the convergence study: its own seed, never a training design's
CONVERGENCE_TEST_SEED = 1000
CONVERGENCE_TEST_POINTS = 200


def brake_cutoff_force(brake: str) -> float:
    """The static cut-off force [N] of one brake's FOM (the ROMs' exact dead zone)."""

    return {"front": FRONT_BRAKE, "rear": REAR_BRAKE}[brake].cutoff_force


def _fit(method: str, design: Any, seed: int, test_fraction: float, *,
         output_floor: float | None = OUTPUT_FLOOR_NM, dead_zone: bool = True
         ) -> tuple[Any, dict[str, Any]]:
    """Fit one ROM of ``method`` on ``design`` (the recipe of :func:`build_rom`).

    ``output_floor`` and ``dead_zone`` (the brake's static cut-off as ``input_cutoff``) default
    to the recipe; the other values exist for the like-for-like comparison of
    ``bench/bench_dead_zone.py``.
    """
    from models.rom.ffnn import BayesianFFNN  # noqa: PLC0415  models.rom.* costs 1.5-4 s (chaospy/torch), only ROM work needs it
    from models.rom.pce import PolynomialChaos  # noqa: PLC0415  models.rom.* costs 1.5-4 s (chaospy/torch), only ROM work needs it

    cutoff = brake_cutoff_force(design.brake) if dead_zone else None
    if method == "pce":
        estimator = PolynomialChaos(bounds=design.bounds, output_floor=output_floor,
                                    input_cutoff=cutoff)
        estimator.fit(design.X, design.y)
        return estimator, {"degree": int(estimator.degree_),
                           "loo_error": float(estimator.loo_error_)}
    estimator = BayesianFFNN(seed=seed, bounds=design.bounds, output_floor=output_floor,
                             input_cutoff=cutoff, val_fraction=VAL_FRACTION,
                             test_fraction=test_fraction)
    estimator.fit(design.X, design.y)
    return estimator, {"hidden": int(estimator.hidden_), "gamma": float(estimator.gamma_),
                       "log_evidence": float(estimator.log_evidence_)}


def convergence(brake: str, method: str, points: list[int], seeds: int, *,
                roms_dir: Path = DEFAULT_ROMS_DIR, progress: bool = True) -> dict[str, Any]:
    """ROM error against the design size and the seed (`hil rom convergence`).

    For every seed ``s < seeds`` and size ``n`` in ``points`` a design of ``n`` seeded LHS points
    (seed ``s``) is built (cached under ``roms_dir/designs``) and one ROM fitted on all of it
    (the FFNN keeps its validation share for the size selection); every ROM is tested on one
    independent design of :data:`CONVERGENCE_TEST_POINTS` points (seed
    :data:`CONVERGENCE_TEST_SEED`), so the sizes are compared on the same points. Records carry
    ``points``, ``seed``, ``test_nrmse_pct`` and the method's own estimate: ``loo_error``
    (PCE, relative leave-one-out error) or ``log_evidence`` (FFNN, MacKay's evidence of the
    selected network on its scaled training targets).
    """
    from models.rom.design import build_design  # noqa: PLC0415  models.rom.* costs 1.5-4 s (chaospy/torch), only ROM work needs it
    from models.rom.metrics import nrmse_pct  # noqa: PLC0415  models.rom.* costs 1.5-4 s (chaospy/torch), only ROM work needs it

    if brake not in BRAKES:
        raise ConfigError(f"expected one of {list(BRAKES)}, got {brake!r}", field="--brake")
    if method not in METHODS:
        raise ConfigError(f"expected one of {list(METHODS)}, got {method!r}", field="--method")
    cache = Path(roms_dir) / "designs"
    test = build_design(brake, n=CONVERGENCE_TEST_POINTS, seed=CONVERGENCE_TEST_SEED,
                        cache_dir=cache, progress=progress)
    records = []
    for seed in range(seeds):
        for n in points:
            design = build_design(brake, n=n, seed=seed, cache_dir=cache, progress=progress)
            estimator, extra = _fit(method, design, seed, test_fraction=0.0)
            records.append({"points": int(n), "seed": int(seed),
                            "test_nrmse_pct": float(nrmse_pct(test.y, estimator.predict(test.X))),
                            **extra})
    medians = {str(n): float(np.median([r["test_nrmse_pct"] for r in records if r["points"] == n]))
               for n in points}
    result = {"brake": brake, "method": method, "test_points": CONVERGENCE_TEST_POINTS,
              "test_seed": CONVERGENCE_TEST_SEED, "records": records,
              "median_test_nrmse_pct": medians}
    path = convergence_path(roms_dir, brake, method)  # the study report draws it from here
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=1) + "\n", encoding="utf-8")
    return result


def convergence_path(roms_dir: Path, brake: str, method: str) -> Path:
    """Where `hil rom convergence` stores its result (read by the study report)."""
    return Path(roms_dir) / "convergence" / f"{brake}-{method}.json"
