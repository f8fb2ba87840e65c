"""FMI figures: C evaluation cost of exported ROMs, FMU step cost per exchange, FMU-built vs native.

    python bench/bench_fmu.py [--quick] [--sections c_eval,fmu_step,kernel,agreement]

* ``c_eval``: the C evaluator of `hil rom export` (the FMU's own source, compiled with its
  flags), ns per call in a tight C loop over 1024 random box points (PCE, FFNN) and per NARX
  step, next to the numba evaluator's us per call (models.rom.evaluator).
* ``fmu_step``: one co-simulation step (set inputs, doStep, get outputs) through FMPy's API,
  through the adapter (hil.substructures.fmu) and through its raw library calls, for an exported
  ROM FMU and for the pythonfmu brake FOM; the per-exchange cost of two brakes at the host step
  (10 substeps per 1 ms exchange) and at one step per exchange.
* ``agreement``: the front-brake PCE built through the brake FMU (reference scheme, Table 1
  box, 200 points, seed 0) against the native one: design values, coefficients, and Table 3
  (tau_fw NRMSE [%] of the nominal coupled run against the FOM run, rear brake native PCE).
  ``--quick``: 10 s runs.

Writes ``bench/results/fmu.json`` (``results/bench-quick/fmu.json`` with ``--quick``).
Every section runs in a Python process of its own and writes its figures before that process
ends: a pythonfmu FMU loaded into a running Python (``fmu_step``'s FOM, ``agreement``'s design)
can crash it later or break the next build (docs/fmi.md, the known defect).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

import _timing as T  # noqa: N812

SECTIONS = ("c_eval", "fmu_step", "kernel", "agreement")
HARNESS = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "%(ident)s.c"
int main(int argc, char **argv) {
    long n = atol(argv[1]), i;
    double F[1024], W[1024], sink = 0.0;
    int clamped, r;
    struct timespec a, b, ca, cb;
    srand(1);
    for (r = 0; r < 1024; r++) {
        F[r] = PACKED[3] + (PACKED[4] - PACKED[3]) * rand() / (double)RAND_MAX;
        W[r] = PACKED[5] + (PACKED[6] - PACKED[5]) * rand() / (double)RAND_MAX;
    }
#if ROM_NARX
    static double state[N_STATE];
#endif
    clock_gettime(CLOCK_MONOTONIC, &a);
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ca);
    for (i = 0; i < n; i++) {
#if ROM_STATIC
        sink += rom_static(F[i & 1023], W[i & 1023], &clamped);
#else
        sink += rom_narx(state, F[i & 1023], W[i & 1023], &clamped);
#endif
    }
    clock_gettime(CLOCK_MONOTONIC, &b);
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &cb);
    printf("%%.6f %%.6f %%g\n", ((b.tv_sec - a.tv_sec) * 1e9 + (b.tv_nsec - a.tv_nsec)) / n,
           ((cb.tv_sec - ca.tv_sec) * 1e9 + (cb.tv_nsec - ca.tv_nsec)) / n, sink);
    return 0;
}
"""


def _artifacts() -> dict[str, Path]:
    from hil.offline.roms import ensure_rom

    return {m: ensure_rom("front", m, T.ROMS_DIR, progress=False).path
            for m in ("pce", "ffnn", "narx-pce")}


def _c_ns_per_call(fmu: Path, ident: str, n: int, work: Path) -> tuple[float, float]:
    """Median (wall, CPU) ns per call of the FMU's own C evaluator in a tight loop."""
    from hil.offline.rom_fmu import CFLAGS, c_compiler

    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(work)
    src = work / "sources"
    (src / "harness.c").write_text(HARNESS % {"ident": ident}, encoding="utf-8")
    exe = work / "harness"
    flags = [f for f in CFLAGS if f not in ("-shared", "-fPIC")]
    subprocess.run([c_compiler(), *flags, "-o", str(exe), str(src / "harness.c"), "-lm"],
                   check=True)
    runs = [subprocess.run([str(exe), str(n)], capture_output=True, text=True,
                           check=True).stdout.split() for _ in range(5)]
    return (float(np.median([float(r[0]) for r in runs])),
            float(np.median([float(r[1]) for r in runs])))


def c_eval(quick: bool) -> dict[str, Any]:
    from hil.offline.rom_fmu import export_rom_fmu
    from models.rom.evaluator import time_evaluator_us
    from models.rom.narx_evaluator import time_narx_us
    from models.rom.store import load_rom

    out: dict[str, Any] = {}
    n = 2_000_000 if quick else 20_000_000
    with tempfile.TemporaryDirectory() as tmp:
        for method, path in _artifacts().items():
            ident = f"front_{method.replace('-', '_')}"
            fmu = Path(tmp) / f"{ident}.fmu"
            export_rom_fmu(path, fmu)
            load = T.loadavg()
            ns, cpu_ns = _c_ns_per_call(fmu, ident, n if method != "narx-pce" else n // 10,
                                        Path(tmp) / ident)
            packed = load_rom(path).packed
            numba_us = time_narx_us(packed) if method.startswith("narx") else \
                time_evaluator_us(packed)
            out[method] = {"c_ns_per_call": round(ns, 2), "c_cpu_ns_per_call": round(cpu_ns, 2),
                           "numba_us_per_call": numba_us, "load": load}
            print(f"c_eval {method}: C {ns:.1f} ns/call ({cpu_ns:.1f} CPU), numba "
                  f"{numba_us * 1e3:.1f} ns/call", flush=True)
    return out


def _step_costs(fmu: Path, inputs: list[str], output: str, u: list[float], h: float,
                n: int) -> dict[str, float]:
    from hil.substructures.fmu import FmuSubstructure

    x = np.asarray(u)
    with FmuSubstructure(fmu, inputs, [output]) as sub:
        vr_in, vr_out = sub.value_references
        slave = sub.slave
        sub.step(0.0, h, x)
        raw = sub._raw
        assert raw is not None
        clock = time.thread_time  # CPU time of this thread: not inflated by other processes
        with T.gc_paused():
            t0 = clock()
            for k in range(n):
                slave.setReal(vr_in, u)
                slave.doStep(currentCommunicationPoint=k * h, communicationStepSize=h)
                slave.getReal(vr_out)
            t1 = clock()
            for k in range(n):
                sub.step(k * h, h, x)
            t2 = clock()
            for k in range(n):
                raw.step(k * h, h, x)
            t3 = clock()
    return {"fmpy_cpu_us": (t1 - t0) / n * 1e6, "adapter_cpu_us": (t2 - t1) / n * 1e6,
            "raw_cpu_us": (t3 - t2) / n * 1e6}


def fmu_step(quick: bool) -> dict[str, Any]:
    from hil.offline.model_fmus import export_model
    from hil.offline.rom_fmu import export_rom_fmu

    n = 5_000 if quick else 50_000
    out: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        arts = _artifacts()
        cases = {
            "rom-pce (C)": (export_rom_fmu(arts["pce"], Path(tmp) / "pce.fmu")["path"],
                            ["F_br_fw", "w_fw"], "tau_fw"),
            "rom-narx-pce (C)": (export_rom_fmu(arts["narx-pce"], Path(tmp) / "narx.fmu")["path"],
                                 ["F_br_fw", "w_fw"], "tau_fw"),
            "brake-front FOM (pythonfmu)": (str(export_model("brake-front",
                                                             Path(tmp) / "bf.fmu")),
                                            ["F_br", "w_fw"], "tau_fw"),
        }
        for name, (path, inputs, output) in cases.items():
            load = T.loadavg()
            cost = _step_costs(Path(path), inputs, output, [30.0, 20.0], 1e-4,
                               n if "FOM" not in name else n // 10)
            per_exchange = {"host_step_2_brakes_x10_cpu_us": 20 * cost["raw_cpu_us"],
                            "exchange_step_2_brakes_cpu_us": 2 * cost["raw_cpu_us"]}
            out[name] = {**{k: round(v, 3) for k, v in cost.items()},
                         **{k: round(v, 2) for k, v in per_exchange.items()}, "load": load}
            print(f"fmu_step {name}: {out[name]}", flush=True)
    return out


def kernel(quick: bool) -> dict[str, Any]:
    """Brake cost per exchange inside the host kernel (HybridModel.substructure_us, 20 brake
    steps per 1 ms exchange): exported ROM FMUs called by address, against the same ROMs as
    native packed slots and the native FOM; and whether the runs are bit-identical."""
    from hil.offline.rom_fmu import export_rom_fmu
    from hil.offline.roms import ensure_rom
    from hil.offline.simulate import simulate
    from models.parameters import PrototypeParameters

    duration = 5.0 if quick else 20.0
    proto = PrototypeParameters.nominal()
    out: dict[str, Any] = {"duration_s": duration}
    with tempfile.TemporaryDirectory() as tmp:
        arts = {b: ensure_rom(b, "pce", T.ROMS_DIR, progress=False) for b in ("front", "rear")}
        fmus = [export_rom_fmu(arts[b].path, Path(tmp) / f"{b}_pce.fmu")["path"]
                for b in ("front", "rear")]
        native = (("rom", arts["front"].packed), ("rom", arts["rear"].packed))
        runs = {"pce native": ("pce", native),
                "pce fmu": (f"fmu:{fmus[0]},{fmus[1]}", None),
                "fom native": ("fom", T.scenario_slots("fom"))}
        signals = {}
        for name, (brakes, slots) in runs.items():
            load = T.loadavg()
            run = simulate(proto, brakes, duration=duration, slots=slots, profile=True)
            signals[name] = run.signals
            out[name] = {"brakes_us_per_exchange": round(run.substructure_us["brakes"], 3),
                         "load": load}
            print(f"kernel {name}: {out[name]}", flush=True)
    out["fmu_equals_native_bit_for_bit"] = all(
        np.array_equal(signals["pce native"][k], signals["pce fmu"][k])
        for k in signals["pce native"])
    return out


def agreement(quick: bool) -> dict[str, Any]:
    from hil.offline.blackbox import dead_zone_from_data
    from hil.offline.blackbox_design import BlackBox, InputBox, static_design
    from hil.offline.model_fmus import export_model
    from hil.offline.roms import ensure_rom, fit_design, fom_cutoff_force
    from hil.offline.simulate import simulate
    from models.parameters import PrototypeParameters
    from models.rom.builder import fit_static_rom
    from models.rom.design import build_design
    from models.rom.metrics import nrmse_pct

    native = build_design("front", n=200, seed=0, cache_dir=T.ROMS_DIR / "designs",
                          progress=False)
    with tempfile.TemporaryDirectory() as tmp:
        fmu = export_model("brake-front", Path(tmp) / "brake_front.fmu")
        b = native.bounds
        box = InputBox(("F_br", "w_fw"), ((b[0, 0], b[0, 1]), (b[1, 0], b[1, 1])))
        t0 = time.perf_counter()
        design = static_design(BlackBox("fmu", str(fmu), {"efficient": 0.0}), box, ["tau_fw"],
                               n=200, seed=0, cache_dir=None, jobs=None, progress=False)
        design_s = time.perf_counter() - t0
    y, yn = design.Y[:, 0], native.y
    # both through the one static builder: the native build's recipe on the FMU's outputs
    est_native = fit_design("pce", native, 0).estimator
    est_fmu = fit_static_rom(design.X, y, method="pce", bounds=b, seed=0).estimator
    c_n = est_native.coef_
    dz = dead_zone_from_data(design.X, y)
    live = yn > 0
    result: dict[str, Any] = {
        "design_s": round(design_s, 1), "same_points": bool(np.array_equal(design.X, native.X)),
        "design_max_rel_diff": float(np.max(np.abs(y - yn)[live] / yn[live])),
        "design_zeros": [int(np.sum(y == 0)), int(np.sum(yn == 0))],
        "data_dead_zone_N": dz.cutoff, "fom_cutoff_N_grey_box_reference": fom_cutoff_force("front"),
        "same_basis": bool(np.array_equal(est_fmu.multi_indices_, est_native.multi_indices_)),
        "coef_max_rel_diff": float(np.max(np.abs(est_fmu.coef_ - c_n) / np.abs(c_n))),
        "coef_max_diff_rel_to_largest": float(np.max(np.abs(est_fmu.coef_ - c_n))
                                              / np.max(np.abs(c_n)))}
    print(f"agreement: {result}", flush=True)
    duration = 10.0 if quick else 45.0
    proto = PrototypeParameters.nominal()
    rear = ("rom", ensure_rom("rear", "pce", T.ROMS_DIR, progress=False).packed)
    fom = simulate(proto, "fom", duration=duration, slots=T.scenario_slots("fom"), profile=False)
    table3 = {}
    for name, est in (("native", est_native), ("fmu", est_fmu)):
        run = simulate(proto, "pce", duration=duration, slots=(("rom", est.to_packed()), rear),
                       profile=False)
        table3[name] = nrmse_pct(fom.signals["tau_fw"], run.signals["tau_fw"])
    result["table3_tau_fw_nrmse_pct"] = table3
    result["table3_diff_points"] = abs(table3["fmu"] - table3["native"])
    result["duration_s"] = duration
    print(f"table 3: {table3}", flush=True)
    return result


def _section_in_child(name: str, quick: bool, folder: Path) -> dict[str, Any]:
    """One section in a Python of its own: its figures, or the reason it gave none."""
    out = folder / f"{name}.json"
    cmd = [sys.executable, str(Path(__file__).resolve()), "--sections", name, "--out", str(out),
           *(["--quick"] if quick else [])]
    code = subprocess.call(cmd, cwd=T.ROOT)
    if out.exists():  # written before the process ended, whatever ended it
        return json.loads(out.read_text())["results"][name]
    return {"error": f"the section's process ended with {code} before writing its figures"}


def main() -> int:
    p = T.parser(__doc__.splitlines()[0])
    p.add_argument("--sections", default=",".join(SECTIONS),
                   help=f"comma-separated subset of {','.join(SECTIONS)}")
    args = p.parse_args()
    meta = T.run_meta()
    chosen = [s for s in args.sections.split(",") if s]
    unknown = sorted(set(chosen) - set(SECTIONS))
    if unknown:
        p.error(f"--sections: unknown {unknown}; expected some of {list(SECTIONS)}")
    if len(chosen) == 1:
        results = {chosen[0]: globals()[chosen[0]](args.quick)}
    else:  # each section in its own process: see the module's docstring
        with tempfile.TemporaryDirectory() as tmp:
            results = {name: _section_in_child(name, args.quick, Path(tmp)) for name in chosen}
    T.write_result(T.result_path("fmu", args.quick, args.out), meta, results)
    failed = [name for name, r in results.items() if "error" in r]
    for name in failed:
        print(f"bench_fmu: {name}: {results[name]['error']}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
