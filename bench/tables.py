"""Every numeric table README.md, docs/ and bench/README.md quote, rendered from its JSON in
bench/results (one home per table: the documents hold what these functions return).

    python bench/tables.py            # write every table between its markers
    python bench/tables.py --check    # exit 1 naming each table that differs from its JSON

A table sits in a document between ``<!-- bench:NAME:start -->`` and ``<!-- bench:NAME:end -->``;
``make results`` runs the scripts that write the JSONs and then this module.
``tests/test_quoted_tables.py`` fails when a quoted table is not what its JSON gives.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
RESULTS_DIR = ROOT / "bench" / "results"

if str(ROOT) not in sys.path:  # `python bench/tables.py` without an installed package
    sys.path.insert(0, str(ROOT))

from hil.offline.sensitivity import sensitivity_markdown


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


def _captioned(caption: list[str], header: list[str], rows: list[list[str]],
               d: dict[str, Any]) -> str:
    """A table under its caption lines, with where its result was made below it."""
    return "\n".join([*caption, "", _table(header, rows), "", _made_at(d)])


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


# --------------------------------------------------------------------------- README and docs
def _pct(x: float | None) -> str:
    """An NRMSE [%]: three decimals below 10 %, one above; two significant figures below
    0.01 % (so that a small error still shows its size)."""
    if x is None:
        return "-"
    return f"{x:.2g}" if x < 0.01 else f"{x:.3f}" if x < 10 else f"{x:.1f}"


def revision(d: dict[str, Any]) -> tuple[str, bool]:
    """The git revision a result names (its ``meta`` block or its own keys; the commands write
    ``git_revision`` with a ``-dirty`` suffix, the bench scripts ``git_commit`` and
    ``git_dirty``) and whether the code was dirty; ("", False) when it names none."""
    meta = d.get("meta", d)
    text = meta.get("git_commit") or meta.get("git_revision") or ""
    return text.removesuffix("-dirty"), bool(meta.get("git_dirty")) or text.endswith("-dirty")


def _made_at(d: dict[str, Any]) -> str:
    """``clean tree 84dff66, load 1.05-1.10``: where a result was made."""
    commit, dirty = revision(d)
    meta = d.get("meta", d)
    state = "dirty tree" if dirty else "clean tree"
    load = [x for x in (meta.get("loadavg_start"), meta.get("loadavg_end"), meta.get("load_avg"))
            if x]
    lo, hi = (min(v[0] for v in load), max(v[0] for v in load)) if load else (0.0, 0.0)
    span = "" if not load else f", load {lo:.2f}" if lo == hi else f", load {lo:.2f}-{hi:.2f}"
    return f"{state} {(commit or '?')[:7]}{span}"


def readme_timing(d: dict[str, Any]) -> str:
    """README's offline timing table: median compute and the cost of each substructure."""
    labels = {"fom": "fom (efficient)"}
    r = d["results"]
    lines = [f"| {r['duration_s']:g} s nominal run (`python bench/bench_runs.py`, "
             f"`bench/results/runs.json`, {_made_at(d['meta'])}; median of {r['repeats']}, "
             f"interleaved) | compute_s | brakes [µs / exchange] | engine | body | ecvt |",
             "|---|---|---|---|---|---|"]
    for config in ("fom", "pce", "ffnn", "mixed", "fom-reference"):
        row = r["configs"][config]
        compute = row["compute_s_median"]
        us = row["substructure_us_median"]
        brakes = f"{us['brakes']:.0f}" if us["brakes"] >= 100 else f"{us['brakes']:.2f}"
        lines.append(f"| {labels.get(config, config)} | "
                     + (f"{compute:.1f} s" if compute >= 10 else f"{compute:.3f} s")
                     + f" | {brakes} | {us['engine']:.2f} | {us['body']:.2f} | "
                       f"{us['ecvt']:.2f} |")
    roms = [r["configs"][c] for c in ("pce", "ffnn", "mixed")]
    fom, ref = r["configs"]["fom"], r["configs"]["fom-reference"]
    brakes = [fom["substructure_us_median"]["brakes"] / c["substructure_us_median"]["brakes"]
              for c in roms]
    whole = [fom["compute_s_median"] / c["compute_s_median"] for c in roms]
    versus_ref = [ref["compute_s_median"] / c["compute_s_median"] for c in roms]
    lines += ["", f"A ROM makes the brake substructure {min(brakes):.1f}-{max(brakes):.1f}x "
                  f"cheaper per exchange than the efficient FOM and the whole run "
                  f"{min(whole):.2f}-{max(whole):.2f}x; against the reference FOM the whole run "
                  f"would be {min(versus_ref):.0f}-{max(versus_ref):.0f}x cheaper."]
    accuracy = r.get("fom_vs_reference_nrmse_pct")
    if accuracy:
        lines += ["", "The efficient FOM against the reference FOM, the same runs, NRMSE: "
                      + ", ".join(f"{name} {x:.1e} %" for name, x in accuracy.items()) + "."]
    return "\n".join(lines)


#: the dead-zone study's variants, in the order and with the labels the tables give them
DEAD_ZONE_VARIANTS: dict[str, str] = {
    "pce black-box": "PCE, black box (learned floor + dead zone)",
    "ffnn black-box": "FFNN, black box (learned floor + dead zone)",
    "pce plain": "PCE, no floor, no dead zone",
    "pce floor": "PCE, learned floor only",
    "ffnn plain": "FFNN, no floor, no dead zone",
    "ffnn floor": "FFNN, learned floor only",
    "pce grey-box fom-cutoff": "PCE, grey-box (FOM cut-off)",
    "ffnn grey-box fom-cutoff": "FFNN, grey-box (FOM cut-off)",
}


def table3_nominal(d: dict[str, Any]) -> str:
    """README's Table 3 of the nominal run: each variant, whole run and braking window."""
    variants = d["results"]["variants"]
    lines = [f"Nominal run (`python bench/bench_dead_zone.py`, `bench/results/dead_zone.json`, "
             f"{_made_at(d['meta'])}); NRMSE [%] against the efficient FOM:", "",
             "| ROM (200-point design) | tau_fw whole run / braking window | "
             "tau_rw whole run / braking window | released-brake cut-off learned front / rear "
             "[N] |", "|---|---|---|---|"]
    for key, label in DEAD_ZONE_VARIANTS.items():
        if key not in variants:
            continue
        v = variants[key]
        n, rom = v["nrmse_pct"], v["rom"]
        cut = " / ".join("-" if rom[b]["input_cutoff_n"] is None
                         else f"{rom[b]['input_cutoff_n']:.3f}" for b in ("front", "rear"))
        lines.append(f"| {label} | {_pct(n['tau_fw']['whole'])} / {_pct(n['tau_fw']['braking'])}"
                     f" % | {_pct(n['tau_rw']['whole'])} / {_pct(n['tau_rw']['braking'])} % | "
                     f"{cut} |")
    fom = variants["ffnn grey-box fom-cutoff"]["rom"]
    lines += ["", f"The FOM's own cut-off (read from its parameters, grey-box rows only): "
                  f"{fom['front']['fom_cutoff_n']:.3f} N front, "
                  f"{fom['rear']['fom_cutoff_n']:.3f} N rear."]
    return "\n".join(lines)


def table3_variants(d: dict[str, Any]) -> str:
    """docs/rom.md's full dead-zone table: NRMSE of the coupled signals, the released-brake
    corner, the torque at F = 1 N and the test error of each variant."""
    variants = d["results"]["variants"]
    lines = [f"`python bench/bench_dead_zone.py`, `bench/results/dead_zone.json`, "
             f"{_made_at(d['meta'])}; NRMSE [%]:", "",
             "| ROM, variant | tau_fw whole | tau_fw braking | tau_rw whole | tau_rw braking "
             "| v whole | w_fw whole | corner front / rear [N m] | F = 1 N front / rear [N m] "
             "| test NRMSE front / rear |", "|---|---|---|---|---|---|---|---|---|---|"]
    clamps = 0
    for key, label in DEAD_ZONE_VARIANTS.items():
        if key not in variants:
            continue
        v = variants[key]
        n, rom = v["nrmse_pct"], v["rom"]
        clamps += sum(v["counters"].get(k, 0) for k in ("rom_clamps_front", "rom_clamps_rear",
                                                       "rom_excursions_front",
                                                       "rom_excursions_rear"))
        corner = " / ".join(_nm(rom[b]["f0_w_le_1_nm"]) for b in ("front", "rear"))
        one_newton = " / ".join(_nm(rom[b]["f1_any_w_nm"]) for b in ("front", "rear"))
        test = " / ".join(f"{rom[b]['test_nrmse_pct']:.2f}" for b in ("front", "rear"))
        lines.append(f"| {label} | {n['tau_fw']['whole']:.3f} | {n['tau_fw']['braking']:.3f} | "
                     f"{n['tau_rw']['whole']:.3f} | {n['tau_rw']['braking']:.3f} | "
                     f"{n['v']['whole']:.3f} | {n['w_fw']['whole']:.3f} | {corner} | "
                     f"{one_newton} | {test} |")
    lines += ["", f"Input clamps and ROM excursions over every variant's run: {clamps}."]
    return "\n".join(lines)


def _nm(x: float) -> str:
    return "0" if abs(x) < 5e-3 else f"{x:.2f}"


def convergence(*results: dict[str, Any]) -> str:
    """docs/rom.md's convergence rows: test NRMSE per seed, the median, the size chosen."""
    method = results[0]["method"]
    chosen = {"pce": ("degree", "degrees chosen"), "ffnn": ("hidden", "hidden units chosen")}
    key, title = chosen[method]
    seeds = sorted({r["seed"] for res in results for r in res["records"]})
    lines = ["| brake | points | " + " | ".join(f"seed {s}" for s in seeds)
             + f" | median test NRMSE [%] | {title} |",
             "|---|---|" + "---|" * len(seeds) + "---|---|"]
    for result in results:
        by_size: dict[int, dict[int, dict[str, Any]]] = {}
        for record in result["records"]:
            by_size.setdefault(record["points"], {})[record["seed"]] = record
        for points, by_seed in sorted(by_size.items()):
            runs = [by_seed[s] for s in sorted(by_seed)]
            errors = [r["test_nrmse_pct"] for r in runs]
            lines.append(f"| {result['brake']} | {points} | "
                         + " | ".join(f"{e:.2f}" for e in errors)
                         + f" | {statistics.median(errors):.2f} | "
                         + ", ".join(str(r[key]) for r in runs) + " |")
    made = sorted({_made_at(r) for r in results})
    points = ",".join(str(n) for n in sorted({r["points"] for r in results[0]["records"]}))
    lines += ["", f"`hil rom convergence --brake front|rear --method {method} --points {points} "
                  f"--seeds {len(seeds)}`, {', '.join(made)}; test design "
                  f"{results[0]['test_points']} points, seed {results[0]['test_seed']}."]
    return "\n".join(lines)


def exchange_periods(d: dict[str, Any]) -> str:
    return sensitivity_markdown(d)


def study_table3(d: dict[str, Any]) -> str:
    """README's 30-prototype Table 3: both readings of the source's mean, whole run and braking
    window, beside the source's figures."""
    variants = d["nrmse_variants"]
    source_table3 = d["source"]["table3"]  # the report carries the source's values
    lines = [f"{d['prototypes']} prototypes (`python bench/studies.py --only study-30` = `hil "
             f"study --prototypes {d['prototypes']} --jobs 2`, "
             f"`bench/results/study-30/report.json`, {_made_at(d)}); NRMSE [%] against the "
             f"efficient FOM of the same prototype:",
             "", "| ROM | signal | mean of per-run NRMSE, whole run / braking window | "
                 "NRMSE of the mean histories, whole run / braking window | source (mean of "
                 "30) |", "|---|---|---|---|---|"]
    for method, label in (("pce", "PCE, black box"), ("ffnn", "FFNN, black box"),
                          ("mixed", "mixed (FFNN front, PCE rear), black box")):
        if method not in variants:
            continue
        for signal in ("tau_fw", "tau_rw"):
            v = variants[method][signal]
            runs, mean_h = v["mean_of_runs"], v["of_mean_histories"]
            source = source_table3.get(method, {}).get(signal)
            lines.append(f"| {label} | {signal} | {_pct(runs['whole'])} / "
                         f"{_pct(runs['braking'])} | {_pct(mean_h['whole'])} / "
                         f"{_pct(mean_h['braking'])} | "
                         + ("-" if source is None else f"{source:g}") + " |")
    head = []
    for method, name in (("ffnn", "FFNN"), ("pce", "PCE")):
        v = variants[method]
        head.append(f"{name} tau_fw {_pct(v['tau_fw']['mean_of_runs']['whole'])} % whole run / "
                    f"{_pct(v['tau_fw']['mean_of_runs']['braking'])} % braking window, tau_rw "
                    f"{_pct(v['tau_rw']['mean_of_runs']['whole'])} % / "
                    f"{_pct(v['tau_rw']['mean_of_runs']['braking'])} %")
    lines += ["", f"Headline, black box, mean over the {d['prototypes']} prototypes: "
                  + "; ".join(head) + f" (the source: FFNN {source_table3['ffnn']['tau_fw']:g} / "
                  f"{source_table3['ffnn']['tau_rw']:g} %, PCE {source_table3['pce']['tau_fw']:g}"
                  f" / {source_table3['pce']['tau_rw']:g} % for tau_fw / tau_rw)."]
    return "\n".join(lines)


def study_table4(d: dict[str, Any]) -> str:
    """README's 30-prototype Table 4: the coupled responses, the NRMSE of the mean histories
    (the source's definition) and the mean of per-run NRMSE, whole run, beside the source."""
    variants, source = d["nrmse_variants"], d["source"]["table4"]
    methods = [m for m in ("pce", "ffnn", "mixed") if m in variants]
    lines = ["| signal | " + " | ".join(f"{m.upper() if m != 'mixed' else 'mixed'}: of mean "
                                        f"histories / mean of runs | source" for m in methods)
             + " |", "|---|" + "---|---|" * len(methods)]
    for signal in ("v", "w_fw", "w_rw", "w_en", "w_vd", "tau_en", "tau_vd"):
        cells = []
        for m in methods:
            v = variants[m][signal]
            cells.append(f"{_pct(v['of_mean_histories']['whole'])} / "
                         f"{_pct(v['mean_of_runs']['whole'])} | "
                         + (f"{source[m][signal]:g}" if signal in source.get(m, {}) else "-"))
        lines.append(f"| {signal} | " + " | ".join(cells) + " |")
    lines += ["", f"NRMSE [%] over the whole {d['duration_s']:g} s run, {d['prototypes']} "
                  f"prototypes, ROMs black box (`bench/results/study-30/report.json`, "
                  f"{_made_at(d)})."]
    return "\n".join(lines)


def compensation(d: dict[str, Any]) -> str:
    """docs/architecture.md's compensation table of one mode: v / tau_vd NRMSE per injected
    delay and scheme."""
    rows = d["rows"]
    delays = sorted({r["delay_ms"] for r in rows})
    schemes = ("none", "linear", "quadratic")
    cell = {(r["delay_ms"], r["compensate"]): r for r in rows}
    lines = ["| delay [ms] | none: v / tau_vd NRMSE [%] | linear | quadratic |",
             "|---|---|---|---|"]
    for delay in delays:
        cells = []
        for scheme in schemes:
            r = cell.get((delay, scheme))
            cells.append("-" if r is None else
                         f"{r['nrmse_pct']['v']:.4f} / {r['nrmse_pct']['tau_vd']:.4f}"
                         if r["complete"] else f"incomplete: {r['reason']}")
        lines.append(f"| {delay:g} | " + " | ".join(cells) + " |")
    lines += ["", f"`{d['meta']['command']}`, {d['duration_s']:g} s, {_made_at(d['meta'])}."]
    return "\n".join(lines)


def auth_cost(d: dict[str, Any]) -> str:
    """docs/security.md's cost per frame, plain and authenticated (p50 of batch averages)."""
    r = d["results"]
    tx, rx = r["plain_protect"]["us"]["p50"], r["plain_check"]["us"]["p50"]
    atx, arx = r["auth_protect"]["us"]["p50"], r["auth_verify"]["us"]["p50"]
    return "\n".join([
        f"`python bench/bench_auth.py` ({r['frame']}, batch-averaged over {r['per_batch']} "
        f"frames, {r['n_batches']} batches, p50; {_made_at(d['meta'])}):", "",
        "| | protect (tx) | check (rx) |", "|---|---|---|",
        f"| plain (session CRC, second-sender detector) | {tx:.2f} us | {rx:.2f} us |",
        f"| authenticated, added | {atx:.2f} us | {arx:.2f} us |",
        f"| authenticated, total | {tx + atx:.2f} us | {rx + arx:.2f} us |", "",
        f"Frame data bytes: {r['frame_bytes']['plain']} plain, {r['frame_bytes']['auth']} "
        f"authenticated."])


def realtime_runs(acceptance: dict[str, Any], campaign: dict[str, Any]) -> str:
    """README's real-time table: the acceptance script's parts and the healthy-bench campaign,
    each with the platform probe of the same minutes."""
    parts = acceptance["parts"]
    main = parts["45 s mixed run, one core busy"]
    probe = acceptance["platform"]
    rows = [
        ("45 s `hil-host --spawn-vps --brakes mixed --out`, one core kept busy "
         "(`python bench/acceptance_rt.py`)",
         f"{'complete' if main['complete'] else 'incomplete: ' + main['reason']}; feedback age "
         f"p50 {main['feedback_age_periods']['p50']:g} (max "
         f"{main['feedback_age_periods']['max']:g}); deadline misses {main['deadline_misses']} "
         f"({main['misses_pct']:.2f} %); frames lost {main['frames_lost']}; commands unanswered "
         f"{main['commands_unanswered']}; round trip p50 / p99 {main['rtt_us']['p50']:.0f} / "
         f"{main['rtt_us']['p99']:.0f} µs; compute p50 / p99 {main['compute_us']['p50']:.0f} / "
         f"{main['compute_us']['p99']:.0f} µs; NRMSE against `hil simulate --brakes mixed` v "
         f"{main['nrmse_pct']['v']:.4f} %, tau_vd {main['nrmse_pct']['tau_vd']:.3f} %; checks "
         f"failed: {_failed(main['checks'])}"),
    ]
    pce = parts["ten 2 s pce runs"]["runs"]
    rows.append(("ten 2 s `hil-host --spawn-vps --brakes pce --pacing realtime`",
                 f"{sum(r['complete'] for r in pce)} of {len(pce)} complete, frames lost "
                 f"{sum(r['frames_lost'] for r in pce)}"))
    lock = parts["lockstep transport"]
    rows.append(("10 s `--sync lockstep --pacing realtime`",
                 f"round trip p50 {lock['rtt_us']['p50']:.0f} µs, p99 "
                 f"{lock['rtt_us']['p99']:.0f} µs, frames lost {lock['frames_lost']}"))
    hand = parts["hand-started bench, two sessions"]
    rows.append(("hand-started `vps-emulator --bus auto`, two `hil-host --bus auto` sessions",
                 f"{sum(s['complete'] for s in hand['sessions'])} of {len(hand['sessions'])} "
                 f"complete, the bench "
                 + ("still running" if hand["bench_alive_after"] else "gone")))
    rows.append(("`hil latency --duration 5`, the same minutes", _probe(probe)))
    runs = campaign["results"]
    misses = [r["deadline_misses"] for r in runs]
    p99 = [r["compute_us"]["p99"] for r in runs if r.get("compute_us")]
    rtt = [r["rtt_us"]["p50"] for r in runs if r.get("rtt_us")]
    rows.append((f"healthy-bench campaign, {campaign['planned']} x {campaign['duration_s']:g} s "
                 f"`hil-host --spawn-vps --brakes {campaign['brakes']}` (`python bench/"
                 f"{campaign['command']}`)",
                 f"{campaign['complete']} of {campaign['planned']} complete, "
                 f"{campaign['false_stops']} false stops; frames lost "
                 f"{sum(r['frames_lost'] for r in runs)}; deadline misses {min(misses)}-"
                 f"{max(misses)} per run (median {statistics.median(misses):g}); feedback age "
                 f"p50 {_span([r['feedback_age_periods']['p50'] for r in runs])}; round trip p50 "
                 f"{_span(rtt)} µs; compute p99 {_span(p99)} µs (median "
                 f"{statistics.median(p99):.0f}); probe before: "
                 f"{_probe(campaign['platform_before'])}; after: "
                 f"{_probe(campaign['platform_after'])}"))
    lines = ["| what | result |", "|---|---|"] + [f"| {a} | {b} |" for a, b in rows]
    lines += ["", f"Acceptance: {_made_at(acceptance['meta'])}; campaign: "
                  f"{_made_at(campaign['meta'])}."]
    return "\n".join(lines)


def _failed(checks: dict[str, bool]) -> str:
    failed = [k for k, ok in checks.items() if not ok]
    return ", ".join(failed) if failed else "none"


def _span(values: list[float]) -> str:
    lo, hi = min(values), max(values)
    return f"{lo:.0f}" if round(lo) == round(hi) else f"{lo:.0f}-{hi:.0f}"


def _probe(p: dict[str, Any]) -> str:
    late, over = p["lateness_us"], p["over_ms"]
    p99 = f"{late['p99']:.2g}" if late["p99"] < 10 else f"{late['p99']:.0f}"
    return (f"wake-up lateness p99 {p99} µs, max {late['max'] / 1e3:.1f} ms; "
            f"{over['1']} > 1 ms, {over['3']} > 3 ms, {over['10']} > 10 ms")


#: narx_accuracy's columns: label (and what the ROM knows)
NARX_COLUMNS: dict[str, str] = {
    "perfect-static": "perfect static map",
    "narx-pce": "narx-pce (grey-box)",
    "narx-ffnn": "narx-ffnn (grey-box)",
    "pce": "static PCE, black box",
    "ffnn": "static FFNN, black box",
    "black-box narx-pce, on the FOM run's inputs": "narx-pce, black box `*`",
    "black-box narx-ffnn, on the FOM run's inputs": "narx-ffnn, black box `*`",
}


def narx_accuracy(d: dict[str, Any]) -> str:
    """README's and docs/rom.md's dynamic-ROM table: brake-torque NRMSE front / rear per
    manoeuvre and ROM."""
    table = d["nrmse_pct"]
    columns = [c for c in NARX_COLUMNS if c in next(iter(table.values()))]
    columns += [c for c in next(iter(table.values())) if c not in columns]
    lines = ["| manoeuvre (test) | " + " | ".join(NARX_COLUMNS.get(c, c) for c in columns)
             + " |", "|---|" + "---|" * len(columns)]
    for scenario, row in table.items():
        lines.append(f"| {scenario} | " + " | ".join(
            f"{row[c][0]:.2f} / {row[c][1]:.2f}" if c in row else "-" for c in columns) + " |")
    lines += ["", f"`python bench/narx_accuracy.py`, `bench/results/narx_accuracy.json`, "
                  f"{_made_at(d)}; NRMSE [%] front / rear against the coupled FOM run."]
    return "\n".join(lines)


def narx_selection(d: dict[str, Any]) -> str:
    """docs/rom.md's held-out NARX selection: validation NRMSE per brake and seed, the mean,
    the fit seconds and the choice, per candidate."""
    r = d["results"]
    seeds = " ".join(str(s) for s in r["validation"]["seeds"])
    lines = [f"| family | setting | front NRMSE [%], seeds {seeds} | rear | mean | fit front / "
             f"rear [s] | |", "|---|---|---|---|---|---|---|"]
    for family, res in r["families"].items():
        for c in res["candidates"]:
            setting = ", ".join(f"{k} {v}" for k, v in c["params"].items()
                                if k != "time_constants")
            if "bank" in c:
                setting += f", {c['bank']}"
            errs = [" ".join(f"{e:.2f}" for e in c["nrmse_pct"][b].values())
                    for b in ("front", "rear")]
            chosen = "**chosen**" if c["params"] == res["selected"] else ""
            lines.append(f"| {family} | {setting} | {errs[0]} | {errs[1]} | "
                         f"{c['mean_nrmse_pct']:.2f} | {c['fit_s']['front']:.1f} / "
                         f"{c['fit_s']['rear']:.1f} | {chosen} |")
    lines += ["", f"`python bench/narx_selection.py`, `bench/results/narx_selection.json`, "
                  f"{_made_at(d)}."]
    return "\n".join(lines)


def narx_design_test(d: dict[str, Any]) -> str:
    """docs/rom.md's rows of every NARX ROM on the dynamic-design test sequence."""
    test = d["design_test"]
    lines = ["| ROM | NRMSE [%] front / rear |", "|---|---|"]
    lines += [f"| {name} | {f:.2f} / {r:.2f} |" for name, (f, r) in test["nrmse_pct"].items()]
    lines += ["", f"Test sequence: {test['duration_s']:g} s, seed {test['seed']} "
                  f"(`bench/results/narx_accuracy.json`, {_made_at(d)})."]
    return "\n".join(lines)


def soak(d: dict[str, Any]) -> str:
    """docs/faults.md's soak result: one long faulted run's checks and counters."""
    stream, drift = d["feedback_stream"], d["miss_drift"]
    rows = [("verdict", "**OK**" if d["ok"] else "**FAILED**"),
            ("run", f"{d['minutes']:g} min at {d['rate_hz']:g} Hz, `--inject {d['inject']}` on "
                    f"both nodes; {'complete' if d['complete'] else 'ended: ' + d['reason']}, "
                    f"{d['steps']} exchanges"),
            ("deadline misses", f"{d['deadline_misses']} "
                                f"({100 * d['deadline_misses'] / max(d['steps'], 1):.2f} %); "
                                f"drift: Kendall tau {drift['kendall_tau']:.3f}, p "
                                f"{drift['p_value']:.2f} ({'none' if drift['ok'] else 'DRIFT'})"),
            ("memory after warm-up", f"host {d['rss_growth_mb']['host']:+.2f} MB, bench "
                                     f"{d['rss_growth_mb']['bench']:+.2f} MB"),
            ("missing feedback", f"runs of >= 3 periods {d['gaps_ge_3_periods']}, >= 5 "
                                 f"{d['gaps_ge_5_periods']}, all bridged; feedback age p50 "
                                 f"{d['feedback_age_periods']['p50']:g}, max "
                                 f"{d['feedback_age_periods']['max']:g}"),
            ("feedback stream", f"produced {stream['produced_by_bench']}, accepted "
                                f"{stream['accepted']}, rejected {stream['rejected']}, dropped "
                                f"{stream['dropped_by_bench']} + {stream['dropped_by_host']}, "
                                f"unread at the end {stream['unread_at_end']}; accounting "
                                + ("adds up" if all(d["consistency"].values()) else
                                   "**does not add up**"))]
    lines = ["| soak | result |", "|---|---|"] + [f"| {a} | {b} |" for a, b in rows]
    lines += ["", f"`python bench/soak.py`, `bench/results/soak.json`, {_made_at(d)}."]
    return "\n".join(lines)


def noise(*results: dict[str, Any]) -> str:
    """docs/faults.md's random-frame pairs: each mode's noisy runs against the clean runs of the
    same pairs."""
    lines = ["| mode | noisy runs complete | random frames refused per run | deadline misses "
             "noisy | clean | measured at |", "|---|---|---|---|---|---|"]
    for d in results:
        noisy = [r for r in d["runs"] if r["noise"]]
        refused = [r["frames_rejected"] for r in noisy]
        lines.append(f"| {'authenticated' if d['auth'] else 'plain'} | "
                     f"{sum(r['complete'] for r in noisy)} of {len(noisy)} | "
                     f"{min(refused)}-{max(refused)} | "
                     + ", ".join(str(m) for m in d["misses_noise"]) + " | "
                     + ", ".join(str(m) for m in d["misses_clean"]) + f" | {_made_at(d)} |")
    first = results[0]
    lines += ["", f"Random frames at {first['noise_hz_per_id']:g} Hz on every host and bench ID "
                  f"from the first frame on, {first['duration_s']:g} s runs `hil-host "
                  f"--spawn-vps`, each noisy run paired with a clean one, order alternating "
                  f"(`python bench/bench_noise.py --pairs N [--auth]`)."]
    return "\n".join(lines)


def fmu_agreement(d: dict[str, Any]) -> str:
    """docs/fmi.md's FMU-built against native front-brake PCE."""
    a = d["results"]["agreement"]
    t3 = a["table3_tau_fw_nrmse_pct"]
    rows = [("design points", f"{'the same' if a['same_points'] else '**not the same**'}; "
                              f"zeros in the dead zone {a['design_zeros'][0]} native, "
                              f"{a['design_zeros'][1]} FMU; settled torques at most "
                              f"{a['design_max_rel_diff']:.2g} apart (relative)"),
            ("basis and coefficients",
             ("the same basis" if a["same_basis"] else "**another basis**")
             + f"; coefficients at most {a['coef_max_rel_diff']:.2g} apart relative "
               f"({a['coef_max_diff_rel_to_largest']:.2g} of the largest)"),
            ("dead zone", f"learned from the data {a['data_dead_zone_N']:.3f} N; the FOM's own "
                          f"cut-off force (grey-box, for reference) "
                          f"{a['fom_cutoff_N_grey_box_reference']:.3f} N"),
            ("Table 3, tau_fw", f"{t3['native']:.6f} % native, {t3['fmu']:.6f} % through the "
                                f"FMU ({a['table3_diff_points']:.2g} points apart)")]
    lines = ["| | FMU-built against native |", "|---|---|"] + [f"| {x} | {y} |" for x, y in rows]
    lines += ["", f"`python bench/bench_fmu.py`, section `agreement` of "
                  f"`bench/results/fmu.json`, {_made_at(d)}; the FMU design took "
                  f"{a['design_s']:.0f} s."]
    return "\n".join(lines)


def fmu_costs(d: dict[str, Any]) -> str:
    """docs/fmi.md's costs: the exported C evaluators, one co-simulation step, the kernel."""
    r = d["results"]
    lines = ["| exported C evaluator, per call | C wall [ns] | C CPU [ns] | numba [ns] |",
             "|---|---|---|---|"]
    for name, c in r["c_eval"].items():
        lines.append(f"| {name} | {c['c_ns_per_call']:.0f} | {c['c_cpu_ns_per_call']:.0f} | "
                     f"{1e3 * c['numba_us_per_call']:.0f} |")
    lines += ["", "| one co-simulation step (set, doStep, get) | FMPy API [µs CPU] | adapter | "
                  "raw library calls |", "|---|---|---|---|"]
    for name, c in r["fmu_step"].items():
        lines.append(f"| {name} | {c['fmpy_cpu_us']:.1f} | {c['adapter_cpu_us']:.1f} | "
                     f"{c['raw_cpu_us']:.1f} |")
    k = r["kernel"]
    lines += ["", "| brakes inside the host kernel | µs per exchange |", "|---|---|"]
    lines += [f"| {name} | {v['brakes_us_per_exchange']:.1f} |" for name, v in k.items()
              if isinstance(v, dict)]
    lines += ["", f"FMU run equal to the native run bit for bit: "
                  f"{'yes' if k['fmu_equals_native_bit_for_bit'] else '**no**'} "
                  f"({k['duration_s']:g} s run). `python bench/bench_fmu.py`, "
                  f"`bench/results/fmu.json`, {_made_at(d)}."]
    return "\n".join(lines)


def demo_runs(d: dict[str, Any]) -> str:
    """README's demo table: each `make demo` of one fresh clone, its verdict and error split."""
    signals = ("v", "tau_vd", "tau_fw", "tau_rw")
    lines = ["| run | exit | complete (rows) | verdict | deadline misses | warnings | "
             + " | ".join(f"{s} total = coupling + ROM [%]" for s in signals) + " |",
             "|---|---|---|---|---|---|" + "---|" * len(signals)]
    for i, run in enumerate(d["runs"], 1):
        criteria = {c["name"]: c for c in (run.get("verdict") or {}).get("criteria", [])}
        misses = criteria.get("deadline_miss_rate", {}).get("figure")
        warned = ", ".join(f"{n} {c['figure']:g}" + (f" {c['unit']}" if c["unit"] else "")
                           for n, c in criteria.items() if c["status"] != "ok") or "none"
        split = run.get("split") or {}
        nrmse = {part: {s["name"]: s["nrmse_pct"] for s in split[part]["signals"]}
                 for part in ("total", "coupling", "rom") if part in split}
        cells = [f"{nrmse['total'][s]:.3f} = {nrmse['coupling'][s]:.3f} + {nrmse['rom'][s]:.3f}"
                 if len(nrmse) == 3 and s in nrmse["total"] else "-" for s in signals]
        lines.append(f"| {i} | {run['exit_code']} | "
                     + (f"yes ({run['rows']})" if run["complete"] else
                        f"**no**: {run.get('reason', '')}")
                     + f" | {run.get('verdict_status') or '-'} | "
                     + ("-" if misses is None else f"{misses:.2f} %")
                     + f" | {warned} | " + " | ".join(cells) + " |")
    done = sum(r["exit_code"] == 0 and r["complete"] for r in d["runs"])
    lines += ["", f"{done} of {len(d['runs'])} completed; `python bench/demo_runs.py --runs "
                  f"{len(d['runs'])}`, {_made_at(d)}."]
    return "\n".join(lines)


def exchange_breakdown(d: dict[str, Any]) -> str:
    """docs/realtime.md: where an exchange's time goes on both nodes, per tree (before/after)."""
    trees = d["trees"]
    labels = list(trees)
    header = ["node", "phase"]
    for label in labels:
        header += [f"{label} p50 [µs]", f"{label} p99 [µs]"]
    rows = []
    for node in ("host", "bench"):
        phases: list[str] = []
        for label in labels:
            phases += [p for p in trees[label]["breakdown_us"][node] if p not in phases]
        for phase in phases:
            row = [node, f"**{phase}**" if phase == "total" else phase]
            for label in labels:
                cell = trees[label]["breakdown_us"][node].get(phase) or {}
                row += [_f(cell.get("p50")), _f(cell.get("p99"))]
            rows.append(row)
    lines = [f"`{d['command']}`, {d['runs_per_tree']} runs per tree, interleaved; each figure "
             f"the median over the runs of the run's p50 / p99.", ""]
    for label in labels:
        t = trees[label]
        extra = f" `{t['extra_args']}`" if t.get("extra_args") else ""
        misses = ", ".join(map(str, t["deadline_misses"]))
        lines.append(f"- **{label}**: revision `{t['revision'][:7]}`{extra}; {t['complete']} of "
                     f"{t['runs']} complete; deadline misses {misses}; host compute p50 / p99 "
                     f"{_f(t['compute_p50_us'])} / {_f(t['compute_p99_us'])} µs; round trip "
                     f"p50 {_f(t['rtt_p50_us'], 0)} µs")
    return _captioned(lines, header, rows, d)


def frame_path(d: dict[str, Any]) -> str:
    """docs/realtime.md: what each piece of the per-frame path costs, warm and after a sleep."""
    r = d["results"]
    header = ["piece", "warm p50 [µs]", "warm p99 [µs]", "after a sleep p50 [µs]",
              "after a sleep p99 [µs]"]
    rows = []
    for entry in r["pieces"].values():
        warm, cold = entry["warm"]["us"], entry["after_sleep"]["us"]
        rows.append([entry["what"], _f(warm["p50"]), _f(warm["p99"]), _f(cold["p50"]),
                     _f(cold["p99"])])
    n_warm = next(iter(r["pieces"].values()))["warm"]["us"]["n"]
    n_cold = next(iter(r["pieces"].values()))["after_sleep"]["us"]["n"]
    head = (f"`python bench/frame_path.py`: each piece timed alone, {n_warm} calls in a row "
            f"(warm) and {n_cold} calls each after a {r['sleep_s'] * 1e3:g} ms sleep, on the "
            f"{r['bus']} bus.")
    return _captioned([head], header, rows, d)


def platform_floor(d: dict[str, Any]) -> str:
    """docs/realtime.md: the exchange with nothing but the exchange, in C and in Python."""
    r = d["results"]
    header = ["rate", "implementation", "spin window", "runs meeting", "misses [%]",
              "unanswered [%]", "host p50 / p99 [µs]", "round trip p50 / p99 [µs]"]
    rows = []
    for rate, variants in r["rates"].items():
        for name, e in variants.items():
            impl, spin = name.split("-")
            m = e["median"]
            rows.append([f"{int(rate) // 1000} kHz", "C" if impl == "c" else "Python",
                         "polls the bus" if spin == "poll" else "reads the clock",
                         f"{e['meeting']} / {len(e['runs'])}", _f(m["miss_pct"], 3),
                         _f(m["unanswered_pct"], 3),
                         f"{_f(m['host_us_p50'])} / {_f(m['host_us_p99'])}",
                         f"{_f(m['rtt_us_p50'])} / {_f(m['rtt_us_p99'])}"])
    runs = next(iter(next(iter(r["rates"].values())).values()))["runs"]
    head = (f"`python bench/platform_floor.py`: {len(runs)} runs of {r['seconds']:g} s per "
            f"row, interleaved, spin window {r['spin_us']} µs (capped at a tenth of the "
            f"period); medians over the runs of each run's figure; \"meeting\": misses "
            f"<= 0.5 %, unanswered <= 1 %, feedback age p50 1.")
    return _captioned([head], header, rows, d)


def rate_campaign(d: dict[str, Any]) -> str:
    """docs/realtime.md: real time at higher exchange rates against the acceptance."""
    lim = d["limits"]
    header = ["rate", "runs meeting all", "complete", "false stops", "misses [%]",
              "unanswered [%]",
              "age p50", "NRMSE v / tau_vd [%]", "host compute p50 / p99 [µs]",
              "round trip p50 [µs]", "recorder calls forced", "what was missed"]
    rows = []
    for rate, e in d["rates"].items():
        runs = e["results"]
        done = [r for r in runs if r["complete"]]

        def span(key: str, sub: str | None = None, runs: list = done) -> str:
            values = [(r.get(key) or {}).get(sub) if sub else r.get(key) for r in runs]
            values = [v for v in values if v is not None]
            if not values:
                return "-"
            lo, hi = min(values), max(values)
            return _f(lo, 2) if lo == hi else f"{_f(lo, 2)}-{_f(hi, 2)}"
        nrmse = " / ".join(span("nrmse_pct", name) for name in ("v", "tau_vd"))
        counts: dict[str, int] = {}
        for r in runs:
            for m in r["missed"]:
                kind = " ".join(m.split(":")[0].split()[:2 if m.startswith(("NRMSE", "age"))
                                                       else 1])
                counts[kind] = counts.get(kind, 0) + 1
        missed = [f"{kind} ({n} runs)" for kind, n in counts.items()]
        rows.append([f"{rate} Hz", f"{e.get('met', 0)} of {len(runs)}",
                     f"{len(done)} of {len(runs)}", str(e.get("false_stops", "-")),
                     span("misses_pct"), span("unanswered_pct"),
                     span("feedback_age_periods", "p50"), nrmse,
                     f"{span('compute_us', 'p50')} / {span('compute_us', 'p99')}",
                     span("rtt_us", "p50"), span("writer_calls_forced"),
                     ", ".join(missed) or "nothing"])
    first = next(iter(d["rates"].values()))
    head = (f"`{first['command']}` ({d['runs_per_rate']} x {d['duration_s']:g} s per rate, each "
            f"after `hil latency` at its rate; against `{first['reference']['command']}` at "
            f"the same period). Acceptance per run: complete, misses <= {lim['misses_pct']} %, "
            f"unanswered <= {lim['unanswered_pct']} %, feedback age p50 {lim['age_p50']}, NRMSE "
            f"v <= {lim['nrmse_v_pct']} %, tau_vd <= {lim['nrmse_tau_vd_pct']} %. A stop is "
            f"false unless the host itself had not run for the bench's watchdog before it.")
    return _captioned([head], header, rows, d)


# --------------------------------------------------------------------------- the registry
@dataclass(frozen=True)
class Table:
    """One quoted table: the JSONs it is made from, its renderer, the documents quoting it."""

    name: str
    sources: tuple[str, ...]
    render: Callable[..., str]
    documents: tuple[str, ...]


def _bench(name: str, render: Callable[[dict[str, Any]], str]) -> Table:
    return Table(name, (f"bench/results/{name}.json",), render, ("bench/README.md",))


TABLES: tuple[Table, ...] = (
    _bench("kernels", table_kernels),
    _bench("rom_eval", table_rom_eval),
    _bench("runs", table_runs),
    _bench("bus", table_bus),
    _bench("realtime", table_realtime),
    Table("readme-timing", ("bench/results/runs.json",), readme_timing, ("README.md",)),
    Table("table3-nominal", ("bench/results/dead_zone.json",), table3_nominal, ("README.md",)),
    Table("table3-variants", ("bench/results/dead_zone.json",), table3_variants,
          ("docs/rom.md",)),
    Table("study-table3", ("bench/results/study-30/report.json",), study_table3,
          ("README.md",)),
    Table("study-table4", ("bench/results/study-30/report.json",), study_table4,
          ("README.md",)),
    Table("convergence-pce", ("bench/results/convergence/front-pce.json",
                              "bench/results/convergence/rear-pce.json"), convergence,
          ("docs/rom.md",)),
    Table("convergence-ffnn", ("bench/results/convergence/front-ffnn.json",
                               "bench/results/convergence/rear-ffnn.json"), convergence,
          ("docs/rom.md",)),
    Table("exchange-periods", ("bench/results/exchange_periods.json",), exchange_periods,
          ("docs/study.md",)),
    Table("compensation-lockstep", ("bench/results/compensation.lockstep.json",), compensation,
          ("docs/architecture.md",)),
    Table("compensation-realtime", ("bench/results/compensation.realtime.json",), compensation,
          ("docs/architecture.md",)),
    Table("auth-cost", ("bench/results/auth.json",), auth_cost, ("docs/security.md",)),
    Table("narx", ("bench/results/narx_accuracy.json",), narx_accuracy,
          ("README.md", "docs/rom.md")),
    Table("narx-selection", ("bench/results/narx_selection.json",), narx_selection,
          ("docs/rom.md",)),
    Table("narx-design-test", ("bench/results/narx_accuracy.json",), narx_design_test,
          ("docs/rom.md",)),
    Table("soak", ("bench/results/soak.json",), soak, ("docs/faults.md",)),
    Table("noise", ("bench/results/noise.json", "bench/results/noise.auth.json"), noise,
          ("docs/faults.md",)),
    Table("fmu-agreement", ("bench/results/fmu.json",), fmu_agreement, ("docs/fmi.md",)),
    Table("fmu-costs", ("bench/results/fmu.json",), fmu_costs, ("docs/fmi.md",)),
    Table("demo-runs", ("bench/results/demo_runs.json",), demo_runs, ("README.md",)),
    Table("realtime-runs", ("bench/results/acceptance_rt.json", "bench/results/campaign.json"),
          realtime_runs, ("README.md",)),
    Table("exchange-breakdown", ("bench/results/exchange_breakdown.json",), exchange_breakdown,
          ("docs/realtime.md",)),
    Table("rate-campaign", ("bench/results/rate_campaign.json",), rate_campaign,
          ("docs/realtime.md",)),
    Table("frame-path", ("bench/results/frame_path.json",), frame_path, ("docs/realtime.md",)),
    Table("platform-floor", ("bench/results/platform_floor.json",), platform_floor,
          ("docs/realtime.md",)),
)


def markers(name: str) -> tuple[str, str]:
    return f"<!-- bench:{name}:start -->", f"<!-- bench:{name}:end -->"


def render(table: Table, root: Path = ROOT) -> str:
    """The table from its JSONs; a missing source says which command writes it."""
    docs = []
    for source in table.sources:
        path = root / source
        if not path.exists():
            return f"_no results yet: `{source}` is written by `make results`_"
        docs.append(json.loads(path.read_text()))
    try:
        return table.render(*docs).strip("\n")
    except (KeyError, TypeError, ValueError, IndexError, ZeroDivisionError) as err:
        return (f"_could not render {', '.join(table.sources)} ({type(err).__name__}: {err}): "
                f"written by an older script; `make results` writes it anew_")


def quoted(text: str, name: str) -> str | None:
    """What a document holds between the table's markers (None: no markers)."""
    start, end = markers(name)
    i, j = text.find(start), text.find(end)
    if i < 0 or j < i:
        return None
    return text[i + len(start):j].strip("\n")


def replace(text: str, name: str, body: str) -> str:
    start, end = markers(name)
    i, j = text.find(start), text.find(end)
    if i < 0 or j < i:
        raise SystemExit(f"tables: the document has no {start} ... {end} pair")
    return text[:i + len(start)] + "\n" + body + "\n" + text[j:]


def write_all(root: Path = ROOT, tables: tuple[Table, ...] = TABLES) -> list[str]:
    """Write every table into its documents; the ``document: table`` pairs that changed."""
    changed = []
    for table in tables:
        body = render(table, root)
        for document in table.documents:
            path = root / document
            text = path.read_text()
            new = replace(text, table.name, body)
            if new != text:
                path.write_text(new)
                changed.append(f"{document}: {table.name}")
    return changed


def differing(root: Path = ROOT, tables: tuple[Table, ...] = TABLES) -> list[str]:
    """The ``document: table`` pairs whose quoted table is not what its JSON gives."""
    out = []
    for table in tables:
        body = render(table, root)
        for document in table.documents:
            if quoted((root / document).read_text(), table.name) != body:
                out.append(f"{document}: {table.name}")
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--check", action="store_true",
                   help="change nothing; exit 1 naming every table that differs from its JSON")
    args = p.parse_args(argv)
    if args.check:
        stale = differing()
        for item in stale:
            print(f"differs from its JSON: {item}", file=sys.stderr)
        return 1 if stale else 0
    for item in write_all():
        print(f"written {item}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
