"""`make demo` from a fresh clone, N times in a row: does the main job complete every time?

    python bench/demo_runs.py [--runs 3]

Clones the committed HEAD into a temporary directory (what a newcomer gets: no .venv, no ROMs),
runs ``make demo`` there ``--runs`` times (the first one sets up the environment and builds the
ROMs), and after each run reads ``results/demo/run.h5`` (complete, rows, verdict) and the error
split (``hil compare results/demo/run.h5 --split --json``). Writes
``bench/results/demo_runs.json``; no path of the temporary clone is kept.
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

from hil.host.recording.hdf5 import read_recording

import _timing as T  # noqa: N812  (puts the repository root on sys.path)


def one_demo(clone: Path, index: int) -> dict[str, Any]:
    started = time.monotonic()
    proc = subprocess.run(["make", "demo"], cwd=clone, capture_output=True, text=True,
                          check=False)
    out: dict[str, Any] = {"exit_code": proc.returncode,
                           "wall_s": round(time.monotonic() - started, 1),
                           "loadavg_end": T.loadavg()}
    run = clone / "results" / "demo" / "run.h5"
    if not run.exists():
        out.update(complete=False, reason=proc.stderr.strip()[-400:])
        return out
    data, attrs = read_recording(run)
    out.update(complete=bool(attrs.get("complete")), rows=len(data.get("t", [])),
               reason=attrs.get("incomplete_reason", ""), verdict=attrs.get("verdict"),
               verdict_status=attrs.get("verdict_status"))
    split = subprocess.run([str(clone / ".venv" / "bin" / "hil"), "compare", str(run), "--split",
                            "--json"], cwd=clone, capture_output=True, text=True, check=False)
    try:
        out["split"] = json.loads(split.stdout.strip().splitlines()[-1])
    except (json.JSONDecodeError, IndexError):
        out["split"] = {"error": split.stderr.strip()[-400:]}
    print(f"demo {index}: exit {out['exit_code']}, complete {out['complete']}, "
          f"{out['verdict_status']}, {out['wall_s']:.0f} s", file=sys.stderr, flush=True)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=3, help="make demo runs in the one clone")
    args = p.parse_args(argv)
    meta = T.run_meta()
    with tempfile.TemporaryDirectory(prefix="demo-clone-") as tmp:
        clone = Path(tmp) / "clone"
        subprocess.run(["git", "clone", "-q", str(T.ROOT), str(clone)], check=True)
        runs = [one_demo(clone, i) for i in range(args.runs)]
        text = json.dumps({"meta": T.finish_meta(meta), "runs": runs}, indent=1)
        text = text.replace(str(clone), "CLONE").replace(tmp, "TMP")
    path = T.RESULTS_DIR / "demo_runs.json"
    path.write_text(text + "\n")
    completed = sum(r["exit_code"] == 0 and r["complete"] for r in runs)
    print(f"{completed} of {len(runs)} demo runs completed; written "
          f"{path.relative_to(T.ROOT)}", flush=True)
    return 0 if completed == len(runs) else 1


if __name__ == "__main__":
    raise SystemExit(main())
