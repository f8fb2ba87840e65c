"""The 45 s driving scenario of the case study: throttle, brake force and road profile.

The source's printed Eqs. 10-12 are garbled; its text and Figure 3 describe continuous
trapezoids, read as follows (``docs/models.md`` discusses the reading):

* throttle ``thr(t)`` [-]: 0 before 5 s, linear ramp to 0.5 over 5-9 s, 0.5 until 13 s,
  linear ramp back to 0 over 13-17 s, 0 after.
* brake force ``F_br(t)`` [N], the same on front and rear: 0 before 20 s, ramp to 50 N over
  20-25 s, 50 N until 32 s, ramp back to 0 over 32-37 s, 0 after.
* road height ``h(x)`` [m]: 0 on 0 <= x <= 2 m, ``0.02 (cos(2 pi x / 3) - 1)`` elsewhere
  (so the road is continuous at x = 2 m only up to a small step the source also has;
  the waviness has a 3 m wavelength and 4 cm peak to peak). No wind.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from models._typing import FloatArray

#: duration of the source's scenario [s]
SCENARIO_DURATION_S = 45.0
#: half-open throttle plateau [-]
THROTTLE_PLATEAU = 0.5
#: brake force plateau [N]
BRAKE_FORCE_PLATEAU_N = 50.0
#: road waviness amplitude [m] and wavelength [m]
ROAD_AMPLITUDE_M = 0.02
ROAD_WAVELENGTH_M = 3.0
#: flat run-up [m]
ROAD_FLAT_UNTIL_M = 2.0


@njit(cache=True)
def trapezoid(t, t_rise, t_top, t_fall, t_end, height):  # noqa: PLR0913
    """Continuous trapezoid: 0, linear rise on [t_rise, t_top), plateau, linear fall to t_end."""
    if t < t_rise or t > t_end:
        return 0.0
    if t < t_top:
        return height * (t - t_rise) / (t_top - t_rise)
    if t <= t_fall:
        return height
    return height * (t_end - t) / (t_end - t_fall)


@njit(cache=True)
def throttle(t):
    """Throttle opening thr(t) [-] at time t [s]."""
    return trapezoid(t, 5.0, 9.0, 13.0, 17.0, THROTTLE_PLATEAU)


@njit(cache=True)
def brake_force(t):
    """Brake lever/pedal force F_br(t) [N] at time t [s], front and rear alike."""
    return trapezoid(t, 20.0, 25.0, 32.0, 37.0, BRAKE_FORCE_PLATEAU_N)


@njit(cache=True)
def road_height(x):
    """Road height h(x) [m] at longitudinal position x [m]."""
    if 0.0 <= x <= ROAD_FLAT_UNTIL_M:
        return 0.0
    return ROAD_AMPLITUDE_M * (math.cos(2.0 * math.pi * x / ROAD_WAVELENGTH_M) - 1.0)


@njit(cache=True)
def road_slope(x):
    """dh/dx [-] at position x [m] (for the vertical input velocity h' * v)."""
    if 0.0 <= x <= ROAD_FLAT_UNTIL_M:
        return 0.0
    k = 2.0 * math.pi / ROAD_WAVELENGTH_M
    return -ROAD_AMPLITUDE_M * k * math.sin(k * x)


def throttle_series(t: FloatArray) -> FloatArray:
    """Vectorised :func:`throttle`, ``t`` shape (n,) [s] -> shape (n,) [-]."""
    return np.array([throttle(float(ti)) for ti in np.asarray(t, dtype=float)])


def brake_force_series(t: FloatArray) -> FloatArray:
    """Vectorised :func:`brake_force`, ``t`` shape (n,) [s] -> shape (n,) [N]."""
    return np.array([brake_force(float(ti)) for ti in np.asarray(t, dtype=float)])


def road_height_series(x: FloatArray) -> FloatArray:
    """Vectorised :func:`road_height`, ``x`` shape (n,) [m] -> shape (n,) [m]."""
    return np.array([road_height(float(xi)) for xi in np.asarray(x, dtype=float)])
