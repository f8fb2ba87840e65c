"""Brake-torque NRMSE of the dynamic (NARX) and static ROMs against the FOM, per manoeuvre.

    PYTHONPATH=. .venv/bin/python bench/narx_selection.py     # first: the held-out selection
    PYTHONPATH=. .venv/bin/python bench/narx_accuracy.py [--roms results/roms] [--rebuild]

For each named scenario and an unseen random band-limited brake profile (0.5-6 Hz, 0-50 N,
written to ``bench/results/unseen_brake_profile.csv`` and read back through the CSV parser), one
coupled FOM run is the reference. Every ROM setting comes from ``bench/results/narx_selection.json``
(chosen on validation sequences disjoint from all of these), so every row here is a test.

* grey-box ``narx-pce`` / ``narx-ffnn`` (:mod:`models.rom.narx`) and the static ``pce`` /
  ``ffnn`` run in the same coupled model (free run: the ROM's torque drives the body, whose
  wheel speed feeds the ROM back);
* black-box ``narx-pce`` / ``narx-ffnn`` (:mod:`models.rom.blackbox_narx`: force and wheel
  speed histories to the torque, no clamp force, no friction curve) have no brake slot in the
  coupled model, so they run open loop on the FOM run's own inputs: the scenario's force at
  every host step and the recorded wheel speed, linearly interpolated between exchanges (the
  columns are labelled so);
* the "perfect static map" is the FOM's exact settled torque (closed form) fed with the FOM
  run's own inputs;
* a second table: every NARX ROM in free run on the brake FOM alone over the test sequence
  ``hil rom build`` reports (:data:`DESIGN_TEST_S` s of the dynamic-design distribution, seed
  :data:`DESIGN_TEST_SEED`), far harsher than any manoeuvre.

Writes ``bench/results/narx_accuracy.json`` (with the run's ``meta``) and ``.md``; FOM runs are
cached in ``--roms``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np
from narx_selection import DESIGN_S, TRAIN_SEED, estimator
from tqdm import tqdm

from hil.link.errors import ConfigError
from models.brake import FRONT_BRAKE, REAR_BRAKE, steady_state_torque
from models.hybrid import S_F_BR, S_T, S_TAU_FW, S_TAU_RW, S_W_FW, S_W_RW, HybridModel
from models.parameters import PrototypeParameters
from models.rom.blackbox_narx import blackbox_narx_simulate
from models.rom.dynamic_design import brake_preset, build_dynamic_design, dynamic_design_hash
from models.rom.layout import designs_dir
from models.rom.metrics import nrmse_pct
from models.rom.narx import NarxFFNN, NarxPCE
from models.rom.narx_evaluator import time_narx_us
from models.scenario import SCENARIOS, named_scenario, parse_scenario_csv, scenario_inputs

import _timing as T  # noqa: N812

RESULTS = Path(__file__).resolve().parent / "results"
UNSEEN_CSV = RESULTS / "unseen_brake_profile.csv"
SELECTION_JSON = RESULTS / "narx_selection.json"
UNSEEN_SEED = 20261216
#: the dynamic-design test sequence of ``hil rom build`` (hil.offline.roms: seed + 1000, 10 s)
DESIGN_TEST_SEED = TRAIN_SEED + 1000
DESIGN_TEST_S = 10.0
#: configuration name -> selection family; the black-box ones run open loop (module docstring)
GREY = {"narx-pce": "narx-pce", "narx-ffnn": "narx-ffnn"}
BLACK_BOX = {"black-box narx-pce, on the FOM run's inputs": "blackbox-narx-pce",
             "black-box narx-ffnn, on the FOM run's inputs": "blackbox-narx-ffnn"}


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


def load_selection(path: Path = SELECTION_JSON) -> dict[str, object]:
    """The held-out selection: ``{"selected": {family: params}, "meta": ...}``.

    Raises
    ------
    ConfigError
        When the file is missing, lacks a family, was made on another training design than the
        one fitted here, or its grey-box choice is not the default of :mod:`models.rom.narx`
        (the setting ``hil rom build`` ships, so the table would describe other ROMs).
    """
    rerun = "run `python bench/narx_selection.py` first"
    try:
        doc = json.loads(path.read_text())
        res = doc["results"]
        selected = {f: res["families"][f]["selected"] for f in (*GREY.values(),
                                                                *BLACK_BOX.values())}
    except (OSError, ValueError, KeyError) as err:
        raise ConfigError(f"{path.name}: no usable held-out selection ({err!r}); {rerun}") \
            from None
    for brake in ("front", "rear"):
        if res["training"]["design_hash"][brake] != dynamic_design_hash(brake, DESIGN_S,
                                                                        TRAIN_SEED):
            raise ConfigError(f"{path.name}: made on another {brake} training design; {rerun}")
    for family, cls in (("narx-pce", NarxPCE), ("narx-ffnn", NarxFFNN)):
        defaults = {k: v for k, v in cls().get_params().items() if k in selected[family]}
        if defaults != selected[family]:
            raise ConfigError(f"{path.name}: {family} selected {selected[family]}, but the "
                              f"default of models/rom/narx.py is {defaults}")
    return {"selected": selected, "meta": {k: doc.get("meta", {}).get(k)
                                           for k in ("git_commit", "git_dirty", "date")}}


def fit_narx(brake: str, roms: Path, selected: dict) -> dict[str, tuple]:
    """Every NARX ROM of one brake on its dynamic design with the selected settings; returns
    {configuration: (estimator, fit seconds)}."""
    _, bounds = brake_preset(brake)
    design = build_dynamic_design(brake, DESIGN_S, TRAIN_SEED, designs_dir(roms))
    X = np.column_stack([design.force, design.omega])
    out = {}
    for name, family in {**GREY, **BLACK_BOX}.items():
        est = estimator(family, bounds, selected[family])
        t0 = time.perf_counter()
        if name in BLACK_BOX:
            est.fit(X, design.torque)
        else:
            est.fit(X, design.torque, clamp=design.clamp)
        out[name] = (est, time.perf_counter() - t0)
    return out


def design_test(fits: dict, roms: Path) -> dict[str, list[float]]:
    """Free-run NRMSE [%] front / rear of every NARX ROM on the dynamic-design test sequence
    through the brake FOM alone (every ROM on the sequence's own inputs, so the black-box
    labels lose their open-loop note)."""
    out: dict[str, list[float]] = {}
    for brake in ("front", "rear"):
        test = build_dynamic_design(brake, DESIGN_TEST_S, DESIGN_TEST_SEED, designs_dir(roms))
        X = np.column_stack([test.force, test.omega])
        for name, (est, _) in fits[brake].items():
            label = name.split(",")[0]
            out.setdefault(label, []).append(nrmse_pct(test.torque, est.predict(X)))
    return out


def host_inputs(scenario, rec: np.ndarray, model: HybridModel) -> tuple[np.ndarray, np.ndarray]:
    """Per-host-step inputs (n_host, 2) [force N, wheel speed rad/s] of the front and rear
    brake in a coupled run: the scenario's force at each host step (what the brake saw) and
    the recorded wheel speed (one row per exchange) interpolated linearly in between."""
    h, n_sub = model.host_step, model.n_sub
    t = np.arange(rec.shape[0] * n_sub) * h
    forces = np.array([scenario_inputs(scenario.times, scenario.values, ti)[1:] for ti in t])
    w_f = np.interp(t, rec[:, S_T], rec[:, S_W_FW])
    w_r = np.interp(t, rec[:, S_T], rec[:, S_W_RW])
    return np.column_stack([forces[:, 0], w_f]), np.column_stack([forces[:, 1], w_r])


def open_loop(est_front, est_rear, scenario, rec: np.ndarray, model: HybridModel
              ) -> tuple[np.ndarray, np.ndarray]:
    """Black-box torques at the exchange instants of ``rec`` (the recorded torque is the first
    host step's of each exchange), driven by the FOM run's inputs."""
    u_f, u_r = host_inputs(scenario, rec, model)
    rows = slice(None, None, model.n_sub)
    return (blackbox_narx_simulate(est_front.to_packed(), u_f)[rows],
            blackbox_narx_simulate(est_rear.to_packed(), u_r)[rows])


def coupled_model(scenario, front, rear) -> HybridModel:
    return HybridModel(PrototypeParameters.nominal(), front, rear, scenario=scenario)


def coupled(scenario, front, rear, cache: Path | None = None) -> np.ndarray:
    """One coupled nominal run; cached when ``cache`` is given (FOM runs)."""
    if cache is not None and cache.exists():
        return np.load(cache)
    rec = coupled_model(scenario, front, rear).run(scenario.duration)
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
    meta = T.run_meta(sys.argv if argv is None else [sys.argv[0], *argv])
    try:
        selection = load_selection()
        static = _static_slots(args.roms, args.rebuild)
    except ConfigError as err:
        sys.stderr.write(f"narx_accuracy: {err}\n")
        return 2
    RESULTS.mkdir(parents=True, exist_ok=True)
    UNSEEN_CSV.write_text(unseen_profile_csv())
    scenarios = [named_scenario(n) for n in SCENARIOS]
    scenarios.append(parse_scenario_csv(UNSEEN_CSV.read_text(), "unseen_brake_profile.csv"))
    fits = {}
    for b in tqdm(("front", "rear"), desc="NARX fits", file=sys.stderr):
        fits[b] = fit_narx(b, args.roms, selection["selected"])
    configs = {m: (("narx", fits["front"][m][0].to_packed()),
                   ("narx", fits["rear"][m][0].to_packed())) for m in GREY}
    configs.update(static)
    rom_info: dict[str, object] = {}
    for b, d in fits.items():
        for m, (e, s) in d.items():
            rom_info[f"{b}/{m}"] = {"fit_s": round(s, 2)}
            if m in GREY:
                rom_info[f"{b}/{m}"].update(eval_us=time_narx_us(e.to_packed()),
                                           eval_cpu_us=time_narx_us(e.to_packed(), cpu=True))
    rom_info["load_average"] = T.loadavg()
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
        fom = coupled_model(sc, ("fom", None), ("fom", None))
        for name in BLACK_BOX:
            bf, br = open_loop(fits["front"][name][0], fits["rear"][name][0], sc, ref, fom)
            row[name] = [nrmse_pct(ref[:, S_TAU_FW], bf), nrmse_pct(ref[:, S_TAU_RW], br)]
        table[sc.name] = row
    write_results(table, design_test(fits, args.roms), rom_info, selection, meta)
    return 0


def write_results(table: dict, dyn_test: dict, rom_info: dict, selection: dict, meta: dict
                  ) -> None:
    """JSON and Markdown tables: NRMSE [%] front / rear per scenario and configuration (every
    row a test: the settings were selected on validation sequences only), and per NARX ROM on
    the dynamic-design test sequence."""
    (RESULTS / "narx_accuracy.json").write_text(json.dumps(
        {"meta": T.finish_meta(meta), "nrmse_pct": table,
         "design_test": {"seed": DESIGN_TEST_SEED, "duration_s": DESIGN_TEST_S,
                         "nrmse_pct": dyn_test},
         "roms": rom_info,
         "design_s": DESIGN_S, "train_seed": TRAIN_SEED, "selection": selection},
        indent=1) + "\n")
    names = list(next(iter(table.values())))
    lines = ["| scenario | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
    for sc, row in table.items():
        lines.append(f"| {sc} | " + " | ".join(f"{row[n][0]:.2f} / {row[n][1]:.2f}"
                                               for n in names) + " |")
    dyn_lines = ["| ROM | NRMSE [%] |", "|---|---|"]
    dyn_lines += [f"| {n} | {v[0]:.2f} / {v[1]:.2f} |" for n, v in dyn_test.items()]
    settings = "; ".join(f"{f}: " + ", ".join(f"{k}={v}" for k, v in p.items())
                         for f, p in selection["selected"].items())
    (RESULTS / "narx_accuracy.md").write_text(
        "Brake-torque NRMSE [%] against the coupled FOM run, front / rear (free run in the "
        "coupled model; black-box columns open loop on the FOM run's inputs; perfect-static: "
        "exact settled map at the FOM run's inputs). Every row is a test: the NARX settings "
        f"were selected on held-out validation sequences (bench/narx_selection.py): {settings}."
        "\n\n" + "\n".join(lines) + "\n\n"
        f"Free run on the brake FOM alone, dynamic-design test sequence ({DESIGN_TEST_S:g} s, "
        f"seed {DESIGN_TEST_SEED}, the one `hil rom build` reports), front / rear:\n\n"
        + "\n".join(dyn_lines) + "\n")
    print("\n".join([*lines, "", *dyn_lines]))


if __name__ == "__main__":
    raise SystemExit(main())
