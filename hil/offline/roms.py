"""Building, caching and loading the brake ROMs of the case study.

One experimental design per brake (Table 1 box, seeded LHS, FOM settled torques, cached under
``--roms DIR``) trains, validates and tests both static ROM kinds through the black-box builder
:func:`models.rom.builder.fit_static_rom`, which sees the design's inputs and outputs only and
learns the released brake's dead zone from them. Artifacts are cached under ``--roms DIR``
(layout: :mod:`models.rom.store`) and recorded in its lock; an artifact made by other training
code, for another design, or not in the lock is refused with its reason unless a rebuild is
asked for.
"""

from __future__ import annotations

import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hil.link.errors import ConfigError
from models.errors import ArtifactError
from models.rom.configs import (  # re-exported: the one home of these names
    BRAKE_CONFIGS,
    BRAKES,
    CONFIG_METHODS,
    FOM_CONFIGS,
    NARX_METHODS,
)
from models.rom.configs import METHODS as _ESTIMATORS
from models.rom.layout import (  # re-exported: the one home of the layout
    artifact_path,
    convergence_path,
    designs_dir,
)

#: where ROM artifacts (and their experimental designs) are cached by default
DEFAULT_ROMS_DIR = Path("results") / "roms"
#: every ROM method, in the order of models.rom.configs.METHODS
METHODS: tuple[str, ...] = tuple(_ESTIMATORS)
#: dynamic ROMs (models.rom.narx): trained on a dynamic design of DYNAMIC_DESIGN_S seconds,
#: tested in free run on an unseen sequence of DYNAMIC_TEST_S seconds (design seed + 1000)
DYNAMIC_DESIGN_S = 60.0
DYNAMIC_TEST_S = 10.0
#: static ROM dead-zone variants: the black box learns it from the design (the default); the
#: grey-box variant reads the brake FOM's own cut-off force (labelled grey-box where reported)
DEAD_ZONES = ("learned", "fom-cutoff (grey-box)", "none")


@dataclass
class BuiltRom:
    """A fitted ROM with the figures `hil rom build --json` reports."""

    path: Path
    summary: dict[str, Any]


def _check_names(brake: str, method: str) -> None:
    if brake not in BRAKES:
        raise ConfigError(f"expected one of {list(BRAKES)}, got {brake!r}", field="--brake")
    if method not in METHODS:
        raise ConfigError(f"expected one of {list(METHODS)}, got {method!r}", field="--method")


def fom_cutoff_force(brake: str) -> float:
    """GREY-BOX: the static cut-off force [N] of one brake's FOM, read from its parameters
    (:attr:`models.brake.BrakeParameters.cutoff_force`); only the labelled grey-box variant uses
    it, never the default build."""
    from models.brake import FRONT_BRAKE, REAR_BRAKE  # noqa: PLC0415  (grey-box only)

    return {"front": FRONT_BRAKE, "rear": REAR_BRAKE}[brake].cutoff_force


def fit_design(method: str, design: Any, seed: int, *, dead_zone: str = "learned",
               output_floor: float | str | None = "learned", test_fraction: float | None = None
               ) -> Any:
    """:func:`models.rom.builder.fit_static_rom` on a brake design, with a dead-zone variant
    of :data:`DEAD_ZONES` (``bench/bench_dead_zone.py`` compares them like for like)."""
    from models.rom.builder import TEST_FRACTION, fit_static_rom  # noqa: PLC0415  models.rom.* costs 1.5-4 s (chaospy/torch), only ROM work needs it

    if dead_zone not in DEAD_ZONES:
        raise ValueError(f"unknown dead zone '{dead_zone}'; expected one of {list(DEAD_ZONES)}")
    cutoff: float | str | None = {"learned": "learned", "none": None}.get(dead_zone) \
        if dead_zone != DEAD_ZONES[1] else fom_cutoff_force(design.brake)
    return fit_static_rom(design.X, design.y, method=method, bounds=design.bounds, seed=seed,
                          input_cutoff=cutoff, output_floor=output_floor,  # type: ignore[arg-type]
                          test_fraction=TEST_FRACTION if test_fraction is None else test_fraction)


def build_rom(brake: str, method: str, *, points: int = 200, seed: int = 0,
              roms_dir: Path = DEFAULT_ROMS_DIR, progress: bool = True) -> BuiltRom:
    """Build (or rebuild) one ROM on the cached experimental design, save and lock its artifact."""
    from models.rom.design import build_design  # noqa: PLC0415  models.rom.* costs 1.5-4 s (chaospy/torch), only ROM work needs it
    from models.rom.evaluator import time_evaluator_us  # noqa: PLC0415  models.rom.* costs 1.5-4 s (chaospy/torch), only ROM work needs it
    from models.rom.store import save_rom  # noqa: PLC0415  models.rom.* costs 1.5-4 s (chaospy/torch), only ROM work needs it

    _check_names(brake, method)
    roms_dir = Path(roms_dir)
    if method in NARX_METHODS:
        return _build_narx(brake, method, seed, roms_dir)
    design = build_design(brake, n=points, seed=seed, cache_dir=designs_dir(roms_dir),
                          progress=progress)
    fit = fit_design(method, design, seed)
    summary: dict[str, Any] = {**fit.summary, "brake": brake,
                               "eval_us": time_evaluator_us(fit.estimator.to_packed()),
                               "design_hash": design.hash, "points": int(points),
                               "seed": int(seed)}
    path = artifact_path(roms_dir, brake, method)
    save_rom(path, fit.estimator, brake=brake, design_hash=design.hash, metrics=summary)
    summary["path"] = str(path)
    return BuiltRom(path=path, summary=summary)


def _build_narx(brake: str, method: str, seed: int, roms_dir: Path) -> BuiltRom:
    """One dynamic ROM on its dynamic design, free-run tested on an unseen sequence."""
    from models.rom.dynamic_design import brake_preset, build_dynamic_design  # noqa: PLC0415  models.rom.* costs 1.5-4 s (chaospy/torch), only ROM work needs it
    from models.rom.metrics import nrmse_pct  # noqa: PLC0415  models.rom.* costs 1.5-4 s (chaospy/torch), only ROM work needs it
    from models.rom.narx import NarxFFNN, NarxPCE  # noqa: PLC0415  models.rom.* costs 1.5-4 s (chaospy/torch), only ROM work needs it
    from models.rom.narx_evaluator import time_narx_us  # noqa: PLC0415  models.rom.* costs 1.5-4 s (chaospy/torch), only ROM work needs it
    from models.rom.store import save_rom  # noqa: PLC0415  models.rom.* costs 1.5-4 s (chaospy/torch), only ROM work needs it

    _, bounds = brake_preset(brake)
    design = build_dynamic_design(brake, DYNAMIC_DESIGN_S, seed, designs_dir(roms_dir))
    test = build_dynamic_design(brake, DYNAMIC_TEST_S, seed + 1000, designs_dir(roms_dir))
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
        "design_hash": design.hash, "design_s": DYNAMIC_DESIGN_S, "seed": int(seed)}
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


def ensure_rom(brake: str, method: str, roms_dir: Path, *, points: int = 200, seed: int = 0,
               progress: bool = True, rebuild: bool = False):
    """Load the cached artifact when it is in the lock and matches the design and training code.

    A missing artifact is built (a notice on stderr). An artifact that exists but does not match
    (truncated, not in the directory's lock or changed since, another layout, made by other
    training code, invalid fields, the other brake's, built with other ``--points`` or seed) is
    the user's: it is named with what is wrong and rebuilt only when
    ``rebuild`` is True (a warning on stderr), never silently overwritten.

    Raises
    ------
    ConfigError
        (field ``--rebuild``) for a bad artifact without ``rebuild``.
    """
    from models.rom.identity import training_code_hash  # noqa: PLC0415  models.rom.* costs 1.5-4 s (chaospy/torch), only ROM work needs it
    from models.rom.store import load_rom  # noqa: PLC0415  models.rom.* costs 1.5-4 s (chaospy/torch), only ROM work needs it

    _check_names(brake, method)
    expected = {"expect_brake": brake, "expect_method": method,
                "expect_design_hash": _expected_design_hash(brake, method, points, seed),
                "expect_code_hash": training_code_hash(method)}
    path = artifact_path(roms_dir, brake, method)
    if path.exists():
        try:
            return load_rom(path, **expected)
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
    return load_rom(path, **expected)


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

    _check_names(brake, method)
    if method in NARX_METHODS:
        raise ConfigError(f"expected a static method {METHODS[:2]}, got {method!r} (a dynamic "
                          f"ROM has no point design)", field="--method")
    cache = designs_dir(roms_dir)
    test = build_design(brake, n=CONVERGENCE_TEST_POINTS, seed=CONVERGENCE_TEST_SEED,
                        cache_dir=cache, progress=progress)
    records = []
    for seed in range(seeds):
        for n in points:
            design = build_design(brake, n=n, seed=seed, cache_dir=cache, progress=progress)
            fit = fit_design(method, design, seed, test_fraction=0.0)
            estimate = {k: fit.summary[k] for k in ("degree", "loo_error", "hidden", "gamma",
                                                    "log_evidence") if k in fit.summary}
            records.append({"points": int(n), "seed": int(seed), "test_nrmse_pct": float(
                nrmse_pct(test.y, fit.estimator.predict(test.X))), **estimate})
    medians = {str(n): float(np.median([r["test_nrmse_pct"] for r in records if r["points"] == n]))
               for n in points}
    from hil.host.recording.metadata import git_revision  # noqa: PLC0415  (git: only here)

    result = {"brake": brake, "method": method, "test_points": CONVERGENCE_TEST_POINTS,
              "test_seed": CONVERGENCE_TEST_SEED, "records": records,
              "median_test_nrmse_pct": medians, "git_revision": git_revision(),
              "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "load_avg": list(os.getloadavg())}
    path = convergence_path(roms_dir, brake, method)  # the study report draws it from here
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(result, indent=1) + "\n", encoding="utf-8")
    return result
