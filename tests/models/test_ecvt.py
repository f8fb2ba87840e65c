"""eCVT (bench): clutch engagement, ratio control, energy balance, checked wrapper."""

from __future__ import annotations

import math

import numpy as np
import pytest

from models import ecvt
from models.errors import ParameterError
from models.parameters import RPM_TO_RAD_S, PrototypeParameters

J = PrototypeParameters.nominal().J


@pytest.fixture()
def bench() -> ecvt.Ecvt:
    return ecvt.Ecvt(ecvt.EcvtParameters(), J)


def test_initial_state_idle_low_ratio_at_rest(bench: ecvt.Ecvt) -> None:
    w_en, tau_vd = bench.outputs()
    assert w_en / RPM_TO_RAD_S == pytest.approx(1600.0)
    assert bench.ratio == pytest.approx(2.4)
    assert tau_vd == 0.0
    assert bench.state.shape == (ecvt.N_STATES,)
    assert bench.p[ecvt.I_J_TOTAL] == pytest.approx(J + ecvt.EcvtParameters().primary_inertia)


def test_clutch_open_at_idle(bench: ecvt.Ecvt) -> None:
    """Idle 1600 rpm at ratio 2.4 is 667 rpm on the secondary, below the 1000 rpm engagement."""
    for _ in range(500):
        w_en, tau_vd = bench.advance(0.0, 0.0, 0.0, 1e-3)
        assert tau_vd == 0.0
    assert w_en / RPM_TO_RAD_S == pytest.approx(1600.0, abs=1e-9)


def test_clutch_capacity_law() -> None:
    par = ecvt.EcvtParameters()
    p = par.as_array(J)
    assert ecvt.clutch_capacity(0.99 * par.engagement_speed, p) == 0.0
    assert ecvt.clutch_capacity(1.01 * par.full_engagement_speed, p) == par.clutch_capacity
    w = 0.5 * (par.engagement_speed + par.full_engagement_speed)
    frac = (w**2 - par.engagement_speed**2) / (par.full_engagement_speed**2
                                               - par.engagement_speed**2)
    assert ecvt.clutch_capacity(w, p) == pytest.approx(par.clutch_capacity * frac)


def test_clutch_engaged_transmits_engine_torque(bench: ecvt.Ecvt) -> None:
    """Output shaft held at 250 rad/s (secondary well above engagement): the clutch locks and
    passes eta i tau_en once the ratio has settled."""
    tau_en, w_vd = 12.0, 250.0
    for _ in range(3000):
        w_en, tau_vd = bench.advance(tau_en, w_vd, 0.3, 1e-3)
    i = bench.ratio
    w_sec = w_en / i
    assert abs(w_sec - w_vd) < 2.0  # locked within the regularisation band
    assert tau_vd == pytest.approx(0.9 * i * tau_en, rel=2e-3)
    assert 0.8 <= i <= 2.4


def test_overrun_passes_only_the_overrun_capacity(bench: ecvt.Ecvt) -> None:
    par = ecvt.EcvtParameters()
    for _ in range(2000):  # coasting: wheel drives, closed throttle, no engine torque
        _, tau_vd = bench.advance(0.0, 300.0, 0.0, 1e-3)
        assert tau_vd >= -par.overrun_capacity - 1e-12
    assert tau_vd < 0.0


def test_ratio_limits_and_rate_limit(bench: ecvt.Ecvt) -> None:
    par = ecvt.EcvtParameters()
    prev = bench.ratio
    for k in range(4000):
        w_vd = 600.0 if k < 2000 else 20.0  # force both stops
        bench.advance(5.0, w_vd, 0.2, 1e-3)
        assert par.ratio_overdrive - 1e-12 <= bench.ratio <= par.ratio_low + 1e-12
        assert abs(bench.ratio - prev) <= par.ratio_rate_limit * 1e-3 * (1 + 1e-9)
        prev = bench.ratio
    assert bench.ratio == pytest.approx(par.ratio_low, abs=5e-3)


def test_energy_balance(bench: ecvt.Ecvt) -> None:
    """Input work - output work = change of kinetic energy + belt/clutch losses (rtol 1e-3)."""
    p = bench.p
    dt = 1e-4
    e_in = e_out = 0.0
    ke0 = 0.5 * p[ecvt.I_J_TOTAL] * bench.state[0] ** 2
    for k in range(20000):  # 2 s: launch-like slip, then lock-up, varying inputs
        t = k * dt
        tau_en = 10.0 + 4.0 * math.sin(3.0 * t)
        w_vd = 40.0 * t
        w0 = bench.state[0]
        _, tau_vd = bench.advance(tau_en, w_vd, 0.4, dt)
        e_in += tau_en * 0.5 * (w0 + bench.state[0]) * dt
        e_out += tau_vd * w_vd * dt
    ke1 = 0.5 * p[ecvt.I_J_TOTAL] * bench.state[0] ** 2
    e_loss = bench.state[2]
    assert e_loss > 0.0
    assert e_in - e_out == pytest.approx(ke1 - ke0 + e_loss, rel=1e-3)


def test_kernel_matches_wrapper() -> None:
    par = ecvt.EcvtParameters()
    p = par.as_array(J)
    x = ecvt.ecvt_initial_state(p)
    work = ecvt.ecvt_workspace()
    b = ecvt.Ecvt(par, J)
    for k in range(50):
        tau = ecvt.ecvt_advance(x, p, 8.0, 30.0, 0.3, k * 1e-3, 1e-3, 1e-4, work)
        _, tau_b = b.advance(8.0, 30.0, 0.3, 1e-3)
        assert tau == tau_b
    np.testing.assert_array_equal(x, b.state)
    b.reset()
    np.testing.assert_array_equal(b.state, ecvt.ecvt_initial_state(p))
    assert b.time == 0.0


def test_wrapper_rejects_bad_inputs(bench: ecvt.Ecvt) -> None:
    with pytest.raises(ValueError, match='"thr": expected within \\[0, 1\\]'):
        bench.advance(1.0, 0.0, -0.1, 1e-3)
    with pytest.raises(ValueError, match='"dt": expected a positive multiple of step'):
        bench.advance(1.0, 0.0, 0.1, 1.5e-4)
    with pytest.raises(ValueError, match='"w_vd": expected a finite number'):
        bench.advance(1.0, math.inf, 0.1, 1e-3)
    with pytest.raises(ValueError, match='"step"'):
        ecvt.Ecvt(ecvt.EcvtParameters(), J, step=0.0)


def test_parameters_are_checked() -> None:
    with pytest.raises(ParameterError, match='"crank_inertia"') as err:
        ecvt.EcvtParameters().as_array(-1.0)
    assert err.value.field == "crank_inertia"
    with pytest.raises(ParameterError, match='"efficiency": expected within') as err2:
        ecvt.EcvtParameters(efficiency=1.5)
    assert err2.value.field == "efficiency"
    with pytest.raises(ParameterError, match='"ratio_overdrive": expected < ratio_low'):
        ecvt.EcvtParameters(ratio_overdrive=1.5, ratio_low=1.2)
