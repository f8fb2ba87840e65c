"""The real-time bridge's acceptance checks, each as a user types it, with its verdict.

1. the platform: ``hil latency --duration 5 --json`` (what the machine alone does);
2. a 45 s ``hil-host --spawn-vps --brakes mixed --pacing realtime --out`` run while an unrelated
   process keeps one core busy, compared with ``hil simulate --brakes mixed`` (NRMSE of v and
   tau_vd); targets: complete, feedback age p50 1, frames lost <= 1 % of the frames sent,
   deadline misses <= 0.5 % of the exchanges, compute p99 <= 200 us, v <= 0.05 %, tau_vd <= 0.5 %;
3. ten 2 s ``hil-host --spawn-vps --brakes pce --pacing realtime`` runs in a row, all complete;
4. the transport: a 10 s ``--sync lockstep --pacing realtime`` run, round trip p50 <= 400 us;
5. a hand-started ``vps-emulator --bus auto`` serves two consecutive ``hil-host --bus auto``
   sessions and is still running afterwards.

Writes ``bench/results/acceptance_rt.json`` and ``.md``; exit 0 when every check passed.

    python bench/acceptance_rt.py [--skip-loaded]
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from hil.host.recording.hdf5 import read_recording
from models.rom.metrics import nrmse_pct

import _timing as T  # noqa: N812  (puts the repository root on sys.path)

RESULTS = T.RESULTS_DIR
ROOT = T.ROOT


def _host(*args: str, timeout: float = 300.0) -> dict[str, Any]:
    return T.tool_json([*T.tool_command("hil-host"), *args, "--json", "--quiet"], timeout)


def platform() -> dict[str, Any]:
    s = T.tool_json([*T.tool_command("hil"), "latency", "--duration", "5", "--json"], 60.0)
    return {"lateness_us": s.get("lateness_us"), "over_ms": s.get("over_ms"),
            "sched": s.get("sched")}


def loaded_run(work: Path) -> dict[str, Any]:
    """The 45 s mixed run with one core kept busy, and its NRMSE against the offline run."""
    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        s = _host("--spawn-vps", "--brakes", "mixed", "--pacing", "realtime",
                  "--out", str(work / "loaded.h5"), "--overwrite")
    finally:
        busy.send_signal(signal.SIGTERM)
        busy.wait(timeout=10)
    offline = T.tool_json([*T.tool_command("hil"), "simulate", "--brakes", "mixed", "--out",
                        str(work / "offline.h5"), "--overwrite", "--json", "--quiet"], 600.0)
    nrmse: dict[str, float | None] = {"v": None, "tau_vd": None}
    if (work / "loaded.h5").exists() and (work / "offline.h5").exists():
        run, _ = read_recording(work / "loaded.h5")
        ref, _ = read_recording(work / "offline.h5")
        n = min(len(run["t"]), len(ref["t"]))
        nrmse = {k: round(float(nrmse_pct(ref[k][:n], run[k][:n])), 5) for k in nrmse}
    steps = max(int(s.get("steps") or 0), 1)
    sent = max(int(s.get("frames_sent") or 0), 1)
    figures = {
        "complete": s.get("complete"), "reason": s.get("reason", ""),
        "steps": s.get("steps"), "deadline_misses": s.get("deadline_misses"),
        "misses_pct": round(100.0 * (s.get("deadline_misses") or 0) / steps, 3),
        "frames_sent": s.get("frames_sent"), "frames_lost": s.get("frames_lost"),
        "frames_lost_pct": round(100.0 * (s.get("frames_lost") or 0) / sent, 3),
        "commands_unanswered": s.get("commands_unanswered"),
        "feedback_age_periods": s.get("feedback_age_periods"), "rtt_us": s.get("rtt_us"),
        "compute_us": s.get("compute_us"), "lateness_us": s.get("lateness_us"),
        "nrmse_pct": nrmse, "offline_complete": offline.get("complete")}
    age = (s.get("feedback_age_periods") or {}).get("p50")
    compute = (s.get("compute_us") or {}).get("p99")
    figures["checks"] = {
        "complete": bool(s.get("complete")),
        "feedback age p50 = 1": age == 1.0,
        "frames lost <= 1 %": figures["frames_lost_pct"] <= 1.0,
        "deadline misses <= 0.5 %": figures["misses_pct"] <= 0.5,
        "compute p99 <= 200 us": compute is not None and compute <= 200.0,
        "v NRMSE <= 0.05 %": nrmse["v"] is not None and nrmse["v"] <= 0.05,
        "tau_vd NRMSE <= 0.5 %": nrmse["tau_vd"] is not None and nrmse["tau_vd"] <= 0.5,
    }
    return figures


def short_runs(n: int = 10) -> dict[str, Any]:
    runs = [_host("--spawn-vps", "--brakes", "pce", "--pacing", "realtime", "--duration", "2")
            for _ in range(n)]
    rows = [{k: r.get(k) for k in ("complete", "reason", "deadline_misses", "frames_lost",
                                   "commands_unanswered")} for r in runs]
    return {"runs": rows, "checks": {f"{n} of {n} complete": all(r["complete"] for r in rows)}}


def lockstep_transport() -> dict[str, Any]:
    s = _host("--spawn-vps", "--brakes", "pce", "--sync", "lockstep", "--pacing", "realtime",
              "--duration", "10")
    rtt = s.get("rtt_us") or {}
    return {"complete": s.get("complete"), "rtt_us": rtt, "frames_lost": s.get("frames_lost"),
            "checks": {"round trip p50 <= 400 us": rtt.get("p50") is not None
                       and rtt["p50"] <= 400.0}}


def hand_started_bench() -> dict[str, Any]:
    """`vps-emulator --bus auto` in its own process, two host sessions against it."""
    emu = subprocess.Popen([*T.tool_command("vps-emulator"), "--bus", "auto", "--mode", "free"],
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT)
    try:
        time.sleep(3.0)  # imports and warm-up before it reports anything
        sessions = [_host("--bus", "auto", "--brakes", "pce", "--pacing", "realtime",
                          "--duration", "2") for _ in range(2)]
        alive = emu.poll() is None
    finally:
        if emu.poll() is None:
            emu.send_signal(signal.SIGTERM)
        emu.wait(timeout=10)
    rows = [{k: r.get(k) for k in ("complete", "reason")} for r in sessions]
    return {"sessions": rows, "bench_alive_after": alive,
            "checks": {"two sessions complete": all(r["complete"] for r in rows),
                       "bench still running": alive}}


def markdown(report: dict[str, Any]) -> str:
    lines = ["# Real-time acceptance", "", f"load before: {report['uptime_before']}  ",
             f"load after: {report['uptime_after']}", "",
             f"platform (`hil latency --duration 5`): {report['platform']}", ""]
    for name, part in report["parts"].items():
        lines.append(f"## {name}")
        lines.append("")
        lines.extend(f"* {k}: {v}" for k, v in part.items() if k != "checks")
        lines.append("")
        lines.extend(["| check | passed |", "|---|---|"])
        lines.extend(f"| {k} | {v} |" for k, v in part["checks"].items())
        lines.append("")
    lines.append(f"**all passed: {report['all_passed']}**")
    return "\n".join(lines) + "\n"


def _uptime() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True, check=False).stdout.strip()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--skip-loaded", action="store_true", help="leave out the 45 s loaded run")
    args = p.parse_args(argv)
    meta = T.run_meta()
    report: dict[str, Any] = {"uptime_before": _uptime(), "platform": platform(), "parts": {}}
    parts = report["parts"]
    with tempfile.TemporaryDirectory() as tmp:
        steps = [("ten 2 s pce runs", short_runs), ("lockstep transport", lockstep_transport),
                 ("hand-started bench, two sessions", hand_started_bench)]
        if not args.skip_loaded:
            steps.insert(0, ("45 s mixed run, one core busy",
                             lambda: loaded_run(Path(tmp))))
        for name, step in steps:
            print(f"acceptance: {name} ...", file=sys.stderr, flush=True)
            parts[name] = step()
            print(f"  {parts[name]['checks']}", file=sys.stderr, flush=True)
    report["uptime_after"] = _uptime()
    report["all_passed"] = all(all(p["checks"].values()) for p in parts.values())
    report["meta"] = T.finish_meta(meta)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "acceptance_rt.json").write_text(json.dumps(report, indent=1) + "\n")
    (RESULTS / "acceptance_rt.md").write_text(markdown(report))
    print(markdown(report))
    return 0 if report["all_passed"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
