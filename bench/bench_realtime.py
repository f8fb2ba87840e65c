"""Real-time 1 kHz runs of the host against the spawned bench, ROM brakes vs FOM brakes.

Each configuration runs as a subprocess, exactly as a user would start it::

    hil-host --spawn-vps --brakes X --pacing realtime --json --duration D --quiet

on the default bus ``auto`` (vcan0 if present, else python-can ``udp_multicast`` on the
interface-local group, a private port per pair; the bench is a separate ``vps-emulator``
process). Recorded per run: exit code, completeness and
the reason of an early end, deadline misses, host compute per exchange (p50/p99/max) against the
1 ms budget, clock lateness, round trip, feedback age, frames lost / rejected / late, scheduler
policy, and the host's whole ``--json`` summary. Targets with ROM brakes: zero deadline misses and
compute p99 < 20 % of the period. The FOM run is reported as it happens under the same clock (the
host's bench-loss detection may end it early: exit code and reason are the result).
``--quick``: 10 s runs instead of the 45 s scenario.

    python bench/bench_realtime.py [--quick]
"""

from __future__ import annotations

import json
import subprocess
import time
from typing import Any

import _timing as T  # noqa: N812

#: label -> (brakes, extra hil-host arguments), all on the default supervision (50 ms timeouts;
#: the earlier ``mixed_relaxed`` diagnostic raised period-count limits that no longer exist)
RUNS: dict[str, tuple[str, list[str]]] = {
    "mixed": ("mixed", []),
    "pce": ("pce", []),
    "fom": ("fom", []),
}
DURATION_S = {"full": 45.0, "quick": 10.0}
PERIOD_US = 1000.0
COMPUTE_P99_TARGET = 0.2 * PERIOD_US
#: wall-clock allowance beyond the simulated duration (startup, ROM load, compile, shutdown) [s]
SLACK_S = 240.0


def host_command() -> list[str]:
    """The hil-host entry point of this interpreter's environment."""
    return T.tool_command("hil-host")


def run_one(config: str, duration: float, extra: list[str] | None = None) -> dict[str, Any]:
    cmd = [*host_command(), "--spawn-vps", "--brakes", config, "--pacing", "realtime", "--json",
           "--duration", f"{duration:g}", "--quiet", *(extra or [])]
    shown = " ".join(["hil-host", *cmd[len(host_command()):]])
    load = T.loadavg()
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, cwd=T.ROOT, capture_output=True, text=True,
                              timeout=duration + SLACK_S, check=False)
        code, out, err = proc.returncode, proc.stdout, proc.stderr
    except subprocess.TimeoutExpired as exc:  # subprocess.run killed the child it started
        code = None
        out = exc.stdout.decode() if isinstance(exc.stdout, bytes) else (exc.stdout or "")
        err = (exc.stderr.decode() if isinstance(exc.stderr, bytes) else (exc.stderr or "")) + \
            f"\n[bench] timed out after {duration + SLACK_S:g} s"
    wall = time.perf_counter() - t0
    summary: dict[str, Any] | None = None
    for line in reversed(out.strip().splitlines()):
        try:
            summary = json.loads(line)
            break
        except json.JSONDecodeError:
            continue
    entry: dict[str, Any] = {"command": shown, "exit_code": code, "wall_s": round(wall, 1),
                             "loadavg_start": load, "loadavg_end": T.loadavg(),
                             "stderr_tail": err.strip()[-1500:]}
    if summary is None:
        entry["complete"] = False
        entry["reason"] = f"no JSON summary (exit code {code})"
        return entry
    comp = summary.get("compute_us") or {}
    entry.update({
        "complete": bool(summary.get("complete")),
        "reason": summary.get("reason", ""),
        "steps": summary.get("steps"),
        "expected_steps": round(duration * 1000),
        "sched": summary.get("sched"),
        "sync": summary.get("sync"),
        "deadline_misses": summary.get("deadline_misses"),
        "compute_us": comp,
        "compute_p99_fraction_of_period": (round(comp["p99"] / PERIOD_US, 4)
                                           if comp.get("p99") is not None else None),
        "lateness_us": summary.get("lateness_us"),
        "rtt_us": summary.get("rtt_us"),
        "feedback_age_periods": summary.get("feedback_age_periods"),
        "frames_sent": summary.get("frames_sent"),
        "frames_received": summary.get("frames_received"),
        "frames_lost": summary.get("frames_lost"),
        "frames_rejected": summary.get("frames_rejected"),
        "frames_late": summary.get("frames_late"),
        "bench_state": summary.get("bench_state"),
        "host_summary": summary,
    })
    if config != "fom":
        entry["targets"] = {
            "zero_deadline_misses": entry["deadline_misses"] == 0,
            "compute_p99_below_20pct": (comp.get("p99") is not None
                                        and comp["p99"] < COMPUTE_P99_TARGET),
            "complete": entry["complete"],
        }
        entry["meets_targets"] = all(entry["targets"].values())
    return entry


def main() -> int:
    args = T.parser(__doc__.splitlines()[0]).parse_args()
    meta = T.run_meta()
    duration = DURATION_S["quick" if args.quick else "full"]
    results: dict[str, Any] = {"quick": args.quick, "duration_s": duration,
                               "period_us": PERIOD_US, "compute_p99_target_us": COMPUTE_P99_TARGET,
                               "runs": {}}
    for label, (config, extra) in RUNS.items():
        print(f"  {label}: {duration:g} s real-time run ...", flush=True)
        e = run_one(config, duration, extra)
        e["brakes"] = config
        e["diagnostic"] = bool(extra)
        results["runs"][label] = e
        comp = e.get("compute_us") or {}
        print(f"  {label:<6} exit {e['exit_code']} complete {e['complete']} steps "
              f"{e.get('steps')} misses {e.get('deadline_misses')} compute p50/p99/max "
              f"{comp.get('p50')}/{comp.get('p99')}/{comp.get('max')} us  "
              f"(load {e['loadavg_start'][0]}->{e['loadavg_end'][0]})"
              + (f"\n         reason: {e['reason']}" if e.get("reason") else ""), flush=True)
        time.sleep(2.0)  # let the transport and the bench of the previous run go away
    T.write_result(T.result_path("realtime", args.quick, args.out), meta, results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
