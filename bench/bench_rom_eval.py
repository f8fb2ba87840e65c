"""Single-sample cost of the brake ROM evaluators: numba evaluate_packed vs chaospy and torch eager.

On the real fitted artifacts (``hil.offline.roms.ensure_rom``, front and rear; a missing or stale
artifact is built once, ~2 min), for each ROM:

* ``numba_loop``: :func:`models.rom.evaluator.evaluate_packed` inside a compiled loop (what the
  host kernel pays per call), batch-averaged (``per_batch`` calls per timed batch);
* ``numba_py``: the same kernel called from Python, one sample per call (dispatch included);
* PCE ``chaospy``: the same fitted expansion rebuilt as a chaospy/numpoly polynomial
  (``generate_expansion(normed=True)`` with our orthonormal coefficients), called on one sample;
* FFNN ``torch_eager``: ``BayesianFFNN.to_torch()`` forward on one (1, 2) float64 tensor under
  ``torch.inference_mode()``, one thread;
* ``predict``: the estimator's numpy ``predict`` on one row (sklearn input validation included).

Single-call figures are timed one call at a time with ``perf_counter_ns``; the methods run in
interleaved rounds (rotating order) over the same random points of the design box, so they see
the same load. ``max_abs_diff_Nm`` is the largest difference to ``evaluate_packed`` on the points.

    python bench/bench_rom_eval.py [--quick]
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from models.rom.evaluator import evaluate_packed

import _timing as T  # noqa: N812

#: single-call sample counts (full, quick) per method; chaospy costs milliseconds per call
SAMPLES: dict[str, tuple[int, int]] = {
    "numba_py": (5000, 1000),
    "chaospy": (300, 60),
    "torch_eager": (5000, 1000),
    "predict": (2000, 400),
}
#: compiled loop: calls per batch, batches (full, quick)
LOOP = {"per_batch": 1000, "batches": (300, 100)}
#: interleaved rounds
ROUNDS = 5


@njit
def _loop(n, packed, pts):
    acc = 0.0
    for i in range(n):
        tau, _ = evaluate_packed(packed, pts[i, 0], pts[i, 1])
        acc += tau
    return acc


def _chaospy_model(est: Any) -> Any:
    """The fitted PCE as a chaospy (numpoly) polynomial in physical inputs (force, omega)."""
    import chaospy

    dist = chaospy.J(*(chaospy.Uniform(float(lo), float(hi)) for lo, hi in est.bounds_))
    expansion = chaospy.generate_expansion(int(est.degree_), dist, normed=True)
    ours = {tuple(a): c for a, c in zip(est.multi_indices_.tolist(), est.coef_, strict=True)}
    coeffs = []
    for term in expansion:
        exps = np.asarray(term.exponents)
        lead = tuple(int(v) for v in exps[np.argmax(exps.sum(axis=1))])
        coeffs.append(ours.get(lead, 0.0))
    model = (expansion * np.asarray(coeffs)).sum()
    floor = getattr(est, "output_floor", None)
    return model, (None if floor is None else float(floor))


def _methods(method: str, artifact: Any) -> dict[str, Any]:
    """name -> (callable(F, w) -> float) of the single-call variants for one ROM."""
    est = artifact.estimator
    packed = artifact.packed
    fns: dict[str, Any] = {"numba_py": lambda f, w: evaluate_packed(packed, f, w)[0]}
    if method == "pce":
        model, floor = _chaospy_model(est)
        if floor is None:
            fns["chaospy"] = lambda f, w: float(model(f, w))
        else:
            fns["chaospy"] = lambda f, w: max(floor, float(model(f, w)))
    else:
        import torch

        torch.set_num_threads(1)
        net = est.to_torch()

        def torch_eager(f: float, w: float, net=net, torch=torch) -> float:
            with torch.inference_mode():
                return float(net(torch.tensor([[f, w]], dtype=torch.float64))[0, 0])

        fns["torch_eager"] = torch_eager
    fns["predict"] = lambda f, w: float(est.predict(np.array([[f, w]]))[0])
    return fns


def bench_rom(brake: str, method: str, artifact: Any, quick: bool, seed: int) -> dict[str, Any]:
    packed = artifact.packed
    lo, hi = packed[3:7:2], packed[4:7:2]
    rng = np.random.default_rng(seed)
    per_batch = LOOP["per_batch"]
    n_batches = LOOP["batches"][1 if quick else 0]
    pts_loop = rng.uniform(lo, hi, size=(per_batch, 2))
    load = T.loadavg()
    loop_us = T.time_batches(lambda: _loop(per_batch, packed, pts_loop), n_batches, per_batch)
    out: dict[str, Any] = {
        "size": int(packed[7]), "packed_len": int(packed.size),
        "numba_loop": T.figure(loop_us, load, kind="batch-averaged", per_batch=per_batch,
                               batches=n_batches)}
    fns = _methods(method, artifact)
    names = list(fns)
    counts = {m: SAMPLES[m][1 if quick else 0] for m in names}
    pts = rng.uniform(lo, hi, size=(max(counts.values()), 2))
    ref = np.array([evaluate_packed(packed, float(f), float(w))[0] for f, w in pts])
    samples: dict[str, list[np.ndarray]] = {m: [] for m in names}
    loads: list[float] = []
    for r in range(ROUNDS):
        loads.append(T.loadavg()[0])
        for m in names[r % len(names):] + names[:r % len(names)]:
            n_round = counts[m] // ROUNDS
            chunk = pts[r * n_round:(r + 1) * n_round]
            samples[m].append(T.time_calls(fns[m], [(float(f), float(w)) for f, w in chunk]))
    for m in names:
        check = pts[:min(200, counts[m])]
        got = np.array([fns[m](float(f), float(w)) for f, w in check])
        fig = T.figure(np.concatenate(samples[m]), [max(loads), *T.loadavg()[1:]],
                       kind="single call")
        fig["max_abs_diff_Nm"] = float(np.max(np.abs(got - ref[:check.shape[0]])))
        out[m] = fig
    med = out["numba_loop"]["us"]["p50"]
    line = " ".join(f"{m} {out[m]['us']['p50']:.3f}" for m in names)
    print(f"  {brake:<5} {method:<4} numba_loop {med:.4f} {line}  [us, medians]")
    return out


def main() -> int:
    args = T.parser(__doc__.splitlines()[0]).parse_args()
    meta = T.run_meta()
    from hil.offline.roms import ensure_rom

    results: dict[str, Any] = {"quick": args.quick, "roms": {}}
    for i, brake in enumerate(("front", "rear")):
        for j, method in enumerate(("pce", "ffnn")):
            artifact = ensure_rom(brake, method, T.ROMS_DIR, progress=False)
            results["roms"][f"{brake}-{method}"] = bench_rom(brake, method, artifact,
                                                             args.quick, seed=10 * i + j)
    T.write_result(T.result_path("rom_eval", args.quick, args.out), meta, results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
