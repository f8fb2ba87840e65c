"""Hydraulic disc brake, full-order model (FOM): lever, master cylinder, line, caliper, LuGre pads.

One module serves both wheels; :data:`FRONT_BRAKE` and :data:`REAR_BRAKE` are its two presets.
Inputs are the lever/pedal force ``F`` [N] and the wheel speed ``omega`` [rad/s]; the output is
the brake torque ``tau`` [N m], signed like ``omega`` (it opposes the rotation; the body
subtracts it). ``docs/models.md`` gives every equation, parameter value and source.

Model (state ``x``, shape ``(2 N + 3,)``, ``N = n_segments``):

* master cylinder, a pressure source: ``p_mc = max(0, F i_lever - F_pre) / A_mc`` [Pa]
  (``F_pre`` is the return-spring preload at the piston; with the seal rollback it makes the
  small cut-off: no torque below F ~ 1.6 N front, ~1.9 N rear);
* line: N lumped segments, each an inertance ``I = rho L_s / A_l`` and a laminar
  (Hagen-Poiseuille) resistance ``R = 128 eta L_s / (pi d_l^4)`` carrying the flow ``q_k``
  [m^3/s] into a node of compliance ``C = A_l L_s / beta_eff`` (``beta_eff`` includes the hose
  expansion; the last node also holds the caliper chamber). The node's elastic pressure
  ``p_k`` [Pa] is the state; the hose wall is Kelvin-Voigt, so the pressure the fluid sees is
  ``P_k = p_k + (tau_w / C_k)(q_k - q_{k+1})``. The fittings (master-cylinder outlet, banjo
  bolts, caliper bore) add a laminar resistance, half in the first and half in the last
  segment: ``I dq_k/dt = P_{k-1} - P_k - R_k q_k`` (``P_0 = p_mc``),
  ``C_k dp_k/dt = q_k - q_{k+1}`` (``q_{N+1} = A_p v_p``);
* caliper piston (mass ``m_p`` with its pad), seal retraction spring/damper and the one-sided
  pad contact beyond the running clearance ``c``:
  ``m_p dv_p/dt = A_p P_N - k_s x_p - d_s v_p - F_cl``,
  ``F_cl = max(0, k_pad (x_p - c) + d_pad v_p)`` if ``x_p > c`` else 0 (pushes, never pulls);
* LuGre pad/disc friction (normalised by the clamp force), sliding speed ``v = omega r_eff``:
  ``dz/dt = v - sigma0 |v| z / g(v)``, ``g(v) = mu_c + (mu_s - mu_c) exp(-(v / v_s)^2)``,
  ``mu = sigma0 z + sigma1 dz/dt + sigma2 v``, ``tau = n_pads mu F_cl r_eff``.

Zero wheel speed gives zero settled torque, and the model never reverses a stopped wheel:
the friction torque is the bristle force ``sigma0 z`` (+ its damping), and the bristle
deflection only changes when the disc slides (``dz/dt = v`` at ``v = 0``). Held at
``omega = 0`` from the released state, ``z`` stays 0, so ``mu = 0`` and ``tau = 0`` whatever
the clamp force; a static Coulomb law ``mu_c sign(v)`` would instead give +-``mu_c F_cl`` at
rest and, integrated by the body, drive the wheel backwards (chatter). When a wheel stops
while braked, what is left is the elastic bristle reaction (``|sigma0 z| <= mu_s``): it
relaxes as the wheel yields by the bristle deflection (micrometres), it cannot spin it
backwards. For ``omega -> 0+`` the settled torque tends to the stiction level
``n_pads mu_s F_cl r_eff`` (the LuGre steady state is ``g(v) sign(v) + sigma2 v``), so the
settled map jumps at exactly ``omega = 0``; the bristle relaxation time ``g / (sigma0 |v|)``
grows as ``1/|omega|``, which bounds how small an ``omega`` :func:`settled_torque` can settle.

Stiffness and the FOM step: the bristle equation is linear in ``z`` with rate
``lambda = sigma0 |v| / g(v)`` (1.35e6 1/s at the top of the front design box), so explicit
RK4 (real-axis stability limit ``h lambda < 2.785``) needs ``h`` of the order of a microsecond.
The pad contact (|eigenvalue| ~3.3e4 1/s) and the line modes (~230-1900 rad/s) are far less
stiff. ``step = 1e-6 s`` (``BrakeParameters.step``) is chosen by the convergence study in
``tests/models/test_brake.py``: halving it changes the settled torque by ~1e-13 and a braking
transient by <= 1e-4 (relative); 2x it is stable with only 3 % margin at the front top
speed; 4x diverges for |omega| > ~27 rad/s. The FOM therefore costs 100 RK4 steps per
0.1 ms host step (~31 us compiled, ``docs/models.md``).

Release: the torque is exactly 0 once the pad lifts off (``x_p <= c``); after a step release
from 50 N that takes ~8 ms (front) / ~12 ms (rear), and on the scenario's ramp the torque
vanishes when F passes the cut-off (~1.6 N front, ~1.9 N rear), i.e. before F reaches 0.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields

import numpy as np
from numba import njit

from models._typing import FloatArray
from models._validation import whole_steps
from models.errors import ModelError, NumericalFault, ParameterError
from models.integrate import rk4_workspace

__all__ = [
    "EFFICIENT_STEP_S",
    "FRONT_BRAKE",
    "FRONT_DESIGN_BOUNDS",
    "MAX_FORCE_N",
    "N_PARAMS",
    "REAR_BRAKE",
    "REAR_DESIGN_BOUNDS",
    "RK4_REAL_STABILITY_LIMIT",
    "SCHEMES",
    "Brake",
    "BrakeNotSettledError",
    "BrakeParameters",
    "brake_advance",
    "brake_advance_efficient",
    "brake_dynamics",
    "brake_initial_state",
    "brake_n_states",
    "brake_torque",
    "efficient_parameters",
    "settled_torque",
    "settled_torque_batch",
    "steady_state_torque",
    "torque_history",
]

#: rev/min -> rad/s
_RPM = 2.0 * math.pi / 60.0
#: Table 1 input box of the front brake, SI: [[F_lo, F_hi] [N], [w_lo, w_hi] [rad/s]]
FRONT_DESIGN_BOUNDS: FloatArray = np.array([[0.0, 50.0], [0.0, 490.0 * _RPM]])
#: Table 1 input box of the rear brake, SI: [[F_lo, F_hi] [N], [w_lo, w_hi] [rad/s]]
REAR_DESIGN_BOUNDS: FloatArray = np.array([[0.0, 50.0], [0.0, 470.0 * _RPM]])
FRONT_DESIGN_BOUNDS.flags.writeable = False
REAR_DESIGN_BOUNDS.flags.writeable = False

#: |h lambda| at which classical RK4 loses stability on the negative real axis
RK4_REAL_STABILITY_LIMIT = 2.785
#: fraction of the RK4 limit that :class:`Brake` and :func:`settled_torque` accept for |omega|
_STABILITY_MARGIN = 0.9
#: largest lever force the wrappers accept [N] (10x the design box; the model stays linear)
MAX_FORCE_N = 500.0
#: hydraulic RK4 step of the efficient FOM [s]: the largest step of the convergence study
#: (tests/models/test_brake_efficient.py, docs/models.md) within 0.01 % NRMSE of the reference
#: on the nominal run; 100 us diverges in pad contact (|h lambda| = 3.3 > 2.785)
EFFICIENT_STEP_S = 5.0e-5
#: integration schemes of the FOM: the 1 us all-RK4 reference and the efficient one
SCHEMES = ("reference", "efficient")


def efficient_parameters(params: BrakeParameters, step: float = EFFICIENT_STEP_S
                         ) -> BrakeParameters:
    """``params`` with ``step`` set to the efficient FOM's hydraulic RK4 step [s]."""
    return dataclasses.replace(params, step=step)


class BrakeNotSettledError(ModelError, RuntimeError):
    """:func:`settled_torque` did not meet its settling criterion within ``max_time``."""

    def __init__(self, message: str, *, force: float, omega: float, torque: float) -> None:
        super().__init__(message)
        #: inputs of the point that did not settle [N], [rad/s]
        self.force = force
        self.omega = omega
        #: torque at the end of the attempt [N m]
        self.torque = torque


@dataclass(frozen=True)
class BrakeParameters:
    """Physical parameters of one hydraulic disc brake (SI) and the FOM's integration step.

    Values, units and sources of both presets: ``docs/models.md``. Construction checks
    every field and raises one :class:`~models.errors.ParameterError` listing every problem.

    Attributes
    ----------
    lever_ratio : float
        Lever (or pedal) mechanical advantage from the force input to the master-cylinder
        piston [-].
    mc_diameter : float
        Master-cylinder bore [m].
    mc_preload : float
        Master-cylinder return-spring preload at its piston [N] (the cut-off).
    line_length, line_diameter : float
        Hose length and bore [m].
    n_segments : int
        Number of lumped line segments N [-].
    fluid_density : float
        Brake-fluid density [kg/m^3].
    fluid_viscosity : float
        Brake-fluid dynamic viscosity [Pa s].
    bulk_modulus : float
        Effective bulk modulus of the line, fluid and hose expansion together [Pa].
    fitting_resistance : float
        Total laminar resistance of the fittings [Pa s/m^3], split between both line ends.
    hose_retardation_time : float
        Kelvin-Voigt retardation time of the hose-wall expansion [s]: a node's pressure is
        its elastic pressure plus ``hose_retardation_time / C`` times its net inflow.
    caliper_volume : float
        Fluid volume of the caliper chamber and passages [m^3].
    caliper_bulk_modulus : float
        Effective bulk modulus of the caliper chamber (fluid, seal and housing) [Pa].
    piston_diameter : float
        Caliper piston diameter [m] (one equivalent piston; floating caliper).
    piston_mass : float
        Piston plus pad and backing plate [kg].
    seal_stiffness, seal_damping : float
        Square-seal rollback (retraction) spring [N/m] and its damping [N s/m].
    running_clearance : float
        Pad-disc clearance of the released brake at the piston [m].
    pad_stiffness, pad_damping : float
        Contact stiffness (pads and caliper housing in series) [N/m] and damping [N s/m].
    n_pads : float
        Friction faces acting on the disc [-] (2: both sides of one disc).
    effective_radius : float
        Effective friction radius of the pads on the disc [m].
    mu_static, mu_coulomb : float
        Stiction and Coulomb friction coefficients of the Stribeck curve [-].
    stribeck_velocity : float
        Stribeck velocity v_s [m/s].
    sigma0 : float
        LuGre bristle stiffness, normalised by the clamp force [1/m].
    sigma1 : float
        LuGre bristle damping, normalised [s/m].
    sigma2 : float
        LuGre viscous term, normalised [s/m].
    step : float
        The FOM's own fixed RK4 step [s].
    """

    lever_ratio: float  #: [-]
    mc_diameter: float  #: [m]
    mc_preload: float  #: [N]
    line_length: float  #: [m]
    line_diameter: float  #: [m]
    n_segments: int  #: [-]
    fluid_density: float  #: [kg/m^3]
    fluid_viscosity: float  #: [Pa s]
    bulk_modulus: float  #: [Pa]
    fitting_resistance: float  #: [Pa s/m^3]
    hose_retardation_time: float  #: [s]
    caliper_volume: float  #: [m^3]
    caliper_bulk_modulus: float  #: [Pa]
    piston_diameter: float  #: [m]
    piston_mass: float  #: [kg]
    seal_stiffness: float  #: [N/m]
    seal_damping: float  #: [N s/m]
    running_clearance: float  #: [m]
    pad_stiffness: float  #: [N/m]
    pad_damping: float  #: [N s/m]
    n_pads: float  #: [-]
    effective_radius: float  #: [m]
    mu_static: float  #: [-]
    mu_coulomb: float  #: [-]
    stribeck_velocity: float  #: [m/s]
    sigma0: float  #: [1/m]
    sigma1: float  #: [s/m]
    sigma2: float  #: [s/m]
    step: float  #: [s]

    def __post_init__(self) -> None:
        problems = []
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "n_segments":
                if not isinstance(value, int) or isinstance(value, bool) or not (
                    1 <= value <= _MAX_SEGMENTS
                ):
                    problems.append(
                        f"n_segments: expected an int in [1, {_MAX_SEGMENTS}], got {value!r}")
                continue
            if not isinstance(value, int | float) or isinstance(value, bool):
                problems.append(f"{f.name}: expected a number, got {value!r}")
                continue
            if not math.isfinite(value):
                problems.append(f"{f.name}: expected a finite number, got {value!r}")
                continue
            allow_zero = f.name in _MAY_BE_ZERO
            if value < 0.0 or (value == 0.0 and not allow_zero):
                bound = ">= 0" if allow_zero else "> 0"
                problems.append(f"{f.name}: expected {bound}, got {value!r}")
        if _is_num(self.mu_static) and _is_num(self.mu_coulomb) and (
            self.mu_static < self.mu_coulomb
        ):
            problems.append(
                f"mu_static: expected >= mu_coulomb ({self.mu_coulomb!r}), got {self.mu_static!r}"
            )
        if problems:
            raise ParameterError(
                "BrakeParameters: " + "; ".join(problems),
                field=problems[0].split(":", 1)[0],
            )

    @property
    def cutoff_force(self) -> float:
        """Largest lever force [N] whose settled torque is exactly 0, at every wheel speed.

        The pads stay off the disc while the piston force does not overcome the seal rollback
        over the running clearance, ``A_p p_mc <= k_s c``, i.e.
        ``F <= (F_pre + A_mc k_s c / A_p) / i_lever`` (1.57 N front, 1.90 N rear). The ROMs
        reproduce this dead zone exactly (``input_cutoff``, :mod:`models.rom.floor`).
        """
        a_mc = 0.25 * math.pi * self.mc_diameter**2
        a_p = 0.25 * math.pi * self.piston_diameter**2
        push_at_contact = a_mc * self.seal_stiffness * self.running_clearance / a_p
        return (self.mc_preload + push_at_contact) / self.lever_ratio

    @property
    def max_stable_omega(self) -> float:
        """Largest |omega| [rad/s] the wrappers accept: 0.9 x the RK4 bristle-stability limit."""
        g_min = min(self.mu_static, self.mu_coulomb)
        lam_per_omega = self.sigma0 * self.effective_radius / g_min
        return _STABILITY_MARGIN * RK4_REAL_STABILITY_LIMIT / (lam_per_omega * self.step)

    def as_array(self) -> FloatArray:
        """Parameter array ``p`` of the kernels, shape (``N_PARAMS``,), float64.

        The fields in declaration order (``n_segments`` as a float), then the derived
        coefficients the kernels use (areas, segment inertance/resistance/compliance).
        """
        head = [float(getattr(self, f.name)) for f in fields(self)]
        n = self.n_segments
        seg_len = self.line_length / n
        a_line = 0.25 * math.pi * self.line_diameter**2
        inertance = self.fluid_density * seg_len / a_line
        resistance = 128.0 * self.fluid_viscosity * seg_len / (math.pi * self.line_diameter**4)
        compliance = a_line * seg_len / self.bulk_modulus
        caliper_compliance = self.caliper_volume / self.caliper_bulk_modulus
        derived = [
            0.25 * math.pi * self.mc_diameter**2,  # A_mc [m^2]
            0.25 * math.pi * self.piston_diameter**2,  # A_p [m^2]
            1.0 / inertance,  # 1/I [m^4/kg]
            resistance,  # R per segment [Pa s/m^3]
            0.5 * self.fitting_resistance,  # at each line end [Pa s/m^3]
            1.0 / compliance,  # 1/C of an inner node [Pa/m^3]
            1.0 / (compliance + caliper_compliance),  # 1/C of the caliper node [Pa/m^3]
        ]
        return np.array(head + derived, dtype=np.float64)


_MAY_BE_ZERO = frozenset(
    {"mc_preload", "fitting_resistance", "hose_retardation_time", "caliper_volume",
     "seal_damping", "running_clearance", "pad_damping", "sigma1", "sigma2"}
)
_MAX_SEGMENTS = 64


def _is_num(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


# Parameter-array layout (indices are compile-time constants in the kernels).
_FIELD_NAMES = [f.name for f in fields(BrakeParameters)]
_LEVER, _PRELOAD = _FIELD_NAMES.index("lever_ratio"), _FIELD_NAMES.index("mc_preload")
_NSEG = _FIELD_NAMES.index("n_segments")
_M_P = _FIELD_NAMES.index("piston_mass")
_K_S, _D_S = _FIELD_NAMES.index("seal_stiffness"), _FIELD_NAMES.index("seal_damping")
_CLEAR = _FIELD_NAMES.index("running_clearance")
_K_PAD, _D_PAD = _FIELD_NAMES.index("pad_stiffness"), _FIELD_NAMES.index("pad_damping")
_NPADS, _R_EFF = _FIELD_NAMES.index("n_pads"), _FIELD_NAMES.index("effective_radius")
_MU_S, _MU_C = _FIELD_NAMES.index("mu_static"), _FIELD_NAMES.index("mu_coulomb")
_V_S = _FIELD_NAMES.index("stribeck_velocity")
_SIG0, _SIG1, _SIG2 = (_FIELD_NAMES.index(f"sigma{i}") for i in range(3))
_STEP = _FIELD_NAMES.index("step")
_TAU_W = _FIELD_NAMES.index("hose_retardation_time")
_A_MC = len(_FIELD_NAMES)
_A_P = _A_MC + 1
_INV_I = _A_MC + 2
_R_SEG = _A_MC + 3
_R_FIT = _A_MC + 4
_INV_C = _A_MC + 5
_INV_C_CAL = _A_MC + 6
#: length of ``BrakeParameters.as_array()``
N_PARAMS = _A_MC + 7

#: floors of the settling criterion's scales: pressure [Pa], torque [N m]
_P_FLOOR = 1.0e3
_TAU_FLOOR = 1.0e-9


# --------------------------------------------------------------------------------------------
# kernels
# --------------------------------------------------------------------------------------------
@njit(cache=True)
def brake_n_states(p):
    """Number of states, ``2 n_segments + 3``: flows, pressures, piston x and v, bristle z."""
    return 2 * int(p[_NSEG]) + 3


@njit(cache=True)
def brake_initial_state(p):
    """Released brake at rest: no pressure, no flow, piston retracted, bristles relaxed."""
    return np.zeros(brake_n_states(p))


@njit(cache=True)
def _mc_pressure(force, p):
    """Master-cylinder pressure [Pa] for lever force ``force`` [N] (zero below the cut-off)."""
    f = force * p[_LEVER] - p[_PRELOAD]
    if f <= 0.0:
        return 0.0
    return f / p[_A_MC]


@njit(cache=True)
def _clamp_force(xp, vp, p):
    """One-sided pad contact force [N]: spring-damper beyond the clearance, never pulling."""
    pen = xp - p[_CLEAR]
    if pen <= 0.0:
        return 0.0
    f = p[_K_PAD] * pen + p[_D_PAD] * vp
    if f <= 0.0:
        return 0.0
    return f


@njit(cache=True)
def _stribeck(v, p):
    """Stribeck curve g(v) [-] between mu_s (v = 0) and mu_c (|v| >> v_s)."""
    r = v / p[_V_S]
    return p[_MU_C] + (p[_MU_S] - p[_MU_C]) * math.exp(-r * r)


@njit(cache=True)
def _bristle_rate(z, v, p):
    """LuGre dz/dt [m/s] at bristle deflection z [m] and sliding speed v [m/s]."""
    return v - p[_SIG0] * abs(v) * z / _stribeck(v, p)


@njit(cache=True)
def _rhs_held(x, p_mc, v, g, p, dx):
    """State derivative for held inputs, given p_mc [Pa], v = omega r_eff [m/s], g = g(v)."""
    n = int(p[_NSEG])
    inv_i = p[_INV_I]
    r_seg = p[_R_SEG]
    r_fit = p[_R_FIT]
    kv = p[_TAU_W] * p[_INV_C]
    i_xp = 2 * n
    xp = x[i_xp]
    vp = x[i_xp + 1]
    a_p = p[_A_P]
    q_piston = a_p * vp
    # line flows: I dq_k/dt = p_{k-1} - p_k - R_k q_k with p_0 = p_mc; node pressure
    # p_k = elastic pressure + Kelvin-Voigt hose-wall term tau_w / C_k * (q_k - q_{k+1})
    p_up = p_mc
    for k in range(n - 1):
        p_k = x[n + k] + kv * (x[k] - x[k + 1])
        r = r_seg + r_fit if k == 0 else r_seg
        dx[k] = inv_i * (p_up - p_k - r * x[k])
        p_up = p_k
    q_n = x[n - 1]
    p_cal = x[2 * n - 1] + p[_TAU_W] * p[_INV_C_CAL] * (q_n - q_piston)
    r = r_seg + r_fit if n > 1 else r_seg + 2.0 * r_fit
    dx[n - 1] = inv_i * (p_up - p_cal - r * q_n)
    # elastic node pressures: C_k dp_k/dt = q_k - q_{k+1}
    inv_c = p[_INV_C]
    for k in range(n - 1):
        dx[n + k] = inv_c * (x[k] - x[k + 1])
    dx[2 * n - 1] = p[_INV_C_CAL] * (q_n - q_piston)
    # caliper piston, driven by the caliper pressure
    f_cl = _clamp_force(xp, vp, p)
    dx[i_xp] = vp
    dx[i_xp + 1] = (a_p * p_cal - p[_K_S] * xp - p[_D_S] * vp - f_cl) / p[_M_P]
    # LuGre bristles
    dx[i_xp + 2] = v - p[_SIG0] * abs(v) * x[i_xp + 2] / g


@njit(cache=True)
def _rhs(x, force, omega, p, dx):
    """Time derivative of the state for held inputs (scalar form of :func:`brake_dynamics`)."""
    v = omega * p[_R_EFF]
    _rhs_held(x, _mc_pressure(force, p), v, _stribeck(v, p), p, dx)


@njit(cache=True)
def brake_dynamics(t, x, u, p, dx):
    """Brake dynamics in the :func:`models.integrate.rk4_step` signature.

    ``t`` [s] (unused: autonomous), ``x`` shape (n_states,), ``u = [F [N], omega [rad/s]]``,
    ``p = BrakeParameters.as_array()``; writes dx/dt into ``dx``, allocates nothing.
    """
    _rhs(x, u[0], u[1], p, dx)


@njit(cache=True)
def brake_torque(x, p, omega):
    """Brake torque [N m] of state ``x`` at wheel speed ``omega`` [rad/s], signed like omega.

    ``tau = n_pads (sigma0 z + sigma1 dz/dt + sigma2 v) F_cl r_eff`` with ``v = omega r_eff``.
    """
    n = int(p[_NSEG])
    f_cl = _clamp_force(x[2 * n], x[2 * n + 1], p)
    if f_cl == 0.0:
        return 0.0
    z = x[2 * n + 2]
    v = omega * p[_R_EFF]
    mu = p[_SIG0] * z + p[_SIG1] * _bristle_rate(z, v, p) + p[_SIG2] * v
    return p[_NPADS] * mu * f_cl * p[_R_EFF]


@njit(cache=True)
def _rk4_steps(x, force, omega, p, h, n_steps, work, n=-1):
    """``n_steps`` classical RK4 steps of ``h`` (same formula as ``models.integrate.rk4_step``).

    Integrates the first ``n`` states (all when ``n < 0``); the efficient FOM passes
    ``n_states - 1`` so that the bristle state, updated exactly, is left alone (the hydraulics
    never read it).
    """
    if n < 0:
        n = x.shape[0]
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    xt = work[4]
    # inputs are held: the source pressure and the Stribeck level are constants of the call
    p_mc = _mc_pressure(force, p)
    v = omega * p[_R_EFF]
    g = _stribeck(v, p)
    for _ in range(n_steps):
        _rhs_held(x, p_mc, v, g, p, k1)
        for i in range(n):
            xt[i] = x[i] + 0.5 * h * k1[i]
        _rhs_held(xt, p_mc, v, g, p, k2)
        for i in range(n):
            xt[i] = x[i] + 0.5 * h * k2[i]
        _rhs_held(xt, p_mc, v, g, p, k3)
        for i in range(n):
            xt[i] = x[i] + h * k3[i]
        _rhs_held(xt, p_mc, v, g, p, k4)
        for i in range(n):
            x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


#: the whole-multiple-of-the-step check of models._validation, compiled for the kernels
_n_fom_steps = njit(cache=True)(whole_steps)


@njit(cache=True)
def brake_advance(x, p, force, omega, dt, work):
    """Advance ``x`` in place by ``dt`` [s] with ``force`` [N] and ``omega`` [rad/s] held.

    ``dt`` must be a positive integer multiple of the FOM step ``p[step]`` (relative
    tolerance 1e-9, else ``ValueError``); ``work`` is ``models.integrate.rk4_workspace(n)``.
    Returns the torque [N m] at the end of ``dt``. Allocates nothing.
    """
    h = p[_STEP]
    n_steps = _n_fom_steps(dt, h)
    if n_steps < 1:
        raise ValueError("brake_advance: dt must be a positive integer multiple of the FOM step")
    _rk4_steps(x, force, omega, p, h, n_steps, work)
    return brake_torque(x, p, omega)


@njit(cache=True)
def _hydraulics_at_rest(x, n_hydraulic):
    """True when every hydraulic and piston state is exactly zero (the released brake at rest)."""
    for i in range(n_hydraulic):
        if x[i] != 0.0:
            return False
    return True


@njit(cache=True)
def _bristle_exact(x, p, omega, dt):
    """Advance the bristle deflection z exactly over ``dt`` [s] with ``omega`` held.

    With v = omega r_eff held, ``dz/dt = v - lambda z`` is linear (``lambda = sigma0 |v| / g``):
    ``z(dt) = z_ss + (z - z_ss) exp(-lambda dt)``, ``z_ss = v / lambda``; at v = 0, z is constant.
    """
    iz = 2 * int(p[_NSEG]) + 2
    v = omega * p[_R_EFF]
    if v == 0.0:
        return
    lam = p[_SIG0] * abs(v) / _stribeck(v, p)
    z_ss = v / lam
    x[iz] = z_ss + (x[iz] - z_ss) * math.exp(-lam * dt)


@njit(cache=True)
def brake_advance_efficient(x, p, force, omega, dt, work):
    """Efficient FOM: advance ``x`` in place by ``dt`` [s] with ``force`` [N], ``omega`` held.

    Same model and state as :func:`brake_advance`; only the integration differs. The bristle
    state is updated exactly (:func:`_bristle_exact`: it is linear in z for held inputs and the
    hydraulics do not depend on it); the hydraulics and the piston take classical RK4 steps of
    ``p[step]`` (``efficient_parameters(params).as_array()`` holds :data:`EFFICIENT_STEP_S`
    there). When the source pressure is zero and every hydraulic state is
    exactly zero the brake is exactly at rest and stays so: no step is taken. ``dt`` must be a
    positive integer multiple of ``p[step]`` (else ``ValueError``). Returns the torque [N m] at
    the end of ``dt``. Allocates nothing.
    """
    h = p[_STEP]
    n_steps = _n_fom_steps(dt, h)
    if n_steps < 1:
        raise ValueError("brake_advance_efficient: dt must be a positive integer multiple of "
                         "the hydraulic step")
    _bristle_exact(x, p, omega, dt)
    n_hydraulic = x.shape[0] - 1
    if _mc_pressure(force, p) == 0.0 and _hydraulics_at_rest(x, n_hydraulic):
        return 0.0  # no clamp force: pads off the disc
    _rk4_steps(x, force, omega, p, h, n_steps, work, n_hydraulic)
    return brake_torque(x, p, omega)


@njit(cache=True)
def _settle(p, force, omega, window_steps, max_windows, rtol, horizon,
            x, work, dx):
    """Advance from ``x`` in windows until settled; returns (torque, n_windows, status).

    status 0: settled; 1: not settled after ``max_windows``; 2: non-finite state. The
    criterion is documented in :func:`settled_torque`.
    """
    h = p[_STEP]
    n = int(p[_NSEG])
    window = window_steps * h
    gain = horizon / window
    # state scales: pressure, flow, piston position/velocity, bristle deflection
    s_p = max(_mc_pressure(force, p), _P_FLOOR)
    s_q = s_p / (p[_INV_C] * n * horizon)
    s_x = p[_CLEAR] + s_p * p[_A_P] / p[_K_PAD]
    s_v = s_x / horizon
    s_z = p[_MU_S] / p[_SIG0]
    tau_prev = brake_torque(x, p, omega)
    for w in range(max_windows):
        _rk4_steps(x, force, omega, p, h, window_steps, work)
        tau = brake_torque(x, p, omega)
        if not math.isfinite(tau):
            return tau, w + 1, 2
        _rhs(x, force, omega, p, dx)
        worst = 0.0
        for i in range(dx.shape[0]):
            if i < n:
                s = s_q
            elif i < 2 * n:
                s = s_p
            elif i == 2 * n:
                s = s_x
            elif i == 2 * n + 1:
                s = s_v
            else:
                s = s_z
            r = abs(dx[i]) * horizon / s
            if not math.isfinite(r):
                return tau, w + 1, 2
            worst = max(worst, r)
        change = abs(tau - tau_prev)
        if change * gain <= rtol * max(abs(tau), _TAU_FLOOR) and worst <= rtol:
            return tau, w + 1, 0
        tau_prev = tau
    return tau_prev, max_windows, 1


@njit(cache=True)
def _simulate(p, forces, omegas, dt, x, work, efficient):
    """Torque [N m] at the end of each interval of a piecewise-constant input sequence."""
    out = np.empty(forces.shape[0])
    for k in range(forces.shape[0]):
        if efficient:
            out[k] = brake_advance_efficient(x, p, forces[k], omegas[k], dt, work)
        else:
            out[k] = brake_advance(x, p, forces[k], omegas[k], dt, work)
    return out


# --------------------------------------------------------------------------------------------
# Python API
# --------------------------------------------------------------------------------------------
def _check_force(where: str, force: float) -> float:
    f = float(force)
    if not (math.isfinite(f) and 0.0 <= f <= MAX_FORCE_N):
        raise ParameterError(
            f'{where}: "force" must be a finite number in [0, {MAX_FORCE_N:g}] N, got {force!r}',
            field="force",
        )
    return f


def _check_omega(where: str, params: BrakeParameters, omega: float) -> float:
    w = float(omega)
    lim = params.max_stable_omega
    if not (math.isfinite(w) and abs(w) <= lim):
        raise ParameterError(
            f'{where}: "omega" must be a finite number in [-{lim:.6g}, {lim:.6g}] rad/s '
            f"(RK4 stability of the bristle state at step {params.step:g} s), got {omega!r}",
            field="omega",
        )
    return w


def steady_state_torque(params: BrakeParameters, force: float, omega: float) -> float:
    """Closed-form equilibrium torque [N m] that :func:`settled_torque` converges to.

    ``p_N = p_mc``; ``F_cl = max(0, A_p p_mc - k_s c) k_pad / (k_pad + k_s)``;
    ``mu = g(v) sign(v) + sigma2 v`` (0 at ``v = 0``: bristles never deflected);
    ``tau = n_pads mu F_cl r_eff``. For checks and documentation; the ROM design uses the FOM.
    """
    p = params.as_array()
    a_p = p[_A_P]
    push = a_p * _mc_pressure(float(force), p) - params.seal_stiffness * params.running_clearance
    if push <= 0.0:
        return 0.0
    f_cl = push * params.pad_stiffness / (params.pad_stiffness + params.seal_stiffness)
    v = float(omega) * params.effective_radius
    if v == 0.0:
        return 0.0
    mu = math.copysign(float(_stribeck(v, p)), v) + params.sigma2 * v
    return float(params.n_pads * mu * f_cl * params.effective_radius)


def torque_history(
    params: BrakeParameters,
    forces: FloatArray,
    omegas: FloatArray,
    dt: float,
    state: FloatArray | None = None,
    *,
    scheme: str = "reference",
) -> FloatArray:
    """FOM torque [N m] for piecewise-constant inputs, each sample held for ``dt`` [s].

    ``forces`` [N] and ``omegas`` [rad/s] broadcast to one shape (n,); returns shape (n,),
    the torque at the end of each interval. Starts from ``state`` (advanced in place) or,
    if None, from the released brake at rest. Compiled loop, for transients and checks.
    ``scheme``: ``"reference"`` (RK4 of every state at ``params.step``, :func:`brake_advance`)
    or ``"efficient"`` (exact bristles, hydraulic RK4 at ``params.step``,
    :func:`brake_advance_efficient`; pass ``efficient_parameters(params)`` for the chosen step).
    """
    if scheme not in SCHEMES:
        raise ParameterError(f'torque_history: "scheme" must be one of {list(SCHEMES)}, got '
                             f"{scheme!r}", field="scheme")
    f_arr, w_arr = np.broadcast_arrays(np.atleast_1d(np.asarray(forces, dtype=float)),
                                       np.atleast_1d(np.asarray(omegas, dtype=float)))
    if f_arr.ndim != 1:
        raise ValueError(f"torque_history: expected 1-D inputs, got shape {f_arr.shape}")
    if not np.isfinite(f_arr).all() or not np.isfinite(w_arr).all():
        raise ParameterError("torque_history: inputs must be finite", field="forces")
    for fk in (float(f_arr.min(initial=0.0)), float(f_arr.max(initial=0.0))):
        _check_force("torque_history", fk)
    if scheme == "reference":  # the exact bristle update has no speed limit
        for wk in (float(w_arr.min(initial=0.0)), float(w_arr.max(initial=0.0))):
            _check_omega("torque_history", params, wk)
    if not math.isfinite(dt) or _n_fom_steps(float(dt), params.step) < 1:
        raise ParameterError(
            f'torque_history: "dt" must be a positive integer multiple of '
            f"step={params.step:g} s, got {dt!r}", field="dt")
    p = params.as_array()
    n = brake_n_states(p)
    if state is None:
        x = brake_initial_state(p)
    else:
        x = state
        if x.shape != (n,) or x.dtype != np.float64:
            raise ValueError(f"torque_history: len(state) must be {n} float64, got "
                             f"{x.shape} {x.dtype}")
    out: FloatArray = _simulate(p, np.ascontiguousarray(f_arr), np.ascontiguousarray(w_arr),
                                float(dt), x, rk4_workspace(n), scheme == "efficient")
    if not np.isfinite(out).all() or not np.isfinite(x).all():
        raise NumericalFault("torque_history: non-finite brake state (step too large?)")
    return out


def settled_torque(
    params: BrakeParameters,
    force: float,
    omega: float,
    *,
    rtol: float = 1.0e-6,
    window: float = 5.0e-3,
    horizon: float = 0.1,
    max_time: float = 5.0,
) -> float:
    """Settled brake torque [N m] for inputs held constant from the released state.

    Simulates the FOM at its own step from :func:`brake_initial_state` with ``force`` [N] and
    ``omega`` [rad/s] held (compiled loop), checking at the end of every ``window`` [s] that
    nothing would move by more than ``rtol`` over a ``horizon`` [s] at the current rate:

    * torque: ``|tau(t) - tau(t - window)| * horizon / window <= rtol * max(|tau|, 1e-9 N m)``;
    * every state derivative: ``|dx_i/dt| * horizon / s_i <= rtol`` with the state scales
      ``s_p = max(p_mc, 1 kPa)`` for pressures, ``s_p C_line / horizon`` for flows,
      ``s_x = c + s_p A_p / k_pad`` for the piston position, ``s_x / horizon`` for its speed
      and ``mu_s / sigma0`` for the bristle deflection.

    A mode decaying with time constant ``T`` is then left with a relative error of at most
    ``rtol * T / horizon``: <= ``rtol`` for every mode of the presets (slowest ~14 ms) and for
    the bristle relaxation ``g / (sigma0 |omega| r_eff)`` down to ``|omega| ~ 5e-4 rad/s``.
    Typical cost: ~0.25-0.35 s of simulated time per point.

    Raises
    ------
    ParameterError
        ``force`` outside [0, 500] N, ``omega`` outside the FOM's stable range, or a bad
        ``rtol``/``window``/``horizon``/``max_time``.
    BrakeNotSettledError
        Not settled after ``max_time`` [s] (e.g. ``0 < |omega| < ~1e-4 rad/s``, whose
        bristle relaxation time is seconds).
    NumericalFault
        A non-finite state appeared.
    """
    f = _check_force("settled_torque", force)
    w = _check_omega("settled_torque", params, omega)
    if not (math.isfinite(rtol) and 0.0 < rtol < 1.0):
        raise ParameterError(f'settled_torque: "rtol" must be in (0, 1), got {rtol!r}',
                             field="rtol")
    window_steps = _n_fom_steps(float(window), params.step) if math.isfinite(window) else 0
    if window_steps < 1:
        raise ParameterError(
            f'settled_torque: "window" must be a positive multiple of step={params.step:g} s, '
            f"got {window!r}", field="window")
    if not (math.isfinite(horizon) and horizon >= window):
        raise ParameterError(
            f'settled_torque: "horizon" must be a finite number >= window ({window:g} s), '
            f"got {horizon!r}", field="horizon")
    if not (math.isfinite(max_time) and max_time >= window):
        raise ParameterError(
            f'settled_torque: "max_time" must be a finite number >= window ({window:g} s), '
            f"got {max_time!r}", field="max_time")
    p = params.as_array()
    n = brake_n_states(p)
    x = brake_initial_state(p)
    work = rk4_workspace(n)
    dx = np.zeros(n)
    max_windows = math.ceil(max_time / window)
    tau, _, status = _settle(p, f, w, window_steps, max_windows, float(rtol), float(horizon),
                             x, work, dx)
    if status == 2:
        raise NumericalFault(
            f"settled_torque: non-finite brake state at force={f!r} N, omega={w!r} rad/s")
    if status == 1:
        raise BrakeNotSettledError(
            f"settled_torque: torque not settled to rtol={rtol:g} within {max_time:g} s at "
            f"force={f!r} N, omega={w!r} rad/s (last torque {tau!r} N m)",
            force=f, omega=w, torque=float(tau))
    return float(tau)


def settled_torque_batch(
    params: BrakeParameters,
    forces: FloatArray,
    omegas: FloatArray,
    **kwargs: float,
) -> FloatArray:
    """:func:`settled_torque` at each point; ``forces`` [N], ``omegas`` [rad/s] broadcast.

    Returns an array of the broadcast shape [N m]. Keyword arguments are those of
    :func:`settled_torque` (``rtol``, ``window``, ``horizon``, ``max_time``); others raise
    TypeError.
    """
    unknown = sorted(set(kwargs) - {"rtol", "window", "horizon", "max_time"})
    if unknown:
        raise TypeError(f"unrecognized keyword: {', '.join(unknown)}")
    f_arr, w_arr = np.broadcast_arrays(np.asarray(forces, dtype=float),
                                       np.asarray(omegas, dtype=float))
    out = np.empty(f_arr.shape)
    for idx in np.ndindex(f_arr.shape):
        out[idx] = settled_torque(params, float(f_arr[idx]), float(w_arr[idx]), **kwargs)
    return out


class Brake:
    """Checked, stateful wrapper of the brake FOM for one wheel.

    Parameters
    ----------
    params : BrakeParameters
        :data:`FRONT_BRAKE`, :data:`REAR_BRAKE` or a variant.

    Attributes
    ----------
    params : BrakeParameters
    torque : float
        Torque at the end of the last :meth:`advance` [N m].

    Examples
    --------
    >>> b = Brake(FRONT_BRAKE)
    >>> tau = b.advance(50.0, 25.0, 0.1)
    >>> 30.0 < tau < 40.0
    True
    """

    def __init__(self, params: BrakeParameters) -> None:
        if not isinstance(params, BrakeParameters):
            raise TypeError(f"Brake: expected BrakeParameters, got {type(params).__name__}")
        self.params = params
        self._p = params.as_array()
        self._n = int(brake_n_states(self._p))
        self._work = rk4_workspace(self._n)
        self._x: FloatArray = brake_initial_state(self._p)
        brake_advance(self._x.copy(), self._p, 0.0, 0.0, params.step, self._work)  # compile
        self.torque = 0.0

    @property
    def state(self) -> FloatArray:
        """Copy of the state, shape (2 n_segments + 3,): [q [m^3/s], p [Pa], x_p [m],
        v_p [m/s], z [m]]."""
        return self._x.copy()

    def reset(self) -> None:
        """Back to the released brake at rest."""
        self._x[:] = 0.0
        self.torque = 0.0

    def advance(self, force: float, omega: float, dt: float) -> float:
        """Advance by ``dt`` [s] (a multiple of ``params.step``) with ``force`` [N] and
        ``omega`` [rad/s] held; return the torque [N m], signed like ``omega``."""
        f = _check_force("Brake.advance", force)
        w = _check_omega("Brake.advance", self.params, omega)
        d = float(dt)
        if not math.isfinite(d) or _n_fom_steps(d, self.params.step) < 1:
            raise ParameterError(
                f'Brake.advance: "dt" must be a positive integer multiple of '
                f"step={self.params.step:g} s, got {dt!r}", field="dt")
        tau = brake_advance(self._x, self._p, f, w, d, self._work)
        if not (math.isfinite(tau) and np.isfinite(self._x).all()):
            raise NumericalFault(
                f"Brake.advance: non-finite brake state at force={f!r} N, omega={w!r} rad/s")
        self.torque = float(tau)
        return self.torque


#: Front brake: scooter single disc, floating caliper; calibrated to ~34 N m at 50 N.
FRONT_BRAKE = BrakeParameters(
    lever_ratio=2.5,
    mc_diameter=14.0e-3,
    mc_preload=1.5,
    line_length=1.2,
    line_diameter=3.2e-3,
    n_segments=6,
    fluid_density=1050.0,
    fluid_viscosity=1.05e-2,
    bulk_modulus=4.0e7,
    fitting_resistance=1.7e10,
    hose_retardation_time=2.0e-4,
    caliper_volume=3.0e-6,
    caliper_bulk_modulus=5.0e8,
    piston_diameter=25.5e-3,
    piston_mass=0.05,
    seal_stiffness=8.0e4,
    seal_damping=200.0,
    running_clearance=0.1e-3,
    pad_stiffness=5.0e7,
    pad_damping=630.0,
    n_pads=2.0,
    effective_radius=0.105,
    mu_static=0.50,
    mu_coulomb=0.40,
    stribeck_velocity=0.1,
    sigma0=1.0e5,
    sigma1=math.sqrt(1.0e5),
    sigma2=2.0e-3,
    step=1.0e-6,
)

#: Rear brake: same hydraulics, longer hose, smaller piston and disc; ~24 N m at 50 N.
REAR_BRAKE = dataclasses.replace(
    FRONT_BRAKE,
    line_length=1.8,
    piston_diameter=22.0e-3,
    effective_radius=0.100,
)
