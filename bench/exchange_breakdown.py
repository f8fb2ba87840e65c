"""Where an exchange's time goes, on both nodes, before and after a change, in one sitting.

Each run is what a user types (the recording on, as in a measurement)::

    hil-host --spawn-vps --brakes mixed --pacing realtime --exchange-rate R --duration D \\
        --out RUN.h5 --json --quiet

and reports the host's ``phases_us`` (drain, supervise, command, send, reply_wait, model,
bookkeeping, total) and the spawned bench's (receive, model, send, total), with the platform
probe of the same minute (``hil latency --rate R --duration 5``) before it. With
``--against REV`` the same runs are made, interleaved (REV, this tree, REV, ...), with the code
of REV checked out in a temporary git worktree: a before/after table measured the same way on
the same machine in one sitting. Each figure of the table is the median over the runs of that
run's p50 (or p99).

    python bench/exchange_breakdown.py [--against REV] [--rate 1000] [--runs 3]
        [--duration 45] [--brakes mixed] [--quick]

Writes ``bench/results/exchange_breakdown.json`` (``exchange_breakdown-RATEhz.json`` at another
rate; ``results/bench-quick/`` with ``--quick``).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import _timing as T  # noqa: N812  (puts the repository root on sys.path)

#: wall-clock allowance beyond the simulated duration (start-up, ROM load, shutdown) [s]
SLACK_S = 240.0
PROBE_S = 5.0


def _git(*args: str) -> str:
    return subprocess.run(["git", *args], cwd=T.ROOT, capture_output=True, text=True,
                          check=True).stdout.strip()


def host_args(args: argparse.Namespace) -> list[str]:
    """The hil-host arguments of every run (the recording path and ROM directory added)."""
    return ["--spawn-vps", "--brakes", args.brakes, "--pacing", "realtime",
            "--exchange-rate", f"{args.rate:g}", "--duration", f"{args.duration:g}",
            "--json", "--quiet"]


def probe(tree: Path, rate: float) -> dict[str, Any] | None:
    """`hil latency` of this minute: the platform's own wake-up lateness at the run's rate."""
    cmd = [sys.executable, "-m", "hil.cli", "latency", "--rate", f"{rate:g}", "--duration",
           f"{PROBE_S:g}", "--json"]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False, cwd=tree,
                          env=_env(tree), timeout=PROBE_S + 60)
    s = T.last_json(proc.stdout)
    return None if s is None else {"lateness_us": s.get("lateness_us"),
                                   "over_ms": s.get("over_ms")}


def _env(tree: Path) -> dict[str, str]:
    """The environment that runs ``tree``'s code (its own spawned bench included)."""
    return {**os.environ, "PYTHONPATH": str(tree)}


def run_host(tree: Path, arguments: list[str], duration: float, out: Path) -> dict[str, Any]:
    """One ``hil-host`` run of ``tree``'s code recording to ``out``: what its summary says."""
    out.unlink(missing_ok=True)
    cmd = [sys.executable, "-m", "hil.commands.host", *arguments, "--out", str(out),
           "--roms", str(T.ROMS_DIR)]
    load = T.loadavg()
    started = time.monotonic()
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False, cwd=tree,
                              env=_env(tree), timeout=duration + SLACK_S)
        code, stdout, stderr = proc.returncode, proc.stdout, proc.stderr
    except subprocess.TimeoutExpired:  # subprocess.run killed the child it started
        code, stdout, stderr = None, "", f"no result within {duration + SLACK_S:g} s"
    s = T.last_json(stdout) or {}
    bench = s.get("bench_summary") or {}
    return {"exit_code": code, "complete": bool(s.get("complete")),
            "reason": s.get("reason", "" if s else stderr.strip()[-400:]),
            "wall_s": round(time.monotonic() - started, 1), "loadavg": load,
            "steps": s.get("steps"), "deadline_misses": s.get("deadline_misses"),
            "commands_unanswered": s.get("commands_unanswered"),
            "frames_lost": s.get("frames_lost"), "rtt_us": s.get("rtt_us"),
            "feedback_age_periods": s.get("feedback_age_periods"),
            "compute_us": s.get("compute_us"), "lateness_us": s.get("lateness_us"),
            "host_phases_us": s.get("phases_us"), "bench_phases_us": bench.get("phases_us"),
            "writer_calls_forced": s.get("writer_calls_forced"),
            "own_stall_ms": s.get("own_stall_ms"), "cpu_steal_ms": s.get("cpu_steal_ms"),
            "supervision": s.get("supervision")}


def _median_of(runs: list[dict[str, Any]], node: str, phase: str, key: str) -> float | None:
    values = [r[f"{node}_phases_us"][phase][key] for r in runs
              if r.get(f"{node}_phases_us") and r[f"{node}_phases_us"].get(phase)
              and r[f"{node}_phases_us"][phase][key] is not None]
    return round(statistics.median(values), 2) if values else None


def breakdown(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """Per node and phase: the median over the runs of the run's p50 and p99 [us]."""
    out: dict[str, Any] = {}
    for node in ("host", "bench"):
        phases: list[str] = []
        for r in runs:
            for phase in r.get(f"{node}_phases_us") or {}:
                if phase not in phases:
                    phases.append(phase)
        out[node] = {phase: {key: _median_of(runs, node, phase, key) for key in ("p50", "p99")}
                     for phase in phases}
    return out


def totals(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """What the runs of one tree did, in one place."""
    def med(key: str, sub: str) -> float | None:
        values = [r[key][sub] for r in runs if r.get(key) and r[key].get(sub) is not None]
        return round(statistics.median(values), 1) if values else None
    return {"runs": len(runs), "complete": sum(r["complete"] for r in runs),
            "deadline_misses": [r["deadline_misses"] for r in runs],
            "commands_unanswered": [r["commands_unanswered"] for r in runs],
            "compute_p50_us": med("compute_us", "p50"), "compute_p99_us": med("compute_us", "p99"),
            "rtt_p50_us": med("rtt_us", "p50")}


def main(argv: list[str] | None = None) -> int:
    p = T.host_runs_parser(__doc__.splitlines()[0], runs=3)
    p.add_argument("--against", default=None, metavar="REV",
                   help="also run the code of this git revision, interleaved (before/after)")
    p.add_argument("--rate", type=float, default=1000.0, help="exchange rate [Hz]")
    p.add_argument("--variant", action="append", default=[], metavar="LABEL=ARGS",
                   help="a run of this tree with more hil-host arguments, e.g. "
                        "'pinned=--cpu auto' (repeatable; default: one run as is, 'after')")
    args = T.host_runs_arguments(p, argv)
    meta = T.run_meta()
    head = _git("rev-parse", "HEAD")
    variants = [v.split("=", 1) for v in args.variant] or [["after", ""]]
    trees: list[tuple[str, str, Path, list[str]]] = [
        (label, head, T.ROOT, extra.split()) for label, extra in variants]
    with tempfile.TemporaryDirectory(prefix="breakdown-") as scratch_dir:
        scratch = Path(scratch_dir)
        if args.against:
            before = scratch / "before"
            revision = _git("rev-parse", args.against)
            _git("worktree", "add", "--detach", str(before), revision)
            trees.insert(0, ("before", revision, before, []))
        try:
            results: dict[str, list[dict[str, Any]]] = {t[0]: [] for t in trees}
            for i in range(args.runs):
                for label, revision, tree, extra in trees:
                    platform = probe(tree, args.rate)
                    run = run_host(tree, [*host_args(args), *extra], args.duration,
                                   scratch / "run.h5")
                    run["platform"] = platform
                    results[label].append(run)
                    host = (run["host_phases_us"] or {}).get("total") or {}
                    print(f"run {i + 1}/{args.runs} {label} ({revision[:7]}): "
                          f"complete {run['complete']}, misses {run['deadline_misses']}, "
                          f"unanswered {run['commands_unanswered']}, host total p50/p99 "
                          f"{host.get('p50')}/{host.get('p99')} us", flush=True)
        finally:
            if args.against:
                _git("worktree", "remove", "--force", str(scratch / "before"))
    doc = {"meta": T.finish_meta(meta),
           "command": "hil-host " + " ".join(host_args(args)) + " --out RUN.h5",
           "rate_hz": args.rate, "duration_s": args.duration, "runs_per_tree": args.runs,
           "trees": {label: {"revision": revision, "extra_args": " ".join(extra),
                             **totals(results[label]),
                             "breakdown_us": breakdown(results[label]),
                             "results": results[label]}
                     for label, revision, _, extra in trees}}
    name = "exchange_breakdown" + ("" if args.rate == 1000.0 else f"-{args.rate:g}hz")
    out = (T.QUICK_DIR if args.quick else T.RESULTS_DIR) / f"{name}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {out.relative_to(T.ROOT)}")
    return 0 if all(r["complete"] for runs in results.values() for r in runs) else 1


if __name__ == "__main__":
    sys.exit(main())
