"""The summary picture of a run: NRMSE and a difference row against the reference, the deadline
on the round-trip and lateness histograms, log counts everywhere, the round-trip count explained,
the eCVT torque's swing named, the verdict at the top."""

from __future__ import annotations

import matplotlib.pyplot as plt
import numpy as np
import pytest

from hil.host.recording.hdf5 import Hdf5Recorder
from hil.host.signals import DELAY_UNITS, SIGNAL_UNITS
from hil.offline.plot import summary_figure
from hil.offline.verdict import RunFacts, judge, stamp_recording

N = 400


def _run(path, *, scale: float = 1.0, delays: bool = True) -> None:
    t = np.arange(N) * 1e-3
    block = np.column_stack([t] + [scale * np.sin(t * (3 + j)) for j in
                                   range(len(SIGNAL_UNITS) - 1)])
    attrs = {"source": "test", "brakes": "pce", "exchange_period_s": 1e-3}
    with Hdf5Recorder(path, SIGNAL_UNITS, attrs) as rec:
        if delays:
            rtt = np.full(N - 1, 300.0)
            rtt[::10] = np.nan  # one command in ten never answered
            rec.add_group("delays", {"t": "s", **DELAY_UNITS})
            rec.append_group("delays", {"t": t[:-1], "rtt_us": rtt,
                                        "feedback_age": np.where(np.arange(N - 1) % 50, 1, 3),
                                        "compute_us": np.full(N - 1, 90.0),
                                        "lateness_us": np.full(N - 1, 5.0)})
            rec.set_attrs(delays={"exchanges": N - 1})
        rec.append(block)
        rec.close(complete=True)


@pytest.fixture
def figure(tmp_path):
    run, ref = tmp_path / "run.h5", tmp_path / "ref.h5"
    _run(run)
    _run(ref, scale=1.01, delays=False)
    stamp_recording(run, judge(RunFacts(exchanges_planned=N - 1, exchanges_done=N - 1,
                                        deadline_misses=0, feedback_age_max=3.0,
                                        frames_received=800, frames_lost=0,
                                        supervision_events=0)))
    fig = summary_figure(run, against=ref)
    yield fig
    plt.close(fig)


def _ax(fig, title_part):
    return next(ax for ax in fig.axes if title_part in ax.get_title())


def test_nrmse_and_the_difference_row(figure) -> None:
    assert "NRMSE" in _ax(figure, "crankshaft speed").get_legend().get_texts()[1].get_text()
    diff = _ax(figure, "w_en: run - reference")
    assert "NRMSE" in diff.get_title() and "max |error|" in diff.get_title()


def test_histograms_show_the_deadline_in_log_counts_and_explain_the_count(figure) -> None:
    for part in ("round trip", "lateness"):
        ax = _ax(figure, part)
        labels = [line.get_label() for line in ax.get_lines()]
        assert "deadline: one period, 1000 us" in labels, part
        assert ax.get_yscale() == "log"
    assert _ax(figure, "feedback age").get_yscale() == "log"
    assert "359 of 399 commands answered" in _ax(figure, "round trip").get_title()


def test_the_torque_swing_is_named_and_the_verdict_heads_the_figure(figure) -> None:
    assert "not an instability" in _ax(figure, "eCVT output torque").get_title()
    texts = [t.get_text() for t in figure.texts]
    assert any(t.startswith("verdict: VALID WITH WARNINGS: feedback_age_max 3 periods")
               for t in texts), texts
