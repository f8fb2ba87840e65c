"""What the kernel did to the two real-time loops during ``hil-host`` runs: CPU share, CPUs,
real-time throttling and steal time.

Per run, one ``hil-host --spawn-vps --pacing realtime --json --quiet`` (``--out`` on) while this
script samples, every 50 ms, the scheduler's per-CPU real-time accounting (``rt_time`` and
``rt_throttled`` of ``/sys/kernel/debug/sched/debug``: the CPU's real-time work in the current
``sched_rt_period_us``, and whether the kernel throttles it for having reached
``sched_rt_runtime_us``) and the per-CPU ``steal`` of ``/proc/stat`` (time the hypervisor took
the virtual CPU away), and every 250 ms each thread's scheduler run time, runqueue wait and CPU
(``/proc/<pid>/task/<tid>/schedstat`` and ``stat``) of the host, the bench and the recording
process. Per thread that ran under SCHED_FIFO: its share of a CPU over the real-time part of the
run, its worst 250 ms, the CPUs it ran on. Per CPU: the largest ``rt_time`` seen and the samples
that found it throttled, with the times of the throttling and of steal jumps.

The debug file needs root and a mounted debugfs (``mount -t debugfs none /sys/kernel/debug``);
without it the thread figures and steal are still taken and ``rt`` says why not.

    python bench/sched_trace.py [--rate 5000] [--runs 1] [--duration 45] [--cpu none|auto]
        [--brakes mixed] [--quick]

Writes ``bench/results/sched_trace.json`` (``results/bench-quick/`` with ``--quick``).
"""

from __future__ import annotations

import itertools
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

from hil.link.steal import cpu_steal_ms

import _timing as T  # noqa: N812  (puts the repository root on sys.path)

SCHED_DEBUG = Path("/sys/kernel/debug/sched/debug")
RT_SAMPLE_S = 0.05
THREAD_SAMPLE_S = 0.25
SCHED_FIFO = 1
_RT_RQ = re.compile(r"rt_rq\[(\d+)\]:/\n.*?rt_throttled\s+:\s+(\d+)\n\s+\.rt_time\s+:\s+([\d.]+)",
                    re.S)


def rt_accounting(text: str) -> dict[int, tuple[int, float]]:
    """Per CPU: (throttled 0/1, real-time work in the current period [ms]) from the scheduler's
    debug file.

    Examples
    --------
    >>> rt_accounting("rt_rq[1]:/\\n  .rt_nr_running : 1\\n  .rt_throttled : 1\\n"
    ...               "  .rt_time : 950.2\\n")
    {1: (1, 950.2)}
    """
    return {int(cpu): (int(thr), float(ms)) for cpu, thr, ms in _RT_RQ.findall(text)}


def _family(pid: int) -> list[int]:
    """``pid`` and its descendants."""
    out = [pid]
    try:
        for task in os.listdir(f"/proc/{pid}/task"):
            for child in Path(f"/proc/{pid}/task/{task}/children").read_text().split():
                out += _family(int(child))
    except OSError:
        pass
    return out


def _threads(pids: list[int]) -> dict[str, tuple[int, int, int, int, str]]:
    """Per ``pid/tid``: run ns, runqueue wait ns, CPU, policy, the process's command."""
    rows: dict[str, tuple[int, int, int, int, str]] = {}
    for pid in pids:
        try:
            command = Path(f"/proc/{pid}/cmdline").read_text().replace("\0", " ").strip()
            for tid in os.listdir(f"/proc/{pid}/task"):
                base = f"/proc/{pid}/task/{tid}"
                run, wait, _ = map(int, Path(f"{base}/schedstat").read_text().split())
                stat = Path(f"{base}/stat").read_text()
                fields = stat[stat.rindex(")") + 2:].split()
                rows[f"{pid}/{tid}"] = (run, wait, int(fields[36]), int(fields[38]), command)
        except (OSError, ValueError, IndexError):
            continue
    return rows


class _RtSampler(threading.Thread):
    """Per-CPU real-time accounting and steal every RT_SAMPLE_S while ``proc`` runs."""

    def __init__(self, proc: subprocess.Popen[str], t0: float) -> None:
        super().__init__(daemon=True, name="rt-sampler")
        self.proc, self.t0 = proc, t0
        self.max_rt_ms: dict[int, float] = {}
        self.throttled_samples: dict[int, int] = {}
        self.events: list[dict[str, Any]] = []
        self.problem = ""

    def run(self) -> None:
        last_steal = cpu_steal_ms()
        while self.proc.poll() is None:
            t = round(time.monotonic() - self.t0, 2)
            try:
                rt = rt_accounting(SCHED_DEBUG.read_text())
            except OSError as err:
                self.problem = f"{SCHED_DEBUG}: {err.strerror or err} (root and debugfs needed)"
                rt = {}
            for cpu, (throttled, ms) in rt.items():
                self.max_rt_ms[cpu] = max(self.max_rt_ms.get(cpu, 0.0), ms)
                if throttled:
                    self.throttled_samples[cpu] = self.throttled_samples.get(cpu, 0) + 1
                    self.events.append({"t_s": t, "cpu": cpu, "throttled_at_rt_ms": ms})
            steal = cpu_steal_ms()
            for cpu, ms in steal.items():
                if ms - last_steal.get(cpu, ms) >= 20.0:
                    self.events.append({"t_s": t, "cpu": cpu,
                                        "steal_ms": round(ms - last_steal[cpu], 1)})
            last_steal = steal
            time.sleep(RT_SAMPLE_S)


def process_label(command: str) -> str:
    """The program of a command line: the module after ``-m``, else the script's name.

    Examples
    --------
    >>> process_label("/opt/venv/bin/python /opt/venv/bin/hil-host --spawn-vps")
    'hil-host'
    >>> process_label("python -m vps_emulator --bus auto")
    'vps_emulator'
    """
    words = command.split()[1:]  # after the interpreter
    if words[:1] == ["-m"] and len(words) > 1:
        return words[1]
    return Path(words[0]).name if words else "?"


def _thread_figures(samples: list[tuple[float, dict[str, tuple[int, int, int, int, str]]]]
                    ) -> list[dict[str, Any]]:
    """Per thread that ran under SCHED_FIFO: CPU share and runqueue wait over the samples that
    found it so, its worst sample interval, the CPUs seen."""
    series: dict[str, list[tuple[float, int, int, int, int, str]]] = {}
    for t, rows in samples:
        for key, row in rows.items():
            series.setdefault(key, []).append((t, *row))
    out = []
    for key, rows in sorted(series.items()):
        fifo = [r for r in rows if r[4] == SCHED_FIFO]
        if len(fifo) < 3:
            continue
        span_ns = (fifo[-1][0] - fifo[0][0]) * 1e9
        steps = [(b[1] - a[1]) / ((b[0] - a[0]) * 1e9) for a, b in itertools.pairwise(fifo)
                 if b[0] > a[0]]
        out.append({"thread": key, "process": process_label(fifo[-1][5]),
                    "cpu_share_pct": round(100 * (fifo[-1][1] - fifo[0][1]) / span_ns, 1),
                    "runqueue_wait_pct": round(100 * (fifo[-1][2] - fifo[0][2]) / span_ns, 2),
                    "worst_interval_pct": round(100 * max(steps), 1),
                    "cpus": sorted({r[3] for r in fifo})})
    return out


def one_run(args: Any, out: Path) -> dict[str, Any]:
    """One traced ``hil-host`` run: its summary's figures and what the kernel did."""
    out.unlink(missing_ok=True)
    cmd = [*T.tool_command("hil-host"), "--spawn-vps", "--brakes", args.brakes, "--pacing",
           "realtime", "--exchange-rate", f"{args.rate:g}", "--duration", f"{args.duration:g}",
           "--cpu", args.cpu, "--json", "--quiet", "--out", str(out), "--roms", str(T.ROMS_DIR)]
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, cwd=T.ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    sampler = _RtSampler(proc, t0)
    sampler.start()
    samples = []
    while proc.poll() is None:
        samples.append((time.monotonic() - t0, _threads(_family(proc.pid))))
        time.sleep(THREAD_SAMPLE_S)
    stdout, stderr = proc.communicate()
    sampler.join(timeout=2.0)
    s = T.last_json(stdout) or {}
    return {"exit_code": proc.returncode, "complete": bool(s.get("complete")),
            "reason": s.get("reason", "" if s else stderr.strip()[-400:]),
            "deadline_misses": s.get("deadline_misses"),
            "commands_unanswered": s.get("commands_unanswered"),
            "compute_us": s.get("compute_us"), "lateness_us": s.get("lateness_us"),
            "own_stall_ms": s.get("own_stall_ms"), "cpu_steal_ms": s.get("cpu_steal_ms"),
            "cpu": s.get("cpu"), "threads": _thread_figures(samples),
            "rt": {"max_rt_time_ms": {str(c): round(v, 1) for c, v in sampler.max_rt_ms.items()},
                   "throttled_samples": {str(c): n for c, n in
                                         sampler.throttled_samples.items()},
                   "events": sampler.events, "problem": sampler.problem}}


def main(argv: list[str] | None = None) -> int:
    p = T.host_runs_parser(__doc__.splitlines()[0], runs=1)
    p.add_argument("--rate", type=float, default=5000.0, help="exchange rate [Hz]")
    p.add_argument("--cpu", default="none", help="hil-host --cpu (none, auto or a CPU)")
    args = T.host_runs_arguments(p, argv)
    if args.quick:
        args.runs, args.duration = 1, 5.0
    meta = T.run_meta()
    runs = []
    with tempfile.TemporaryDirectory(prefix="sched-") as scratch:
        for i in range(args.runs):
            run = one_run(args, Path(scratch) / "run.h5")
            runs.append(run)
            shares = ", ".join(f"{t['process']} {t['cpu_share_pct']} % on CPU "
                               f"{','.join(map(str, t['cpus']))}" for t in run["threads"])
            print(f"run {i + 1}/{args.runs}: complete {run['complete']}, misses "
                  f"{run['deadline_misses']}, unanswered {run['commands_unanswered']}; "
                  f"{shares}; rt_time max {run['rt']['max_rt_time_ms']} ms, throttled "
                  f"{run['rt']['throttled_samples'] or 0}{run['rt']['problem'] and '; '}"
                  f"{run['rt']['problem']}", flush=True)
    T.write_result(T.result_path("sched_trace", args.quick),
                   meta, {"rate_hz": args.rate, "duration_s": args.duration, "cpu": args.cpu,
                          "runs": runs})
    return 0 if all(r["exit_code"] is not None for r in runs) else 1


if __name__ == "__main__":
    sys.exit(main())
