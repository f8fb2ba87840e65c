"""bench/platform_floor.py: both implementations of the bare exchange run, every command is
recorded, feedback comes back, and the table renders from what it wrote."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent.parent


@pytest.mark.timeout(120)
def test_a_short_run_of_each_variant_exchanges_and_renders(tmp_path) -> None:
    if shutil.which("cc") is None and shutil.which("gcc") is None:
        pytest.skip("no C compiler on PATH")
    out = tmp_path / "platform_floor.json"
    done = subprocess.run([sys.executable, str(ROOT / "bench" / "platform_floor.py"),
                           "--rates", "2000", "--seconds", "1", "--runs", "1", "--out", str(out)],
                          capture_output=True, text=True, timeout=110, check=False)
    assert done.returncode == 0, done.stderr
    d = json.loads(out.read_text())
    variants = d["results"]["rates"]["2000"]
    assert set(variants) == {"c-clock", "c-poll", "python-clock", "python-poll"}
    for name, entry in variants.items():
        (run,) = entry["runs"]
        assert run["exchanges"] == 2000, name
        # feedback came back for nearly every command, with a round trip of its own
        assert run["unanswered_pct"] < 50.0 and run["rtt_us"]["n"] > 1000, (name, run)
        assert 0 < run["rtt_us"]["p50"] < 500_000 and run["host_us"]["p50"] > 0, (name, run)
        assert run["age_p50"] is not None and run["age_p50"] >= 1
    sys.path.insert(0, str(ROOT / "bench"))
    try:
        import tables
    finally:
        sys.path.remove(str(ROOT / "bench"))
    assert tables.platform_floor(d).count("\n| ") == len(variants) + 1
