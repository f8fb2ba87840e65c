"""bench/frame_path.py: every piece timed both ways, every call a real one (the bench's node
applied each command it was handed), and the table renders from what it wrote."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent.parent


@pytest.mark.timeout(120)
def test_a_quick_run_times_every_piece_both_ways(tmp_path) -> None:
    out = tmp_path / "frame_path.json"
    done = subprocess.run([sys.executable, str(ROOT / "bench" / "frame_path.py"), "--quick",
                           "--out", str(out)], capture_output=True, text=True, timeout=110,
                          check=False)
    assert done.returncode == 0, done.stderr
    d = json.loads(out.read_text())
    pieces = d["results"]["pieces"]
    assert set(pieces) == {"e2e_pack", "can_message", "datagram_pack", "datagram_template",
                           "bus_send", "bus_send_frame",
                           "bus_receive", "bus_recv_frame", "datagram_unpack", "bench_on_command",
                           "host_feedback_check"}
    for name, entry in pieces.items():
        for mode, n in (("warm", 1000), ("after_sleep", 200)):
            us = entry[mode]["us"]
            assert us["n"] == n, (name, mode)
            assert 0 < us["p50"] <= us["p99"], (name, mode, us)
            if "accepted" in entry[mode]:  # every timed call did the real work
                assert entry[mode]["accepted"] == n, (name, mode)
    sys.path.insert(0, str(ROOT / "bench"))
    try:
        import tables
    finally:
        sys.path.remove(str(ROOT / "bench"))
    table = tables.frame_path(d)
    assert table.count("\n| ") == len(pieces) + 1  # a row per piece below the header
