"""Run every bench script in sequence and regenerate the tables of bench/README.md (`make bench`).

    python bench/run_all.py            # full: writes bench/results/<name>.json, README tables
    python bench/run_all.py --quick    # short variants: <name>.quick.json, results/summary.quick.md
    python bench/run_all.py --only kernels,runs
    python bench/run_all.py --tables-only   # re-render the tables from the existing JSON

Each script is started as its own process (standalone, as documented in bench/README.md), so
one script's compiled kernels, threads or children never leak into the next one's figures.
The tables are written between ``<!-- bench:NAME:start -->`` / ``<!-- bench:NAME:end -->``
markers of bench/README.md (full runs only) and to bench/results/summary[.quick].md.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

BENCH_DIR = Path(__file__).resolve().parent
RESULTS_DIR = BENCH_DIR / "results"
README = BENCH_DIR / "README.md"
#: name -> script, in run order (the long real-time runs last)
SCRIPTS: dict[str, str] = {
    "kernels": "bench_kernels.py",
    "rom_eval": "bench_rom_eval.py",
    "runs": "bench_runs.py",
    "bus": "bench_bus.py",
    "realtime": "bench_realtime.py",
}


# --------------------------------------------------------------------------- formatting
def _f(v: Any, digits: int = 1) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "**no**"
    if isinstance(v, (int,)):
        return str(v)
    try:
        x = float(v)
    except (TypeError, ValueError):
        return str(v)
    if x != x:  # NaN
        return "-"
    if abs(x) >= 1000:
        return f"{x:,.0f}"
    return f"{x:.{digits}f}"


def _load(v: list[float] | None) -> str:
    return "-" if not v else f"{v[0]:.2f}"


def _table(header: list[str], rows: list[list[str]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out)


def _meta_line(meta: dict[str, Any]) -> str:
    commit = (meta.get("git_commit") or "?")[:10] + (" (dirty tree)" if meta.get("git_dirty")
                                                     else "")
    v = meta.get("versions", {})
    return (f"`{meta.get('command')}` - {meta.get('date')} - commit {commit} - "
            f"Python {v.get('python', '?')}, numba {v.get('numba', '?')}, numpy "
            f"{v.get('numpy', '?')} - {meta.get('cpu_count')} CPUs - load average "
            f"{meta.get('loadavg_start')} at start, {meta.get('loadavg_end')} at end "
            f"(1/5/15 min) - wall {meta.get('wall_s')} s")


# --------------------------------------------------------------------------- tables
def table_kernels(d: dict[str, Any]) -> str:
    r = d["results"]
    rows = []
    for name, k in r["kernels"].items():
        s = k["us"]
        rows.append([f"`{name}`", k["what"], _f(s["p50"], 3), _f(s["p99"], 3),
                     f"{k['batches']} x {k['per_batch']}", _load(k["loadavg"])])
    t1 = _table(["kernel", "what", "median [us/call]", "p99 [us/call]", "batches x calls",
                 "load 1 min"], rows)
    h = r["advance_host"]
    rows = []
    for c, f in h["configs"].items():
        s = f["us"]
        rows.append([c, _f(s["p50"], 1), _f(s["p99"], 1), _f(s["p99.9"], 1), _f(s["max"], 0),
                     f"{100 * f['budget_fraction_p99']:.1f} %", str(f["over_budget"]),
                     str(f["over_20pct_budget"]), _f(f["host_command_us"]["p50"], 2)])
    t2 = _table(["brakes", "median [us]", "p99 [us]", "p99.9 [us]", "max [us]",
                 "p99 / 1 ms budget", "calls > 1 ms", "calls > 200 us",
                 "host_command median [us]"], rows)
    return (f"Kernels, batch-averaged (per-call = time of a batch of compiled calls / calls per "
            f"batch; distribution over batches):\n\n{t1}\n\n"
            f"One host exchange, `HybridModel.advance_host` over 1 ms, every call timed "
            f"(perf_counter_ns, {h['exchanges']} exchanges = the {h['duration_s']:g} s scenario "
            f"against the offline eCVT, the four configurations interleaved call by call; load "
            f"{h['loadavg_start'][0]:.2f} -> {h['loadavg_end'][0]:.2f}):\n\n{t2}\n\n"
            f"{_meta_line(d['meta'])}")


def table_rom_eval(d: dict[str, Any]) -> str:
    rows = []
    labels = {"numba_loop": "numba `evaluate_packed`, compiled loop (batch-avg)",
              "numba_py": "numba `evaluate_packed`, called from Python",
              "chaospy": "chaospy/numpoly polynomial call",
              "torch_eager": "torch eager (`to_torch`), 1 thread",
              "predict": "estimator `predict` (numpy + sklearn checks)"}
    for rom, v in d["results"]["roms"].items():
        base = v["numba_loop"]["us"]["p50"]
        for m, label in labels.items():
            if m not in v:
                continue
            s = v[m]["us"]
            rows.append([f"{rom} ({v['size']})", label, _f(s["p50"], 3), _f(s["p99"], 3),
                         f"{s['p50'] / base:,.0f}x", str(s["n"]),
                         _f(v[m].get("max_abs_diff_Nm"), 1) if m == "numba_loop"
                         else f"{v[m].get('max_abs_diff_Nm', 0):.1e}",
                         _load(v[m]["loadavg"])])
    t = _table(["ROM (terms / hidden)", "evaluator", "median [us]", "p99 [us]",
                "vs compiled loop", "samples", "max diff [N m]", "load 1 min"], rows)
    return (f"Single-sample cost on the fitted artifacts (`results/roms`); single-call rows timed "
            f"call by call, interleaved in rounds; max diff = largest |difference| to "
            f"`evaluate_packed` on the same points:\n\n{t}\n\n{_meta_line(d['meta'])}")


def table_runs(d: dict[str, Any]) -> str:
    r = d["results"]
    rows = []
    for c, e in r["configs"].items():
        sub = e.get("substructure_us_median", {})
        rows.append([c, _f(e["compute_s_median"], 3),
                     f"{_f(e['compute_s_min'], 3)} - {_f(e['compute_s_max'], 3)}",
                     _f(e["realtime_factor_median"], 4),
                     _f(e.get("speedup_vs_fom"), 2), _f(e.get("speedup_vs_fom_reference"), 1),
                     " / ".join(_f(sub.get(k), 2) for k in ("engine", "body", "brakes", "ecvt")),
                     _f(e["complete"]),
                     f"{e['loadavg_range'][0]:.2f} - {e['loadavg_range'][1]:.2f}"])
    t = _table(["brakes", "compute_s median [s]", "min - max [s]", "realtime factor",
                "speedup vs efficient FOM", "speedup vs reference FOM (1 us)",
                "us per exchange: engine / body / brakes / ecvt", "complete", "load 1 min"], rows)
    return (f"`hil.offline.simulate.simulate` of the {r['duration_s']:g} s nominal run, "
            f"{r['repeats']} repeats per configuration interleaved round by round, median "
            f"reported (realtime factor = compute_s / simulated time); every speedup against the "
            f"efficient FOM (`--brakes fom`), the 1 us reference FOM as a second, labelled column; "
            f"efficient FOM >= {r['target_speedup']:g}x cheaper than the reference: "
            f"{_f(r.get('efficient_fom_meets_target'))}:\n\n{t}\n\n{_meta_line(d['meta'])}")


def table_bus(d: dict[str, Any]) -> str:
    r = d["results"]
    rows = []
    for name in ("loopback", "virtual"):
        e = r[name]
        s = e["rtt"]["us"]
        j = e["jitter_us"]
        rows.append([name, _f(s["p50"]), _f(s["p99"]), _f(s["p99.9"]), _f(s["max"]),
                     _f(j.get("p99_minus_p50")), str(e["over_period"]), str(e["lost"]),
                     _f(e["lateness_us"]["p99"]), _f(e["lateness_us"]["max"]),
                     e["sched"], _load(e["rtt"]["loadavg"])])
    t1 = _table(["transport", "rtt p50 [us]", "p99", "p99.9", "max", "jitter p99-p50",
                 "rtt > 1 ms", "lost", "tick lateness p99 [us]", "lateness max", "sched",
                 "load 1 min"], rows)
    rows = []
    for case, impls in r["codec"].items():
        if not isinstance(impls, dict):
            continue
        ours = impls["contract"]["us"]
        ct = impls.get("cantools", {}).get("us")
        rows.append([case, _f(ours["p50"], 2), _f(ours["p99"], 2),
                     _f(ct["p50"], 2) if ct else "-", _f(ct["p99"], 2) if ct else "-",
                     f"{ct['p50'] / ours['p50']:.1f}x" if ct else "-",
                     _load(impls["contract"]["loadavg"])])
    t2 = _table(["frame operation", "contract codec median [us]", "p99", "cantools median [us]",
                 "p99", "cantools / contract", "load 1 min"], rows)
    e = r["loopback"]
    return (f"Ping-pong at 1 kHz on `hil.link.clock.RealtimeClock`, {e['pings']} pings (after "
            f"{r['warmup']} warm-up), echo timeout {r['timeout_s'] * 1e3:g} ms; loopback = "
            f"python-can-remote server child + echo process, virtual = echo thread:\n\n{t1}\n\n"
            f"Codec per frame, batch-averaged ({r['codec']['notes']}):\n\n{t2}\n\n"
            f"{_meta_line(d['meta'])}")


def table_realtime(d: dict[str, Any]) -> str:
    r = d["results"]
    rows = []
    for c, e in r["runs"].items():
        comp = e.get("compute_us") or {}
        late = e.get("lateness_us") or {}
        rtt = e.get("rtt_us") or {}
        age = e.get("feedback_age_periods") or {}
        steps = f"{e.get('steps')}/{e.get('expected_steps', '?')}"
        rows.append([c, str(e["exit_code"]), steps, _f(e.get("deadline_misses")),
                     f"{_f(comp.get('p50'))} / {_f(comp.get('p99'))} / {_f(comp.get('max'))}",
                     "-" if e.get("compute_p99_fraction_of_period") is None
                     else f"{100 * e['compute_p99_fraction_of_period']:.1f} %",
                     f"{_f(late.get('p99'))} / {_f(late.get('max'))}",
                     f"{_f(rtt.get('p50'))} / {_f(rtt.get('p99'))} / {_f(rtt.get('max'))}",
                     f"{_f(age.get('p50'), 0)} / {_f(age.get('max'), 0)}",
                     f"{_f(e.get('frames_lost'))} / {_f(e.get('frames_rejected'))} / "
                     f"{_f(e.get('frames_late'))}",
                     "-" if c == "fom" else (_f(e.get("meets_targets"))
                                             + (" (diagnostic)" if e.get("diagnostic") else "")),
                     f"{e['loadavg_start'][0]:.2f} -> {e['loadavg_end'][0]:.2f}"])
    t = _table(["brakes", "exit", "exchanges done", "deadline misses",
                "compute p50 / p99 / max [us]", "p99 / period", "lateness p99 / max [us]",
                "rtt p50 / p99 / max [us]", "feedback age p50 / max", "lost / rejected / late",
                "targets met", "load 1 min"], rows)
    reasons = [f"- **{c}** (`{e['command']}`): exit {e['exit_code']}, "
               + (f"ended early: {e['reason']}" if e.get("reason") else "complete")
               + (f" ({e.get('sched')})" if e.get("sched") else "")
               for c, e in r["runs"].items()]
    cmd = next(iter(r["runs"].values()))["command"]
    return (f"`{cmd.replace('--brakes mixed', '--brakes X')}`, {r['duration_s']:g} s at 1 kHz "
            f"(ROM targets: zero deadline misses, compute p99 < "
            f"{r['compute_p99_target_us']:g} us = 20 % of the period, complete run):\n\n{t}\n\n"
            + "\n".join(reasons) + f"\n\n{_meta_line(d['meta'])}")


TABLES: dict[str, Callable[[dict[str, Any]], str]] = {
    "kernels": table_kernels, "rom_eval": table_rom_eval, "runs": table_runs,
    "bus": table_bus, "realtime": table_realtime,
}


def render(quick: bool) -> dict[str, str]:
    out = {}
    for name, fn in TABLES.items():
        path = RESULTS_DIR / (f"{name}.quick.json" if quick else f"{name}.json")
        if not path.exists():
            out[name] = f"_no results yet: run `python bench/{SCRIPTS[name]}`_"
            continue
        try:
            out[name] = fn(json.loads(path.read_text()))
        except (KeyError, TypeError, ValueError, ZeroDivisionError) as err:
            out[name] = f"_could not render {path.name}: {type(err).__name__}: {err}_"
    return out


def update_readme(tables: dict[str, str]) -> None:
    text = README.read_text()
    for name, body in tables.items():
        start, end = f"<!-- bench:{name}:start -->", f"<!-- bench:{name}:end -->"
        i, j = text.find(start), text.find(end)
        if i < 0 or j < i:
            text += f"\n{start}\n{body}\n{end}\n"
        else:
            text = text[:i + len(start)] + "\n" + body + "\n" + text[j:]
    README.write_text(text)


def write_summary(tables: dict[str, str], quick: bool) -> Path:
    path = RESULTS_DIR / ("summary.quick.md" if quick else "summary.md")
    parts = [f"# Bench summary{' (quick)' if quick else ''}\n",
             "Generated by `python bench/run_all.py`; shared machine, figures comparable within "
             "one run only; load average sampled next to every figure.\n"]
    titles = {"kernels": "Kernels and host exchange", "rom_eval": "ROM evaluators",
              "runs": "Offline runs", "bus": "Bus round trip and codec",
              "realtime": "Real-time runs"}
    for name, body in tables.items():
        parts.append(f"## {titles[name]}\n\n{body}\n")
    RESULTS_DIR.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(parts))
    return path


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="short variant of every bench")
    p.add_argument("--only", default="", help=f"comma-separated subset of {list(SCRIPTS)}")
    p.add_argument("--tables-only", action="store_true", help="only re-render the tables")
    p.add_argument("--readme", action="store_true",
                   help="also write the tables into bench/README.md after a --quick run")
    args = p.parse_args()
    names = [n.strip() for n in args.only.split(",") if n.strip()] or list(SCRIPTS)
    unknown = sorted(set(names) - set(SCRIPTS))
    if unknown:
        p.error(f"unknown bench {unknown}; expected a subset of {list(SCRIPTS)}")
    failed: dict[str, int] = {}
    if not args.tables_only:
        for name in names:
            cmd = [sys.executable, str(BENCH_DIR / SCRIPTS[name])] + (
                ["--quick"] if args.quick else [])
            print(f"== {name}: {' '.join(['python', 'bench/' + SCRIPTS[name], *cmd[2:]])}",
                  flush=True)
            t0 = time.perf_counter()
            code = subprocess.call(cmd, cwd=BENCH_DIR.parent)
            print(f"== {name}: exit {code} after {time.perf_counter() - t0:.0f} s", flush=True)
            if code != 0:
                failed[name] = code
    tables = render(args.quick)
    summary = write_summary(tables, args.quick)
    print(f"wrote {summary.relative_to(BENCH_DIR.parent)}")
    if not args.quick or args.readme:
        update_readme(tables)
        print(f"updated tables in {README.relative_to(BENCH_DIR.parent)}")
    if failed:
        print(f"failed: {failed}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
