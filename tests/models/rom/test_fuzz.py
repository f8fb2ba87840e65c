"""Fuzz of the ROM artifacts: thousands of seeded mutations of real artifacts, checksums
recomputed. The promise: every mutant is refused with a message or evaluates correctly (the
kernel agrees with the estimator, inside the output limits); never a signal, a hang or a
traceback. The mutants are evaluated in a child process, so a crash fails the test instead of
killing pytest."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from models.rom.archive import array_sha256
from models.rom.builder import fit_static_rom
from models.rom.dynamic_design import build_dynamic_design
from models.rom.narx import NarxFFNN, NarxPCE
from models.rom.store import save_rom
from tests.models.rom._smooth import BOUNDS, smooth

torch.set_num_threads(1)

#: mutants per artifact kind (4 brake kinds, 2 black-box kinds)
CASES_PER_KIND = 400
BLACKBOX_CASES_PER_KIND = 300
SEED = 20261218
ROOT = Path(__file__).resolve().parents[3]
#: the whole worker run; a case that hangs holds it up to here (a few seconds of work per 100
#: cases on an idle machine)
WORKER_TIMEOUT_S = 600
NASTY = [0.0, -0.0, 1.0, -1.0, 0.5, 2.0, 7.0, 41.0, 257.0, 1e7, -1e7, 2e9, 5e6, 1e300, -1e300,
         np.nan, np.inf, -np.inf, 2.0**63, -(2.0**53) + 1]
JSON_NASTY = [None, -1, 0, 1e308, "x" * 300, [], {}, [1, 2], {"a": 1}, True, "pce", "narx-pce",
              "rear"]


@pytest.fixture(scope="module")
def originals(tmp_path_factory) -> dict[str, Path]:
    out = tmp_path_factory.mktemp("fuzz-originals")
    X = np.random.default_rng(1).uniform(BOUNDS[:, 0], BOUNDS[:, 1], size=(120, 2))
    y = np.maximum(0.0, smooth(X) - 2.0)  # a dead zone and a floor to learn
    small = {"pce": {}, "ffnn": {"hidden_range": (3, 4), "n_init": 1, "max_epochs": 30}}
    paths = {}
    for method, params in small.items():
        fit = fit_static_rom(X, y, method=method, bounds=BOUNDS, estimator_params=params)
        paths[method] = save_rom(out / f"front-{method}.rom.npz", fit.estimator, brake="front",
                                 design_hash="fuzz", metrics={})
    design = build_dynamic_design("front", 1.0, 3)
    Xd = np.column_stack([design.force, design.omega])
    for method, est in (("narx-pce", NarxPCE(BOUNDS, degree=2, stride=4)),
                        ("narx-ffnn", NarxFFNN(BOUNDS, hidden=4, max_iter=20, stride=4))):
        est.fit(Xd, design.torque, clamp=design.clamp)
        paths[method] = save_rom(out / f"front-{method}.rom.npz", est, brake="front",
                                 design_hash="fuzz", metrics={})
    return paths


def _arrays(path: Path) -> tuple[dict[str, np.ndarray], dict]:
    with np.load(path, allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    return arrays, json.loads(arrays.pop("__metadata__").tobytes())


def _mutate_array(arr: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    roll = rng.random()
    if roll < 0.08:
        return arr.astype(rng.choice([np.complex128, np.float32, np.int64, np.bool_]))
    if roll < 0.12 and arr.size > 1:
        return arr.ravel()[: int(rng.integers(0, arr.size))]
    out = np.array(arr, dtype=np.float64 if arr.dtype.kind == "f" else arr.dtype, copy=True)
    if out.size == 0:
        return out
    flat = out.reshape(-1)
    for _ in range(int(rng.integers(1, 4))):
        at = int(rng.integers(0, flat.size)) if rng.random() < 0.7 else int(rng.integers(0, 17))
        at = min(at, flat.size - 1)
        value = rng.choice(NASTY) if rng.random() < 0.6 else flat[at] * rng.choice(
            [100.0, -1.0, 1.5, 0.0]) + rng.choice([0.0, 1.0, -1.0])
        if out.dtype.kind in "iub":
            value = np.nan_to_num(value, nan=0, posinf=2**31, neginf=-(2**31))
            value = int(np.clip(value, -(2**62), 2**62))
        flat[at] = value
    return out


def _mutate_meta(meta: dict, rng: np.random.Generator) -> None:
    roll = rng.random()
    if roll < 0.25:
        meta["state_keys"] = [*meta["state_keys"], str(rng.choice(["__class__", "__dict__",
                                                                     "x", "coef_", "_p_"]))]
    elif roll < 0.5:
        key = str(rng.choice(sorted(meta["params"]))) if meta["params"] else "degree"
        meta["params"][key] = JSON_NASTY[int(rng.integers(0, len(JSON_NASTY)))]
    elif roll < 0.75:
        key = str(rng.choice(["method", "brake", "state_keys", "params", "identity",
                              "checksums", "design_hash"]))
        meta[key] = JSON_NASTY[int(rng.integers(0, len(JSON_NASTY)))]
    else:
        meta.pop(str(rng.choice(sorted(meta))), None)


def _write_mutant(src: Path, dst: Path, rng: np.random.Generator) -> None:
    arrays, meta = _arrays(src)
    roll = rng.random()
    if roll < 0.55:
        arrays["packed"] = _mutate_array(arrays["packed"], rng)
    elif roll < 0.85:
        key = str(rng.choice(sorted(k for k in arrays if k.startswith("state/"))))
        arrays[key] = _mutate_array(arrays[key], rng)
    if roll >= 0.85 or rng.random() < 0.1:
        _mutate_meta(meta, rng)
    if isinstance(meta.get("checksums"), dict):  # recomputed: the file looks untouched
        meta["checksums"] = {k: array_sha256(v) for k, v in arrays.items()}
    blob = json.dumps(meta, allow_nan=True).encode()
    arrays["__metadata__"] = np.frombuffer(blob, dtype=np.uint8)
    with open(dst, "wb") as fh:
        np.savez(fh, **arrays)
    if rng.random() < 0.03:  # and a few broken at the byte level
        raw = bytearray(dst.read_bytes())
        raw[int(rng.integers(0, len(raw)))] ^= 0xFF
        dst.write_bytes(bytes(raw[: int(rng.integers(len(raw) // 2, len(raw) + 1))]))


#: worker processes sharing the cases (one per core of the machines the suite runs on)
WORKERS = 2


def _run_worker(lines: list[str]) -> tuple[dict[int, str], int | None, int]:
    """Outcomes per case index, the case a crash or hang stopped at (None), the return code
    (the first nonzero one); the cases dealt round-robin to :data:`WORKERS` child processes."""
    procs = [subprocess.Popen([sys.executable, "-m", "tests.models.rom._fuzz_worker"],
                              stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              stderr=subprocess.DEVNULL, text=True, cwd=ROOT)
             for _ in range(WORKERS)]
    outputs: list[str] = [""] * WORKERS
    threads = [threading.Thread(target=_communicate, args=(proc, lines[w::WORKERS], outputs, w))
               for w, proc in enumerate(procs)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    outcomes: dict[int, str] = {}
    stopped: int | None = None
    for w, out in enumerate(outputs):
        started = None
        for line in out.splitlines():
            rec = json.loads(line)
            if "start" in rec:
                started = rec["start"] * WORKERS + w
            else:
                outcomes[rec["i"] * WORKERS + w] = rec["outcome"]
                started = None
        stopped = started if stopped is None else stopped
    codes = [proc.returncode for proc in procs]
    return outcomes, stopped, next((c for c in codes if c != 0), 0)


def _communicate(proc: subprocess.Popen, lines: list[str], outputs: list[str], w: int) -> None:
    with proc:
        try:
            outputs[w], _ = proc.communicate("\n".join(lines) + "\n", timeout=WORKER_TIMEOUT_S)
        except subprocess.TimeoutExpired:  # a hang: the case it started last is the culprit
            proc.kill()
            outputs[w], _ = proc.communicate()


def _assert_promises_kept(lines: list[str], outcomes: dict[int, str], stopped: int | None,
                          rc: int, worker_s: float) -> None:
    assert stopped is None and rc == 0, (
        f"worker died (rc {rc}) on case {stopped}: {lines[stopped] if stopped is not None else ''}")
    assert len(outcomes) == len(lines)
    broken = {lines[i]: o for i, o in outcomes.items() if o not in ("refused", "ok")}
    assert not broken, f"{len(broken)} broken promises, e.g. {next(iter(broken.items()))}"
    counts = {o: list(outcomes.values()).count(o) for o in ("refused", "ok")}
    assert counts["refused"] > 0 and counts["ok"] > 0  # both paths exercised
    print(f"fuzz: {len(outcomes)} cases, {counts['refused']} refused, {counts['ok']} evaluated, "
          f"0 crashes ({worker_s:.1f} s in the worker)")


@pytest.mark.slow  # ~20 s; test_store and test_evaluator refuse hand-made bad artifacts
@pytest.mark.timeout(900)
def test_mutated_artifacts_are_refused_or_evaluated_correctly(originals, tmp_path) -> None:
    rng = np.random.default_rng(SEED)
    lines = []
    for method, src in originals.items():
        for i in range(CASES_PER_KIND):
            dst = tmp_path / f"{method}-{i}.rom.npz"
            with np.errstate(all="ignore"):  # nasty values overflow on purpose
                _write_mutant(src, dst, rng)
            lines.append(f"{dst} {int(method == 'pce' and i % 10 == 0)}")
    t0 = time.perf_counter()
    outcomes, stopped, rc = _run_worker(lines)
    assert len(lines) == 4 * CASES_PER_KIND
    _assert_promises_kept(lines, outcomes, stopped, rc, time.perf_counter() - t0)


@pytest.fixture(scope="module")
def blackbox_originals(tmp_path_factory) -> dict[str, Path]:
    """A dynamic black-box ROM of each kind, saved as `hil rom build --fmu/--python` saves it."""
    from hil.substructures.artifact import save_blackbox_rom
    from models.rom.blackbox_narx import BlackBoxNarxFFNN, BlackBoxNarxPCE

    out = tmp_path_factory.mktemp("fuzz-blackbox")
    rng = np.random.default_rng(2)
    U = np.column_stack([np.repeat(rng.uniform(0, 6, 40), 30),
                         np.repeat(rng.uniform(0, 1, 40), 30)])
    y = np.maximum(0.0, U[:, 0] - 1.0) * (1.0 + U[:, 1])  # a floor to learn
    box = ((0.0, 6.0), (0.0, 1.0))
    inputs = [{"name": "u", "lo": 0.0, "hi": 6.0}, {"name": "v", "lo": 0.0, "hi": 1.0}]
    paths = {}
    for method, est in (("narx-pce", BlackBoxNarxPCE(box, degree=2)),
                        ("narx-ffnn", BlackBoxNarxFFNN(box, hidden=3, max_iter=20))):
        est.fit(U, y)
        paths[method] = save_blackbox_rom(
            out / f"lag-y-{method}.rom.npz", est, method=method,
            source={"kind": "python", "callable": "m:f"}, inputs=inputs, output={"name": "y"},
            dead_zone={}, design={}, metrics={}, packed=est.to_packed())
    return paths


@pytest.mark.slow  # ~8 s of mutated black-box artifacts
@pytest.mark.timeout(600)
def test_mutated_blackbox_artifacts_are_refused_or_run(blackbox_originals, tmp_path) -> None:
    """Neither the compiled step nor its C port checks an index: every mutant passing the
    validation must run to a finite output above its floor, without a signal."""
    rng = np.random.default_rng(SEED + 1)
    lines = []
    for method, src in blackbox_originals.items():
        for i in range(BLACKBOX_CASES_PER_KIND):
            dst = tmp_path / f"{method}-{i}.rom.npz"
            with np.errstate(all="ignore"):
                _write_mutant(src, dst, rng)
            lines.append(f"{dst} bb{int(i % 10 == 0)}")
    t0 = time.perf_counter()
    outcomes, stopped, rc = _run_worker(lines)
    _assert_promises_kept(lines, outcomes, stopped, rc, time.perf_counter() - t0)
