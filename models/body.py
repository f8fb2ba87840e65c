"""Body numerical substructure: 7-DOF planar motorcycle with tires, suspension, road and air.

Degrees of freedom (positions, then velocities: 14 states)

    q = [x, z, theta, z_f, z_r, phi_f, phi_r]     x: CoG position [m]; z, z_f, z_r: heave of the
    x = [q, v, dz, dtheta, dz_f, dz_r, w_f, w_r]  sprung / front / rear unsprung mass from the
                                                  static equilibrium [m]; theta: pitch, nose-up
                                                  positive [rad]; phi: wheel spin angles [rad]

Forces (all vertical coordinates are deflections from the static equilibrium, so the static
preloads F_s0, F_t0 are solved in closed form from the geometry: the statically determinate
front/rear load split; the initial state ``[l_r, 0, ...]`` is then exactly at rest)

    suspension  F_s = F_s0 + K_s (z_u - z_a) + Z_s (dz_u - dz_a)    z_a = z + l_f theta (front),
                                                                    z - l_r theta (rear)
    tire        F_t = max(0, F_t0 + K_t (h - z_u) + Z_t (dh - dz_u))   one-sided (no pull)
                h = road_height(x_c), dh = road_slope(x_c) v,  x_c = x + l_f / x - l_r
    longitudinal F_x = F_t MF(kappa),  kappa = (w r - v) / sqrt(v^2 + v_reg^2)
                MF(k) = D sin(C atan(B k - E (B k - atan(B k))))  (B 10, C 1.9, D 1, E 0.97)
    rolling     F_rr = sum f_w F_t tanh(v / v_rr),  f_w = 0.0085 + 0.018/p + 1.59e-6 V^2/p
                (p [bar], V [km/h]) -- a force on the chassis, regularised through zero speed
    aero        F_a = 0.5 rho CxA v |v| (wind 0), at the CoG height (no pitch moment)

Equations

    M dv       = F_xf + F_xr - F_a - F_rr
    m_s ddz    = F_sf + F_sr - m_s g
    I_p ddtheta = l_f F_sf - l_r F_sr + h_cg (F_xf + F_xr)     tire forces act at the ground,
                                                                h_cg below the CoG
    m_u ddz_u  = F_t - F_s - m_u g
    I_r dw_r   = i_fd eta_fd(tau_vd) tau_vd - B(tau_rw, w_r) - r_r F_xr
    I_f dw_f   = - B(tau_fw, w_f) - r_f F_xf

Brakes: the brake kernels return a torque signed like the wheel speed. The body applies
``B(tau, w) = max(tau sgn(w), 0) sgn(w) min(|w| / w_lock, 1)``: always opposing the rotation and
fading to zero within ``w_lock`` of standstill, so a brake can dissipate the wheel's energy but
never reverse it. The price is that a brake cannot *hold* a stationary vehicle (no static
friction); the scenario never needs it (the vehicle is still rolling at 45 s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from models._typing import FloatArray
from models._validation import range_problems
from models.errors import ParameterError
from models.parameters import PrototypeParameters
from models.scenario import road_height, road_slope

#: number of body states
N_STATES = 14
GRAVITY = 9.81

# state indices
X, Z, TH, ZF, ZR, PF, PR, V, DZ, DTH, DZF, DZR, WF, WR = range(14)

# parameter-array layout
(P_M, P_MS, P_MUF, P_MUR, P_IP, P_IF, P_IR, P_LF, P_LR, P_HCG, P_RF, P_RR,
 P_KFT, P_ZFT, P_KRT, P_ZRT, P_KFS, P_ZFS, P_KRS, P_ZRS,
 P_FSF0, P_FSR0, P_FTF0, P_FTR0,
 P_B, P_C, P_D, P_E, P_VREG, P_PF, P_PR, P_VRR, P_RHO, P_CXA,
 P_IFD, P_ETAFD, P_WLOCK, P_ROAD, P_IRW) = range(39)
N_P = 39


@dataclass(frozen=True)
class BodyParameters:
    """Body constants that are not prototype parameters (SI unless stated).

    Attributes
    ----------
    wheelbase, cog_behind_front, cog_height : float
        Geometry [m] (docs/models.md).
    unsprung_front, unsprung_rear : float
        Unsprung masses [kg] (included in the prototype's total mass M).
    pitch_inertia : float
        Sprung pitch inertia [kg m^2].
    spin_inertia_front, spin_inertia_rear : float
        Wheel spin inertias [kg m^2].
    radius_rear, radius_front : float
        Effective rolling radii [m]; the front is 4 % smaller (Table 1's 490/470 rpm).
    mf_b, mf_c, mf_d, mf_e : float
        Magic-Formula longitudinal coefficients [-].
    slip_speed_regularisation : float
        v_reg of the slip denominator [m/s] (finite slip at standstill, stable RK4 at 0.1 ms).
    pressure_front, pressure_rear : float
        Tire pressures [bar] for the rolling-resistance law.
    rolling_speed_regularisation : float
        v_rr of the rolling-resistance sign function [m/s].
    air_density, drag_area : float
        rho [kg/m^3] and CxA [m^2].
    final_drive, final_drive_efficiency : float
        Output shaft to rear wheel ratio [-] and its efficiency [-].
    brake_lock_speed : float
        w_lock [rad/s] below which an applied brake torque fades out (see module docstring).
    road : bool
        False: flat road (h = 0), for closed-form tests; True: the scenario's road.
    """

    wheelbase: float = 1.45
    cog_behind_front: float = 0.65
    cog_height: float = 0.6
    unsprung_front: float = 15.0
    unsprung_rear: float = 30.0
    pitch_inertia: float = 45.0
    spin_inertia_front: float = 0.45
    spin_inertia_rear: float = 0.75
    radius_rear: float = 0.30
    radius_front: float = 0.288
    mf_b: float = 10.0
    mf_c: float = 1.9
    mf_d: float = 1.0
    mf_e: float = 0.97
    slip_speed_regularisation: float = 1.0
    pressure_front: float = 2.5
    pressure_rear: float = 2.9
    rolling_speed_regularisation: float = 0.1
    air_density: float = 1.2
    drag_area: float = 0.45
    final_drive: float = 7.4
    final_drive_efficiency: float = 0.97
    brake_lock_speed: float = 0.05
    output_shaft_inertia: float = 0.005
    road: bool = True

    def __post_init__(self) -> None:
        ranges = (
            ("wheelbase", 0.5, 3.0, "m"), ("cog_behind_front", 0.05, 2.9, "m"),
            ("cog_height", 0.1, 2.0, "m"), ("unsprung_front", 1.0, 100.0, "kg"),
            ("unsprung_rear", 1.0, 100.0, "kg"), ("pitch_inertia", 1.0, 1000.0, "kg m^2"),
            ("spin_inertia_front", 0.01, 10.0, "kg m^2"),
            ("spin_inertia_rear", 0.01, 10.0, "kg m^2"),
            ("radius_rear", 0.1, 1.0, "m"), ("radius_front", 0.1, 1.0, "m"),
            ("mf_b", 0.1, 50.0, "-"), ("mf_c", 0.1, 3.0, "-"), ("mf_d", 0.1, 2.0, "-"),
            ("mf_e", -5.0, 1.0, "-"), ("slip_speed_regularisation", 0.01, 10.0, "m/s"),
            ("pressure_front", 0.5, 6.0, "bar"), ("pressure_rear", 0.5, 6.0, "bar"),
            ("rolling_speed_regularisation", 1e-3, 5.0, "m/s"),
            ("air_density", 0.0, 2.0, "kg/m^3"), ("drag_area", 0.0, 5.0, "m^2"),
            ("final_drive", 0.5, 30.0, "-"), ("final_drive_efficiency", 0.5, 1.0, "-"),
            ("brake_lock_speed", 1e-4, 10.0, "rad/s"),
            ("output_shaft_inertia", 0.0, 0.1, "kg m^2"),
        )
        problems, first = range_problems("body", self, ranges)
        if not problems and self.cog_behind_front >= self.wheelbase:
            problems.append(f'body parameter "cog_behind_front": expected < wheelbase '
                            f"({self.wheelbase} m), got {self.cog_behind_front}")
            first = "cog_behind_front"
        if problems:
            raise ParameterError("; ".join(problems), field=first)

    def as_array(self, prototype: PrototypeParameters) -> FloatArray:
        """Pack with the prototype's M and tire/suspension K, Z; solves the static preloads.

        Raises
        ------
        ParameterError
            If the unsprung masses leave no sprung mass.
        """
        m_total = float(prototype.M)
        m_s = m_total - self.unsprung_front - self.unsprung_rear
        if m_s <= 0.0:
            raise ParameterError(f'body: total mass "M" ({m_total} kg) must exceed the unsprung '
                                 f"masses ({self.unsprung_front + self.unsprung_rear} kg)",
                                 field="M")
        l_f = self.cog_behind_front
        l_r = self.wheelbase - l_f
        p = np.zeros(N_P)
        p[P_M] = m_total
        p[P_MS] = m_s
        p[P_MUF] = self.unsprung_front
        p[P_MUR] = self.unsprung_rear
        p[P_IP] = self.pitch_inertia
        p[P_IF] = self.spin_inertia_front
        p[P_IR] = self.spin_inertia_rear
        p[P_LF] = l_f
        p[P_LR] = l_r
        p[P_HCG] = self.cog_height
        p[P_RF] = self.radius_front
        p[P_RR] = self.radius_rear
        p[P_KFT] = prototype.K_ft
        p[P_ZFT] = prototype.Z_ft
        p[P_KRT] = prototype.K_rt
        p[P_ZRT] = prototype.Z_rt
        p[P_KFS] = prototype.K_fs
        p[P_ZFS] = prototype.Z_fs
        p[P_KRS] = prototype.K_rs
        p[P_ZRS] = prototype.Z_rs
        # static equilibrium: moments about the sprung CoG and vertical balance
        p[P_FSF0] = m_s * GRAVITY * l_r / self.wheelbase
        p[P_FSR0] = m_s * GRAVITY * l_f / self.wheelbase
        p[P_FTF0] = p[P_FSF0] + self.unsprung_front * GRAVITY
        p[P_FTR0] = p[P_FSR0] + self.unsprung_rear * GRAVITY
        p[P_B] = self.mf_b
        p[P_C] = self.mf_c
        p[P_D] = self.mf_d
        p[P_E] = self.mf_e
        p[P_VREG] = self.slip_speed_regularisation
        p[P_PF] = self.pressure_front
        p[P_PR] = self.pressure_rear
        p[P_VRR] = self.rolling_speed_regularisation
        p[P_RHO] = self.air_density
        p[P_CXA] = self.drag_area
        p[P_IFD] = self.final_drive
        p[P_ETAFD] = self.final_drive_efficiency
        p[P_WLOCK] = self.brake_lock_speed
        p[P_ROAD] = 1.0 if self.road else 0.0
        # rear wheel + clutch drum / final drive reflected through i_final^2
        p[P_IRW] = self.spin_inertia_rear + self.output_shaft_inertia * self.final_drive ** 2
        return p


@njit(cache=True)
def magic_formula(kappa, p):
    """Normalised longitudinal force F_x / F_z [-] at slip ratio kappa [-]."""
    bk = p[P_B] * kappa
    return p[P_D] * math.sin(p[P_C] * math.atan(bk - p[P_E] * (bk - math.atan(bk))))


@njit(cache=True)
def rolling_coefficient(v, pressure):
    """f_w [-] at speed v [m/s] and tire pressure [bar] (V in km/h inside the law)."""
    vk = 3.6 * v
    return 0.0085 + 0.018 / pressure + 1.59e-6 * vk * vk / pressure


@njit(cache=True)
def brake_applied(tau, w, w_lock):
    """Torque the body subtracts for a brake torque tau [N m] at wheel speed w [rad/s].

    Dissipative by construction: opposes w, zero at w = 0, fades within w_lock, never reverses.
    """
    if w > 0.0:
        mag = tau if tau > 0.0 else 0.0
        return mag * (w / w_lock if w < w_lock else 1.0)
    if w < 0.0:
        mag = -tau if tau < 0.0 else 0.0
        return -mag * (-w / w_lock if -w < w_lock else 1.0)
    return 0.0


@njit(cache=True)
def tire_loads(x, p):
    """(F_tf, F_tr) vertical tire loads [N] (one-sided) for state x."""
    if p[P_ROAD] > 0.5:
        xf = x[X] + p[P_LF]
        xr = x[X] - p[P_LR]
        hf = road_height(xf)
        hr = road_height(xr)
        dhf = road_slope(xf) * x[V]
        dhr = road_slope(xr) * x[V]
    else:
        hf = hr = dhf = dhr = 0.0
    ftf = p[P_FTF0] + p[P_KFT] * (hf - x[ZF]) + p[P_ZFT] * (dhf - x[DZF])
    ftr = p[P_FTR0] + p[P_KRT] * (hr - x[ZR]) + p[P_ZRT] * (dhr - x[DZR])
    return (ftf if ftf > 0.0 else 0.0), (ftr if ftr > 0.0 else 0.0)


@njit(cache=True)
def body_dynamics(t, x, u, p, dx):
    """RK4 dynamics; u = [tau_vd [N m], tau_rw [N m], tau_fw [N m]] held over the step."""
    v = x[V]
    l_f = p[P_LF]
    l_r = p[P_LR]
    # suspension (front attach z + l_f theta, rear z - l_r theta)
    fsf = (p[P_FSF0] + p[P_KFS] * (x[ZF] - x[Z] - l_f * x[TH])
           + p[P_ZFS] * (x[DZF] - x[DZ] - l_f * x[DTH]))
    fsr = (p[P_FSR0] + p[P_KRS] * (x[ZR] - x[Z] + l_r * x[TH])
           + p[P_ZRS] * (x[DZR] - x[DZ] + l_r * x[DTH]))
    ftf, ftr = tire_loads(x, p)
    # longitudinal tire forces
    den = math.sqrt(v * v + p[P_VREG] * p[P_VREG])
    fxf = ftf * magic_formula((x[WF] * p[P_RF] - v) / den, p)
    fxr = ftr * magic_formula((x[WR] * p[P_RR] - v) / den, p)
    f_rr = (rolling_coefficient(v, p[P_PF]) * ftf + rolling_coefficient(v, p[P_PR]) * ftr) \
        * math.tanh(v / p[P_VRR])
    f_a = 0.5 * p[P_RHO] * p[P_CXA] * v * abs(v)
    tau_vd = u[0]
    drive = p[P_IFD] * tau_vd * (p[P_ETAFD] if tau_vd >= 0.0 else 1.0 / p[P_ETAFD])
    for i in range(7):
        dx[i] = x[7 + i]
    dx[V] = (fxf + fxr - f_a - f_rr) / p[P_M]
    dx[DZ] = (fsf + fsr) / p[P_MS] - GRAVITY
    dx[DTH] = (l_f * fsf - l_r * fsr + p[P_HCG] * (fxf + fxr)) / p[P_IP]
    dx[DZF] = (ftf - fsf) / p[P_MUF] - GRAVITY
    dx[DZR] = (ftr - fsr) / p[P_MUR] - GRAVITY
    dx[WF] = (-brake_applied(u[2], x[WF], p[P_WLOCK]) - p[P_RF] * fxf) / p[P_IF]
    dx[WR] = (drive - brake_applied(u[1], x[WR], p[P_WLOCK]) - p[P_RR] * fxr) / p[P_IRW]


@njit(cache=True)
def body_initial_state(p):
    """Static equilibrium at rest, rear contact at road x = 0 (flat run-up, front at l_f + l_r)."""
    x = np.zeros(N_STATES)
    x[X] = p[P_LR]
    return x


@njit(cache=True)
def output_shaft_speed(x, p):
    """w_vd [rad/s] = i_final w_rw."""
    return p[P_IFD] * x[WR]


class Body:
    """Checked wrapper around the body kernels.

    Parameters
    ----------
    params : BodyParameters
        Geometry, tire and environment constants.
    prototype : PrototypeParameters
        Supplies M and the tire/suspension K, Z (Table 2).

    Attributes
    ----------
    p : ndarray, shape (38,)
        Packed parameters.
    """

    n_states = N_STATES

    def __init__(self, params: BodyParameters, prototype: PrototypeParameters) -> None:
        self.params = params
        self.p: FloatArray = params.as_array(prototype)

    def initial_state(self) -> FloatArray:
        """Static equilibrium at rest, shape (14,)."""
        x: FloatArray = body_initial_state(self.p)
        return x

    def dynamics(self, t: float, x: FloatArray, u: FloatArray) -> FloatArray:
        """dx/dt, shape (14,), for ``x`` shape (14,) and ``u = [tau_vd, tau_rw, tau_fw]`` [N m].

        Raises
        ------
        ValueError
            If ``x`` or ``u`` has the wrong shape or holds non-finite values.
        """
        x_arr = _checked(x, (N_STATES,), "body state x")
        u_arr = _checked(u, (3,), "body inputs [tau_vd, tau_rw, tau_fw]")
        dx = np.zeros(N_STATES)
        body_dynamics(float(t), x_arr, u_arr, self.p, dx)
        return dx

    def outputs(self, x: FloatArray) -> dict[str, float]:
        """Interface outputs ``w_vd, w_rw, w_fw`` [rad/s], ``v`` [m/s], ``x`` [m] of state ``x``."""
        x_arr = _checked(x, (N_STATES,), "body state x")
        return {"w_vd": float(output_shaft_speed(x_arr, self.p)), "w_rw": float(x_arr[WR]),
                "w_fw": float(x_arr[WF]), "v": float(x_arr[V]), "x": float(x_arr[X])}

    def tire_loads(self, x: FloatArray) -> tuple[float, float]:
        """``(F_front, F_rear)`` vertical tire loads [N]."""
        x_arr = _checked(x, (N_STATES,), "body state x")
        ftf, ftr = tire_loads(x_arr, self.p)
        return float(ftf), float(ftr)


def _checked(a: FloatArray, shape: tuple[int, ...], name: str) -> FloatArray:
    arr = np.ascontiguousarray(a, dtype=float)
    if arr.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: expected finite values, got {arr}")
    return arr
