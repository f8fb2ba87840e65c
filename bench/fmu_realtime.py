"""FMUs in the real-time loop: the two checks, each as a user types it, with its verdict.

1. ROM FMUs as the host's brakes: the front and rear PCE artifacts exported with
   ``hil rom export``, then a 45 s ``hil-host --spawn-vps --pacing realtime --brakes
   fmu:front.fmu,rear.fmu --out`` run; target: complete, deadline misses <= 0.5 % of the
   exchanges; its NRMSE against the same ROMs as built-in brakes (``--brakes pce``, same
   command) on v and tau_vd, and the per-exchange brake cost (``substructure_us``) of both;
2. the bench as an FMU: ``hil fmu export-model ecvt``, then a hand-started ``vps-emulator
   --bus auto --mode lockstep --fmu ecvt.fmu`` behind a 45 s ``hil-host --bus auto --sync
   lockstep --pacing realtime --out`` run, and the same with the built-in bench; target: both
   complete, NRMSE of v and tau_vd <= 0.1 %; the same pair in free sync is reported (two
   free-sync runs differ by their exchanges' timing whatever the bench).

Writes ``bench/results/fmu_realtime.json``; exit 0 when every check passed. Run it on a quiet
machine (real time).

    python bench/fmu_realtime.py [--duration 45] [--brakes-rom pce]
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

SIGNALS = ("v", "tau_vd")


def _host(duration: float, *args: str) -> dict[str, Any]:
    """A real-time host run's summary, with the command line (the report says what was run)."""
    cmd = [*T.tool_command("hil-host"), "--pacing", "realtime", "--duration", str(duration),
           *args, "--json", "--quiet"]
    return {**T.tool_json(cmd, timeout=duration * 4 + 120), "command": " ".join(cmd)}


def _nrmse(ref: Path, run: Path) -> dict[str, float | None]:
    try:
        a, _ = read_recording(ref)
        b, _ = read_recording(run)
    except (OSError, KeyError, ValueError):
        return dict.fromkeys(SIGNALS)
    n = min(len(a["t"]), len(b["t"]))
    return {k: round(float(nrmse_pct(a[k][:n], b[k][:n])), 5) for k in SIGNALS}


def _summary(s: dict[str, Any]) -> dict[str, Any]:
    steps = max(int(s.get("steps") or 0), 1)
    return {"complete": s.get("complete"), "reason": s.get("reason"), "steps": s.get("steps"),
            "deadline_misses": s.get("deadline_misses"),
            "misses_pct": round(100.0 * (s.get("deadline_misses") or 0) / steps, 3),
            "brakes_us": (s.get("substructure_us") or {}).get("brakes"),
            "command": s.get("command")}


def rom_brakes(work: Path, duration: float, method: str) -> dict[str, Any]:
    from hil.offline.rom_fmu import export_rom_fmu
    from hil.offline.roms import ensure_rom

    fmus = [export_rom_fmu(ensure_rom(b, method, T.ROMS_DIR, progress=False).path,
                           work / f"{b}.fmu")["path"] for b in ("front", "rear")]
    fmu = _host(duration, "--spawn-vps", "--brakes", f"fmu:{fmus[0]},{fmus[1]}",
                "--roms", str(T.ROMS_DIR), "--out", str(work / "fmu_brakes.h5"))
    builtin = _host(duration, "--spawn-vps", "--brakes", method, "--roms", str(T.ROMS_DIR),
                    "--out", str(work / "builtin_brakes.h5"))
    res = {"fmu": _summary(fmu), "builtin": _summary(builtin),
           "nrmse_pct_vs_builtin": _nrmse(work / "builtin_brakes.h5", work / "fmu_brakes.h5")}
    res["checks"] = {"complete": bool(fmu.get("complete")),
                     "misses <= 0.5 %": res["fmu"]["misses_pct"] <= 0.5}
    return res


def _bench_run(work: Path, duration: float, name: str, extra: list[str],
               mode: str) -> dict[str, Any]:
    emu = subprocess.Popen([*T.tool_command("vps-emulator"), "--bus", "auto", "--mode", mode,
                            *extra], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                           cwd=T.ROOT)
    try:
        time.sleep(5.0)  # imports and warm-up before it reports anything
        run = _host(duration, "--bus", "auto", "--sync", mode, "--brakes", "pce", "--roms",
                    str(T.ROMS_DIR), "--out", str(work / f"{name}.h5"))
    finally:
        if emu.poll() is None:
            emu.send_signal(signal.SIGTERM)
        emu.wait(timeout=20)
    return _summary(run)


def ecvt_bench(work: Path, duration: float, mode: str) -> dict[str, Any]:
    """The FMU bench against the built-in one, both real time, in one sync ``mode``. In lockstep
    (bench and host) the exchanges are the same in both runs, so the NRMSE is the FMU's own
    difference; in free sync two runs of the *same* bench already differ by the exchanges'
    timing (~0.1 % on tau_vd, the coupling error), so that figure is reported, not checked."""
    from hil.offline.model_fmus import export_model

    fmu = export_model("ecvt", work / "ecvt.fmu")
    res = {"mode": mode,
           "fmu": _bench_run(work, duration, f"fmu_bench_{mode}", ["--fmu", str(fmu)], mode),
           "builtin": _bench_run(work, duration, f"builtin_bench_{mode}", [], mode)}
    res["nrmse_pct"] = _nrmse(work / f"builtin_bench_{mode}.h5", work / f"fmu_bench_{mode}.h5")
    if mode == "free":
        res["checks"] = {"both complete": bool(res["fmu"]["complete"] and
                                               res["builtin"]["complete"])}
        return res
    res["checks"] = {"both complete": bool(res["fmu"]["complete"] and
                                           res["builtin"]["complete"]),
                     **{f"{k} NRMSE <= 0.1 %": v is not None and v <= 0.1
                        for k, v in res["nrmse_pct"].items()}}
    return res


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=45.0, help="simulated seconds per run")
    p.add_argument("--brakes-rom", default="pce", choices=("pce", "ffnn"),
                   help="which ROM the brake FMUs carry")
    p.add_argument("--out", type=Path, default=T.RESULTS_DIR / "fmu_realtime.json")
    args = p.parse_args()
    meta = T.run_meta()
    with tempfile.TemporaryDirectory(prefix="fmu-rt-") as tmp:
        report = {"rom_brakes": rom_brakes(Path(tmp), args.duration, args.brakes_rom),
                  "ecvt_bench": ecvt_bench(Path(tmp), args.duration, "lockstep"),
                  "ecvt_bench_free": ecvt_bench(Path(tmp), args.duration, "free")}
        report = json.loads(json.dumps(report).replace(tmp, "$WORK")
                            .replace(str(T.ROOT), "."))  # no machine paths in results
    T.write_result(args.out, meta, report)
    ok = all(all(section["checks"].values()) for section in report.values())
    print(json.dumps({k: v["checks"] for k, v in report.items()}, indent=1))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
