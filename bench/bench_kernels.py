"""Cost of each substructure kernel per call, and of one host exchange (advance_host) per brake
kind.

Part 1, kernels (batch-averaged): each kernel runs ``per_batch`` times inside a compiled numba
loop, the batch is timed with ``perf_counter_ns``, per-call = batch time / ``per_batch``; the
distribution reported (median, p99, ...) is over batches of such averages, not over single calls.
States come from a scenario run (drive phase at 11 s, braking at 28 s), inputs vary slightly
from call to call so the compiler cannot hoist the work out of the loop.

Part 2, host exchange (single calls): ``HybridModel.advance_host`` over one 1 ms exchange, each
call timed individually, while the 45 s scenario is run against the offline eCVT (so the states
are the scenario's). The four brake configurations (fom, pce, ffnn, mixed) advance in lockstep,
interleaved call by call (rotating order), so they see the same machine load; compared against
the 1 ms budget.

    python bench/bench_kernels.py [--quick]
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from numba import njit

from models.body import body_dynamics
from models.brake import FRONT_BRAKE, REAR_BRAKE, brake_advance, brake_initial_state
from models.ecvt import ecvt_advance, ecvt_workspace
from models.engine import engine_dynamics
from models.hybrid import HybridModel
from models.integrate import rk4_workspace
from models.parameters import PrototypeParameters
from models.rom.evaluator import evaluate_packed
from models.scenario import brake_force

import _timing as T  # noqa: N812  (bench/ is on sys.path when run as a script)

#: batch sizes [calls per batch] and batch counts (full, quick) per kernel
KERNELS: dict[str, dict[str, int]] = {
    "engine_dynamics": {"per_batch": 1000, "batches": 300, "quick_batches": 100},
    "body_dynamics": {"per_batch": 1000, "batches": 300, "quick_batches": 100},
    "ecvt_advance_1ms": {"per_batch": 1000, "batches": 300, "quick_batches": 100},
    "brake_fom_front_0.1ms": {"per_batch": 100, "batches": 300, "quick_batches": 60},
    "brake_fom_rear_0.1ms": {"per_batch": 100, "batches": 300, "quick_batches": 60},
    "rom_pce_front": {"per_batch": 1000, "batches": 300, "quick_batches": 100},
    "rom_pce_rear": {"per_batch": 1000, "batches": 300, "quick_batches": 100},
    "rom_ffnn_front": {"per_batch": 1000, "batches": 300, "quick_batches": 100},
    "rom_ffnn_rear": {"per_batch": 1000, "batches": 300, "quick_batches": 100},
}
#: host exchange: brake configurations, exchange period [s], host step [s], scenario length [s]
HOST_CONFIGS = ("fom", "pce", "ffnn", "mixed")
EXCHANGE_PERIOD_S = 1e-3
HOST_STEP_S = 1e-4
HOST_DURATION_S = {"full": 45.0, "quick": 10.0}
BUDGET_US = 1000.0
#: scenario instants of the state snapshots [s]: drive (thr 0.5) and braking (F = 50 N)
T_DRIVE_S = 11.0
T_BRAKE_S = 28.0


# --------------------------------------------------------------------------- compiled loops
@njit
def _loop_engine(n, x, u, p, dx, w0):
    acc = 0.0
    for i in range(n):
        u[0] = w0 + 0.01 * (i & 63)
        engine_dynamics(0.0, x, u, p, dx)
        acc += dx[0]
    return acc


@njit
def _loop_body(n, x, u, p, dx, tau0):
    acc = 0.0
    for i in range(n):
        u[0] = tau0 + 1e-3 * (i & 63)
        body_dynamics(0.0, x, u, p, dx)
        acc += dx[7]
    return acc


@njit
def _loop_ecvt(n, x0, x, p, tau_en, w_vd, thr, dt, h, work):
    acc = 0.0
    m = x0.shape[0]
    for i in range(n):
        for j in range(m):  # same realistic start state for every call
            x[j] = x0[j]
        acc += ecvt_advance(x, p, tau_en + 1e-3 * (i & 63), w_vd, thr, 0.0, dt, h, work)
    return acc


@njit
def _loop_brake(n, x0, x, p, force, omega, dt, work):
    acc = 0.0
    m = x0.shape[0]
    for i in range(n):
        for j in range(m):
            x[j] = x0[j]
        acc += brake_advance(x, p, force, omega + 1e-3 * (i & 63), dt, work)
    return acc


@njit
def _loop_rom(n, packed, pts):
    acc = 0.0
    for i in range(n):
        tau, _ = evaluate_packed(packed, pts[i, 0], pts[i, 1])
        acc += tau
    return acc


# --------------------------------------------------------------------------- part 1
def _snapshots(slots: Any) -> dict[str, Any]:
    """Engine/body/eCVT states in the drive phase and wheel speeds in the braking phase."""
    m = HybridModel(PrototypeParameters.nominal(), slots[0], slots[1],
                    exchange_period=EXCHANGE_PERIOD_S, host_step=HOST_STEP_S)
    rec = m.run(T_DRIVE_S)
    drive = {"xe": m.xe.copy(), "xb": m.xb.copy(), "xc": m.ecvt.state.copy(),
             "pe": m.pe, "pb": m.pb, "pc": m.ecvt.p, "h": m.ecvt.step,
             "w_en": float(rec[-1, 3]), "tau_vd": float(rec[-1, 8]),
             "tau_en": float(rec[-2, 7]), "w_vd": float(rec[-2, 4]), "thr": float(rec[-2, 11])}
    m.run(T_BRAKE_S - T_DRIVE_S)
    out = m.host_outputs()
    return {"drive": drive, "brake": {"w_fw": out["w_fw"], "w_rw": out["w_rw"],
                                      "force": float(brake_force(T_BRAKE_S))}}


def _settled_brake_state(p: np.ndarray, force: float, omega: float) -> np.ndarray:
    """FOM brake state after 50 ms of braking at (force, omega) from the released state."""
    x = brake_initial_state(p)
    work = rk4_workspace(x.shape[0])
    for _ in range(500):
        brake_advance(x, p, force, omega, HOST_STEP_S, work)
    return x


def bench_kernels(quick: bool, roms: dict[tuple[str, str], np.ndarray]) -> dict[str, Any]:
    snap = _snapshots(T.scenario_slots("mixed"))
    d = snap["drive"]
    b = snap["brake"]
    rng = np.random.default_rng(0)
    jobs: dict[str, tuple[Any, dict[str, Any]]] = {}

    u_e = np.array([d["w_en"], d["thr"]])
    jobs["engine_dynamics"] = (
        lambda n: _loop_engine(n, d["xe"].copy(), u_e, d["pe"], np.zeros(1), d["w_en"]),
        {"what": "engine_dynamics(t, x, u, p, dx): one RHS evaluation",
         "inputs": {"w_en_rad_s": d["w_en"], "thr": d["thr"]}})
    tau_r = 0.0
    u_b = np.array([d["tau_vd"], tau_r, 0.0])
    jobs["body_dynamics"] = (
        lambda n: _loop_body(n, d["xb"].copy(), u_b, d["pb"], np.zeros(14), d["tau_vd"]),
        {"what": "body_dynamics(t, x, u, p, dx): one RHS evaluation (14 states)",
         "inputs": {"tau_vd_Nm": d["tau_vd"], "v_m_s": float(d["xb"][7])}})
    xc = d["xc"]
    wc = ecvt_workspace()
    jobs["ecvt_advance_1ms"] = (
        lambda n: _loop_ecvt(n, xc, xc.copy(), d["pc"], d["tau_en"], d["w_vd"], d["thr"],
                             EXCHANGE_PERIOD_S, d["h"], wc),
        {"what": "ecvt_advance over one 1 ms exchange (10 RK4 steps of 0.1 ms)",
         "inputs": {"tau_en_Nm": d["tau_en"], "w_vd_rad_s": d["w_vd"], "thr": d["thr"]}})
    for name, preset, omega in (("front", FRONT_BRAKE, b["w_fw"]), ("rear", REAR_BRAKE, b["w_rw"])):
        p = preset.as_array()
        x0 = _settled_brake_state(p, b["force"], omega)
        work = rk4_workspace(x0.shape[0])
        n_steps = round(HOST_STEP_S / preset.step)
        jobs[f"brake_fom_{name}_0.1ms"] = (
            lambda n, p=p, x0=x0, work=work, omega=omega: _loop_brake(
                n, x0, x0.copy(), p, b["force"], omega, HOST_STEP_S, work),
            {"what": f"brake_advance over one 0.1 ms host step ({n_steps} RK4 steps of "
                     f"{preset.step:g} s, {x0.shape[0]} states)",
             "inputs": {"force_N": b["force"], "omega_rad_s": omega}})
    for (brake, method), packed in roms.items():
        lo, hi = packed[3:7:2], packed[4:7:2]
        n_max = max(v["per_batch"] for v in KERNELS.values())
        pts = rng.uniform(lo, hi, size=(n_max, 2))
        jobs[f"rom_{method}_{brake}"] = (
            lambda n, packed=packed, pts=pts: _loop_rom(n, packed, pts),
            {"what": f"evaluate_packed ({method}, {brake}): one ROM call, random points in the "
                     f"design box", "size": int(packed[7]), "packed_len": int(packed.size)})

    results: dict[str, Any] = {}
    for name, spec in KERNELS.items():
        fn, info = jobs[name]
        per_batch = spec["per_batch"]
        n_batches = spec["quick_batches" if quick else "batches"]
        load = T.loadavg()
        per_call = T.time_batches(lambda fn=fn, per_batch=per_batch: fn(per_batch),
                                  n_batches, per_batch)
        results[name] = T.figure(per_call, load, **info, per_batch=per_batch,
                                 batches=n_batches, kind="batch-averaged")
        s = results[name]["us"]
        print(f"  {name:<24} median {s['p50']:9.4f} us  p99 {s['p99']:9.4f} us  (load {load[0]})")
    return results


# --------------------------------------------------------------------------- part 2
def bench_host(quick: bool) -> dict[str, Any]:
    duration = HOST_DURATION_S["quick" if quick else "full"]
    n = round(duration / EXCHANGE_PERIOD_S)
    proto = PrototypeParameters.nominal()
    models = {}
    for config in HOST_CONFIGS:
        slots = T.scenario_slots(config)
        models[config] = HybridModel(proto, slots[0], slots[1],
                                     exchange_period=EXCHANGE_PERIOD_S, host_step=HOST_STEP_S)
    names = list(models)
    fb = {c: models[c].ecvt.outputs() for c in names}
    adv = {c: np.empty(n) for c in names}
    cmd = {c: np.empty(n) for c in names}
    clock = time.perf_counter_ns
    load_start = T.loadavg()
    t_wall = time.perf_counter()
    with T.gc_paused():
        for k in range(n):
            r = k % len(names)
            for c in names[r:] + names[:r]:  # rotate the order: no config always goes first
                m = models[c]
                w_en, tau_vd = fb[c]
                t0 = clock()
                tau_en, w_vd, thr = m.host_command(w_en)
                t1 = clock()
                m.advance_host(w_en, tau_vd, k)
                t2 = clock()
                cmd[c][k] = (t1 - t0) / 1e3
                adv[c][k] = (t2 - t1) / 1e3
                fb[c] = m.ecvt.advance(tau_en, w_vd, thr, EXCHANGE_PERIOD_S)
    load_end = T.loadavg()
    results: dict[str, Any] = {
        "what": "HybridModel.advance_host over one 1 ms exchange, each call timed with "
                "perf_counter_ns, through the 45 s scenario against the offline eCVT; "
                "configs interleaved call by call",
        "duration_s": duration, "exchanges": n, "budget_us": BUDGET_US,
        "wall_s": round(time.perf_counter() - t_wall, 1),
        "loadavg_start": load_start, "loadavg_end": load_end, "configs": {}}
    for c in names:
        a = adv[c]
        fig = T.figure(a, load_end, brakes=c, kind="single call")
        fig["budget_fraction_p50"] = round(float(np.median(a)) / BUDGET_US, 4)
        fig["budget_fraction_p99"] = round(float(np.percentile(a, 99)) / BUDGET_US, 4)
        fig["over_budget"] = int(np.sum(a > BUDGET_US))
        fig["over_20pct_budget"] = int(np.sum(a > 0.2 * BUDGET_US))
        fig["t_of_max_s"] = round(float(np.argmax(a)) * EXCHANGE_PERIOD_S, 3)
        fig["host_command_us"] = T.dist(cmd[c])
        fig["counters"] = models[c].counter_dict()
        fig["final_v_m_s"] = round(models[c].host_outputs()["v"], 4)
        results["configs"][c] = fig
        s = fig["us"]
        print(f"  advance_host {c:<6} median {s['p50']:8.2f} us  p99 {s['p99']:8.2f} us  "
              f"max {s['max']:8.1f} us  over budget {fig['over_budget']}")
    return results


def main() -> int:
    args = T.parser(__doc__.splitlines()[0]).parse_args()
    meta = T.run_meta()
    from hil.offline.roms import ensure_rom

    roms = {}
    for method in ("pce", "ffnn"):
        for brake in ("front", "rear"):
            roms[(brake, method)] = ensure_rom(brake, method, T.ROMS_DIR, progress=False).packed
    print("kernels (batch-averaged per-call cost):")
    kernels = bench_kernels(args.quick, roms)
    print("host exchange (single calls):")
    host = bench_host(args.quick)
    T.write_result(T.result_path("kernels", args.quick, args.out), meta,
                   {"quick": args.quick, "kernels": kernels, "advance_host": host})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
