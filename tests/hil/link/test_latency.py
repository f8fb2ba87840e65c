"""`hil latency`: the platform probe measures every tick and reports its lateness figures."""

from __future__ import annotations

import json

import numpy as np

from hil.cli import main
from hil.link.latency import LatencyReport, probe


def test_probe_measures_every_tick() -> None:
    report = probe(1000.0, 0.05)
    assert report.lateness_us.shape == (50,) and (report.lateness_us >= 0).all()
    assert report.sched.startswith(("SCHED_FIFO:", "SCHED_OTHER"))


def test_summary_counts_above_the_thresholds() -> None:
    late = np.array([10.0, 500.0, 1500.0, 3500.0, 12000.0])
    s = LatencyReport(1000.0, 0.005, "SCHED_FIFO:50", late).summary()
    assert s["over_ms"] == {"1": 3, "3": 2, "10": 1}
    assert s["lateness_us"]["max"] == 12000.0 and s["lateness_us"]["p50"] == 1500.0
    assert s["ticks"] == 5


def test_cli_json(capsys) -> None:
    assert main(["latency", "--rate", "1000", "--duration", "0.05", "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert {"p50", "p99", "p999", "max"} <= set(s["lateness_us"]) and "sched" in s


def test_the_spin_window_is_the_nodes_own_unless_given(capsys) -> None:
    assert probe(5000.0, 0.01).spin_us == 20.0  # a tenth of the 5 kHz period
    assert probe(1000.0, 0.01).spin_us == 100.0
    assert main(["latency", "--rate", "5000", "--duration", "0.01", "--spin-us", "0",
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["spin_us"] == 0.0
    assert main(["latency", "--rate", "5000", "--duration", "0.01", "--spin-us", "500"]) == 2
    assert "--spin-us: expected [0, 200] us" in capsys.readouterr().err
