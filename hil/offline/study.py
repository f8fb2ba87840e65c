"""The parametric study (`hil study`): seeded prototypes x hybrid models, resumable, with NRMSE.

Every prototype of the seeded Table 2 Latin hypercube is run offline
(:func:`hil.offline.simulate.simulate`) with every requested brake configuration; each run is one
HDF5 file ``runs/pNN-CONFIG.h5`` under ``--out``. A stored run is reused when it is complete and
its attributes match what would be run now (prototype, configuration, duration, exchange period,
brake-slot contents), so an interrupted study continues where it stopped. The ROM slots are built
once here, in the parent, and shipped to the workers with each run.

NRMSE (:func:`models.rom.metrics.nrmse_pct`) of each ROM run against the FOM run of the same
prototype, on the common exchange-rate time grid (checked sample for sample), then mean, std
(ddof=1) and max over prototypes. Timing: median of the per-run ``compute_s`` over prototypes.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
import platform
from collections.abc import Callable, Sequence
from concurrent.futures import as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

import hil.offline.simulate  # module attribute lookup: tests replace simulate() on it
from hil.host.signals import TABLE3_SIGNALS, TABLE4_SIGNALS
from hil.link.errors import ConfigError
from hil.offline.executors import open_executor
from hil.offline.roms import CONFIG_METHODS, DEFAULT_ROMS_DIR, brake_slots
from models._typing import FloatArray
from models.parameters import PrototypeParameters, sample_prototypes
from models.progress import progress_bar
from models.scenario import SCENARIO_DURATION_S, brake_force

#: every brake configuration a study can run; "fom" is the reference of every comparison
STUDY_CONFIGS: tuple[str, ...] = ("fom", *CONFIG_METHODS)
#: signals compared with the FOM (Table 3 then Table 4)
COMPARED_SIGNALS: tuple[str, ...] = (*TABLE3_SIGNALS, *TABLE4_SIGNALS)
EXCHANGE_PERIOD_S = 1e-3

Slots = tuple[tuple[str, Any], tuple[str, Any]]


def parse_configs(text: str) -> tuple[str, ...]:
    """``"fom,pce"`` -> ``("fom", "pce")``; the FOM (the reference) is always included, first.

    Raises
    ------
    ConfigError
        (field ``--configs``) listing every empty, unknown or repeated name.
    """
    names = [s.strip() for s in str(text).split(",")]
    problems = []
    if any(not n for n in names):
        problems.append(f"empty name in {text!r}")
    unknown = [n for n in names if n and n not in STUDY_CONFIGS]
    if unknown:
        problems.append(f"unknown {unknown}")
    repeated = sorted({n for n in names if n and names.count(n) > 1})
    if repeated:
        problems.append(f"repeated {repeated}")
    if problems:
        raise ConfigError(f"{'; '.join(problems)}; expected a comma-separated subset of "
                          f"{list(STUDY_CONFIGS)}", field="--configs")
    return ("fom", *(n for n in names if n != "fom"))


def run_name(index: int, config: str) -> str:
    """File name of one run, e.g. ``p07-pce.h5``."""
    return f"p{index:02d}-{config}.h5"


def slots_hash(slots: Slots) -> str:
    """SHA-256 of the brake slots (kinds and packed ROM arrays): stored runs must match it."""
    h = hashlib.sha256()
    for kind, packed in slots:
        h.update(kind.encode())
        if packed is not None:
            h.update(np.ascontiguousarray(packed, dtype=np.float64).tobytes())
    return h.hexdigest()


# -- the run function (the same for every executor) ------------------------------------------

@dataclass(frozen=True)
class RunTask:
    """One prototype x configuration run: pure, picklable data for a worker."""

    index: int
    config: str
    prototype: dict[str, float]
    slots: Slots
    duration: float
    exchange_period: float
    out: str
    attrs: dict[str, Any] = field(default_factory=dict)
    #: driving inputs (models.scenario.Scenario); None: the paper scenario
    scenario: Any = None


def run_case(task: RunTask) -> dict[str, Any]:
    """Run one task with :func:`hil.offline.simulate.simulate`, recording to ``task.out``.

    Module-level and free of global state, so local processes and Dask workers run the same code.
    Returns the run's result dict (``index, config, path, complete, reason, compute_s, steps,
    realtime_factor, counters``); exceptions propagate to the executor (the file stays marked
    incomplete).
    """

    result = hil.offline.simulate.simulate(
        PrototypeParameters.from_dict(task.prototype), task.config, duration=task.duration,
        exchange_period=task.exchange_period, slots=task.slots, out=Path(task.out),
        progress=False, attrs=task.attrs, scenario=task.scenario)
    return {"index": task.index, "config": task.config, "path": task.out,
            "complete": bool(result.complete), "reason": result.reason,
            "compute_s": float(result.compute_s), "steps": int(result.steps),
            "realtime_factor": float(result.realtime_factor),
            "counters": {k: int(v) for k, v in result.counters.items()}}


# -- configuration and results ----------------------------------------------------------------

@dataclass(frozen=True)
class StudyConfig:
    """What a study runs and where (the `hil study` arguments)."""

    prototypes: int = 30
    seed: int = 0
    configs: tuple[str, ...] = STUDY_CONFIGS
    out: Path = Path("results/study")
    jobs: int | None = None
    executor: str = "local"
    scheduler: str | None = None
    duration: float = SCENARIO_DURATION_S
    exchange_period: float = EXCHANGE_PERIOD_S
    roms_dir: Path = DEFAULT_ROMS_DIR
    progress: bool = False
    #: rebuild ROM artifacts that do not match (hil.offline.roms.ensure_rom)
    rebuild: bool = False
    #: the one manoeuvre of the study (models.scenario.Scenario); None: the paper scenario
    scenario: Any = None


@dataclass
class RunRecord:
    """One run as the study sees it (fresh or reused)."""

    index: int
    config: str
    path: Path
    complete: bool
    reason: str = ""
    compute_s: float = math.nan
    reused: bool = False
    executor: str = ""
    jobs: int = 0
    measured_at: str = ""


@dataclass
class StudyResult:
    """Everything the report needs: runs, NRMSE, timing and the mean histories.

    Attributes
    ----------
    nrmse_pct : {config: {signal: {"mean", "std", "max"}}} over prototypes [%]
    nrmse_runs : {config: {signal: [NRMSE of prototype i or None]}} [%]
    nrmse_variants : Table 3 read both ways (:func:`_nrmse_variants`), whole run and braking
        window (F_br > 0) [%]
    timing : {config: {"compute_s_median", "realtime_factor", "speedup_vs_fom"}}
    t : ndarray, shape (n_t,), [s]; the common exchange-rate grid
    means : {config: {signal: ndarray (n_t,)}}, SI units, mean over complete runs
    fom_histories : {"tau_fw" | "v": ndarray (n_prototypes_complete, n_t)}
    """

    config: StudyConfig
    prototypes: list[dict[str, float]]
    runs: list[RunRecord]
    failed: list[dict[str, Any]]
    nrmse_pct: dict[str, dict[str, dict[str, float | None]]]
    nrmse_runs: dict[str, dict[str, list[float | None]]]
    #: {config: {signal: {"mean_of_runs" | "of_mean_histories": {"whole" | "braking": %}}}}
    nrmse_variants: dict[str, dict[str, dict[str, dict[str, float | None]]]]
    timing: dict[str, dict[str, float | None]]
    t: FloatArray
    means: dict[str, dict[str, FloatArray]]
    counts: dict[str, int]
    fom_histories: dict[str, FloatArray]
    conditions: list[dict[str, Any]]
    executor: dict[str, Any]
    #: the ``--via-bus`` cross-check (:func:`cross_check_via_bus`), when it was run
    via_bus: dict[str, Any] | None = None

    @property
    def complete(self) -> bool:
        """Every run complete and compared, and the bus cross-check (if run) passed."""
        bus_ok = self.via_bus is None or bool(self.via_bus.get("passed"))
        return not self.failed and all(r.complete for r in self.runs) and bus_ok

    def summary(self) -> dict[str, Any]:
        """The `hil study --json` object."""
        return {
            "prototypes": self.config.prototypes,
            "complete": self.complete,
            "nrmse_pct": self.nrmse_pct,
            "nrmse_variants": self.nrmse_variants,
            "timing": self.timing,
            "configs": list(self.config.configs),
            "seed": self.config.seed,
            "duration_s": self.config.duration,
            "runs": {"total": len(self.runs), "reused": sum(r.reused for r in self.runs),
                     "run": sum(not r.reused for r in self.runs)},
            "failed": self.failed,
            "executor": self.executor,
            **({"via_bus": self.via_bus} if self.via_bus is not None else {}),
        }


# -- the study ------------------------------------------------------------------------------

def scenario_attrs(scenario: Any) -> dict[str, str]:
    """Run attributes that tie a stored run to its manoeuvre: the name, and for any other than
    ``paper`` (whose runs predate scenarios as data) a SHA-256 of its table."""
    if scenario is None or scenario.name == "paper":
        return {"scenario": "paper"}
    digest = hashlib.sha256(np.ascontiguousarray(scenario.times).tobytes()
                            + np.ascontiguousarray(scenario.values).tobytes()).hexdigest()
    return {"scenario": scenario.name, "scenario_hash": digest[:16]}


def _expected_attrs(config: str, prototype_json: str, cfg: StudyConfig, digest: str
                    ) -> dict[str, Any]:
    return {"brakes": config, "prototype": prototype_json, "duration_s": cfg.duration,
            "exchange_period_s": cfg.exchange_period, "slots_hash": digest,
            **scenario_attrs(cfg.scenario)}


def stored_run(path: Path, expected: dict[str, Any]) -> tuple[dict[str, Any] | None, str]:
    """The attributes of a stored run if it can be reused, else ``(None, why not)``."""

    if not path.exists():
        return None, "not stored"
    try:
        with h5py.File(path, "r", locking=False) as f:
            attrs = {k: (v.decode() if isinstance(v, bytes) else v) for k, v in f.attrs.items()}
            rows = {name: f[name].shape[0] for name in f if isinstance(f[name], h5py.Dataset)}
    except OSError as err:  # truncated by a kill: unreadable, run again
        return None, f"unreadable ({err})"
    if not bool(attrs.get("complete", False)):
        return None, f"incomplete ({attrs.get('incomplete_reason', '')})"
    for key, want in expected.items():
        got = attrs.get(key)
        if key == "prototype":
            same = isinstance(got, str) and json.loads(got) == json.loads(want)
        elif isinstance(want, float):
            same = isinstance(got, (float, np.floating)) and float(got) == want
        else:
            same = got == want
        if not same:
            return None, f"attribute {key!r}: expected {want!r}, got {got!r}"
    n = round(expected["duration_s"] / expected["exchange_period_s"]) + 1
    if not rows or set(rows.values()) != {n}:
        return None, f"expected {n} rows per signal, got {sorted(set(rows.values()))}"
    return attrs, ""


def run_study(cfg: StudyConfig, *,
              build_slots: Callable[[str], Slots] | None = None) -> StudyResult:
    """Run (or resume) a study and compare every run with the FOM.

    Parameters
    ----------
    cfg : what to run.
    build_slots : ``config -> (front, rear)`` slots; default :func:`hil.offline.roms.brake_slots` on
        ``cfg.roms_dir`` (ROMs built or loaded once, here in the parent).
    """

    if build_slots is None:
        def build_slots(config: str) -> Slots:
            return brake_slots(config, cfg.roms_dir, progress=cfg.progress,
                               rebuild=cfg.rebuild)

    prototypes = sample_prototypes(cfg.prototypes, cfg.seed)
    runs_dir = Path(cfg.out) / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    slots = {config: build_slots(config) for config in cfg.configs}
    digests = {config: slots_hash(s) for config, s in slots.items()}

    records: dict[tuple[int, str], RunRecord] = {}
    pending: list[RunTask] = []
    for i, proto in enumerate(prototypes):
        for config in cfg.configs:
            path = runs_dir / run_name(i, config)
            expected = _expected_attrs(config, proto.to_json(), cfg, digests[config])
            attrs, _why = stored_run(path, expected)
            if attrs is not None:
                records[i, config] = RunRecord(
                    i, config, path, True, compute_s=float(attrs.get("compute_s", math.nan)),
                    reused=True, executor=str(attrs.get("study_executor", "")),
                    jobs=int(attrs.get("study_jobs", 0)),
                    measured_at=str(attrs.get("measured_at", "")))
            else:
                pending.append(RunTask(i, config, proto.to_dict(), slots[config], cfg.duration,
                                       cfg.exchange_period, str(path),
                                       attrs=scenario_attrs(cfg.scenario), scenario=cfg.scenario))

    executor_info: dict[str, Any] = {"executor": cfg.executor, "jobs": cfg.jobs}
    if pending:
        executor_info = _run_pending(cfg, pending, records, len(records),
                                     len(prototypes) * len(cfg.configs), open_executor)
    ordered = [records[i, c] for i in range(len(prototypes)) for c in cfg.configs]
    return _compare(cfg, [p.to_dict() for p in prototypes], ordered, executor_info)


def _run_pending(cfg: StudyConfig, pending: list[RunTask],
                 records: dict[tuple[int, str], RunRecord], reused: int, total: int,
                 open_executor: Callable[..., Any]) -> dict[str, Any]:
    bar = progress_bar(total, cfg.progress, "study", initial=reused, unit="run",
                       dynamic_ncols=True)
    try:
        with open_executor(cfg.executor, jobs=cfg.jobs, scheduler=cfg.scheduler) as (
                executor, info):
            stamp = {"study_executor": info["executor"], "study_jobs": int(info["jobs"]),
                     "study_seed": cfg.seed, "host": platform.node(),
                     "measured_at": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")}
            tasks = [
                RunTask(t.index, t.config, t.prototype, t.slots, t.duration, t.exchange_period,
                        t.out, {**t.attrs, **stamp, "prototype_index": t.index,
                                "slots_hash": slots_hash(t.slots)}, t.scenario)
                for t in pending
            ]
            failed = 0
            futures = {executor.submit(run_case, task): task for task in tasks}
            for future in as_completed(futures):
                task = futures[future]
                error = future.exception()  # a failed run never stops the others
                result = None if error is not None else future.result()
                if error is not None:
                    rec = RunRecord(task.index, task.config, Path(task.out), False,
                                    reason=f"{type(error).__name__}: {error}")
                else:
                    rec = RunRecord(task.index, task.config, Path(task.out),
                                    result["complete"], result["reason"], result["compute_s"])
                rec.executor, rec.jobs = info["executor"], int(info["jobs"])
                rec.measured_at = stamp["measured_at"]
                records[task.index, task.config] = rec
                failed += not rec.complete
                if bar is not None:
                    bar.set_postfix(failed=failed, refresh=False)
                    bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return info


def _stats(values: Sequence[float]) -> dict[str, float | None]:
    arr = np.asarray([v for v in values if v is not None and math.isfinite(v)], dtype=np.float64)
    if arr.size == 0:
        return {"mean": None, "std": None, "max": None}
    return {"mean": float(arr.mean()),
            "std": float(arr.std(ddof=1)) if arr.size > 1 else None,
            "max": float(arr.max())}


def _load(path: Path, names: Sequence[str]) -> dict[str, FloatArray]:
    with h5py.File(path, "r", locking=False) as f:
        return {name: f[name][()] for name in ("t", *names)}


def _compare(cfg: StudyConfig, prototypes: list[dict[str, float]], runs: list[RunRecord],
             executor_info: dict[str, Any]) -> StudyResult:
    """NRMSE vs the FOM per prototype (streamed: one prototype in memory at a time), timing."""
    from models.rom.metrics import nrmse_pct  # noqa: PLC0415  models.rom.* costs 1.5-4 s (chaospy/torch), only ROM work needs it

    by_key = {(r.index, r.config): r for r in runs}
    roms = [c for c in cfg.configs if c != "fom"]
    failed = [{"prototype": r.index, "config": r.config, "path": str(r.path),
               "reason": r.reason or "incomplete"} for r in runs if not r.complete]
    nrmse_runs, braking_runs = ({c: {s: [None] * len(prototypes) for s in COMPARED_SIGNALS}
                                 for c in roms} for _ in range(2))  # whole run, braking window
    window: FloatArray | None = None  # the braking window, F_br > 0
    sums: dict[str, dict[str, FloatArray]] = {}
    counts: dict[str, int] = dict.fromkeys(cfg.configs, 0)
    fom_hist: dict[str, list[FloatArray]] = {"tau_fw": [], "v": []}
    t_ref: FloatArray | None = None

    def accumulate(config: str, data: dict[str, FloatArray]) -> None:
        acc = sums.setdefault(config, {s: np.zeros_like(t_ref) for s in COMPARED_SIGNALS})
        for s in COMPARED_SIGNALS:
            acc[s] += data[s]
        counts[config] += 1

    for i in range(len(prototypes)):
        fom_rec = by_key[i, "fom"]
        if not fom_rec.complete:
            failed += [{"prototype": i, "config": c, "path": str(by_key[i, c].path),
                        "reason": "not compared: the FOM run of this prototype failed"}
                       for c in roms if by_key[i, c].complete]
            continue
        ref = _load(fom_rec.path, COMPARED_SIGNALS)
        if t_ref is None:
            t_ref = _study_grid(fom_rec.path, ref["t"], cfg.exchange_period)
            window = braking_window(t_ref, cfg.scenario)
        if not np.array_equal(ref["t"], t_ref):
            failed.append({"prototype": i, "config": "fom", "path": str(fom_rec.path),
                           "reason": "time grid differs from the study's grid"})
            continue
        accumulate("fom", ref)
        for k, hist in fom_hist.items():
            hist.append(ref[k])
        for c in roms:
            data = _compare_run(by_key[i, c], ref, window, failed)
            if data is not None:
                for s in COMPARED_SIGNALS:
                    nrmse_runs[c][s][i] = nrmse_pct(ref[s], data[s])
                    braking_runs[c][s][i] = nrmse_pct(ref[s][window], data[s][window])
                accumulate(c, data)

    nrmse = {c: {s: _stats(nrmse_runs[c][s]) for s in COMPARED_SIGNALS} for c in roms}
    timing = _timing(cfg, runs)
    means = {c: {s: acc[s] / counts[c] for s in acc} for c, acc in sums.items()}
    variants = _nrmse_variants(roms, nrmse_runs, braking_runs, means, window)
    conditions = sorted({(r.executor, r.jobs) for r in runs if r.complete})
    return StudyResult(
        config=cfg, prototypes=prototypes, runs=runs, failed=failed, nrmse_pct=nrmse,
        nrmse_runs=nrmse_runs, nrmse_variants=variants, timing=timing,
        t=t_ref if t_ref is not None else np.zeros(0), means=means, counts=counts,
        fom_histories={k: np.array(v) for k, v in fom_hist.items()},
        conditions=[{"executor": e, "jobs": j} for e, j in conditions], executor=executor_info)


def _study_grid(path: Path, t: FloatArray, exchange_period: float) -> FloatArray:
    """The first FOM run's time grid, checked to be ``k * exchange_period`` [s]."""
    expected_t = np.arange(t.size) * exchange_period
    if not np.allclose(t, expected_t, rtol=0.0, atol=1e-9 * exchange_period):
        raise ValueError(f"run {path}: time grid is not k * {exchange_period:g} s")
    return t


def _compare_run(rec: RunRecord, ref: dict[str, FloatArray], window: FloatArray | None,
                 failed: list[dict[str, Any]]) -> dict[str, FloatArray] | None:
    """A complete ROM run's signals on the FOM run's grid, or None (a bad grid is listed)."""
    if not rec.complete:
        return None
    data = _load(rec.path, COMPARED_SIGNALS)
    if not np.array_equal(data["t"], ref["t"]):
        failed.append({"prototype": rec.index, "config": rec.config, "path": str(rec.path),
                       "reason": f"time grid ({data['t'].size} samples) differs from the FOM "
                                 f"run's ({ref['t'].size})"})
        return None
    return data


def braking_window(t: FloatArray, scenario: Any = None) -> FloatArray:
    """Boolean mask of the samples of ``t`` [s] where the scenario's brake force is > 0 (either
    brake; ``scenario`` None: the paper scenario)."""

    if scenario is None:
        return np.array([brake_force(float(x)) > 0.0 for x in t], dtype=bool)
    return np.asarray((scenario.inputs(t)[:, 1:] > 0.0).any(axis=1), dtype=bool)


def _nrmse_variants(roms: list[str], whole: dict[str, dict[str, list[float | None]]],
                    braking: dict[str, dict[str, list[float | None]]],
                    means: dict[str, dict[str, FloatArray]], window: FloatArray | None
                    ) -> dict[str, dict[str, dict[str, dict[str, float | None]]]]:
    """Table 3 both ways the source can be read, over the whole run and the braking window.

    ``mean_of_runs``: the mean over prototypes of each run's NRMSE against its FOM run;
    ``of_mean_histories``: the NRMSE of the ROM's mean history against the FOM's mean history.
    """
    from models.rom.metrics import nrmse_pct  # noqa: PLC0415  models.rom.* costs 1.5-4 s (chaospy/torch), only ROM work needs it

    out: dict[str, dict[str, dict[str, dict[str, float | None]]]] = {}
    for c in roms:
        out[c] = {}
        for s in COMPARED_SIGNALS:
            row: dict[str, dict[str, float | None]] = {
                "mean_of_runs": {"whole": _stats(whole[c][s])["mean"],
                                 "braking": _stats(braking[c][s])["mean"]},
                "of_mean_histories": {"whole": None, "braking": None}}
            if c in means and "fom" in means and window is not None:
                ref, got = means["fom"][s], means[c][s]
                row["of_mean_histories"] = {"whole": nrmse_pct(ref, got),
                                            "braking": nrmse_pct(ref[window], got[window])}
            out[c][s] = row
    return out


def _timing(cfg: StudyConfig, runs: list[RunRecord]) -> dict[str, dict[str, float | None]]:
    medians: dict[str, float | None] = {}
    for c in cfg.configs:
        values = [r.compute_s for r in runs
                  if r.config == c and r.complete and math.isfinite(r.compute_s)]
        medians[c] = float(np.median(values)) if values else None
    fom = medians.get("fom")
    return {c: {"compute_s_median": m,
                "realtime_factor": None if m is None else m / cfg.duration,
                "speedup_vs_fom": None if m is None or fom is None or m == 0 else fom / m}
            for c, m in medians.items()}


# -- the bus cross-check hook ---------------------------------------------------------------

#: prototypes re-run over the bus by ``--via-bus`` and the bound their NRMSE must stay under
VIA_BUS_PROTOTYPES = 3
VIA_BUS_LIMIT_PCT = 0.1


def cross_check_via_bus(cfg: StudyConfig, result: StudyResult, *, bus: str = "auto",
                        n_prototypes: int = VIA_BUS_PROTOTYPES,
                        build_slots: Callable[[str], Slots] | None = None) -> dict[str, Any]:
    """Re-run a subset of the study over the bus and compare it with the offline runs.

    The first ``n_prototypes`` prototypes, with one ROM configuration (``mixed`` if studied, else
    the last one; the FOM if no ROM configuration was studied), run through the host in
    lockstep against the bench emulator as a separate process (``hil-host --sync lockstep
    --spawn-vps``), on ``bus`` (default ``auto``: a bus of the pair's own), following the study's
    scenario. In
    lockstep the exchange scheme is the offline one, so only the contract's quantisation
    differs: every compared signal must stay below ``VIA_BUS_LIMIT_PCT`` NRMSE.

    Returns
    -------
    dict
        ``config``, ``prototypes``, ``nrmse_pct`` {signal: max over the subset},
        ``max_nrmse_pct``, ``limit_pct``, ``passed``, ``runs`` (per prototype: NRMSE, rtt p50).
    """
    from hil.host.loop import Host, HostConfig  # noqa: PLC0415  host loop pulls python-can: 1.1 s, only --via-bus needs it
    from models.rom.metrics import nrmse_pct  # noqa: PLC0415  models.rom.* costs 1.5-4 s (chaospy/torch), only ROM work needs it

    roms = [c for c in cfg.configs if c != "fom"]
    config = "mixed" if "mixed" in roms else (roms[-1] if roms else "fom")
    slots = (build_slots(config) if build_slots is not None
             else brake_slots(config, cfg.roms_dir, progress=cfg.progress))
    worst: dict[str, float] = {}
    per_run = []
    for record in result.runs:
        if record.config != config or record.index >= n_prototypes or not record.complete:
            continue
        offline = _load(record.path, COMPARED_SIGNALS)
        host_cfg = HostConfig(
            bus=bus, brakes=config, duration=cfg.duration, rate_hz=1.0 / cfg.exchange_period,
            pacing="fast", sync="lockstep", spawn_vps=True,
            prototype=PrototypeParameters.from_dict(result.prototypes[record.index]),
            scenario=cfg.scenario,
            duration_limit=max(45.0, cfg.scenario.duration if cfg.scenario else 0.0),
            out=Path(cfg.out) / "via_bus" / run_name(record.index, config))
        with Host(host_cfg, slots) as host:
            bus_run = host.run()
        if not bus_run.complete:
            raise RuntimeError(f"study --via-bus: prototype {record.index} ({config}) over the "
                               f"bus ended early: {bus_run.reason}")
        errors = {name: nrmse_pct(offline[name], bus_run.signals[name])
                  for name in COMPARED_SIGNALS}
        for name, value in errors.items():
            worst[name] = max(worst.get(name, 0.0), value)
        per_run.append({"prototype": record.index, "nrmse_pct": errors,
                        "rtt_us_p50": bus_run.delays["rtt_us"]["p50"]})
    top = max(worst.values()) if worst else math.nan
    return {"config": config, "bus": bus, "prototypes": [r["prototype"] for r in per_run],
            "nrmse_pct": worst, "max_nrmse_pct": top, "limit_pct": VIA_BUS_LIMIT_PCT,
            "passed": bool(per_run) and top < VIA_BUS_LIMIT_PCT, "runs": per_run}
