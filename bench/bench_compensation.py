"""Delay compensation table: NRMSE against the offline run for fixed feedback delays.

For each injected fixed delay d in {0, 1, 2, 5} ms (host side,
``HostConfig.feedback_delay_periods``: a feedback answering command j becomes usable at exchange
j + 1 + d) and each
``--compensate none|linear|quadratic``, one host run against a spawned bench on its own bus:

- ``lockstep``: ``--sync lockstep --pacing fast`` (deterministic: the same figures every run),
  FOM brakes, against ``hil simulate --brakes fom`` (the offline FOM run); the bench runs in a
  thread of this process on a python-can ``virtual`` bus (same frames, same codec; no process
  start-up per run);
- ``realtime``: ``--sync free --pacing realtime`` at 1 kHz, PCE brakes (the FOM does not fit
  the 1 ms period reliably on 2 shared cores), against the offline run with the same PCE brakes,
  so the figure is the exchange's own error, not the ROM's.

NRMSE = RMSE / (max - min of the reference) x 100 on the 1 ms grid, for v and tau_vd (and w_en).
Writes ``bench/results/compensation[.MODE].json`` and ``.md`` (the duration recorded inside).
``--quick``: 10 s scenario.

    python bench/bench_compensation.py [--quick] [--duration S]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from hil.host.loop import Host, HostConfig
from hil.link.bus import open_bus
from hil.link.errors import HilError
from hil.offline.roms import DEFAULT_ROMS_DIR, brake_slots
from hil.offline.simulate import simulate
from models.parameters import PrototypeParameters
from models.rom.metrics import nrmse_pct
from vps_emulator.node import EcvtNode
from vps_emulator.serve import StopFlag, serve

import _timing as T  # noqa: N812  (the bench scripts' run metadata)

DELAYS_MS = (0, 1, 2, 5)
COMPENSATIONS = ("none", "linear", "quadratic")
SIGNALS = ("v", "tau_vd", "w_en")
#: mode -> (brakes, sync, pacing)
MODES: dict[str, tuple[str, str, str]] = {"lockstep": ("fom", "lockstep", "fast"),
                                          "realtime": ("pce", "free", "realtime")}
RESULTS = ROOT / "bench" / "results"


@contextlib.contextmanager
def _bench(mode: str, channel: str) -> Iterator[None]:
    """Lockstep: the bench in a thread on ``virtual:channel``; real time: spawned by the host."""
    if mode != "lockstep":
        yield
        return
    stop = StopFlag()
    bus = open_bus(f"virtual:{channel}")
    node = EcvtNode(bus, mode="lockstep")
    thread = threading.Thread(target=serve, name=f"bench-{channel}", kwargs={
        "node": node, "pacing": "fast", "lockstep_timeout": 60.0, "exit_on_stop": False,
        "idle_timeout": 0.0, "stop": stop})
    thread.start()
    try:
        yield
    finally:
        stop.requested = True
        thread.join(timeout=10.0)
        bus.shutdown()


def one_run(mode: str, delay_ms: int, compensate: str, duration: float,
            reference: dict[str, Any]) -> dict[str, Any]:
    """One host run; its NRMSE per signal against ``reference`` and its delay figures."""
    brakes, sync, pacing = MODES[mode]
    channel = f"comp-{delay_ms}-{compensate}"
    config = HostConfig(bus=f"virtual:{channel}" if mode == "lockstep" else "auto",
                        brakes=brakes, duration=duration, sync=sync, pacing=pacing,
                        spawn_vps=mode != "lockstep", compensate=compensate,
                        feedback_delay_periods=delay_ms, feedback_timeout_ms=50.0 + delay_ms,
                        start_timeout=180.0)
    try:
        with _bench(mode, channel), \
                Host(config, brake_slots(brakes, DEFAULT_ROMS_DIR, progress=False)) as host:
            result = host.run()
    except HilError as err:  # a start-up failure is a result too (reported, not hidden)
        return {"mode": mode, "brakes": brakes, "delay_ms": delay_ms, "compensate": compensate,
                "complete": False, "reason": str(err),
                "nrmse_pct": dict.fromkeys(SIGNALS, math.nan),
                "feedback_age_p50": math.nan, "deadline_misses": -1, "frames_lost": -1}
    s = result.summary()
    n = min(len(reference["t"]), len(result.signals["t"]))
    return {"mode": mode, "brakes": brakes, "delay_ms": delay_ms, "compensate": compensate,
            "complete": result.complete, "reason": result.reason,
            "nrmse_pct": {name: nrmse_pct(reference[name][:n], result.signals[name][:n])
                          for name in SIGNALS},
            "feedback_age_p50": s["feedback_age_periods"]["p50"],
            "deadline_misses": s["deadline_misses"], "frames_lost": s["frames_lost"]}


def table(rows: list[dict[str, Any]]) -> str:
    lines = ["| mode | brakes | delay [ms] | compensate | NRMSE v [%] | NRMSE tau_vd [%] | "
             "NRMSE w_en [%] | age p50 | misses | complete |", "|" + "---|" * 10]
    for r in rows:
        e = r["nrmse_pct"]
        lines.append(f"| {r['mode']} | {r['brakes']} | {r['delay_ms']} | {r['compensate']} | "
                     f"{e['v']:.4f} | {e['tau_vd']:.4f} | {e['w_en']:.4f} | "
                     f"{r['feedback_age_p50']:g} | {r['deadline_misses']} | {r['complete']} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="10 s scenario instead of 45 s")
    p.add_argument("--duration", type=float, default=None, help="scenario length [s]")
    p.add_argument("--modes", default="lockstep,realtime")
    args = p.parse_args(argv)
    duration = args.duration or (10.0 if args.quick else 45.0)
    run_meta = T.run_meta()
    load = subprocess.run(["uptime"], capture_output=True, text=True, check=False).stdout.strip()
    rows = []
    for mode in args.modes.split(","):
        brakes = MODES[mode][0]
        reference = simulate(PrototypeParameters.nominal(), brakes, duration=duration,
                             roms_dir=DEFAULT_ROMS_DIR).signals
        for delay_ms in DELAYS_MS:
            for compensate in COMPENSATIONS:
                started = time.monotonic()
                rows.append(one_run(mode, delay_ms, compensate, duration, reference))
                print(f"{mode} d={delay_ms} ms {compensate}: {rows[-1]['nrmse_pct']} "
                      f"({time.monotonic() - started:.0f} s)", flush=True)
    # one file per mode, whatever the duration (recorded inside): the docs quote both modes
    suffix = "" if set(args.modes.split(",")) == set(MODES) else f".{args.modes}"
    RESULTS.mkdir(parents=True, exist_ok=True)
    meta = {"meta": T.finish_meta(run_meta), "duration_s": duration, "uptime": load,
            "command": run_meta["command"]}  # from the repository root, no path of the machine
    (RESULTS / f"compensation{suffix}.json").write_text(json.dumps({**meta, "rows": rows},
                                                                   indent=1) + "\n")
    (RESULTS / f"compensation{suffix}.md").write_text(
        f"# Delay compensation ({duration:g} s scenario)\n\n`{meta['command']}`; load: {load}\n\n"
        + table(rows) + "\n")
    print(table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
