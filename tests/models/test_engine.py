"""Engine NS: full-load curve, throttle map, torque lag, idle governor, checked wrapper."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.interpolate import PchipInterpolator

from models import engine
from models.ecvt import Ecvt, EcvtParameters
from models.errors import ParameterError
from models.parameters import RPM_TO_RAD_S, PrototypeParameters


@pytest.fixture(scope="module")
def eng() -> engine.Engine:
    return engine.Engine(engine.EngineParameters(), PrototypeParameters.nominal().mu)


def test_full_load_curve_peak_and_power(eng: engine.Engine) -> None:
    rpm = np.linspace(500.0, 9500.0, 4501)
    w = rpm * RPM_TO_RAD_S
    t = eng.full_load_torque(w)
    assert t.max() == pytest.approx(29.0, abs=0.3)
    assert 5500.0 <= rpm[np.argmax(t)] <= 6000.0
    power = t * w
    assert 18e3 <= power.max() <= 21e3  # ~20 kW (map torque, before Table 2's mu w)


def test_full_load_kernel_is_scipy_pchip_and_monotone(eng: engine.Engine) -> None:
    knots = np.array(engine.WOT_SPEED_RPM) * RPM_TO_RAD_S
    ref = PchipInterpolator(knots, np.array(engine.WOT_TORQUE_NM))
    w = np.linspace(knots[0], knots[-1], 3001)
    np.testing.assert_allclose(eng.full_load_torque(w), ref(w), rtol=1e-12, atol=1e-12)
    # PCHIP: no overshoot, each segment stays between its knot values
    for a, b, ya, yb in zip(knots[:-1], knots[1:], engine.WOT_TORQUE_NM[:-1],
                            engine.WOT_TORQUE_NM[1:], strict=True):
        seg = eng.full_load_torque(np.linspace(a, b, 50))
        assert seg.min() >= min(ya, yb) - 1e-9 and seg.max() <= max(ya, yb) + 1e-9
    # clamped outside the table
    assert eng.full_load_torque(-10.0)[0] == pytest.approx(engine.WOT_TORQUE_NM[0])
    assert eng.full_load_torque(2000.0)[0] == pytest.approx(engine.WOT_TORQUE_NM[-1])


@pytest.mark.parametrize("k", [-3.0, -1.85, 0.0, 2.0])
def test_throttle_map_monotone_unit_range(k: float) -> None:
    thr = np.linspace(0.0, 1.0, 101)
    g = np.array([engine.throttle_map(x, k) for x in thr])
    assert g[0] == 0.0 and g[-1] == pytest.approx(1.0)
    assert np.all(np.diff(g) > 0.0)
    if k < 0:  # concave: part throttle gives more than its share (flow saturation)
        assert g[50] > 0.5


def test_demand_is_governor_at_idle_and_map_above(eng: engine.Engine) -> None:
    w_idle = 1600.0 * RPM_TO_RAD_S
    mu = PrototypeParameters.nominal().mu
    # at the set point the governor supplies exactly the viscous friction: no droop
    assert eng.demand(w_idle, 0.0) == pytest.approx(mu * w_idle, rel=1e-12)
    assert eng.steady_torque(w_idle, 0.0) == pytest.approx(0.0, abs=1e-12)
    # far above idle, closed throttle: motoring (negative) torque only
    assert eng.demand(400.0, 0.0) < 0.0
    # open throttle: the map
    w = 450.0
    p = eng.p
    expected = engine.motoring_torque(w, p) + (engine.wot_torque(w, p) - engine.motoring_torque(
        w, p)) * engine.throttle_map(0.5, p[engine.I_K_THR])
    assert eng.demand(w, 0.5) == pytest.approx(expected, rel=1e-12)
    # fuel cut above the rev limit
    assert eng.demand(10000.0 * RPM_TO_RAD_S, 1.0) == pytest.approx(
        float(engine.motoring_torque(10000.0 * RPM_TO_RAD_S, p)))


def test_torque_lag_first_order(eng: engine.Engine) -> None:
    """Step of demand at constant speed: x(tau) = (1 - 1/e) of the step (RK4, rtol 1e-6)."""
    w = 500.0
    target = eng.demand(w, 0.5)
    x = np.zeros(1)
    u = np.array([w, 0.5])
    h = 1e-4
    tau = engine.EngineParameters().torque_lag
    n = round(tau / h)
    for _ in range(n):  # classical RK4 on the linear lag
        k1 = eng.dynamics(0.0, x, u)
        k2 = eng.dynamics(0.0, x + 0.5 * h * k1, u)
        k3 = eng.dynamics(0.0, x + 0.5 * h * k2, u)
        k4 = eng.dynamics(0.0, x + h * k3, u)
        x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert x[0] == pytest.approx(target * (1.0 - math.exp(-1.0)), rel=1e-6)


def test_idle_governor_recovers_without_stalling() -> None:
    """Engine NS + bench inertia (clutch open): from 1200 rpm back to 1600 rpm, never below."""
    proto = PrototypeParameters.nominal()
    p = engine.EngineParameters().as_array(proto.mu)
    bench = Ecvt(EcvtParameters(), proto.J)
    bench.state[0] = 1200.0 * RPM_TO_RAD_S
    x = engine.engine_initial_state(p, bench.state[0])
    dx = np.zeros(1)
    u = np.zeros(2)
    low = math.inf
    for _ in range(1500):  # 1.5 s, 1 ms exchange, the engine lag by explicit Euler at 0.1 ms
        w_en = bench.state[0]
        low = min(low, w_en)
        tau_en = engine.engine_torque(x, w_en, p)
        for _ in range(10):
            u[0], u[1] = w_en, 0.0
            engine.engine_dynamics(0.0, x, u, p, dx)
            x += 1e-4 * dx
        bench.advance(tau_en, 0.0, 0.0, 1e-3)
    assert low >= 1200.0 * RPM_TO_RAD_S - 1e-9
    assert bench.state[0] / RPM_TO_RAD_S == pytest.approx(1600.0, abs=5.0)
    assert bench.outputs()[1] == 0.0  # clutch open at idle


def test_wrapper_rejects_bad_inputs(eng: engine.Engine) -> None:
    with pytest.raises(ValueError, match='"thr": expected within \\[0, 1\\]'):
        eng.demand(300.0, 1.5)
    with pytest.raises(ValueError, match='"w_en"'):
        eng.demand(math.nan, 0.2)
    with pytest.raises(ValueError, match="expected shape \\(2,\\)"):
        eng.dynamics(0.0, np.zeros(1), np.zeros(3))
    with pytest.raises(ValueError, match="engine state"):
        eng.dynamics(0.0, np.zeros(2), np.zeros(2))


def test_parameters_are_checked() -> None:
    with pytest.raises(ParameterError, match='"torque_lag": expected within') as err:
        engine.EngineParameters(torque_lag=0.0)
    assert err.value.field == "torque_lag"
    with pytest.raises(ParameterError, match="strictly increasing"):
        engine.EngineParameters(wot_speed_rpm=(0.0, 2000.0, 1000.0), wot_torque=(1.0, 2.0, 3.0))
    with pytest.raises(ParameterError, match='"mu"') as err2:
        engine.EngineParameters().as_array(-1.0)
    assert err2.value.field == "mu"
