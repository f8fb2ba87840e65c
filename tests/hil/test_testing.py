"""The pytest plugin (hil.testing, entry point pytest11): the fixtures are there without an
import, the bench lives on a private bus and is stopped after the test, the assertions fail
with the figures."""

from __future__ import annotations

import numpy as np
import pytest

from hil import api
from hil.offline.verdict import RunFacts, judge
from hil.testing import assert_nrmse_below, assert_valid_run
from tests.hil.offline.test_compare import _recording


def test_a_lockstep_bench_run_against_the_offline_reference(
        vps_bench, hybrid_run, assert_nrmse_below, assert_valid_run, tmp_path) -> None:
    assert vps_bench.process.poll() is None
    assert "port=" in vps_bench.bus or "vcan" in vps_bench.bus
    reference = api.simulate("fom", duration=6.0, out=tmp_path / "reference.h5")
    run = hybrid_run("fom", duration=6.0)
    assert run.summary["sync"] == "lockstep" and run.complete
    assert_valid_run(run)
    nrmse = assert_nrmse_below(reference, run, 0.1, signals=["v", "w_rw", "tau_vd"])
    assert set(nrmse) == {"v", "w_rw", "tau_vd"}


def test_the_assertions_fail_with_the_figures(tmp_path) -> None:
    t = np.arange(100) * 1e-3
    a, b = tmp_path / "a.h5", tmp_path / "b.h5"
    _recording(a, t, v=t)
    _recording(b, t, v=2 * t)
    with pytest.raises(AssertionError, match=r"NRMSE >= 1 % for \['v'\]"):
        assert_nrmse_below(a, b, 1.0, signals=["v"])
    with pytest.raises(AssertionError, match="no verdict recorded"):
        assert_valid_run(a)
    stopped = api.Recording({"t": t}, verdict=judge(RunFacts(
        exchanges_planned=100, exchanges_done=40, reason="bench lost")))
    with pytest.raises(AssertionError, match=r"verdict: INVALID .*exchanges_missing"):
        assert_valid_run(stopped)
