"""Paired real-time runs with and without a third node's random frames on the bus.

Each pair: one ``hil-host --spawn-vps`` run of ``--duration`` seconds on a private bus, clean, and
one with a noise node sending random payloads at ``--noise-hz`` on every host and bench frame ID
(or unknown IDs, or wrong lengths: ``--kind``), in alternating order so a change of machine load
hits both. Prints and writes (``bench/results/noise.json``) the deadline misses, whether each run
completed, and what the host counted. Run on a quiet machine: ``python bench/bench_noise.py
--pairs 3`` (each pair is two runs of 20 s).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

import _timing as T  # noqa: N812  (the bench scripts' run metadata)

ROOT = T.ROOT
RESULTS = T.RESULTS_DIR


def _noise(spec: str, kind: str, rate_hz: float, seed: int, stop: threading.Event) -> int:
    """Send random frames until ``stop``; returns how many were sent."""
    import can

    from hil.link.bus import open_bus
    from hil.link.contract import load_contract

    ids = sorted(load_contract().by_id)
    if kind == "unknown":
        ids = [0x300 + i for i in range(len(ids))]
    rng = np.random.default_rng(seed)
    period = 1.0 / (rate_hz * len(ids))
    sent = 0
    with open_bus(spec) as bus:
        due = time.perf_counter()
        while not stop.is_set():
            length = 3 if kind == "length" else 8
            data = rng.integers(0, 256, size=length, dtype=np.uint8).tobytes()
            bus.send(can.Message(arbitration_id=ids[sent % len(ids)], data=data,
                                 is_extended_id=False))
            sent += 1
            due += period
            time.sleep(max(0.0, due - time.perf_counter()))
    return sent


def _run(duration: float, noise: str | None, rate_hz: float, seed: int,
         key: Path | None = None) -> dict:
    from hil.link.bus import private_spec

    spec = str(private_spec())
    cmd = [sys.executable, "-m", "hil.commands.host", "--spawn-vps", "--bus", spec,
           "--duration", str(duration), "--pacing", "realtime", "--json"]
    if key is not None:  # both nodes authenticate every frame (the spawned bench gets the key)
        cmd += ["--auth", str(key)]
    stop = threading.Event()
    counted: list[int] = []
    sender = None
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    if noise is not None:
        sender = threading.Thread(target=lambda: counted.append(
            _noise(spec, noise, rate_hz, seed, stop)), name="noise", daemon=True)
        sender.start()
    out, err = proc.communicate(timeout=duration + 120)
    stop.set()
    if sender is not None:
        sender.join()
    lines = [line for line in out.splitlines() if line.startswith("{")]
    summary = json.loads(lines[-1]) if lines else {"complete": False, "reason": err[-500:]}
    return {"noise": noise, "noise_frames": counted[0] if counted else 0, "rc": proc.returncode,
            "complete": summary.get("complete"), "reason": summary.get("reason", ""),
            "deadline_misses": summary.get("deadline_misses"),
            "frames_rejected": summary.get("frames_rejected"),
            "checks": summary.get("checks"), "bus": summary.get("bus")}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--pairs", type=int, default=1, help="clean/noisy pairs")
    p.add_argument("--duration", type=float, default=20.0, help="seconds per run")
    p.add_argument("--noise-hz", type=float, default=100.0, help="noise frames/s per frame ID")
    p.add_argument("--kind", choices=("random", "unknown", "length"), default="random",
                   help="random payloads on the contract's IDs, on unknown IDs, or 3-byte frames")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--auth", action="store_true",
                   help="authenticated mode on both nodes (a fresh random key for the sitting)")
    args = p.parse_args()
    meta = T.run_meta()
    with tempfile.TemporaryDirectory() as tmp:
        key = _key_file(Path(tmp)) if args.auth else None
        runs = _pairs(args, key)
    clean = [r["deadline_misses"] for r in runs if r["noise"] is None]
    noisy = [r["deadline_misses"] for r in runs if r["noise"] is not None]
    result = {"duration_s": args.duration, "noise_hz_per_id": args.noise_hz, "kind": args.kind,
              "auth": bool(args.auth), "runs": runs, "misses_clean": clean,
              "misses_noise": noisy, "meta": T.finish_meta(meta)}
    RESULTS.mkdir(parents=True, exist_ok=True)
    name = "noise.auth.json" if args.auth else "noise.json"
    (RESULTS / name).write_text(json.dumps(result, indent=1) + "\n")
    print(f"misses clean {clean} noise {noisy} (load average {os.getloadavg()[0]:.2f})")
    return 0


def _key_file(folder: Path) -> Path:
    key = folder / "bench.key"
    key.write_bytes(os.urandom(32))
    key.chmod(0o600)
    return key


def _pairs(args: argparse.Namespace, key: Path | None) -> list[dict]:
    runs = []
    for i in range(args.pairs):
        order = (None, args.kind) if i % 2 == 0 else (args.kind, None)
        for noise in order:
            r = _run(args.duration, noise, args.noise_hz, args.seed + i, key)
            runs.append(r)
            print(f"pair {i + 1} {'noise ' + noise if noise else 'clean':<13} complete "
                  f"{r['complete']} misses {r['deadline_misses']} rejected "
                  f"{r['frames_rejected']} noise sent {r['noise_frames']} {r['reason']}",
                  flush=True)
    return runs


if __name__ == "__main__":
    raise SystemExit(main())
