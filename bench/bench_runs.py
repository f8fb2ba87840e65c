"""Offline 45 s nominal run per brake configuration: compute_s, speedups, cost per substructure.

``hil.offline.simulate.simulate(nominal, brakes, duration=45, slots=...)`` for fom (the efficient
FOM), fom-reference (the 1 us all-RK4 FOM), pce, ffnn and mixed, all in ONE bench run: each
configuration is repeated ``REPEATS`` times, interleaved round by round (then rotated), and the
median ``compute_s`` is reported (the loop time of ``HybridModel.run``; model construction and
numba warm-up are outside it), with ``substructure_us`` (mean us per exchange of engine, body,
brakes, ecvt; a replay after the run, outside compute_s). The ROM slots are loaded once before
timing. Every speedup is against the efficient FOM (``speedup_vs_fom``); the reference FOM is the
second, labelled column (``speedup_vs_fom_reference``); per round (same load) as min / median.
Target: the efficient FOM at least 4x cheaper than the reference; the ROM gains are
reported as they come out. ``--quick`` simulates 10 s instead of 45 s.

    python bench/bench_runs.py [--quick]
"""

from __future__ import annotations

from typing import Any

import numpy as np

from models.scenario import SCENARIO_DURATION_S

import _timing as T  # noqa: N812

CONFIGS = ("fom", "fom-reference", "pce", "ffnn", "mixed")
REPEATS = 3
DURATION_S = {"full": SCENARIO_DURATION_S, "quick": 10.0}
#: the efficient FOM against the reference FOM
TARGET_SPEEDUP = 4.0


def main() -> int:
    args = T.parser(__doc__.splitlines()[0]).parse_args()
    meta = T.run_meta()
    from hil.offline.simulate import simulate
    from models.parameters import PrototypeParameters

    duration = DURATION_S["quick" if args.quick else "full"]
    proto = PrototypeParameters.nominal()
    slots = {c: T.scenario_slots(c) for c in CONFIGS}
    simulate(proto, "mixed", duration=0.01, slots=slots["mixed"])  # warm every kernel once
    simulate(proto, "fom", duration=0.01, slots=slots["fom"])
    runs: dict[str, list[dict[str, Any]]] = {c: [] for c in CONFIGS}
    signals: dict[str, dict[str, np.ndarray]] = {}  # the last run of each configuration
    for r in range(REPEATS):
        order = list(CONFIGS[r % len(CONFIGS):] + CONFIGS[:r % len(CONFIGS)])
        for c in order:
            load = T.loadavg()
            res = simulate(proto, c, duration=duration, slots=slots[c])
            signals[c] = res.signals
            runs[c].append({"round": r, "compute_s": round(res.compute_s, 4),
                            "realtime_factor": round(res.realtime_factor, 5),
                            "complete": res.complete, "steps": res.steps,
                            "final_v_m_s": round(float(res.signals["v"][-1]), 4),
                            "counters": res.counters, "loadavg": load,
                            "substructure_us": {k: round(v, 3)
                                                for k, v in res.substructure_us.items()}})
            print(f"  round {r} {c:<6} compute {res.compute_s:8.3f} s  "
                  f"rtf {res.realtime_factor:.4f}  (load {load[0]})")
    results: dict[str, Any] = {"quick": args.quick, "duration_s": duration, "repeats": REPEATS,
                               "target_speedup": TARGET_SPEEDUP, "configs": {}}
    fom = np.array([x["compute_s"] for x in runs["fom"]])
    fom_ref = np.array([x["compute_s"] for x in runs["fom-reference"]])
    for c in CONFIGS:
        cs = np.array([x["compute_s"] for x in runs[c]])
        med = float(np.median(cs))
        entry: dict[str, Any] = {
            "compute_s_median": round(med, 4), "compute_s_min": round(float(cs.min()), 4),
            "compute_s_max": round(float(cs.max()), 4),
            "realtime_factor_median": round(med / duration, 5),
            "complete": all(x["complete"] for x in runs[c]),
            "loadavg_range": [min(x["loadavg"][0] for x in runs[c]),
                              max(x["loadavg"][0] for x in runs[c])],
            "runs": runs[c]}
        entry["substructure_us_median"] = {
            k: round(float(np.median([x["substructure_us"][k] for x in runs[c]])), 3)
            for k in runs[c][0]["substructure_us"]}
        for label, ref in (("fom", fom), ("fom_reference", fom_ref)):
            per_round = ref / cs  # same round = same machine load
            entry[f"speedup_vs_{label}"] = round(float(np.median(ref)) / med, 2)
            entry[f"speedup_vs_{label}_per_round_min"] = round(float(per_round.min()), 2)
            entry[f"speedup_vs_{label}_per_round_median"] = round(float(np.median(per_round)), 2)
        print(f"  {c:<13} speedup vs efficient FOM {entry['speedup_vs_fom']:6.2f}x, vs reference "
              f"FOM {entry['speedup_vs_fom_reference']:6.1f}x; brakes "
              f"{entry['substructure_us_median']['brakes']:.2f} us/exchange")
        results["configs"][c] = entry
    from models.rom.metrics import nrmse_pct

    # the efficient FOM's accuracy beside its speed: the same run against the 1 us reference
    results["fom_vs_reference_nrmse_pct"] = {
        name: float(nrmse_pct(signals["fom-reference"][name], signals["fom"][name]))
        for name in ("tau_fw", "tau_rw", "v", "w_fw", "w_rw", "w_en", "tau_vd")}
    results["efficient_fom_meets_target"] = bool(
        results["configs"]["fom"]["speedup_vs_fom_reference_per_round_min"] >= TARGET_SPEEDUP)
    T.write_result(T.result_path("runs", args.quick, args.out), meta, results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
