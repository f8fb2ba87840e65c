"""Brake-torque NRMSE of the dynamic (NARX) and static ROMs against the FOM, per manoeuvre.

    PYTHONPATH=. .venv/bin/python bench/narx_accuracy.py [--roms results/roms] [--rebuild]

For each named scenario and an unseen random band-limited brake profile (0.5-6 Hz, 0-50 N,
written to ``bench/results/unseen_brake_profile.csv`` and read back through the CSV parser), one
coupled FOM run is the reference; every ROM configuration runs in the same coupled model (free
run: the ROM's torque drives the body, whose wheel speed feeds the ROM back). The "perfect
static map" is the FOM's exact settled torque (closed form) fed with the FOM run's own inputs.
Writes ``bench/results/narx_accuracy.json`` and ``.md``; FOM runs are cached in ``--roms``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from hil.link.errors import ConfigError
from models.brake import FRONT_BRAKE, REAR_BRAKE, steady_state_torque
from models.hybrid import S_F_BR, S_TAU_FW, S_TAU_RW, S_W_FW, S_W_RW, HybridModel
from models.parameters import PrototypeParameters
from models.rom.dynamic_design import brake_preset, build_dynamic_design
from models.rom.layout import designs_dir
from models.rom.metrics import nrmse_pct
from models.rom.narx import NarxFFNN, NarxPCE
from models.rom.narx_evaluator import time_narx_us
from models.scenario import SCENARIOS, named_scenario, parse_scenario_csv

RESULTS = Path(__file__).resolve().parent / "results"
UNSEEN_CSV = RESULTS / "unseen_brake_profile.csv"
DESIGN_S = 60.0
UNSEEN_SEED = 20261216


def unseen_profile_csv(seed: int = UNSEEN_SEED) -> str:
    """Paper run-up, then 12 s of random brake force band-limited to 0.5-6 Hz on [0, 50] N."""
    rng = np.random.default_rng(seed)
    dt, start, length = 0.005, 18.0, 12.0
    n = int(length / dt)
    spec = np.fft.rfft(rng.standard_normal(n))
    freq = np.fft.rfftfreq(n, dt)
    spec[(freq < 0.5) | (freq > 6.0)] = 0.0
    x = np.fft.irfft(spec, n)
    force = np.clip(25.0 + 25.0 * x / np.max(np.abs(x)), 0.0, 50.0)
    force *= np.minimum(1.0, np.arange(n) * dt / 0.2)  # 0.2 s fade-in from the released brake
    rows = ["t,thr,F_br", "0,0,0", "5,0,0", "9,0.5,0", "13,0.5,0", "17,0,0"]
    rows += [f"{start + i * dt:.3f},0,{f:.6f}" for i, f in enumerate(force)]
    rows.append(f"{start + length:.3f},0,0")
    rows.append(f"{start + length + 2.0:.3f},0,0")
    return "\n".join(rows) + "\n"


def fit_narx(brake: str, roms: Path) -> dict[str, object]:
    """Both NARX ROMs of one brake on its dynamic design; returns {method: (estimator, s)}."""
    _, bounds = brake_preset(brake)
    design = build_dynamic_design(brake, DESIGN_S, 0, designs_dir(roms))
    X = np.column_stack([design.force, design.omega])
    out = {}
    for name, est in (("narx-pce", NarxPCE(bounds)), ("narx-ffnn", NarxFFNN(bounds))):
        t0 = time.perf_counter()
        est.fit(X, design.torque, clamp=design.clamp)
        out[name] = (est, time.perf_counter() - t0)
    return out


def coupled(scenario, front, rear, cache: Path | None = None) -> np.ndarray:
    """One coupled nominal run; cached when ``cache`` is given (FOM runs)."""
    if cache is not None and cache.exists():
        return np.load(cache)
    rec = HybridModel(PrototypeParameters.nominal(), front, rear, scenario=scenario).run(
        scenario.duration)
    if cache is not None:
        cache.parent.mkdir(parents=True, exist_ok=True)
        np.save(cache, rec)
    return rec


def perfect_static(rec: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact settled torques at the FOM run's own inputs (front force recorded; both equal
    in every scenario here)."""
    f = rec[:, S_F_BR]
    tf = np.array([steady_state_torque(FRONT_BRAKE, fi, wi) for fi, wi in
                   zip(f, rec[:, S_W_FW], strict=True)])
    tr = np.array([steady_state_torque(REAR_BRAKE, fi, wi) for fi, wi in
                   zip(f, rec[:, S_W_RW], strict=True)])
    return tf, tr


def _static_slots(roms: Path, rebuild: bool) -> dict[str, tuple]:
    """The static ROMs of ``roms`` through :func:`hil.offline.roms.ensure_rom`: an artifact in
    the lock, of the current design and made by the current training code, or (with
    ``--rebuild``) rebuilt; any other is refused with its reason, never passed as new."""
    from hil.offline.roms import brake_slots

    return {method: brake_slots(method, roms, progress=False, rebuild=rebuild)
            for method in ("pce", "ffnn")}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--roms", type=Path, default=Path("results") / "roms")
    ap.add_argument("--rebuild", action="store_true",
                    help="rebuild static ROM artifacts that are stale, untrusted or missing")
    args = ap.parse_args(argv)
    RESULTS.mkdir(parents=True, exist_ok=True)
    UNSEEN_CSV.write_text(unseen_profile_csv())
    scenarios = [named_scenario(n) for n in SCENARIOS]
    scenarios.append(parse_scenario_csv(UNSEEN_CSV.read_text(), "unseen_brake_profile.csv"))
    fits = {b: fit_narx(b, args.roms) for b in ("front", "rear")}
    configs = {m: (("narx", fits["front"][m][0].to_packed()),
                   ("narx", fits["rear"][m][0].to_packed()))
               for m in ("narx-pce", "narx-ffnn")}
    try:
        configs.update(_static_slots(args.roms, args.rebuild))
    except ConfigError as err:
        sys.stderr.write(f"narx_accuracy: {err}\n")
        return 2
    rom_info = {f"{b}/{m}": {"fit_s": round(s, 2), "eval_us": time_narx_us(e.to_packed()),
                             "eval_cpu_us": time_narx_us(e.to_packed(), cpu=True)}
                for b, d in fits.items() for m, (e, s) in d.items()}
    rom_info["load_average"] = os.getloadavg()
    table = {}
    for sc in tqdm(scenarios, desc="scenarios", file=sys.stderr):
        key = hashlib.sha256(sc.times.tobytes() + sc.values.tobytes()).hexdigest()[:12]
        ref = coupled(sc, ("fom", None), ("fom", None), args.roms / "fom-runs" / f"{key}.npy")
        tf, tr = perfect_static(ref)
        row = {"perfect-static": [nrmse_pct(ref[:, S_TAU_FW], tf),
                                  nrmse_pct(ref[:, S_TAU_RW], tr)]}
        for name, (front, rear) in configs.items():
            rec = coupled(sc, front, rear)
            row[name] = [nrmse_pct(ref[:, S_TAU_FW], rec[:, S_TAU_FW]),
                         nrmse_pct(ref[:, S_TAU_RW], rec[:, S_TAU_RW])]
        table[sc.name] = row
    write_results(table, rom_info)
    return 0


def write_results(table: dict, rom_info: dict) -> None:
    """JSON and Markdown tables: NRMSE [%] front / rear per scenario and configuration."""
    (RESULTS / "narx_accuracy.json").write_text(json.dumps(
        {"nrmse_pct": table, "roms": rom_info, "design_s": DESIGN_S}, indent=1))
    names = list(next(iter(table.values())))
    lines = ["| scenario | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
    for sc, row in table.items():
        lines.append(f"| {sc} | " + " | ".join(f"{row[n][0]:.2f} / {row[n][1]:.2f}"
                                               for n in names) + " |")
    (RESULTS / "narx_accuracy.md").write_text(
        "Brake-torque NRMSE [%] against the coupled FOM run, front / rear (free run in the "
        "coupled model; perfect-static: exact settled map at the FOM run's inputs).\n\n"
        + "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    raise SystemExit(main())
