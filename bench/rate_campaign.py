"""Real time at higher exchange rates: N runs per rate, each against the offline run of its period.

Per rate R, first the offline reference at the same exchange period (the same scheme, all five
substructures in one process)::

    hil simulate --brakes mixed --exchange-period 1/R --duration D --out REF.h5

then N real-time runs as a user types them, each after the platform probe of the same minute
(``hil latency --rate R --duration 5``)::

    hil-host --spawn-vps --brakes mixed --pacing realtime --exchange-rate R --duration D \\
        --out RUN.h5 --json --quiet

Per run: completeness and reason, deadline misses and commands unanswered (also as % of the
exchanges), feedback age p50/max, round trip, host compute, the phases of both nodes, and the
NRMSE of ``v`` and ``tau_vd`` against the reference. The verdict per rate is the acceptance
of real time at that rate: every run complete, misses <= 0.5 %, unanswered <= 1 %, feedback
age p50 1, NRMSE v <= 0.05 % and tau_vd <= 0.5 %. A stop is a *false stop* unless the host
itself had not run for the bench's watchdog before it (``stopped_by_own_stall``: a stall of the
host's CPU alone, the hypervisor's where ``cpu_steal_ms`` shows it; such a run still counts as
not met).

    python bench/rate_campaign.py [--rates 2000,5000] [--runs 10] [--duration 45]
        [--brakes mixed] [--quick] [--strict] [HOST ARGS after --]

Writes ``bench/results/rate_campaign.json`` (``results/bench-quick/`` with ``--quick``).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from exchange_breakdown import probe, run_host

import _timing as T  # noqa: N812  (puts the repository root on sys.path)

#: the acceptance of real time at a rate (per run)
LIMITS = {"misses_pct": 0.5, "unanswered_pct": 1.0, "age_p50": 1, "nrmse_v_pct": 0.05,
          "nrmse_tau_vd_pct": 0.5}
COMPARED = ("v", "tau_vd")


def host_args(rate: float, args: argparse.Namespace) -> list[str]:
    return ["--spawn-vps", "--brakes", args.brakes, "--pacing", "realtime", "--exchange-rate",
            f"{rate:g}", "--duration", f"{args.duration:g}", "--json", "--quiet",
            *args.host_args]


def reference(rate: float, args: argparse.Namespace, out: Path) -> dict[str, Any]:
    """The offline run at the same exchange period (its recording at ``out``)."""
    cmd = [sys.executable, "-m", "hil.cli", "simulate", "--brakes", args.brakes,
           "--exchange-period", f"{1.0 / rate:.10g}", "--duration", f"{args.duration:g}",
           "--out", str(out), "--overwrite", "--roms", str(T.ROMS_DIR), "--json"]
    started = time.monotonic()
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False, cwd=T.ROOT,
                          timeout=args.duration * 20 + 600)
    return {"exit_code": proc.returncode, "wall_s": round(time.monotonic() - started, 1),
            "reason": "" if proc.returncode == 0 else proc.stderr.strip()[-400:]}


def nrmse(reference_path: Path, run_path: Path) -> dict[str, float | None]:
    """NRMSE [%] of the compared signals of a run against the reference recording."""
    from hil.host.recording.hdf5 import read_recording
    from models.rom.metrics import nrmse_pct

    ref, _ = read_recording(reference_path)
    got, _ = read_recording(run_path)
    out: dict[str, float | None] = {}
    for name in COMPARED:
        a, b = ref[name], got[name]
        out[name] = round(float(nrmse_pct(a, b)), 5) if len(a) == len(b) else None
    return out


def stopped_by_own_stall(run: dict[str, Any], rate: float) -> bool:
    """An incomplete run whose host had itself not run for the bench's watchdog before it
    stopped (``own_stall_ms``): the silence the bench's watchdog saw was real, a stall of the
    host's CPU alone (``cpu_steal_ms`` says whether the hypervisor took it), not a false stop."""
    periods = (run.get("supervision") or {}).get("bench_watchdog_periods")
    gap = run.get("own_stall_ms") or 0.0
    return not run["complete"] and periods is not None and gap >= periods * 1e3 / rate


def verdict(run: dict[str, Any], exchanges: int) -> list[str]:
    """What a run missed of the acceptance (empty: it met it)."""
    if not run["complete"]:
        return [f"incomplete: {run['reason']}"]
    missed = []
    misses_pct = 100.0 * run["deadline_misses"] / exchanges
    unanswered_pct = 100.0 * run["commands_unanswered"] / exchanges
    run["misses_pct"], run["unanswered_pct"] = round(misses_pct, 3), round(unanswered_pct, 3)
    if misses_pct > LIMITS["misses_pct"]:
        missed.append(f"misses {misses_pct:.2f} %")
    if unanswered_pct > LIMITS["unanswered_pct"]:
        missed.append(f"unanswered {unanswered_pct:.2f} %")
    if (run["feedback_age_periods"] or {}).get("p50") != LIMITS["age_p50"]:
        missed.append(f"age p50 {(run['feedback_age_periods'] or {}).get('p50')}")
    for name in COMPARED:
        value = (run.get("nrmse_pct") or {}).get(name)
        if value is None or value > LIMITS[f"nrmse_{name}_pct"]:
            missed.append(f"NRMSE {name} {value} %")
    return missed


def main(argv: list[str] | None = None) -> int:
    p = T.host_runs_parser(__doc__.splitlines()[0], runs=10)
    p.add_argument("--rates", default="2000,5000", help="exchange rates [Hz], comma-separated")
    p.add_argument("--strict", action="store_true",
                   help="exit 1 unless every run of every rate met the acceptance (a gate; "
                        "without it the exit code says only whether the runs could be measured)")
    p.add_argument("host_args", nargs="*", help="more hil-host arguments (after --)")
    args = T.host_runs_arguments(p, argv)
    rates = [float(r) for r in args.rates.split(",")]
    meta = T.run_meta()
    doc: dict[str, Any] = {"meta": meta, "limits": LIMITS, "duration_s": args.duration,
                           "runs_per_rate": args.runs, "rates": {}}
    out = (T.QUICK_DIR if args.quick else T.RESULTS_DIR) / "rate_campaign.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="rates-") as scratch_dir:
        scratch = Path(scratch_dir)
        for rate in rates:
            exchanges = round(args.duration * rate)
            ref_path = scratch / "reference.h5"
            ref = reference(rate, args, ref_path)
            print(f"{rate:g} Hz: offline reference exit {ref['exit_code']} "
                  f"({ref['wall_s']} s)", flush=True)
            runs: list[dict[str, Any]] = []
            entry = {"command": "hil-host " + " ".join(host_args(rate, args)) + " --out RUN.h5",
                     "reference": {"command": f"hil simulate --brakes {args.brakes} "
                                              f"--exchange-period {1.0 / rate:.10g} --duration "
                                              f"{args.duration:g} --out REF.h5", **ref},
                     "exchanges": exchanges, "results": runs}
            doc["rates"][f"{rate:g}"] = entry
            for i in range(args.runs):
                platform = probe(T.ROOT, rate)
                run = run_host(T.ROOT, host_args(rate, args), args.duration, scratch / "run.h5")
                run["platform"] = platform
                if run["complete"] and ref["exit_code"] == 0:
                    run["nrmse_pct"] = nrmse(ref_path, scratch / "run.h5")
                run["missed"] = verdict(run, exchanges)
                runs.append(run)
                print(f"{rate:g} Hz run {i + 1}/{args.runs}: complete {run['complete']}, "
                      f"misses {run['deadline_misses']}, unanswered "
                      f"{run['commands_unanswered']}, age p50 "
                      f"{(run['feedback_age_periods'] or {}).get('p50')}, NRMSE "
                      f"{run.get('nrmse_pct')}; {'; '.join(run['missed']) or 'met'}",
                      flush=True)
                run["stopped_by_own_stall"] = stopped_by_own_stall(run, rate)
                entry["met"] = sum(not r["missed"] for r in runs)
                entry["false_stops"] = sum(not r["complete"] and not r["stopped_by_own_stall"]
                                           for r in runs)
                out.write_text(json.dumps(doc, indent=1) + "\n")  # an interrupted one counts
    doc["meta"] = T.finish_meta(meta)
    out.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {out.relative_to(T.ROOT)}")
    measured = all(e["reference"]["exit_code"] == 0 and all(r["exit_code"] is not None
                                                            for r in e["results"])
                   for e in doc["rates"].values())
    met = all(e["met"] == args.runs for e in doc["rates"].values())
    return 0 if measured and (met or not args.strict) else 1


if __name__ == "__main__":
    sys.exit(main())
