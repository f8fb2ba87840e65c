"""Table 3 like for like: the black-box brake ROMs against fits without the floor or the dead zone
and against the grey-box variant that reads the FOM's cut-off.

For PCE and FFNN (both brakes, the default 200-point design, seed 0) four fits through the one
static builder (``models.rom.builder.fit_static_rom``) that differ only in how the released brake
is handled:

* ``plain``: fitted through the kink (no floor, no dead zone; the source's setting);
* ``floor``: the output floor learned from the design (its minimum, 0 N m, attained by many
  samples), no dead zone;
* ``black-box``: floor and input dead zone both learned from the design (the default build:
  the largest force region whose design torques are all exactly 0, edge at the midpoint of the
  sampling interval);
* ``grey-box fom-cutoff``: the learned floor and the FOM's own static cut-off force read from
  its parameters (1.56 N front / 1.90 N rear): knowledge a black box does not have, kept for
  comparison and labelled so.

Each pair (front, rear) runs the nominal 45 s hybrid simulation; the NRMSE [%] of tau_fw, tau_rw,
v, w_fw, w_rw against the efficient FOM run is reported over the whole run and over the braking
window (F_br > 0), with the learned cut-off, the ROM excursion counters and max |tau| of each
ROM at F = 0, omega in [0, 1] rad/s (the released-brake corner) and at F = 1 N over the design
speed range. ``--quick`` simulates 10 s.

    python bench/bench_dead_zone.py [--quick]
"""

from __future__ import annotations

from typing import Any

import numpy as np

from models.scenario import SCENARIO_DURATION_S

import _timing as T  # noqa: N812

#: variant -> (dead zone of hil.offline.roms.DEAD_ZONES, output floor)
VARIANTS: dict[str, tuple[str, Any]] = {
    "plain": ("none", None),
    "floor": ("none", "learned"),
    "black-box": ("learned", "learned"),
    "grey-box fom-cutoff": ("fom-cutoff (grey-box)", "learned"),
}
SIGNALS = ("tau_fw", "tau_rw", "v", "w_fw", "w_rw")
DURATION_S = {"full": SCENARIO_DURATION_S, "quick": 10.0}


def _corner(packed: np.ndarray, w_hi: float) -> dict[str, float]:
    from models.rom.evaluator import Evaluator

    ev = Evaluator(packed)
    w = np.linspace(0.0, 1.0, 201)
    w_all = np.linspace(0.0, w_hi, 601)
    return {"f0_w_le_1_nm": float(np.abs(ev.predict(np.column_stack([0 * w, w]))).max()),
            "f1_any_w_nm": float(np.abs(ev.predict(np.column_stack([0 * w_all + 1.0,
                                                                    w_all]))).max())}


def _fit_variants(method: str) -> dict[str, dict[str, Any]]:
    from hil.offline.roms import fit_design, fom_cutoff_force
    from models.rom.design import build_design
    from models.rom.layout import designs_dir

    out: dict[str, dict[str, Any]] = {v: {} for v in VARIANTS}
    for brake in ("front", "rear"):
        design = build_design(brake, n=200, seed=0, cache_dir=designs_dir(T.ROMS_DIR),
                              progress=False)
        for name, (dead_zone, floor) in VARIANTS.items():
            fit = fit_design(method, design, 0, dead_zone=dead_zone, output_floor=floor)
            packed = fit.estimator.to_packed()
            out[name][brake] = {"packed": packed,
                                "test_nrmse_pct": fit.summary["test_nrmse_pct"],
                                "input_cutoff_n": fit.summary["input_cutoff"],
                                "output_floor_nm": fit.summary["output_floor"],
                                "fom_cutoff_n": fom_cutoff_force(brake),
                                **_corner(packed, float(design.bounds[1, 1]))}
    return out


def _nrmse(ref: dict[str, np.ndarray], got: dict[str, np.ndarray], window: np.ndarray
           ) -> dict[str, dict[str, float]]:
    from models.rom.metrics import nrmse_pct

    return {s: {"whole": nrmse_pct(ref[s], got[s]),
                "braking": nrmse_pct(ref[s][window], got[s][window])} for s in SIGNALS}


def main() -> int:
    args = T.parser(__doc__.splitlines()[0]).parse_args()
    meta = T.run_meta()
    import torch

    torch.set_num_threads(1)  # the fits are sequential; extra threads only contend on 2 cores
    from hil.offline.simulate import simulate
    from hil.offline.study import braking_window
    from models.parameters import PrototypeParameters

    duration = DURATION_S["quick" if args.quick else "full"]
    proto = PrototypeParameters.nominal()
    fom = simulate(proto, "fom", duration=duration, slots=T.scenario_slots("fom"), profile=False)
    window = braking_window(fom.signals["t"])
    results: dict[str, Any] = {"duration_s": duration, "variants": {}}
    for method in ("pce", "ffnn"):
        for name, fits in _fit_variants(method).items():
            slots = (("rom", fits["front"].pop("packed")), ("rom", fits["rear"].pop("packed")))
            run = simulate(proto, method, duration=duration, slots=slots, profile=False)
            results["variants"][f"{method} {name}"] = {
                "rom": fits, "counters": run.counters,
                "nrmse_pct": _nrmse(fom.signals, run.signals, window)}
            print(f"{method} {name}: done", flush=True)
    T.write_result(T.result_path("dead_zone", args.quick, args.out), meta, results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
