"""Table 3 like for like: the brake ROMs with and without the output floor and the input dead zone.

For PCE and FFNN (both brakes, the default 200-point design, seed 0) three fits of the recipe of
``hil.offline.roms`` that differ only in how the released brake is handled:

* ``plain``: fitted through the kink (no floor, no cut-off);
* ``floor``: ``output_floor = 0`` only (recipe 2: active samples, ``max(0, model)``);
* ``floor+cutoff``: the recipe (3): also the brake's static cut-off force as an exact input dead
  zone (``input_cutoff``: torque exactly 0 for F <= 1.56 N front / 1.90 N rear).

Each pair (front, rear) runs the nominal 45 s hybrid simulation; the NRMSE [%] of tau_fw, tau_rw,
v, w_fw, w_rw against the efficient FOM run is reported over the whole run and over the braking
window (F_br > 0), and max |tau| of each ROM at F = 0, omega in [0, 1] rad/s (the released-brake
corner) and at F = 1 N over the design speed range. ``--quick`` simulates 10 s.

    python bench/bench_dead_zone.py [--quick]
"""

from __future__ import annotations

from typing import Any

import numpy as np

from models.scenario import SCENARIO_DURATION_S

import _timing as T  # noqa: N812

VARIANTS = {"plain": {"output_floor": None, "dead_zone": False},
            "floor": {"output_floor": 0.0, "dead_zone": False},
            "floor+cutoff": {"output_floor": 0.0, "dead_zone": True}}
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
    from hil.offline.roms import TEST_FRACTION, VAL_FRACTION, _fit, _subset
    from models.rom.design import build_design, split_design
    from models.rom.metrics import nrmse_pct

    out: dict[str, dict[str, Any]] = {v: {} for v in VARIANTS}
    for brake in ("front", "rear"):
        design = build_design(brake, n=200, seed=0, cache_dir=T.ROMS_DIR / "designs",
                              progress=False)
        train, val, test = split_design(len(design.y), 0, VAL_FRACTION, TEST_FRACTION)
        fit_on = _subset(design, np.concatenate([train, val])) if method == "pce" else design
        for name, kw in VARIANTS.items():
            est, _ = _fit(method, fit_on, 0, TEST_FRACTION, **kw)
            packed = est.to_packed()
            out[name][brake] = {"packed": packed, "test_nrmse_pct": float(
                nrmse_pct(design.y[test], est.predict(design.X[test]))),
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
                "rom": fits, "nrmse_pct": _nrmse(fom.signals, run.signals, window)}
            print(f"{method} {name}: done", flush=True)
    T.write_result(T.result_path("dead_zone", args.quick, args.out), meta, results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
