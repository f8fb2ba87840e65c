"""Brake FOM: convergence study of its step, calibration, physics checks and checked wrappers."""

from __future__ import annotations

import dataclasses
import math

import numba
import numpy as np
import pytest

from models import brake as B
from models.brake import FRONT_BRAKE, REAR_BRAKE, Brake, BrakeParameters
from models.errors import ModelError, NumericalFault, ParameterError
from models.integrate import rk4_advance, rk4_workspace

needs_jit = pytest.mark.skipif(
    numba.config.DISABLE_JIT, reason="millions of FOM steps: too slow as plain Python"
)
PRESETS = pytest.mark.parametrize("params", [FRONT_BRAKE, REAR_BRAKE], ids=["front", "rear"])
HOST_DT = 1.0e-4  #: host step [s]


def ramp_history(params: BrakeParameters, omega: float, t_ramp: float = 0.2,
                 t_end: float = 0.3, f_max: float = 50.0) -> tuple[np.ndarray, np.ndarray]:
    """Torque on a 1 ms grid for F ramping 0 -> f_max over t_ramp (ZOH at 0.1 ms), omega held.

    Runs the kernels directly so that a deliberately unstable step can be shown to diverge.
    """
    p = params.as_array()
    x = B.brake_initial_state(p)
    work = rk4_workspace(B.brake_n_states(p))
    n = round(t_end / HOST_DT)
    per_ms = round(1e-3 / HOST_DT)
    t_grid = np.arange(1, n // per_ms + 1) * 1e-3
    out = np.empty(t_grid.shape)
    with np.errstate(all="ignore"):
        for k in range(n):
            force = min(f_max * (k + 0.5) * HOST_DT / t_ramp, f_max)
            tau = B.brake_advance(x, p, force, omega, HOST_DT, work)
            if (k + 1) % per_ms == 0:
                out[(k + 1) // per_ms - 1] = tau
    return t_grid, out


# --------------------------------------------------------------------------------------------
# convergence study of the FOM step
# --------------------------------------------------------------------------------------------
@needs_jit
@PRESETS
def test_convergence_study_step(params: BrakeParameters) -> None:
    """The chosen step (1 us) is converged to << 0.5 %; 4x it diverges at the top speed.

    Stability, not accuracy, sets the step: the bristle rate sigma0 |v| / g(v) reaches
    ~1.4e6 1/s at the top of the design box, so RK4 (limit h lambda < 2.785) needs h < ~2 us.
    """
    h = params.step
    assert h == 1.0e-6
    half = dataclasses.replace(params, step=h / 2)
    w_mid, w_top = 25.0, float(B.FRONT_DESIGN_BOUNDS[1, 1])  # [rad/s]
    # 1) settled torque at mid and top speed: step halved changes it by < 0.5 % (in fact ~1e-9)
    for w in (w_mid, w_top):
        tau_h = B.settled_torque(params, 50.0, w)
        tau_h2 = B.settled_torque(half, 50.0, w)
        assert abs(tau_h - tau_h2) / abs(tau_h2) < 5e-3
        assert abs(tau_h - tau_h2) / abs(tau_h2) < 1e-6  # what is actually achieved
    # 2) braking transient: F 0 -> 50 N over 0.2 s, omega held, on a common 1 ms grid
    for w in (w_mid, w_top):
        _, tau_h = ramp_history(params, w)
        _, tau_h2 = ramp_history(half, w)
        scale = np.max(np.abs(tau_h2))
        assert np.max(np.abs(tau_h - tau_h2)) / scale < 5e-3
        assert np.max(np.abs(tau_h - tau_h2)) / scale < 5e-4  # achieved: <= 1e-4
    # 3) 2x the step is still stable (h lambda = 2.6 at the top speed: no margin left) ...
    double = dataclasses.replace(params, step=2 * h)
    _, tau_2h = ramp_history(double, w_top)
    _, tau_h = ramp_history(params, w_top)
    assert np.isfinite(tau_2h).all()
    assert np.max(np.abs(tau_2h - tau_h)) / np.max(np.abs(tau_h)) < 5e-3
    # ... 4x diverges (h lambda = 5.2 at the top speed, 2.6 already at 25 rad/s)
    quad = dataclasses.replace(params, step=4 * h)
    _, tau_4h = ramp_history(quad, w_top)
    assert not np.isfinite(tau_4h).all() or np.max(np.abs(tau_4h)) > 1e3
    assert quad.max_stable_omega < w_top < params.max_stable_omega


# --------------------------------------------------------------------------------------------
# calibration and settled map
# --------------------------------------------------------------------------------------------
@needs_jit
@pytest.mark.parametrize(("params", "target"), [(FRONT_BRAKE, 34.0), (REAR_BRAKE, 24.0)],
                         ids=["front", "rear"])
def test_calibration_at_50_newton(params: BrakeParameters, target: float) -> None:
    tau = B.settled_torque(params, 50.0, 25.0)
    assert tau == pytest.approx(target, rel=0.01)


def test_design_bounds_in_si() -> None:
    rpm = 2 * math.pi / 60
    np.testing.assert_allclose(B.FRONT_DESIGN_BOUNDS, [[0, 50], [0, 490 * rpm]])
    np.testing.assert_allclose(B.REAR_DESIGN_BOUNDS, [[0, 50], [0, 470 * rpm]])
    assert B.FRONT_DESIGN_BOUNDS.shape == (2, 2)
    with pytest.raises(ValueError, match="read-only"):
        B.FRONT_DESIGN_BOUNDS[0, 0] = 1.0
    for params, bounds in ((FRONT_BRAKE, B.FRONT_DESIGN_BOUNDS), (REAR_BRAKE,
                                                                 B.REAR_DESIGN_BOUNDS)):
        assert params.max_stable_omega > 1.5 * bounds[1, 1]


@needs_jit
@PRESETS
def test_settling_criterion(params: BrakeParameters) -> None:
    """Settled values agree with the closed-form equilibrium and do not move afterwards."""
    for force, omega in ((50.0, 25.0), (2.5, 40.0), (30.0, 0.5), (10.0, 1e-3), (1.0, 20.0)):
        tau = B.settled_torque(params, force, omega)
        exact = B.steady_state_torque(params, force, omega)
        assert tau == pytest.approx(exact, rel=2e-6, abs=1e-9)
    # continue after the criterion fired: torque and state keep still
    p = params.as_array()
    n = B.brake_n_states(p)
    x, work, dx = B.brake_initial_state(p), rk4_workspace(n), np.zeros(n)
    tau, n_win, status = B._settle(p, 50.0, 25.0, 5000, 1000, 1e-6, 0.1, x, work, dx)
    assert status == 0
    assert 0.1 < n_win * 5e-3 < 1.0  # settles in a fraction of a second of simulated time
    tau_later = B.brake_advance(x, p, 50.0, 25.0, 0.5, work)
    assert abs(tau_later - tau) <= 1e-6 * abs(tau)
    B._rhs(x, 50.0, 25.0, p, dx)
    assert np.max(np.abs(dx[n // 2: 2 * (n // 2)])) * 0.1 < 1e-6 * B._mc_pressure(50.0, p)


@needs_jit
def test_not_settled_fails_loudly() -> None:
    with pytest.raises(B.BrakeNotSettledError, match="not settled") as err:
        B.settled_torque(FRONT_BRAKE, 50.0, 25.0, max_time=0.02)
    assert isinstance(err.value, ModelError)
    assert err.value.force == 50.0
    # bristle relaxation g / (sigma0 |v|) ~ 50 s at 1e-6 rad/s: cannot settle in 1 s
    with pytest.raises(B.BrakeNotSettledError):
        B.settled_torque(FRONT_BRAKE, 50.0, 1e-6, max_time=1.0)


@needs_jit
@PRESETS
def test_settled_map_physics(params: BrakeParameters) -> None:
    forces = np.array([0.0, 1.0, 5.0, 25.0, 50.0])
    omegas = np.array([0.0, 0.5, 25.0, 51.0])
    tau = B.settled_torque_batch(params, forces[:, None], omegas[None, :])
    assert tau.shape == (5, 4)
    # zero force and force below the cut-off give zero torque; zero speed gives zero torque
    assert np.all(tau[:2] == 0.0)
    assert np.all(tau[:, 0] == 0.0)
    # torque grows with force at every speed > 0
    assert np.all(np.diff(tau[1:, 1:], axis=0) > 0.0)
    # sign follows omega
    neg = B.settled_torque_batch(params, forces[2:], -25.0)
    np.testing.assert_allclose(neg, -tau[2:, 2], rtol=1e-12)
    # nearly linear in F above the cut-off (one kink only)
    lin = B.settled_torque_batch(params, np.array([10.0, 20.0, 30.0]), 25.0)
    assert lin[2] - lin[1] == pytest.approx(lin[1] - lin[0], rel=1e-6)


@needs_jit
@PRESETS
def test_zero_speed_never_produces_torque(params: BrakeParameters) -> None:
    """Held at omega = 0 the bristles never deflect: no torque, whatever the clamp force."""
    brake = Brake(params)
    for _ in range(20):
        assert brake.advance(50.0, 0.0, 5e-3) == 0.0
    assert brake.state[-1] == 0.0


@needs_jit
@PRESETS
def test_zero_force_zero_torque(params: BrakeParameters) -> None:
    brake = Brake(params)
    for _ in range(10):
        assert brake.advance(0.0, 40.0, 1e-2) == 0.0


@needs_jit
@PRESETS
def test_release_after_force_removed(params: BrakeParameters) -> None:
    """Scenario-like ramp 50 -> 0 N over 1 s: torque is exactly 0 before F reaches 0."""
    settle = np.full(3000, 50.0)  # 0.3 s at 50 N
    n_ramp = 10000  # 1 s
    ramp = 50.0 * (1.0 - (np.arange(n_ramp) + 0.5) / n_ramp)
    tail = np.zeros(2000)
    forces = np.concatenate([settle, ramp, tail])
    tau = B.torque_history(params, forces, 20.0, HOST_DT)
    t = np.arange(1, forces.size + 1) * HOST_DT
    t_zero_force = (settle.size + n_ramp) * HOST_DT
    last_on = t[np.nonzero(tau != 0.0)[0][-1]]
    assert last_on < t_zero_force + 0.05
    assert np.all(tau[t > t_zero_force + 0.05] == 0.0)
    # step release from 50 N: zero within 20 ms
    x = B.brake_initial_state(params.as_array())
    B.torque_history(params, np.full(3000, 50.0), 20.0, HOST_DT, state=x)
    tau_rel = B.torque_history(params, np.zeros(1000), 20.0, HOST_DT, state=x)
    assert np.all(tau_rel[200:] == 0.0)


# --------------------------------------------------------------------------------------------
# kernels and API
# --------------------------------------------------------------------------------------------
@PRESETS
def test_kernel_layout_and_initial_state(params: BrakeParameters) -> None:
    p = params.as_array()
    assert p.dtype == np.float64
    assert p.shape == (B.N_PARAMS,)
    n = B.brake_n_states(p)
    assert n == 2 * params.n_segments + 3
    x0 = B.brake_initial_state(p)
    assert x0.shape == (n,)
    assert np.all(x0 == 0.0)
    dx = np.ones(n)
    B.brake_dynamics(0.0, x0, np.array([0.0, 0.0]), p, dx)
    assert np.all(dx == 0.0)  # released brake at rest: an equilibrium
    B.brake_dynamics(0.0, x0, np.array([0.0, 30.0]), p, dx)
    assert np.all(dx[:-1] == 0.0)  # a spinning wheel only deflects the bristles ...
    assert dx[-1] == pytest.approx(30.0 * params.effective_radius)
    assert B.brake_torque(x0, p, 30.0) == 0.0  # ... and without clamp force there is no torque


def test_brake_advance_equals_shared_rk4() -> None:
    """brake_advance's loop is the classical RK4 of models.integrate on brake_dynamics."""
    p = FRONT_BRAKE.as_array()
    n = B.brake_n_states(p)
    x1 = B.brake_initial_state(p)
    x2 = x1.copy()
    w1, w2 = rk4_workspace(n), rk4_workspace(n)
    u = np.array([30.0, 20.0])
    for _ in range(5):
        B.brake_advance(x1, p, 30.0, 20.0, 2e-5, w1)
        rk4_advance(B.brake_dynamics, 0.0, x2, u, p, FRONT_BRAKE.step, 20, w2)
    np.testing.assert_allclose(x1, x2, rtol=1e-12, atol=0.0)


def test_brake_advance_rejects_non_multiple_dt() -> None:
    p = FRONT_BRAKE.as_array()
    x = B.brake_initial_state(p)
    work = rk4_workspace(B.brake_n_states(p))
    for dt in (1.5e-6, 0.0, -1e-4):
        with pytest.raises(ValueError, match="integer multiple"):
            B.brake_advance(x, p, 10.0, 10.0, dt, work)


@pytest.mark.parametrize(
    ("force", "omega", "dt", "field", "pattern"),
    [
        (float("nan"), 10.0, 1e-4, "force", r'"force" must be a finite number in \[0, 500\] N'),
        (-1.0, 10.0, 1e-4, "force", r"\[0, 500\] N, got -1.0"),
        (1e4, 10.0, 1e-4, "force", "got 10000.0"),
        (10.0, float("inf"), 1e-4, "omega", r'"omega" must be a finite number in \[-'),
        (10.0, 1e3, 1e-4, "omega", "RK4 stability"),
        (10.0, 10.0, 1.5e-6, "dt", r'"dt" must be a positive integer multiple of step=1e-06 s'),
        (10.0, 10.0, -1e-4, "dt", "got -0.0001"),
        (10.0, 10.0, float("nan"), "dt", "got nan"),
    ],
)
def test_wrapper_rejects_bad_input(force: float, omega: float, dt: float, field: str,
                                   pattern: str) -> None:
    brake = Brake(FRONT_BRAKE)
    with pytest.raises(ValueError, match=pattern) as err:
        brake.advance(force, omega, dt)
    assert isinstance(err.value, ParameterError)
    assert err.value.field == field
    assert np.all(brake.state == 0.0)  # nothing was advanced


def test_settled_torque_rejects_bad_input() -> None:
    with pytest.raises(ParameterError, match='settled_torque: "force"'):
        B.settled_torque(FRONT_BRAKE, -5.0, 10.0)
    with pytest.raises(ParameterError, match='settled_torque: "omega"'):
        B.settled_torque(FRONT_BRAKE, 5.0, float("nan"))
    with pytest.raises(ParameterError, match='"window"'):
        B.settled_torque(FRONT_BRAKE, 5.0, 10.0, window=1.5e-6)
    with pytest.raises(TypeError, match="unrecognized keyword: tol"):
        B.settled_torque_batch(FRONT_BRAKE, np.array([1.0]), np.array([1.0]), tol=1e-3)


def test_parameters_validated_completely() -> None:
    with pytest.raises(ParameterError) as err:
        dataclasses.replace(FRONT_BRAKE, piston_mass=-1.0, step=float("nan"), n_segments=0,
                            mu_static=0.1)
    msg = str(err.value)
    for name in ("piston_mass", "step", "n_segments", "mu_static"):
        assert name in msg
    assert err.value.field == "n_segments"  # the first problem in declaration order
    assert msg.count("n_segments") == 1
    with pytest.raises(TypeError, match="colour"):
        dataclasses.replace(FRONT_BRAKE, colour=1.0)
    with pytest.raises(TypeError, match="expected BrakeParameters"):
        Brake(FRONT_BRAKE.as_array())  # type: ignore[arg-type]


@needs_jit
def test_wrapper_reset_and_numerical_fault() -> None:
    brake = Brake(FRONT_BRAKE)
    tau = brake.advance(50.0, 25.0, 0.1)
    assert 30.0 < tau < 40.0
    assert brake.torque == tau
    brake.reset()
    assert np.all(brake.state == 0.0)
    assert brake.torque == 0.0
    # a corrupted state is reported as a fault, never continued silently
    brake._x[3] = float("nan")
    with pytest.raises(NumericalFault, match="non-finite brake state"):
        brake.advance(50.0, 25.0, 1e-4)
