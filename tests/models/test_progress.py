"""Progress shows also when stderr is not a terminal: plain lines at a bounded rate."""

from __future__ import annotations

import pytest

from hil.cli import main
from models import progress
from models.progress import ProgressLines, progress_bar


def test_off_a_terminal_progress_is_lines_at_a_bounded_rate(capsys, monkeypatch) -> None:
    clock = iter(float(k) for k in range(10_000))
    monkeypatch.setattr(progress.time, "monotonic", lambda: next(clock))
    bar = progress_bar(1000, True, "design", unit="point")
    assert isinstance(bar, ProgressLines)  # pytest's stderr is no terminal
    for _ in range(1000):  # one update per "second"
        bar.update(1)
    bar.set_postfix(failed=0)
    bar.close()
    bar.close()
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1000 // progress.LINE_INTERVAL_S + 1  # one per interval, one at the end
    assert lines[-1] == "design: 1000/1000 point (100 %), 1001 s, failed=0"


def test_disabled_progress_is_none() -> None:
    assert progress_bar(10, False, "x") is None


@pytest.mark.timeout(120)
def test_simulate_reports_progress_into_a_log(capsys) -> None:
    assert main(["simulate", "--duration", "0.2", "--json"]) == 0
    err = capsys.readouterr().err
    assert "simulate fom: 200/200 step (100 %)" in err, err
