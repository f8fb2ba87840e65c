"""Soak: a long real-time run at 1 kHz under fault injection (`make soak`, not part of `make test`).

Host in this process, `vps-emulator` as a subprocess (free mode), both on a bus of their own (the
default ``auto`` bus on a private port: interface-local UDP multicast, or vcan0 where it exists);
``drop=0.01,corrupt=0.001`` injected on both nodes (seeded), ROM brakes (built on first use).
Checks: no deadline-miss drift (no upward trend in the misses per 10 s: one-sided Kendall tau
test at 1 %; the platform's own stalls come in bursts, so one minute against another says
nothing), no memory growth (RSS
of host and bench sampled every 10 s), and the feedback stream's counters add up::

    produced (bench)            = on_bus + dropped by the bench's injector
    on_bus                      = read by the host (before its injector) + unread at the end
    read - dropped by the host  = received = accepted + rejected
    rejected                    = corrupted (bench out + host in): CRC8 catches every bit flip

Writes ``bench/results/soak.json`` and ``bench/results/soak.md``. The scenario is 45 s; the soak
raises ``HostConfig.duration_limit`` to the soak's length (after 45 s the scenario idles: the
exchange stream, the bus and the faults are the same). Supervision is the programs' own default
(host feedback timeout and bench watchdog 50 ms, above the platform's stalls: `hil latency`);
``--feedback-timeout-ms`` / ``--watchdog-ms`` change it. With 1 % drops on 4 hops (~4 % of
exchanges lose their feedback) gaps of 3 and 5 periods are frequent: the soak counts them, and
they must be bridged.

    .venv/bin/python bench/soak.py --minutes 2
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import psutil
from scipy import stats

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from hil.host.loop import FEEDBACK_TIMEOUT_MS, WATCHDOG_MS, Host, HostConfig
from hil.link.bus import private_spec
from hil.link.threads import BackgroundLoop
from hil.offline.roms import brake_slots

import _timing as T  # noqa: N812  (the bench scripts' run metadata)

SAMPLE_S = 10.0
#: the deadline-miss trend is tested on counts per this many seconds, one-sided at DRIFT_P
DRIFT_INTERVAL_S = 10.0
DRIFT_P = 0.01
INJECT = "drop=0.01,corrupt=0.001"


def _rss_mb(pid: int) -> float | None:
    try:
        return psutil.Process(pid).memory_info().rss / 2**20
    except psutil.NoSuchProcess:
        return None


class Sampler:
    """RSS of host and bench every ``SAMPLE_S`` seconds, from a named thread."""

    def __init__(self, bench_pid: int, host: Host) -> None:
        self.bench_pid = bench_pid
        self.host = host
        self.samples: list[dict[str, float | None]] = []
        self._t0 = time.monotonic()
        self._sample()
        self._loop = BackgroundLoop("soak-sampler", self._sample, SAMPLE_S)

    def _sample(self) -> None:
        k = self.host.rows_done
        self.samples.append({"t_s": round(time.monotonic() - self._t0, 1), "exchange": k,
                             "host_rss_mb": _rss_mb(os.getpid()),
                             "bench_rss_mb": _rss_mb(self.bench_pid)})
        if k and k % 60000 < 10000:
            print(f"soak: exchange {k}, host RSS {self.samples[-1]['host_rss_mb']:.1f} MB",
                  file=sys.stderr, flush=True)

    def close(self) -> None:
        self._loop.close()


def _misses_per(seconds: float, host: Host, steps: int, rate: float) -> list[int]:
    late_us = host.stats.lateness_us[:steps]  # DelayStats keeps lateness in us now
    per = round(seconds * rate)
    return [int(np.count_nonzero(late_us[i:i + per] > host.period_ns / 1e3))
            for i in range(0, steps - per + 1, per)]


def _drift(counts: list[int]) -> dict[str, Any]:
    """Upward trend of the miss counts? Kendall's tau (one-sided) and the Theil-Sen slope."""
    if len(counts) < 4:
        return {"ok": True, "note": "too few intervals for a trend test"}
    x = np.arange(len(counts))
    tau = stats.kendalltau(x, counts, alternative="greater")
    slope = stats.theilslopes(counts, x)
    return {"ok": bool(not tau.pvalue < DRIFT_P), "kendall_tau": round(float(tau.statistic), 3),
            "p_value": round(float(tau.pvalue), 4),
            "theil_sen_slope_per_interval": round(float(slope.slope), 3)}


def _gaps(age: np.ndarray, threshold: int) -> int:
    """Runs of exchanges whose fresh feedback was missing ``threshold`` times in a row."""
    missing = age - 1  # age 1 = the fresh feedback
    hit = (missing[1:] >= threshold) & (missing[:-1] < threshold)
    return int(np.count_nonzero(hit))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--minutes", type=float, default=10.0)
    p.add_argument("--rate", type=float, default=1000.0)
    p.add_argument("--inject", default=INJECT)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--feedback-timeout-ms", type=float, default=FEEDBACK_TIMEOUT_MS)
    p.add_argument("--watchdog-ms", type=float, default=WATCHDOG_MS)
    p.add_argument("--out", type=Path, default=ROOT / "bench" / "results")
    args = p.parse_args(argv)
    meta = T.run_meta()
    duration = round(args.minutes * 60.0, 3)
    slots = brake_slots("pce", ROOT / "results" / "roms", progress=sys.stderr.isatty())
    args.out.mkdir(parents=True, exist_ok=True)
    spec = str(private_spec())
    # the bench's stderr goes to a file: a pipe nobody reads for 10 minutes could fill and block it
    bench_log = tempfile.TemporaryFile("w+")
    emu = subprocess.Popen(
        [sys.executable, "-m", "vps_emulator", "--bus", spec, "--mode", "free",
         "--json", "--inject", args.inject, "--seed", str(args.seed + 1),
         "--idle-timeout", "120"],
        stdout=subprocess.PIPE, stderr=bench_log, stdin=subprocess.DEVNULL, text=True,
        cwd=ROOT)
    try:
        config = HostConfig(bus=spec, brakes="pce", duration=duration,
                            duration_limit=duration, rate_hz=args.rate, pacing="realtime",
                            sync="free", inject=args.inject, seed=args.seed,
                            feedback_timeout_ms=args.feedback_timeout_ms,
                            watchdog_ms=args.watchdog_ms)
        with Host(config, slots) as host:
            sampler = Sampler(emu.pid, host)
            try:
                result = host.run()
            finally:
                sampler.close()
    finally:
        time.sleep(0.5)  # let the bench take the STOP
        if emu.poll() is None:
            emu.send_signal(signal.SIGTERM)
        bench_out, _ = emu.communicate(timeout=30)
        bench_log.seek(0)
        sys.stderr.write(bench_log.read()[-4000:])
        bench_log.close()
    bench = json.loads([ln for ln in bench_out.splitlines() if ln.startswith("{")][-1])
    report = _report(args, result, host, bench, sampler.samples, spec)
    report["meta"] = T.finish_meta(meta)
    (args.out / "soak.json").write_text(json.dumps(report, indent=2) + "\n")
    (args.out / "soak.md").write_text(_markdown(report))
    print(_markdown(report))
    return 0 if report["ok"] else 1


def _report(args, result, host: Host, bench: dict[str, Any], samples, spec: str
            ) -> dict[str, Any]:
    fb_id = host.contract.feedback.frame_id
    bench_faults = bench.get("faults", {}).get("by_id", {}).get(f"out:0x{fb_id:03X}", {})
    inj = host.injector
    produced = bench["feedback_sent"]
    b_drop, b_corr = bench_faults.get("dropped", 0), bench_faults.get("corrupted", 0)
    h_drop, h_corr = inj.count("in", "dropped", fb_id), inj.count("in", "corrupted", fb_id)
    fb = result.feedback
    read = fb["received"] + h_drop
    unread = produced - b_drop - read
    stream = {"produced_by_bench": produced, "dropped_by_bench": b_drop,
              "corrupted_by_bench": b_corr, "read_by_host": read, "dropped_by_host": h_drop,
              "corrupted_by_host": h_corr, "received": fb["received"],
              "accepted": fb["accepted"], "rejected": fb["rejected"],
              "refaulted_by_host": fb["refaulted"], "unread_at_end": unread}
    consistent = {
        "received = accepted + rejected": fb["received"] == fb["accepted"] + fb["rejected"],
        "rejected = corrupted (bench + host) - re-faulted": fb["rejected"]
            == b_corr + h_corr - fb["refaulted"],
        "produced = accepted + rejected + dropped + unread, 0 <= unread <= 50":
            0 <= unread <= 50 and produced == fb["accepted"] + fb["rejected"] + b_drop + h_drop
            + unread,
    }
    steps = min(result.steps, host.n)
    misses = _misses_per(60.0, host, steps, args.rate)
    drift = _drift(_misses_per(DRIFT_INTERVAL_S, host, steps, args.rate))
    drift_ok = drift["ok"]
    # after warm-up: the bench is sampled from its start (imports, numba load)
    # while the loop runs: after it, the result's copy of the signals (n x 13 float64, 62 MB for
    # 10 min) is the run's output, not growth
    warm = [s for s in samples if s["t_s"] >= 20.0 and 0 < s["exchange"] < steps] \
        or samples[-2:]
    growth = {}
    for who in ("host", "bench"):
        vals = [s[f"{who}_rss_mb"] for s in warm if s[f"{who}_rss_mb"] is not None]
        growth[who] = round(vals[-1] - vals[0], 2) if len(vals) >= 2 else 0.0
    memory_ok = all(g < 10.0 for g in growth.values())
    age = host.stats.age[:steps]
    s = result.summary()
    ok = result.complete and all(consistent.values()) and drift_ok and memory_ok
    return {
        "ok": bool(ok), "minutes": args.minutes, "rate_hz": args.rate, "inject": args.inject,
        "seed": args.seed, "bus": spec, "supervision": result.supervision,
        "bench_sched": bench.get("sched"),
        "complete": result.complete, "reason": result.reason, "steps": result.steps,
        "sched": result.sched, "deadline_misses": s["deadline_misses"],
        "misses_per_minute": misses, "miss_drift_ok": bool(drift_ok), "miss_drift": drift,
        "rss_growth_mb": growth, "memory_ok": bool(memory_ok), "rss_samples": samples,
        "feedback_stream": stream, "consistency": consistent,
        "feedback_age_periods": s["feedback_age_periods"],
        "gaps_ge_3_periods": _gaps(age, 3), "gaps_ge_5_periods": _gaps(age, 5),
        "rtt_us": s["rtt_us"], "lateness_us": s["lateness_us"], "compute_us": s["compute_us"],
        "host_checks": s["checks"], "frames_lost": s["frames_lost"],
        "frames_lost_by_direction": s["frames_lost_by_direction"],
        "commands_unanswered": s["commands_unanswered"],
        "host_faults": inj.summary()["total"], "bench": bench,
    }


def _markdown(r: dict[str, Any]) -> str:
    st = r["feedback_stream"]
    lines = [
        f"# Soak: {r['minutes']:g} min at {r['rate_hz']:g} Hz, `{r['inject']}` on host and bench",
        "",
        f"* result: **{'OK' if r['ok'] else 'FAILED'}**; complete={r['complete']}, "
        f"{r['steps']} exchanges{', reason: ' + r['reason'] if r['reason'] else ''}",
        f"* bus `{r['bus']}`; host loop {r['sched']}; supervision {r['supervision']}",
        f"* deadline misses: {r['deadline_misses']} total; per minute {r['misses_per_minute']} "
        f"(drift ok: {r['miss_drift_ok']}: {r['miss_drift']})",
        f"* RSS growth after warm-up: host {r['rss_growth_mb']['host']} MB, bench "
        f"{r['rss_growth_mb']['bench']} MB (ok: {r['memory_ok']})",
        f"* feedback age [periods]: {r['feedback_age_periods']}; runs of >= 3 missing: "
        f"{r['gaps_ge_3_periods']}, >= 5: {r['gaps_ge_5_periods']}",
        f"* round trip [us]: {r['rtt_us']}; lateness [us]: {r['lateness_us']}",
        "",
        "| feedback stream | frames |", "|---|---|",
        *[f"| {k} | {v} |" for k, v in st.items()],
        "",
        "| check | ok |", "|---|---|",
        *[f"| {k} | {v} |" for k, v in r["consistency"].items()],
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    raise SystemExit(main())
