"""Efficient brake FOM: exact bristle update, hydraulic step by a convergence study, idle skip.

The accuracy reference is the all-RK4 FOM at its 1 us step (``scheme="reference"``); the
efficient FOM is the same model with the bristle state updated exactly and the hydraulics
integrated at :data:`models.brake.EFFICIENT_STEP_S`.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest

from models import brake as B
from models.brake import FRONT_BRAKE, REAR_BRAKE, BrakeParameters, efficient_parameters
from models.integrate import rk4_workspace
from models.rom.metrics import nrmse_pct

needs_jit = pytest.mark.skipif(
    numba.config.DISABLE_JIT, reason="hundreds of thousands of FOM steps: too slow as Python"
)
PRESETS = pytest.mark.parametrize("params", [FRONT_BRAKE, REAR_BRAKE], ids=["front", "rear"])
HOST_DT = 1.0e-4  #: host step [s]


def braking_inputs(omega0: float) -> tuple[np.ndarray, np.ndarray]:
    """Host-step inputs of a short stop: F ramps 0 -> 50 N in 0.2 s, holds, releases in 0.1 s;
    the wheel decelerates linearly from omega0 [rad/s] to 30 % of it."""
    t = np.arange(round(0.5 / HOST_DT)) * HOST_DT
    force = np.interp(t, [0.0, 0.2, 0.35, 0.45], [0.0, 50.0, 50.0, 0.0])
    omega = omega0 * (1.0 - 0.7 * t / t[-1])
    return force, omega


@needs_jit
@PRESETS
@pytest.mark.parametrize("omega0", [25.0, 50.0])
def test_convergence_study_of_the_hydraulic_step(params: BrakeParameters, omega0: float) -> None:
    """50 us (the chosen step) is within 0.01 % NRMSE of the reference; halving it changes little;
    100 us diverges (pad contact |h lambda| = 3.3 beyond RK4's 2.785)."""
    force, omega = braking_inputs(omega0)
    ref = B.torque_history(params, force, omega, HOST_DT)
    assert B.EFFICIENT_STEP_S == 5.0e-5
    errors = {}
    for step in (2.5e-5, 5.0e-5, 1.0e-4):
        with np.errstate(all="ignore"):
            got = B.torque_history(efficient_parameters(params, step), force, omega, HOST_DT,
                                   scheme="efficient")
        errors[step] = nrmse_pct(ref, got) if np.isfinite(got).all() else math.inf
    assert errors[5.0e-5] <= 0.01
    assert errors[2.5e-5] <= errors[5.0e-5] + 1e-4
    assert errors[1.0e-4] > 1.0  # diverged (or far off): the step cannot be doubled


@needs_jit
def test_bristle_update_is_the_exact_solution() -> None:
    """z after dt with omega held equals the closed form of dz/dt = v - lambda z."""
    params = efficient_parameters(FRONT_BRAKE)
    p = params.as_array()
    x = B.brake_initial_state(p)
    iz = x.shape[0] - 1
    x[iz] = -1.0e-6  # a deflection against the motion
    omega, dt = 3.0, 1.0e-4
    v = omega * params.effective_radius
    r = v / params.stribeck_velocity
    g = params.mu_coulomb + (params.mu_static - params.mu_coulomb) * math.exp(-r * r)
    lam = params.sigma0 * abs(v) / g
    expected = v / lam + (-1.0e-6 - v / lam) * math.exp(-lam * dt)
    B.brake_advance_efficient(x, p, 0.0, omega, dt, rk4_workspace(x.shape[0]))
    assert x[iz] == pytest.approx(expected, rel=1e-14)
    B.brake_advance_efficient(x, p, 0.0, 0.0, dt, rk4_workspace(x.shape[0]))
    assert x[iz] == pytest.approx(expected, rel=1e-14)  # v = 0: the bristles do not move


@needs_jit
@PRESETS
def test_idle_at_rest_is_exact(params: BrakeParameters) -> None:
    """Released and at rest, below the cut-off, the state stays exactly zero (steps skipped) and
    matches the reference, which integrates the zeros."""
    force = np.full(200, 0.5)  # below the preload (0.6 N at the lever): p_mc = 0
    omega = np.linspace(0.0, 40.0, 200)
    state_eff = B.brake_initial_state(params.as_array())
    eff = B.torque_history(efficient_parameters(params), force, omega, HOST_DT, state_eff,
                           scheme="efficient")
    state_ref = B.brake_initial_state(params.as_array())
    ref = B.torque_history(params, force, omega, HOST_DT, state_ref)
    assert np.all(eff == 0.0) and np.all(ref == 0.0)
    assert np.all(state_eff[:-1] == 0.0) and np.all(state_ref[:-1] == 0.0)
    assert state_eff[-1] == pytest.approx(state_ref[-1], rel=1e-9)


@needs_jit
def test_efficient_scheme_has_no_bristle_speed_limit() -> None:
    """The reference rejects speeds beyond its RK4 bristle limit; the exact update does not."""
    too_fast = 1.5 * FRONT_BRAKE.max_stable_omega
    with pytest.raises(B.ParameterError, match="omega"):
        B.torque_history(FRONT_BRAKE, [50.0], [too_fast], HOST_DT)
    tau = B.torque_history(efficient_parameters(FRONT_BRAKE), np.full(3000, 50.0),
                           np.full(3000, too_fast), HOST_DT, scheme="efficient")
    assert tau[-1] == pytest.approx(B.steady_state_torque(FRONT_BRAKE, 50.0, too_fast), rel=1e-3)


def test_scheme_is_checked() -> None:
    with pytest.raises(B.ParameterError, match="scheme"):
        B.torque_history(FRONT_BRAKE, [1.0], [1.0], HOST_DT, scheme="implicit")


@needs_jit
@pytest.mark.slow
def test_nominal_run_efficient_equals_reference() -> None:
    """The efficient FOM's acceptance: the nominal 45 s coupled run with the efficient FOM is within
    0.01 % NRMSE of the 1 us reference FOM on tau_fw, tau_rw, v, w_fw and w_rw (measured:
    <= 9.2e-5 %). The cost ratio is a benchmark figure (bench/), not asserted here."""
    from models.hybrid import SIGNALS, HybridModel
    from models.parameters import PrototypeParameters

    runs = {}
    for kind in ("fom", "fom-reference"):
        model = HybridModel(PrototypeParameters.nominal(), (kind, None), (kind, None))
        runs[kind] = model.run(45.0)
    for name in ("tau_fw", "tau_rw", "v", "w_fw", "w_rw"):
        j = SIGNALS.index(name)
        assert nrmse_pct(runs["fom-reference"][:, j], runs["fom"][:, j]) <= 0.01, name
