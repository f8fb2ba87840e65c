"""`hil demo` (= `make demo`): the main job on the embedded defaults.

1. builds the brake ROMs if missing (cached under results/roms);
2. starts the eCVT bench emulator as a child process and the host in real time on the default bus
   (vcan0 if present, else udp_multicast on the interface-local group, on a port of their own),
   with ROM brakes (mixed: FFNN front, PCE rear), for the 45 s scenario;
3. writes results/demo/run.h5, run.rrd and frames.blf;
4. prints the delay summary and the NRMSE against the offline FOM reference (computed once and
   cached as results/demo/reference-fom.h5).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from hil.commands._common import positive_float
from hil.host.signals import TABLE3_SIGNALS, TABLE4_SIGNALS
from models.scenario import SCENARIO_DURATION_S

DEMO_BRAKES = "mixed"
#: how long `hil demo` probes the platform's wake-up lateness first [s]
LATENCY_PROBE_S = 3.0


def _reference(out_dir: Path, duration: float, roms_dir: Path) -> dict[str, np.ndarray]:
    from hil.host.recording.hdf5 import read_recording
    from hil.offline.simulate import simulate
    from models.parameters import PrototypeParameters

    path = out_dir / "reference-fom.h5"
    if path.exists():
        data, attrs = read_recording(path)
        if attrs.get("complete") and abs(float(attrs.get("duration_s", -1)) - duration) < 1e-9:
            return data
    print(f"computing the offline FOM reference ({duration:g} s scenario) ...", flush=True)
    result = simulate(PrototypeParameters.nominal(), "fom", duration=duration, out=path,
                      roms_dir=roms_dir, progress=True)
    print(f"  FOM offline compute {result.compute_s:.1f} s "
          f"(realtime factor {result.realtime_factor:.2f})")
    return result.signals


def add_parser(sub: argparse._SubParsersAction) -> None:
    demo = sub.add_parser("demo", help="the main job on the embedded defaults")
    demo.add_argument("--out", type=Path, default=Path("results") / "demo",
                      help="directory of run.h5, run.rrd, frames.blf, summary.png (replaced)")
    demo.add_argument("--duration", type=positive_float("--duration", 0.0, SCENARIO_DURATION_S),
                      default=SCENARIO_DURATION_S,
                      help="simulated time [s] of the real-time run")


def run(args: argparse.Namespace) -> int:
    """Run the demo; exit code 1 if the real-time run ended early."""
    from hil.host.loop import Host, HostConfig
    from hil.offline.roms import DEFAULT_ROMS_DIR, brake_slots
    from models.rom.metrics import nrmse_pct

    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    roms_dir = DEFAULT_ROMS_DIR
    _platform_line()
    print("1/3 brake ROMs (built once, then cached) ...", flush=True)
    slots = brake_slots(DEMO_BRAKES, roms_dir, progress=True)  # lines when not a terminal
    config = HostConfig(bus="auto", brakes=DEMO_BRAKES, duration=args.duration, overwrite=True,
                        pacing="realtime", spawn_vps=True, out=out / "run.h5",
                        rerun_file=out / "run.rrd", log_frames=out / "frames.blf",
                        progress=sys.stderr.isatty())
    print(f"2/3 real-time run: host + vps-emulator, {DEMO_BRAKES} ROM brakes, "
          f"{args.duration:g} s at 1 kHz ...", flush=True)
    with Host(config, slots, notify=lambda text: print(f"    {text}", flush=True)) as host:
        print(f"    bus: {host.bus_spec}", flush=True)
        result = host.run()
    s = result.summary()
    print(f"    complete={s['complete']}  exchanges={s['steps']}  "
          f"deadline misses={s['deadline_misses']}  scheduler={s['sched']}")
    print(f"    frames sent/received/lost/rejected: {s['frames_sent']}/{s['frames_received']}/"
          f"{s['frames_lost']}/{s['frames_rejected']}")
    for key in ("rtt_us", "compute_us", "lateness_us"):
        v = s[key]
        print(f"    {key:<12} p50 {_fmt(v.get('p50'))}  p99 {_fmt(v.get('p99'))}  "
              f"max {_fmt(v.get('max'))}")
    age = s["feedback_age_periods"]
    print(f"    feedback age [periods] p50 {_fmt(age.get('p50'))}  max {_fmt(age.get('max'))}")
    print("3/3 NRMSE against the offline FOM reference "
          "(RMSE / (max - min of the reference) x 100, on the 1 ms grid):", flush=True)
    reference = _reference(out, args.duration, roms_dir)
    n = min(len(reference["t"]), len(result.signals["t"]))
    if not result.complete:
        print(f"    (the run ended early: compared over its first {n / 1000:g} s only)")
    for name in (*TABLE4_SIGNALS, *TABLE3_SIGNALS):
        value = nrmse_pct(reference[name][:n], result.signals[name][:n])
        shown = f"{value:7.3f} %" if np.isfinite(value) else "    n/a (reference constant)"
        print(f"    {name:<7} {shown}")
    from hil.offline.plot import plot_run

    png = plot_run(out / "run.h5", against=out / "reference-fom.h5", out=out / "summary.png")
    print(f"summary picture: {png}")
    print(f"recordings in {out}/ (run.h5, run.rrd, frames.blf)")
    print(f"open the Rerun recording with:  rerun {out / 'run.rrd'}   "
          f"(from the venv: .venv/bin/rerun {out / 'run.rrd'})")
    if not result.complete:
        sys.stderr.write(f"hil demo: real-time run incomplete: {result.reason}\n")
        return 1
    return 0


def _platform_line() -> None:
    """`hil latency` for a few seconds first: the stalls the run must ride through."""
    from hil.commands.latency import one_line
    from hil.link.latency import probe

    print(f"0/3 platform: {one_line(probe(1000.0, LATENCY_PROBE_S).summary())}", flush=True)


def _fmt(value: float | None) -> str:
    return "   n/a" if value is None else f"{value:8.1f}"
