"""Mean-value engine numerical substructure: crankshaft speed and throttle in, engine torque out.

A ~300 cc scooter single described by a mean-value torque map (no crank-angle resolution)

    T_map(w, thr) = T_mot(w) + (T_wot(w) - T_mot(w)) g(thr)
    T_dem         = max(T_map(w, thr), T_gov(w))            idle governor, never stalls
    dT/dt         = (T_dem - T) / tau_lag                   manifold filling + combustion delay
    tau_en        = T - mu w                                Table 2 viscous friction (prototype)

* ``T_wot`` is the full-load (wide-open throttle) curve, a monotone piecewise-cubic (PCHIP)
  interpolation of a knot table; its coefficients are computed once by scipy and baked into
  the parameter array so that the compiled kernel evaluates the same cubic as scipy.
* ``T_mot(w) = -(c0 + c2 w^2)`` is the closed-throttle pumping and friction torque that the map
  adds *on top of* Table 2's ``mu w`` (which is the prototype parameter and is kept separate).
* ``g(thr)`` is the throttle map (fraction of the full-load torque rise), progressive for a
  butterfly throttle: ``g = (1 - exp(k thr)) / (1 - exp(k))`` with ``k >= 0`` (``k -> 0`` linear).
* ``T_gov(w) = mu w_idle + K_gov (w_idle - w)``, capped at ``T_gov_max``: a proportional
  idle-speed controller with the friction feed-forward ``mu w_idle``, so that the unloaded engine
  idles exactly at ``w_idle`` for every prototype (no droop) and cannot stall at zero throttle.

The only state is the lagged torque ``T`` [N m]. The crankshaft inertia ``J`` is *not* here: it is
physically on the bench (see :mod:`models.ecvt`), so this substructure is a torque source.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.interpolate import PchipInterpolator

from models._typing import FloatArray
from models._validation import range_problems
from models.errors import ParameterError
from models.parameters import RPM_TO_RAD_S

#: number of engine states (lagged torque)
N_STATES = 1

# parameter-array layout (scalars first, then the PCHIP table)
I_TAU_LAG = 0
I_MU = 1
I_W_IDLE = 2
I_K_GOV = 3
I_T_GOV_MAX = 4
I_C0 = 5
I_C2 = 6
I_K_THR = 7
I_W_LIMIT = 8
I_N_KNOTS = 9
I_TABLE = 10  # knots (n), then coefficients c[0..3] per segment (4 (n-1)), highest power first

#: full-load curve knots [rev/min] and torques [N m]: 29 N m peak at 5750 rpm, ~20 kW at 7250 rpm
WOT_SPEED_RPM: tuple[float, ...] = (0.0, 1000.0, 2000.0, 3000.0, 4000.0, 5000.0, 5750.0, 6500.0,
                                    7250.0, 8000.0, 9000.0, 10000.0)
WOT_TORQUE_NM: tuple[float, ...] = (8.0, 12.0, 17.0, 21.0, 25.0, 28.0, 29.0, 28.5, 26.5, 23.0,
                                    16.0, 8.0)


@dataclass(frozen=True)
class EngineParameters:
    """Engine map and controller constants (SI; the knot table is in rpm for readability).

    Attributes
    ----------
    wot_speed_rpm, wot_torque : tuple of float
        Full-load curve knots [rev/min] and torque [N m]; strictly increasing speeds.
    motoring_c0 : float
        Constant part of the closed-throttle torque loss [N m].
    motoring_c2 : float
        Quadratic part of the closed-throttle loss [N m s^2/rad^2] (pumping grows with speed^2).
    throttle_progression : float
        ``k`` of the throttle map ``g`` [-]; 0 is linear, larger is more progressive.
    torque_lag : float
        First-order torque lag time constant [s] (intake filling + ignition delay).
    idle_speed : float
        Governor set point [rad/s] (1600 rpm).
    governor_gain : float
        Proportional idle governor gain [N m s/rad].
    governor_max_torque : float
        Authority of the idle governor (idle air bypass) [N m].
    rev_limit : float
        Above this speed [rad/s] the fuel is cut (demand = motoring torque).
    """

    wot_speed_rpm: tuple[float, ...] = WOT_SPEED_RPM
    wot_torque: tuple[float, ...] = WOT_TORQUE_NM
    motoring_c0: float = 0.6
    motoring_c2: float = 2.0e-6
    throttle_progression: float = -1.85
    torque_lag: float = 0.05
    idle_speed: float = 1600.0 * RPM_TO_RAD_S
    governor_gain: float = 0.3
    governor_max_torque: float = 8.0
    rev_limit: float = 9500.0 * RPM_TO_RAD_S

    def __post_init__(self) -> None:
        problems: list[str] = []
        first: str | None = None

        def bad(name: str, text: str) -> None:
            nonlocal first
            problems.append(f'engine parameter "{name}": {text}')
            first = first or name

        speeds = np.asarray(self.wot_speed_rpm, dtype=float)
        torques = np.asarray(self.wot_torque, dtype=float)
        if speeds.ndim != 1 or speeds.size < 3 or speeds.shape != torques.shape:
            bad("wot_speed_rpm", f"expected >= 3 knots matching wot_torque, got {speeds.size} "
                f"speeds and {torques.size} torques")
        elif not np.all(np.isfinite(speeds)) or np.any(np.diff(speeds) <= 0.0):
            bad("wot_speed_rpm", "expected finite, strictly increasing speeds")
        elif not np.all(np.isfinite(torques)) or np.any(torques < 0.0):
            bad("wot_torque", "expected finite torques >= 0 N m")
        ranged, first_ranged = range_problems("engine", self, (
            ("motoring_c0", 0.0, 20.0, "N m"),
            ("motoring_c2", 0.0, 1e-4, "N m s^2/rad^2"),
            ("throttle_progression", -10.0, 10.0, "-"),
            ("torque_lag", 1e-3, 1.0, "s"),
            ("idle_speed", 50.0, 400.0, "rad/s"),
            ("governor_gain", 0.0, 10.0, "N m s/rad"),
            ("governor_max_torque", 0.0, 50.0, "N m"),
            ("rev_limit", 200.0, 1500.0, "rad/s"),
        ))
        problems += ranged
        first = first or first_ranged
        if problems:
            raise ParameterError("; ".join(problems), field=first)

    def as_array(self, mu: float) -> FloatArray:
        """Pack for the kernels; ``mu`` [N m s/rad] is the prototype's viscous friction.

        Raises
        ------
        ParameterError
            If ``mu`` is not a finite number >= 0.
        """
        if not (isinstance(mu, (int, float, np.floating)) and math.isfinite(mu) and mu >= 0.0):
            raise ParameterError(f'engine "mu": expected a finite value >= 0 N m s/rad, got {mu!r}',
                                 field="mu")
        knots = np.asarray(self.wot_speed_rpm, dtype=float) * RPM_TO_RAD_S
        coeffs = PchipInterpolator(knots, np.asarray(self.wot_torque, dtype=float)).c  # (4, n-1)
        head = np.array([self.torque_lag, float(mu), self.idle_speed, self.governor_gain,
                         self.governor_max_torque, self.motoring_c0, self.motoring_c2,
                         self.throttle_progression, self.rev_limit, float(knots.size)])
        return np.concatenate([head, knots, coeffs.T.ravel()])


@njit(cache=True)
def wot_torque(w, p):
    """Full-load torque T_wot(w) [N m] at crank speed w [rad/s]: the baked PCHIP, clamped at
    the ends."""
    n = int(p[I_N_KNOTS])
    k0 = I_TABLE
    if w <= p[k0]:
        return p[I_TABLE + n + 3]  # first segment evaluated at its left knot = y0
    if w >= p[k0 + n - 1]:
        # right end value: evaluate the last segment at its right knot
        s = n - 2
        dx = p[k0 + n - 1] - p[k0 + s]
        c = I_TABLE + n + 4 * s
        return ((p[c] * dx + p[c + 1]) * dx + p[c + 2]) * dx + p[c + 3]
    lo = 0
    hi = n - 1
    while hi - lo > 1:  # bisection on the knots
        mid = (lo + hi) // 2
        if p[k0 + mid] <= w:
            lo = mid
        else:
            hi = mid
    dx = w - p[k0 + lo]
    c = I_TABLE + n + 4 * lo
    return ((p[c] * dx + p[c + 1]) * dx + p[c + 2]) * dx + p[c + 3]


@njit(cache=True)
def throttle_map(thr, k):
    """Throttle map g(thr) in [0, 1] for opening thr in [0, 1]; progressive for k > 0."""
    if thr <= 0.0:
        return 0.0
    if thr >= 1.0:
        return 1.0
    if abs(k) < 1e-9:
        return thr
    return (1.0 - math.exp(k * thr)) / (1.0 - math.exp(k))


@njit(cache=True)
def motoring_torque(w, p):
    """Closed-throttle torque T_mot(w) [N m] (<= 0), excluding Table 2's mu w."""
    return -(p[I_C0] + p[I_C2] * w * w)


@njit(cache=True)
def torque_demand(w, thr, p):
    """Steady-state torque demand T_dem(w, thr) [N m] before the lag and the mu w friction."""
    t_mot = motoring_torque(w, p)
    if w > p[I_W_LIMIT]:
        return t_mot  # fuel cut
    t_map = t_mot + (wot_torque(w, p) - t_mot) * throttle_map(thr, p[I_K_THR])
    # governor: only ever raises the demand (above idle its request falls below the map)
    t_gov = p[I_MU] * p[I_W_IDLE] + p[I_K_GOV] * (p[I_W_IDLE] - w)
    if t_gov > p[I_T_GOV_MAX]:
        t_gov = p[I_T_GOV_MAX]
    return t_map if t_map > t_gov else t_gov


@njit(cache=True)
def engine_dynamics(t, x, u, p, dx):
    """RK4 dynamics: x = [T_lagged] [N m], u = [w_en [rad/s], thr [-]]; writes dT/dt."""
    dx[0] = (torque_demand(u[0], u[1], p) - x[0]) / p[I_TAU_LAG]


@njit(cache=True)
def engine_torque(x, w_en, p):
    """Output tau_en [N m] = lagged torque - mu w_en (direct feed-through of the crank speed)."""
    return x[0] - p[I_MU] * w_en


@njit(cache=True)
def engine_initial_state(p, w_en):
    """State of an engine settled at speed w_en [rad/s] with closed throttle (the idle)."""
    x = np.zeros(N_STATES)
    x[0] = torque_demand(w_en, 0.0, p)
    return x


class Engine:
    """Checked wrapper around the engine kernels (for tests, plots and single-substructure use).

    Parameters
    ----------
    params : EngineParameters
        Map and controller constants.
    mu : float
        Prototype viscous friction [N m s/rad].

    Attributes
    ----------
    p : ndarray, shape (n_p,)
        Packed parameter array for the kernels.
    """

    def __init__(self, params: EngineParameters, mu: float) -> None:
        self.params = params
        self.p: FloatArray = params.as_array(mu)

    def full_load_torque(self, w: float | FloatArray) -> FloatArray:
        """T_wot [N m] at crank speed(s) ``w`` [rad/s]."""
        w_arr = np.atleast_1d(np.asarray(w, dtype=float))
        return np.array([wot_torque(float(wi), self.p) for wi in w_arr])

    def demand(self, w: float, thr: float) -> float:
        """Steady-state torque demand [N m] at speed ``w`` [rad/s] and throttle ``thr`` [-].

        Raises
        ------
        ValueError
            If ``thr`` is outside [0, 1] or ``w`` is not finite.
        """
        _check_inputs(w, thr)
        return float(torque_demand(float(w), float(thr), self.p))

    def steady_torque(self, w: float, thr: float) -> float:
        """Settled output tau_en [N m] at constant ``w`` [rad/s] and ``thr`` [-]."""
        return self.demand(w, thr) - float(self.p[I_MU]) * float(w)

    def dynamics(self, t: float, x: FloatArray, u: FloatArray) -> FloatArray:
        """dx/dt for state ``x`` shape (1,) [N m] and inputs ``u = [w_en, thr]``.

        Raises
        ------
        ValueError
            If ``x`` or ``u`` have the wrong shape or ``thr`` is outside [0, 1].
        """
        x_arr = np.asarray(x, dtype=float)
        u_arr = np.asarray(u, dtype=float)
        if x_arr.shape != (N_STATES,):
            raise ValueError(f"engine state: expected shape ({N_STATES},), got {x_arr.shape}")
        if u_arr.shape != (2,):
            raise ValueError(f"engine inputs [w_en, thr]: expected shape (2,), got {u_arr.shape}")
        _check_inputs(u_arr[0], u_arr[1])
        dx = np.zeros(N_STATES)
        engine_dynamics(float(t), x_arr, u_arr, self.p, dx)
        return dx


def _check_inputs(w: float, thr: float) -> None:
    if not math.isfinite(float(w)):
        raise ValueError(f'engine input "w_en": expected a finite speed [rad/s], got {w!r}')
    if not 0.0 <= float(thr) <= 1.0:
        raise ValueError(f'engine input "thr": expected within [0, 1], got {thr!r}')
