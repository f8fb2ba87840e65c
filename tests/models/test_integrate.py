"""The shared RK4 reference: closed-form accuracy, and the specialised copies are the same scheme.

numba cannot cache a kernel that takes another kernel as an argument, so the hot paths (engine,
body, eCVT, brake) spell the same classical RK4 out; these tests hold them to the reference.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from models import ecvt as E
from models import hybrid as H
from models.body import BodyParameters, body_dynamics, body_initial_state
from models.integrate import rk4_advance, rk4_workspace
from models.parameters import PrototypeParameters


@njit
def _oscillator(t, x, u, p, dx):
    dx[0] = x[1]
    dx[1] = -p[0] * p[0] * x[0]


def test_rk4_matches_the_closed_form_with_fourth_order_error() -> None:
    omega = 2.0 * math.pi * 3.0  # 3 Hz
    p = np.array([omega])
    errors = []
    for n in (200, 400):
        x = np.array([1.0, 0.0])
        rk4_advance(_oscillator, 0.0, x, np.zeros(1), p, 1.0 / n, n, rk4_workspace(2))
        errors.append(abs(x[0] - math.cos(omega)))
    assert errors[0] < 1e-4
    assert errors[0] / errors[1] > 14.0  # halving h divides the error by at least ~2^4


def test_body_step_is_the_reference_rk4() -> None:
    pb = BodyParameters().as_array(PrototypeParameters.nominal())
    x1 = body_initial_state(pb)
    x1[7] = 10.0  # rolling at 10 m/s
    x1[12] = x1[13] = 10.0 / 0.3
    x2 = x1.copy()
    u = np.array([40.0, 5.0, 8.0])  # drive torque, rear and front brake torques [N m]
    work1, work2 = rk4_workspace(x1.size), rk4_workspace(x1.size)
    for k in range(20):
        H._body_step(k * 1e-4, x1, u, pb, 1e-4, work1)
    rk4_advance(body_dynamics, 0.0, x2, u, pb, 1e-4, 20, work2)
    np.testing.assert_allclose(x1, x2, rtol=1e-12, atol=1e-12)


def test_ecvt_steps_are_the_reference_rk4() -> None:
    pc = E.EcvtParameters().as_array(0.0115)
    x1 = E.ecvt_initial_state(pc)
    x2 = x1.copy()
    u = np.array([12.0, 150.0, 0.4])  # tau_en [N m], w_vd [rad/s], thr [-]
    work = E.ecvt_workspace()
    E._rk4_steps(x1, u, pc, 0.0, 1e-4, 10, work)
    rk4_advance(E.ecvt_dynamics, 0.0, x2, u, pc, 1e-4, 10, rk4_workspace(x2.size))
    np.testing.assert_allclose(x1, x2, rtol=1e-12, atol=1e-12)
