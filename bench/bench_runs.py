"""Offline 45 s nominal run per brake configuration: compute_s, speedup vs FOM, realtime factor.

``hil.offline.simulate.simulate(nominal, brakes, duration=45, slots=...)`` for fom, pce, ffnn and mixed,
all in ONE bench run: each configuration is repeated ``REPEATS`` times, interleaved round by
round (fom, pce, ffnn, mixed, then rotated), and the median ``compute_s`` is reported (the loop
time of ``HybridModel.run``; model construction and numba warm-up are outside it). The ROM slots
are loaded once before timing. Speedup = median FOM compute_s / median ROM compute_s; the
speedup is also given per round (same load), as min / median over rounds. Target: a ROM run is
>= 10x faster than the FOM run. ``--quick`` simulates 10 s instead of 45 s.

    python bench/bench_runs.py [--quick]
"""

from __future__ import annotations

from typing import Any

import numpy as np

import _timing as T  # noqa: N812

CONFIGS = ("fom", "pce", "ffnn", "mixed")
REPEATS = 3
DURATION_S = {"full": 45.0, "quick": 10.0}
TARGET_SPEEDUP = 10.0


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
    for r in range(REPEATS):
        order = list(CONFIGS[r % len(CONFIGS):] + CONFIGS[:r % len(CONFIGS)])
        for c in order:
            load = T.loadavg()
            res = simulate(proto, c, duration=duration, slots=slots[c])
            runs[c].append({"round": r, "compute_s": round(res.compute_s, 4),
                            "realtime_factor": round(res.realtime_factor, 5),
                            "complete": res.complete, "steps": res.steps,
                            "final_v_m_s": round(float(res.signals["v"][-1]), 4),
                            "counters": res.counters, "loadavg": load})
            print(f"  round {r} {c:<6} compute {res.compute_s:8.3f} s  "
                  f"rtf {res.realtime_factor:.4f}  (load {load[0]})")
    results: dict[str, Any] = {"quick": args.quick, "duration_s": duration, "repeats": REPEATS,
                               "target_speedup": TARGET_SPEEDUP, "configs": {}}
    fom = np.array([x["compute_s"] for x in runs["fom"]])
    fom_med = float(np.median(fom))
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
        if c != "fom":
            per_round = fom / cs  # same round = same machine load
            entry["speedup_vs_fom"] = round(fom_med / med, 2)
            entry["speedup_per_round_min"] = round(float(per_round.min()), 2)
            entry["speedup_per_round_median"] = round(float(np.median(per_round)), 2)
            entry["meets_target"] = bool(fom_med / med >= TARGET_SPEEDUP
                                         and per_round.min() >= TARGET_SPEEDUP)
            print(f"  {c:<6} speedup vs fom {fom_med / med:7.1f}x (per round min "
                  f"{per_round.min():.1f}x) -> target >= {TARGET_SPEEDUP:g}x: "
                  f"{'met' if entry['meets_target'] else 'NOT met'}")
        results["configs"][c] = entry
    T.write_result(T.result_path("runs", args.quick, args.out), meta, results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
