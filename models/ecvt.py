"""eCVT: the bench (virtual physical substructure): engine torque and output-shaft speed in,
crankshaft speed and output-shaft torque out.

Physical arrangement and the inertia choice
-------------------------------------------
On the bench an input machine applies the engine torque ``tau_en`` computed by the engine NS and
emulates the crankshaft inertia; an output machine imposes the output-shaft (clutch drum) speed
``w_vd`` computed by the body NS and the shaft torque ``tau_vd`` is measured. The crankshaft
inertia ``J`` of the prototype is therefore physically *on the bench*: the emulator is configured
from the prototype's ``J`` at start (``crank_inertia``) and the engine NS is a pure torque source.
The bench integrates

    (J + J_pri) dw_en/dt = tau_en - tau_pri                      crank + primary pulley
    tau_pri = tau_c / (eta i)   (drive, tau_c >= 0)  |  eta tau_c / i   (overrun)
    w_sec   = w_en / i                                            kinematic belt
    tau_c   = C(w_sec) tanh((w_sec - w_vd) / dw_reg)              centrifugal clutch on secondary
    di/dt   = clip((i_cmd - i) / tau_act, -rate, +rate)           ratio actuator
    i_cmd   = max(i_od, w_target / max(w_vd, w_target / i_low))   eCVT controller
    w_target(thr) = w_idle + (w_wot - w_idle) thr^target_exponent target engine speed

* Belt efficiency ``eta`` acts in the direction of the power flow, so the belt always dissipates.
* The clutch capacity grows with the square of the shoe-carrier (secondary) speed above the
  engagement speed and saturates: ``C = C_max clip((w_sec^2 - w_e^2)/(w_full^2 - w_e^2), 0, 1)``.
  The Coulomb slip law is regularised with ``tanh`` (``dw_reg``); with the output speed held by
  a 1 ms zero-order hold the locked clutch then settles within a fraction of the exchange period.
* Overrun (the wheel driving the engine, ``w_sec < w_vd``): a scooter CVT's torque cam unloads the
  secondary sheave in overrun, so the belt drive only passes the small torque of the sheave
  spring. That slip is lumped into the clutch as an overrun capacity ``C_over`` (``min(C, C_over)``
  for negative slip). This is why a scooter has little engine braking, and it is what lets the
  case study coast and brake to an almost-stop (docs/models.md, calibration).
* ``thr`` is the throttle-position-sensor signal a real eCVT controller reads; the controller
  also reads the output-shaft speed ``w_vd`` (its vehicle-speed sensor).

States ``x = [w_en [rad/s], i [-], E_loss [J]]``; ``E_loss`` integrates the belt and clutch
losses (for energy checks; it never feeds back).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from models._typing import FloatArray
from models._validation import range_problems
from models.errors import ParameterError
from models.parameters import RPM_TO_RAD_S

#: number of eCVT states
N_STATES = 4
#: width of the work array rows (>= N_STATES and >= the 3 inputs)
_WORK_WIDTH = 4

I_J_TOTAL = 0
I_ETA = 1
I_I_LOW = 2
I_I_OD = 3
I_TAU_ACT = 4
I_RATE = 5
I_W_IDLE_T = 6
I_W_WOT_T = 7
I_W_ENG = 8
I_W_FULL = 9
I_C_MAX = 10
I_C_OVER = 11
I_DW_REG = 12
I_J_PRI = 13
I_TARGET_EXP = 14
I_TAU_FILT = 15
N_P = 16


@dataclass(frozen=True)
class EcvtParameters:
    """eCVT constants (SI).

    Attributes
    ----------
    primary_inertia : float
        Primary pulley + variator inertia on the crankshaft [kg m^2] (added to the prototype J).
    efficiency : float
        Belt efficiency [-], applied in the direction of the power flow.
    ratio_low, ratio_overdrive : float
        Ratio limits i = w_en / w_sec [-] (launch and top).
    actuator_time_constant : float
        First-order ratio actuator time constant [s].
    ratio_rate_limit : float
        Actuator rate limit [1/s].
    target_idle_speed, target_wot_speed : float
        Target engine speed at thr = 0 and thr = 1 [rad/s], linear in between.
    engagement_speed, full_engagement_speed : float
        Secondary speeds [rad/s] where the clutch starts to grip and reaches its capacity.
    clutch_capacity : float
        Saturated clutch capacity (drive) [N m].
    overrun_capacity : float
        Torque the drive passes in overrun [N m] (torque-cam unloading, see module docstring).
    slip_regularisation : float
        Slip speed of the tanh regularisation [rad/s].
    """

    primary_inertia: float = 0.003
    efficiency: float = 0.9
    ratio_low: float = 2.4
    ratio_overdrive: float = 0.8
    actuator_time_constant: float = 0.25
    ratio_rate_limit: float = 2.0
    target_idle_speed: float = 1600.0 * RPM_TO_RAD_S
    target_wot_speed: float = 7000.0 * RPM_TO_RAD_S
    engagement_speed: float = 1000.0 * RPM_TO_RAD_S
    full_engagement_speed: float = 2600.0 * RPM_TO_RAD_S
    clutch_capacity: float = 120.0
    overrun_capacity: float = 0.5
    slip_regularisation: float = 10.0
    target_exponent: float = 0.6
    speed_filter_time_constant: float = 0.1

    def __post_init__(self) -> None:
        ranges = (
            ("primary_inertia", 0.0, 0.1, "kg m^2"),
            ("efficiency", 0.5, 1.0, "-"),
            ("ratio_low", 1.0, 5.0, "-"),
            ("ratio_overdrive", 0.3, 2.0, "-"),
            ("actuator_time_constant", 0.01, 5.0, "s"),
            ("ratio_rate_limit", 0.01, 50.0, "1/s"),
            ("target_idle_speed", 50.0, 500.0, "rad/s"),
            ("target_wot_speed", 100.0, 1200.0, "rad/s"),
            ("engagement_speed", 10.0, 500.0, "rad/s"),
            ("full_engagement_speed", 10.0, 1000.0, "rad/s"),
            ("clutch_capacity", 1.0, 1000.0, "N m"),
            ("overrun_capacity", 0.0, 1000.0, "N m"),
            ("slip_regularisation", 0.1, 50.0, "rad/s"),
            ("target_exponent", 0.1, 3.0, "-"),
            ("speed_filter_time_constant", 1e-3, 2.0, "s"),
        )
        problems, first = range_problems("eCVT", self, ranges)
        if not problems:
            if self.ratio_overdrive >= self.ratio_low:
                problems.append(f'eCVT parameter "ratio_overdrive": expected < ratio_low '
                                f"({self.ratio_low}), got {self.ratio_overdrive}")
                first = "ratio_overdrive"
            if self.full_engagement_speed <= self.engagement_speed:
                problems.append('eCVT parameter "full_engagement_speed": expected > '
                                f"engagement_speed ({self.engagement_speed:.6g} rad/s), got "
                                f"{self.full_engagement_speed:.6g}")
                first = first or "full_engagement_speed"
        if problems:
            raise ParameterError("; ".join(problems), field=first)

    def as_array(self, crank_inertia: float) -> FloatArray:
        """Pack for the kernels; ``crank_inertia`` is the prototype's J [kg m^2].

        Raises
        ------
        ParameterError
            If ``crank_inertia`` is not a finite value in (0, 1] kg m^2.
        """
        if not (isinstance(crank_inertia, (int, float, np.floating))
                and math.isfinite(crank_inertia) and 0.0 < crank_inertia <= 1.0):
            raise ParameterError(f'eCVT "crank_inertia": expected within (0, 1] kg m^2, got '
                                 f"{crank_inertia!r}", field="crank_inertia")
        p = np.zeros(N_P)
        p[I_J_TOTAL] = float(crank_inertia) + self.primary_inertia
        p[I_ETA] = self.efficiency
        p[I_I_LOW] = self.ratio_low
        p[I_I_OD] = self.ratio_overdrive
        p[I_TAU_ACT] = self.actuator_time_constant
        p[I_RATE] = self.ratio_rate_limit
        p[I_W_IDLE_T] = self.target_idle_speed
        p[I_W_WOT_T] = self.target_wot_speed
        p[I_W_ENG] = self.engagement_speed
        p[I_W_FULL] = self.full_engagement_speed
        p[I_C_MAX] = self.clutch_capacity
        p[I_C_OVER] = self.overrun_capacity
        p[I_DW_REG] = self.slip_regularisation
        p[I_J_PRI] = self.primary_inertia
        p[I_TARGET_EXP] = self.target_exponent
        p[I_TAU_FILT] = self.speed_filter_time_constant
        return p


@njit(cache=True)
def clutch_capacity(w_sec, p):
    """Centrifugal clutch capacity [N m] at secondary (shoe carrier) speed w_sec [rad/s]."""
    we2 = p[I_W_ENG] * p[I_W_ENG]
    frac = (w_sec * w_sec - we2) / (p[I_W_FULL] * p[I_W_FULL] - we2)
    if w_sec <= 0.0 or frac <= 0.0:
        return 0.0
    if frac >= 1.0:
        return p[I_C_MAX]
    return p[I_C_MAX] * frac


@njit(cache=True)
def clutch_torque(x, w_vd, p):
    """Clutch (= output shaft) torque tau_vd [N m] for state x and drum speed w_vd [rad/s]."""
    w_sec = x[0] / x[1]
    cap = clutch_capacity(w_sec, p)
    slip = w_sec - w_vd
    if slip < 0.0 and cap > p[I_C_OVER]:
        cap = p[I_C_OVER]
    return cap * math.tanh(slip / p[I_DW_REG])


@njit(cache=True)
def ratio_command(thr, w_vd, p):
    """Ratio the eCVT controller asks for: target engine speed over output speed, clipped."""
    w_target = p[I_W_IDLE_T] + (p[I_W_WOT_T] - p[I_W_IDLE_T]) * thr ** p[I_TARGET_EXP]
    w_out = w_target / p[I_I_LOW]
    if w_vd > w_out:
        w_out = w_vd
    i_cmd = w_target / w_out
    if i_cmd < p[I_I_OD]:
        i_cmd = p[I_I_OD]
    return i_cmd


@njit(cache=True)
def ecvt_dynamics(t, x, u, p, dx):
    """RK4 dynamics: x = [w_en, i, E_loss], u = [tau_en [N m], w_vd [rad/s], thr [-]]."""
    w_en = x[0]
    i = x[1]
    tau_c = clutch_torque(x, u[1], p)
    eta = p[I_ETA]
    if tau_c >= 0.0:
        tau_pri = tau_c / (eta * i)
    else:
        tau_pri = eta * tau_c / i
    dx[0] = (u[0] - tau_pri) / p[I_J_TOTAL]
    rate = (ratio_command(u[2], x[3], p) - i) / p[I_TAU_ACT]
    if rate > p[I_RATE]:
        rate = p[I_RATE]
    elif rate < -p[I_RATE]:
        rate = -p[I_RATE]
    # keep the ratio inside its mechanical stops even if the state is started outside
    if (i >= p[I_I_LOW] and rate > 0.0) or (i <= p[I_I_OD] and rate < 0.0):
        rate = 0.0
    dx[1] = rate
    # losses: primary power - secondary power (belt) + clutch slip power
    dx[2] = (tau_pri * w_en - tau_c * w_en / i) + tau_c * (w_en / i - u[1])
    dx[3] = (u[1] - x[3]) / p[I_TAU_FILT]


@njit(cache=True)
def _rk4_steps(x, u, p, t0, h, n, work):
    """n classical RK4 steps of ecvt_dynamics (the integrate.rk4_step scheme, spelled out here
    because numba cannot cache a kernel that passes another kernel as a first-class value)."""
    k1, k2, k3, k4, xt = work[0], work[1], work[2], work[3], work[4]
    m = x.shape[0]
    for s in range(n):
        t = t0 + s * h
        ecvt_dynamics(t, x, u, p, k1)
        for i in range(m):
            xt[i] = x[i] + 0.5 * h * k1[i]
        ecvt_dynamics(t + 0.5 * h, xt, u, p, k2)
        for i in range(m):
            xt[i] = x[i] + 0.5 * h * k2[i]
        ecvt_dynamics(t + 0.5 * h, xt, u, p, k3)
        for i in range(m):
            xt[i] = x[i] + h * k3[i]
        ecvt_dynamics(t + h, xt, u, p, k4)
        for i in range(m):
            x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@njit(cache=True)
def ecvt_initial_state(p):
    """Engine idling at the target idle speed, ratio at low, no losses yet (vehicle at rest)."""
    x = np.zeros(N_STATES)
    x[0] = p[I_W_IDLE_T]
    x[1] = p[I_I_LOW]
    return x


@njit(cache=True)
def ecvt_advance(x, p, tau_en, w_vd, thr, t0, dt, h, work):
    """Advance x in place over [t0, t0 + dt] with the inputs held (zero-order hold).

    RK4 sub-steps of ``h`` [s]; ``dt`` must be a multiple of ``h`` (rounded). ``work`` comes from
    :func:`ecvt_workspace` (rows 0-4 RK4 stages, row 5 the held inputs). Returns tau_vd [N m]
    at t0 + dt, evaluated with the held output speed (what the bench's torque sensor reads).
    """
    n = int(dt / h + 0.5)
    u = work[5]
    u[0] = tau_en
    u[1] = w_vd
    u[2] = thr
    _rk4_steps(x, u, p, t0, h, n, work)
    return clutch_torque(x, w_vd, p)


def ecvt_workspace() -> FloatArray:
    """Work array for :func:`ecvt_advance`, shape (6, 3)."""
    return np.zeros((6, _WORK_WIDTH))


class Ecvt:
    """The eCVT as one steppable object (what the emulator process runs).

    Parameters
    ----------
    params : EcvtParameters
        eCVT constants.
    crank_inertia : float
        The prototype's crankshaft inertia J [kg m^2], emulated by the bench's input machine.
    step : float
        Internal RK4 step [s] (default 0.1 ms).

    Attributes
    ----------
    p : ndarray, shape (14,)
        Packed parameters.
    state : ndarray, shape (3,), [rad/s, -, J]
        ``[w_en, i, E_loss]``.

    Examples
    --------
    >>> e = Ecvt(EcvtParameters(), crank_inertia=0.0115)
    >>> w_en, tau_vd = e.advance(tau_en=0.0, w_vd=0.0, thr=0.0, dt=1e-3)
    >>> round(w_en * 60 / (2 * 3.141592653589793)), tau_vd
    (1600, 0.0)
    """

    def __init__(self, params: EcvtParameters, crank_inertia: float, step: float = 1e-4) -> None:
        if not (isinstance(step, (int, float)) and math.isfinite(step) and 1e-6 <= step <= 1e-3):
            raise ValueError(f'eCVT "step": expected within [1e-06, 0.001] s, got {step!r}')
        self.params = params
        self.p: FloatArray = params.as_array(crank_inertia)
        self.step = float(step)
        self._work = ecvt_workspace()
        self.state: FloatArray = ecvt_initial_state(self.p)
        self._tau_vd = 0.0
        self._t = 0.0
        self._n = 0
        ecvt_advance(self.state.copy(), self.p, 0.0, 0.0, 0.0, 0.0, self.step, self.step,
                     self._work)  # compile / warm up

    def reset(self) -> None:
        """Back to the initial state (idle, low ratio, vehicle at rest, clutch open)."""
        self.state[:] = ecvt_initial_state(self.p)
        self._tau_vd = 0.0
        self._t = 0.0
        self._n = 0

    @property
    def time(self) -> float:
        """Simulated time [s] since reset (sum of the dt advanced)."""
        return self._t

    @property
    def ratio(self) -> float:
        """Current ratio i = w_en / w_sec [-]."""
        return float(self.state[1])

    def outputs(self) -> tuple[float, float]:
        """``(w_en [rad/s], tau_vd [N m])`` as of the last advance."""
        return float(self.state[0]), self._tau_vd

    def advance(self, tau_en: float, w_vd: float, thr: float, dt: float) -> tuple[float, float]:
        """Advance by ``dt`` [s] with the inputs held; returns ``(w_en, tau_vd)`` at the end.

        Parameters
        ----------
        tau_en : float
            Engine torque [N m].
        w_vd : float
            Output-shaft speed imposed by the body [rad/s].
        thr : float
            Throttle position read by the eCVT controller, in [0, 1].
        dt : float
            Interval [s], a positive multiple of ``step``.

        Raises
        ------
        ValueError
            If an input is not finite, ``thr`` is outside [0, 1] or ``dt`` is not a positive
            multiple of ``step``.
        """
        for name, value in (("tau_en", tau_en), ("w_vd", w_vd), ("dt", dt)):
            if not math.isfinite(float(value)):
                raise ValueError(f'eCVT input "{name}": expected a finite number, got {value!r}')
        if not 0.0 <= float(thr) <= 1.0:
            raise ValueError(f'eCVT input "thr": expected within [0, 1], got {thr!r}')
        n = round(float(dt) / self.step)
        if n < 1 or abs(n * self.step - float(dt)) > 1e-9 * max(1.0, float(dt)):
            raise ValueError(f'eCVT "dt": expected a positive multiple of step={self.step} s, '
                             f"got {dt!r}")
        self._tau_vd = float(ecvt_advance(self.state, self.p, float(tau_en), float(w_vd),
                                          float(thr), self._t, float(dt), self.step, self._work))
        self._n += n
        self._t = self._n * self.step
        return float(self.state[0]), self._tau_vd
