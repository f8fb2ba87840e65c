"""The offline studies the docs quote, run through the project's own commands, their results
copied into bench/results (the commands' working directories stay under results/, untracked).

    python bench/studies.py                       # all three parts
    python bench/studies.py --only convergence    # convergence | study-30 | exchange-periods

* ``convergence``: ``hil rom convergence --brake front|rear --method pce|ffnn --points
  50,100,200,400 --seeds 3 --json`` -> ``bench/results/convergence/{brake}-{method}.json``;
* ``study-30``: ``hil study --prototypes 30 --jobs 2`` -> ``bench/results/study-30/`` (report.md,
  report.json and the figures it links);
* ``exchange-periods``: ``hil study --exchange-periods 0.001,0.002,0.005,0.01 --configs fom,pce``
  -> ``bench/results/exchange_periods.json``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import _timing as T  # noqa: N812  (puts the repository root on sys.path)

#: the commands' working directories, relative to the repository root (the commands run there):
#: the reports name them as given, and a committed report names no path of this machine
WORK = Path("results")
BRAKES = ("front", "rear")
METHODS = ("pce", "ffnn")
CONVERGENCE_POINTS = "50,100,200,400"
CONVERGENCE_SEEDS = 3
STUDY_PROTOTYPES = 30
EXCHANGE_PERIODS = "0.001,0.002,0.005,0.01"


def _run(argv: list[str]) -> None:
    """One project command from the repository root. A failure ends this script with the
    command's exit code (its stderr passes through)."""
    print(f"studies: {' '.join(argv)}", file=sys.stderr, flush=True)
    started = time.monotonic()
    code = subprocess.call(argv, cwd=T.ROOT)
    print(f"studies: exit {code} after {time.monotonic() - started:.0f} s", file=sys.stderr,
          flush=True)
    if code != 0:
        raise SystemExit(code)


def convergence() -> None:
    """The brakes' convergence commands two at a time (one per core: the figures are test
    errors of seeded fits, not timings), each one's JSON written as it ends."""
    out = T.RESULTS_DIR / "convergence"
    out.mkdir(parents=True, exist_ok=True)
    for method in METHODS:
        running = {}
        for brake in BRAKES:
            argv = ["rom", "convergence", "--brake", brake, "--method", method, "--points",
                    CONVERGENCE_POINTS, "--seeds", str(CONVERGENCE_SEEDS), "--json"]
            print(f"studies: hil {' '.join(argv)}", file=sys.stderr, flush=True)
            running[brake] = (argv, time.monotonic(), subprocess.Popen(
                [*T.tool_command("hil"), *argv], cwd=T.ROOT, stdout=subprocess.PIPE, text=True))
        for brake, (argv, started, proc) in running.items():
            stdout, _ = proc.communicate()
            print(f"studies: {brake} {method} exit {proc.returncode} after "
                  f"{time.monotonic() - started:.0f} s", file=sys.stderr, flush=True)
            if proc.returncode != 0:
                raise SystemExit(proc.returncode)
            result = json.loads(stdout.strip().splitlines()[-1])
            result["command"] = " ".join(["hil", *argv])
            (out / f"{brake}-{method}.json").write_text(json.dumps(result, indent=1) + "\n")


def study_30() -> None:
    work = WORK / "study-30"
    _run([*T.tool_command("hil"), "study", "--prototypes", str(STUDY_PROTOTYPES), "--jobs", "2",
          "--out", str(work), "--overwrite"])
    out = T.RESULTS_DIR / "study-30"
    shutil.rmtree(out, ignore_errors=True)
    (out / "figures").mkdir(parents=True)
    for name in ("report.md", "report.json"):
        shutil.copy2(T.ROOT / work / name, out / name)
    for figure in sorted((T.ROOT / work / "figures").glob("*.png")):
        shutil.copy2(figure, out / "figures" / figure.name)


def exchange_periods() -> None:
    work = WORK / "exchange-periods"
    _run([*T.tool_command("hil"), "study", "--exchange-periods", EXCHANGE_PERIODS, "--configs",
          "fom,pce", "--scenario", "paper", "--out", str(work), "--overwrite"])
    shutil.copy2(T.ROOT / work / "sensitivity.json", T.RESULTS_DIR / "exchange_periods.json")


PARTS = {"convergence": convergence, "study-30": study_30, "exchange-periods": exchange_periods}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--only", default=",".join(PARTS),
                   help=f"comma-separated parts, of {', '.join(PARTS)}")
    args = p.parse_args(argv)
    chosen = [part.strip() for part in args.only.split(",") if part.strip()]
    unknown = sorted(set(chosen) - set(PARTS))
    if unknown:
        p.error(f"--only: unknown part(s) {unknown}; expected some of {list(PARTS)}")
    for part in chosen:
        PARTS[part]()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
