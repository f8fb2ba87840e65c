"""An example bench test with the `hil.testing` pytest plugin (installed with the package: the
fixtures need no import). Run it with `pytest docs/examples/test_bench_example.py`."""

from __future__ import annotations

from hil import api


def test_lockstep_run_follows_the_offline_reference(hybrid_run, assert_nrmse_below,
                                                    assert_valid_run, tmp_path) -> None:
    reference = api.simulate("fom", duration=8.0, out=tmp_path / "reference.h5")
    run = hybrid_run("fom", duration=8.0)           # against the `vps_bench` fixture's bench
    assert_valid_run(run)                            # VALID: every criterion within its limits
    assert_nrmse_below(reference, run, 0.1, signals=["v", "w_rw", "tau_vd"])
