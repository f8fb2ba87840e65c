"""Body NS: static equilibrium, closed-form coast-down and drive, brakes never reverse a wheel."""

from __future__ import annotations

import math

import numpy as np
import pytest

from models import body
from models.errors import ParameterError
from models.parameters import PrototypeParameters

PROTO = PrototypeParameters.nominal()


def _rk4(b: body.Body, x: np.ndarray, u: np.ndarray, t_end: float, h: float = 1e-4
         ) -> np.ndarray:
    """Integrate with the kernel directly (fast) and return the trajectory (n + 1, 14)."""
    n = round(t_end / h)
    out = np.empty((n + 1, body.N_STATES))
    out[0] = x
    k1, k2, k3, k4 = (np.zeros(body.N_STATES) for _ in range(4))
    f = body.body_dynamics
    for i in range(n):
        t = i * h
        f(t, x, u, b.p, k1)
        f(t, x + 0.5 * h * k1, u, b.p, k2)
        f(t, x + 0.5 * h * k2, u, b.p, k3)
        f(t, x + h * k3, u, b.p, k4)
        x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        out[i + 1] = x
    return out


@pytest.fixture(scope="module")
def bike() -> body.Body:
    return body.Body(body.BodyParameters(), PROTO)


@pytest.fixture(scope="module")
def flat() -> body.Body:
    return body.Body(body.BodyParameters(road=False), PROTO)


def test_static_loads_balance_the_weight(bike: body.Body) -> None:
    x0 = bike.initial_state()
    ff, fr = bike.tire_loads(x0)
    assert ff + fr == pytest.approx(PROTO.M * body.GRAVITY, rel=1e-12)
    par = body.BodyParameters()
    m_s = PROTO.M - par.unsprung_front - par.unsprung_rear
    l_r = par.wheelbase - par.cog_behind_front
    assert ff == pytest.approx(m_s * body.GRAVITY * l_r / par.wheelbase
                               + par.unsprung_front * body.GRAVITY)
    np.testing.assert_allclose(bike.dynamics(0.0, x0, np.zeros(3)), 0.0, atol=1e-12)


def test_static_equilibrium_does_not_drift(bike: body.Body) -> None:
    """At rest on the flat run-up, no input, 2 s: x, z, theta stay put."""
    traj = _rk4(bike, bike.initial_state(), np.zeros(3), 2.0, h=1e-3)
    x0 = bike.initial_state()
    assert np.max(np.abs(traj[:, body.X] - x0[body.X])) < 1e-9
    assert np.max(np.abs(traj[:, body.Z])) < 1e-9
    assert np.max(np.abs(traj[:, body.TH])) < 1e-9
    assert np.max(np.abs(traj[:, body.V])) < 1e-9


def test_initial_contacts_on_the_flat_run_up(bike: body.Body) -> None:
    x0 = bike.initial_state()
    par = body.BodyParameters()
    assert x0[body.X] - (par.wheelbase - par.cog_behind_front) == pytest.approx(0.0)


def _effective_mass(par: body.BodyParameters) -> float:
    i_rw = par.spin_inertia_rear + par.output_shaft_inertia * par.final_drive**2
    return (PROTO.M + par.spin_inertia_front / par.radius_front**2
            + i_rw / par.radius_rear**2)


def test_coast_down_matches_rolling_and_air_resistance(flat: body.Body) -> None:
    """Flat road, free-rolling wheels: dv/dt = -(F_rr + F_a) / M_eff (rtol 1 %)."""
    par = body.BodyParameters()
    v0 = 10.0
    x = flat.initial_state()
    x[body.V] = v0
    x[body.WF] = v0 / par.radius_front
    x[body.WR] = v0 / par.radius_rear
    traj = _rk4(flat, x, np.zeros(3), 0.5)
    decel = -(traj[-1, body.V] - traj[2000, body.V]) / 0.3  # after the slip transient
    v = traj[3500, body.V]
    ff, fr = flat.tire_loads(traj[3500])
    f_rr = body.rolling_coefficient(v, par.pressure_front) * ff + body.rolling_coefficient(
        v, par.pressure_rear) * fr
    f_a = 0.5 * par.air_density * par.drag_area * v * v
    assert decel == pytest.approx((f_rr + f_a) / _effective_mass(par), rel=1e-2)


def test_constant_drive_accelerates_as_newton_says(flat: body.Body) -> None:
    par = body.BodyParameters()
    tau_vd = 20.0
    x = flat.initial_state()
    x[body.V] = 5.0
    x[body.WF] = 5.0 / par.radius_front
    x[body.WR] = 5.0 / par.radius_rear
    traj = _rk4(flat, x, np.array([tau_vd, 0.0, 0.0]), 0.5)
    acc = (traj[-1, body.V] - traj[2000, body.V]) / 0.3
    v = traj[3500, body.V]
    ff, fr = flat.tire_loads(traj[3500])
    f_res = (body.rolling_coefficient(v, par.pressure_front) * ff
             + body.rolling_coefficient(v, par.pressure_rear) * fr
             + 0.5 * par.air_density * par.drag_area * v * v)
    drive = par.final_drive * par.final_drive_efficiency * tau_vd / par.radius_rear
    assert acc == pytest.approx((drive - f_res) / _effective_mass(par), rel=2e-2)
    out = flat.outputs(traj[-1])
    assert out["w_vd"] == pytest.approx(par.final_drive * out["w_rw"])


@pytest.mark.parametrize("tau", [60.0, -60.0])
def test_brake_never_reverses_a_wheel(flat: body.Body, tau: float) -> None:
    """A large brake torque of either sign, from 0.3 m/s: the bike stops, nothing reverses."""
    par = body.BodyParameters()
    x = flat.initial_state()
    x[body.V] = 0.3
    x[body.WF] = 0.3 / par.radius_front
    x[body.WR] = 0.3 / par.radius_rear
    traj = _rk4(flat, x, np.array([0.0, tau, tau]), 3.0, h=1e-4)
    for i in (body.V, body.WF, body.WR):
        assert traj[:, i].min() > -1e-4
    assert abs(traj[-1, body.V]) < 0.05


def test_brake_applied_is_dissipative() -> None:
    for w in (-5.0, -0.01, 0.0, 0.01, 5.0):
        for tau in (-30.0, 0.0, 30.0):
            b = body.brake_applied(tau, w, 0.05)
            assert b * w >= 0.0
            assert abs(b) <= abs(tau)
    assert body.brake_applied(30.0, 0.0, 0.05) == 0.0


def test_magic_formula_shape() -> None:
    p = body.BodyParameters().as_array(PROTO)
    k = np.linspace(-1.0, 1.0, 2001)
    f = np.array([body.magic_formula(x, p) for x in k])
    assert f[1000] == 0.0
    np.testing.assert_allclose(f, -f[::-1], atol=1e-15)
    assert f.max() == pytest.approx(1.0, abs=1e-3)  # D = 1
    assert 0.05 < k[np.argmax(f)] < 0.25


def test_rolling_coefficient_formula() -> None:
    v = 20.0 / 3.6
    assert body.rolling_coefficient(v, 2.0) == pytest.approx(0.0085 + 0.018 / 2.0
                                                             + 1.59e-6 * 400.0 / 2.0)


def test_wrapper_checks_shapes(bike: body.Body) -> None:
    with pytest.raises(ValueError, match=r"body state x: expected shape \(14,\)"):
        bike.dynamics(0.0, np.zeros(13), np.zeros(3))
    with pytest.raises(ValueError, match="body inputs"):
        bike.dynamics(0.0, np.zeros(14), np.zeros(2))
    with pytest.raises(ValueError, match="finite"):
        bike.outputs(np.full(14, math.nan))


def test_parameters_are_checked() -> None:
    with pytest.raises(ParameterError, match='"radius_rear": expected within') as err:
        body.BodyParameters(radius_rear=-0.3)
    assert err.value.field == "radius_rear"
    with pytest.raises(ParameterError, match='"cog_behind_front": expected < wheelbase'):
        body.BodyParameters(cog_behind_front=2.0, wheelbase=1.5)
