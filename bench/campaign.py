"""Healthy-bench campaign: N real-time 45 s runs in a row on the default bus, zero false stops.

Each run is what a user types::

    hil-host --spawn-vps --brakes mixed --pacing realtime --json --quiet

(1 kHz, free sync, the default 50 ms supervision). A healthy bench never stops a run: every run
must be complete. Per run: exit code, reason, deadline misses, frames lost, feedback age p50/max,
round trip p50/p99, compute p99; totals, the load average (``uptime``) and the platform's own
wake-up lateness (``hil latency --duration 5``) before and after.
Writes ``bench/results/campaign[.quick].json`` and ``.md``.

    python bench/campaign.py [--runs 20] [--duration 45] [--brakes mixed] [--quick]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from bench_realtime import host_command

import _timing as T  # noqa: N812  (puts the repository root on sys.path)

RESULTS = Path(__file__).resolve().parent / "results"
#: the runs start where a user would: the repository root (ROMs in results/roms)
ROOT = RESULTS.parent.parent


def _uptime() -> str:
    return subprocess.run(["uptime"], capture_output=True, text=True, check=False).stdout.strip()


def one_run(brakes: str, duration: float) -> dict[str, Any]:
    cmd = [*host_command(), "--spawn-vps", "--brakes", brakes, "--pacing", "realtime", "--json",
           "--quiet", "--duration", f"{duration:g}"]
    started = time.monotonic()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=duration + 300,
                              check=False, cwd=ROOT)
    except subprocess.TimeoutExpired as err:  # a hang is a failed run, recorded as such
        tail = (err.stderr or b"")[-300:]
        return {"exit_code": None, "complete": False, "wall_s": round(time.monotonic() - started),
                "reason": f"no result within {duration + 300:g} s; stderr: "
                          f"{tail.decode(errors='replace') if isinstance(tail, bytes) else tail}",
                "steps": None, "deadline_misses": None, "frames_lost": None,
                "commands_unanswered": None}
    try:
        s = json.loads(proc.stdout.strip().splitlines()[-1])
    except (json.JSONDecodeError, IndexError):
        s = {"complete": False, "reason": proc.stderr.strip()[-300:]}
    return {"exit_code": proc.returncode, "complete": bool(s.get("complete")),
            "reason": s.get("reason", ""), "wall_s": round(time.monotonic() - started, 1),
            "steps": s.get("steps"), "deadline_misses": s.get("deadline_misses"),
            "frames_lost": s.get("frames_lost"),
            "commands_unanswered": s.get("commands_unanswered"), "feedback_age_periods":
            s.get("feedback_age_periods"), "rtt_us": s.get("rtt_us"),
            "compute_us": s.get("compute_us")}


def markdown(meta: dict[str, Any], runs: list[dict[str, Any]]) -> str:
    lines = [f"# Healthy-bench campaign: {len(runs)} of {meta['planned']} x "
             f"{meta['duration_s']:g} s, "
             f"{meta['brakes']} brakes, real time 1 kHz", "",
             f"`{meta['command']}`", "", f"load before: {meta['uptime_before']}  ",
             f"load after: {meta['uptime_after']}", "",
             f"complete: {meta['complete']}/{len(runs)}; false stops: {meta['false_stops']}", "",
             f"platform before (`hil latency --duration 5`): {meta.get('platform_before')}  ",
             f"platform after: {meta.get('platform_after')}", "",
             "| run | exit | misses | frames lost | unanswered | age p50/max | rtt p50/p99 [us] "
             "| compute p99 [us] | reason |", "|" + "---|" * 9]
    for i, r in enumerate(runs):
        age, rtt, comp = (r.get(k) or {} for k in ("feedback_age_periods", "rtt_us",
                                                   "compute_us"))
        lines.append(f"| {i} | {r['exit_code']} | {r['deadline_misses']} | {r['frames_lost']} | "
                     f"{r.get('commands_unanswered')} | {age.get('p50')}/{age.get('max')} | "
                     f"{rtt.get('p50')}/{rtt.get('p99')} | "
                     f"{comp.get('p99')} | {r['reason']} |")
    return "\n".join(lines) + "\n"


def platform() -> dict[str, Any] | None:
    """`hil latency --duration 5 --json`: the machine's own wake-up lateness, for the record."""
    cmd = [sys.executable, "-m", "hil.cli", "latency", "--duration", "5", "--json"]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False, cwd=ROOT, timeout=60)
    try:
        s = json.loads(proc.stdout.strip().splitlines()[-1])
    except (json.JSONDecodeError, IndexError):
        return None
    return {"lateness_us": s.get("lateness_us"), "over_ms": s.get("over_ms")}


def _write(args: argparse.Namespace, before: str, runs: list[dict[str, Any]],
           platform_before: Any, platform_after: Any = None) -> int:
    complete = sum(r["complete"] for r in runs)
    meta = {"meta": T.finish_meta(dict(args.meta)), "platform_before": platform_before,
            "platform_after": platform_after,
            "runs": len(runs), "planned": args.runs, "duration_s": args.duration,
            "brakes": args.brakes, "command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]),
            "uptime_before": before, "uptime_after": _uptime(), "complete": complete,
            "false_stops": len(runs) - complete}
    out = T.QUICK_DIR if args.quick else RESULTS
    out.mkdir(parents=True, exist_ok=True)
    (out / "campaign.json").write_text(json.dumps({**meta, "results": runs},
                                                               indent=1) + "\n")
    (out / "campaign.md").write_text(markdown(meta, runs))
    return complete


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--duration", type=float, default=45.0)
    p.add_argument("--brakes", default="mixed")
    p.add_argument("--quick", action="store_true",
                   help="results in results/bench-quick/, never over the full figures")
    args = p.parse_args(argv)
    args.meta = T.run_meta()
    before = _uptime()
    probe = platform()
    runs: list[dict[str, Any]] = []
    for i in range(args.runs):
        runs.append(one_run(args.brakes, args.duration))
        print(f"run {i}: complete={runs[-1]['complete']} misses={runs[-1]['deadline_misses']} "
              f"lost={runs[-1]['frames_lost']} {runs[-1]['reason']}", flush=True)
        complete = _write(args, before, runs, probe)  # after every run: an interrupted one counts
    complete = _write(args, before, runs, probe, platform())
    return 0 if runs and complete == args.runs else 1


if __name__ == "__main__":
    raise SystemExit(main())
