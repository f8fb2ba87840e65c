"""The host substructures (engine, body, front/rear brake as FOM or ROM) as one steppable model.

Time stepping (docs/architecture.md): the host advances engine and body with RK4 at
``host_step`` (0.1 ms); the brakes are evaluated once per host step with their inputs held
(FOM: sub-stepped at its own step inside :func:`models.brake.brake_advance`; ROM: the static map
:func:`models.rom.evaluator.evaluate_packed`), and their torque is held over that host step. The
eCVT (the bench) is coupled every ``exchange_period`` (1 ms) by a zero-order hold, Jacobi scheme:

    command_k  = host outputs at t_k   (tau_en, w_vd, thr)
    feedback_k = eCVT outputs at t_k   (w_en, tau_vd)
    host advances [t_k, t_k+1] with feedback_k held; eCVT advances [t_k, t_k+1] with command_k held

Row k of a recording holds the signals at t_k (:data:`SIGNALS`): the host's state before the
advance, the feedback it used, the command it produced and the brake torques of the first host
step of the interval. A NaN/Inf anywhere in the host state or a brake torque stops the run and is
reported (``counters[C_FAULT]``), never continued.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numba import njit

from models._typing import FloatArray, IntArray
from models._validation import whole_steps
from models.body import N_STATES as BODY_STATES
from models.body import WF as _BODY_WF
from models.body import WR as _BODY_WR
from models.body import BodyParameters, body_dynamics, body_initial_state, output_shaft_speed
from models.body import V as _BODY_V
from models.body import X as _BODY_X
from models.brake import (
    FRONT_BRAKE,
    REAR_BRAKE,
    BrakeParameters,
    brake_advance,
    brake_advance_efficient,
    brake_initial_state,
    brake_n_states,
    efficient_parameters,
)
from models.cstep import FMU_SLOT_KIND, FMU_STATE_SIZE, fmu_step
from models.ecvt import Ecvt, EcvtParameters, ecvt_advance, ecvt_workspace
from models.engine import N_STATES as ENGINE_STATES
from models.engine import (
    EngineParameters,
    engine_dynamics,
    engine_initial_state,
    engine_torque,
)
from models.errors import NumericalFault, ParameterError
from models.integrate import rk4_workspace
from models.parameters import PrototypeParameters
from models.rom.evaluator import CLAMPED_INPUT, CLAMPED_OUTPUT, check_packed, evaluate_packed
from models.rom.narx_evaluator import check_narx_packed, narx_state, narx_step
from models.scenario import Scenario, paper_scenario, scenario_inputs
from models.signals import (
    N_SIGNALS,
    S_F_BR,
    S_T,
    S_TAU_EN,
    S_TAU_FW,
    S_TAU_RW,
    S_TAU_VD,
    S_THR,
    S_V,
    S_W_EN,
    S_W_FW,
    S_W_RW,
    S_W_VD,
    S_X,
)
from models.signals import SIGNALS as SIGNALS  # re-exported: the recorded columns

#: brake modes: 0 the reference FOM (all states RK4 at 1 us), 1 a static ROM, 2 the efficient FOM
#: (exact bristles, hydraulic RK4 at models.brake.EFFICIENT_STEP_S), 3 a NARX (dynamic) ROM
MODE_FOM = 0
MODE_ROM = 1
MODE_FOM_EFFICIENT = 2
MODE_NARX = 3
#: a brake FMU stepped through its C entry points (models.cstep); the slot value is an object
#: with ``packed`` (the slot array) and ``reset()`` (hil.substructures.brake_fmu.FmuBrake)
MODE_FMU = 4
#: brake-slot kinds (the first element of a BrakeSpec) and their modes
SLOT_KINDS: dict[str, int] = {"fom": MODE_FOM_EFFICIENT, "fom-reference": MODE_FOM,
                              "rom": MODE_ROM, "narx": MODE_NARX, "fmu": MODE_FMU}
#: counter slots: ROM clamps front / rear, fault flag (1 = NaN/Inf), exchange index of the fault
C_CLAMP_FRONT = 0
C_CLAMP_REAR = 1
C_FAULT = 2
C_FAULT_K = 3
#: ROM excursions front / rear: host steps whose ROM output was clamped to its output limits
C_EXCURSION_FRONT = 4
C_EXCURSION_REAR = 5
N_COUNTERS = 6


@njit(cache=True)
def _brake(mode, pb, xb, wb, force, omega, h, counters, slot):
    """Brake torque [N m] held over the next host step (FOM advanced by h in place)."""
    if mode == MODE_FOM_EFFICIENT:
        return brake_advance_efficient(xb, pb, force, omega, h, wb)
    if mode == MODE_FOM:
        return brake_advance(xb, pb, force, omega, h, wb)
    if mode == MODE_NARX:
        tau, clamped = narx_step(pb, xb, force, omega)
    elif mode == MODE_FMU:
        return fmu_step(pb, xb, force, omega, h)
    else:
        tau, clamped = evaluate_packed(pb, force, omega)
    if clamped > 0:
        if clamped & CLAMPED_INPUT:
            counters[slot] += 1
        if clamped & CLAMPED_OUTPUT:
            counters[slot + C_EXCURSION_FRONT] += 1
    return tau


@njit(cache=True)
def _engine_step(t, x, u, p, h, work):
    """One RK4 step of the engine (spelled out: numba cannot cache first-class kernels)."""
    k1, k2, k3, k4, xt = work[0], work[1], work[2], work[3], work[4]
    engine_dynamics(t, x, u, p, k1)
    xt[0] = x[0] + 0.5 * h * k1[0]
    engine_dynamics(t + 0.5 * h, xt, u, p, k2)
    xt[0] = x[0] + 0.5 * h * k2[0]
    engine_dynamics(t + 0.5 * h, xt, u, p, k3)
    xt[0] = x[0] + h * k3[0]
    engine_dynamics(t + h, xt, u, p, k4)
    x[0] += h / 6.0 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])


@njit(cache=True)
def _body_step(t, x, u, p, h, work):
    """One RK4 step of the body (as models.integrate.rk4_step, specialised for caching)."""
    k1, k2, k3, k4, xt = work[0], work[1], work[2], work[3], work[4]
    n = x.shape[0]
    body_dynamics(t, x, u, p, k1)
    for i in range(n):
        xt[i] = x[i] + 0.5 * h * k1[i]
    body_dynamics(t + 0.5 * h, xt, u, p, k2)
    for i in range(n):
        xt[i] = x[i] + 0.5 * h * k2[i]
    body_dynamics(t + 0.5 * h, xt, u, p, k3)
    for i in range(n):
        xt[i] = x[i] + h * k3[i]
    body_dynamics(t + h, xt, u, p, k4)
    for i in range(n):
        x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@njit(cache=True)
def host_advance(k, n_sub, h, w_en, tau_vd, xe, pe, xb, pb, modes,
                 pbf, xbf, wbf, pbr, xbr, wbr, work, u, row, counters, sc_t, sc_v):
    """Advance the host by one exchange period [t_k, t_k + n_sub h] with the feedback held.

    Parameters (all float64 arrays unless stated; updated in place)
    ----------
    k : int
        Exchange index; t_k = k n_sub h (from the counter, never a float sum).
    n_sub, h : int, float
        Host steps per exchange and the host step [s].
    w_en, tau_vd : float
        Held eCVT feedback: crank speed [rad/s] and output-shaft torque [N m].
    xe, pe : engine state (1,) and parameters.
    xb, pb : body state (14,) and parameters.
    modes : int64 array (2,)
        Brake modes [front, rear]: 0 reference FOM, 1 static ROM, 2 efficient FOM, 3 NARX ROM
        (FOM and NARX state in xbf / xbr).
    pbf, xbf, wbf / pbr, xbr, wbr :
        Front / rear brake: parameter or packed-ROM array, FOM state, FOM RK4 work (unused for
        ROM; pass any small arrays).
    work : (5, 14) RK4 stages; u : (3,) input buffer.
    row : (13,) receives the signals at t_k (:data:`SIGNALS`).
    counters : int64 (6,) accumulated ROM clamps, fault flag and index, ROM excursions.
    sc_t, sc_v : scenario table (n,), (n, 3) (:func:`models.scenario.scenario_inputs`).

    Returns
    -------
    bool
        False when a NaN/Inf appeared (host state left as it was at the fault).
    """
    t_k = k * n_sub * h
    v = xb[_BODY_V]
    row[S_T] = t_k
    row[S_V] = v
    row[S_X] = xb[_BODY_X]
    row[S_W_EN] = w_en
    row[S_W_VD] = output_shaft_speed(xb, pb)
    row[S_W_RW] = xb[_BODY_WR]
    row[S_W_FW] = xb[_BODY_WF]
    row[S_TAU_EN] = engine_torque(xe, w_en, pe)
    row[S_TAU_VD] = tau_vd
    row[S_THR], row[S_F_BR], _ = scenario_inputs(sc_t, sc_v, t_k)
    for j in range(n_sub):
        t = (k * n_sub + j) * h
        thr, force_f, force_r = scenario_inputs(sc_t, sc_v, t)
        tau_f = _brake(modes[0], pbf, xbf, wbf, force_f, xb[_BODY_WF], h, counters,
                       C_CLAMP_FRONT)
        tau_r = _brake(modes[1], pbr, xbr, wbr, force_r, xb[_BODY_WR], h, counters, C_CLAMP_REAR)
        if j == 0:
            row[S_TAU_RW] = tau_r
            row[S_TAU_FW] = tau_f
        u[0] = w_en
        u[1] = thr
        _engine_step(t, xe, u, pe, h, work)
        u[0] = tau_vd
        u[1] = tau_r
        u[2] = tau_f
        _body_step(t, xb, u, pb, h, work)
        s = xe[0] + tau_f + tau_r
        for i in range(xb.shape[0]):
            s += xb[i]
        if not math.isfinite(s):
            counters[C_FAULT] = 1
            counters[C_FAULT_K] = k
            return False
    return True


@njit(cache=True)
def host_command(xe, pe, xb, pb, w_en, t, sc_t, sc_v):
    """Command the host sends at time t: (tau_en [N m], w_vd [rad/s], thr [-])."""
    thr, _, _ = scenario_inputs(sc_t, sc_v, t)
    return engine_torque(xe, w_en, pe), output_shaft_speed(xb, pb), thr


@njit(cache=True)
def run_offline(k0, k1, n_sub, h, xe, pe, xb, pb, modes,
                pbf, xbf, wbf, pbr, xbr, wbr, work, u, xc, pc, hc, wc, fb, record, counters,
                sc_t, sc_v):
    """Offline Jacobi co-simulation of exchanges k0 <= k < k1, the eCVT kernel called directly.

    ``xc, pc, hc, wc``: eCVT state, parameters, step [s] and work (:mod:`models.ecvt`);
    ``fb`` (2,): feedback [w_en, tau_vd] at t_k0, updated to t_k1 on return (carry it between
    chunks); ``record`` (k1 - k0, 13): row k - k0 receives the signals at t_k. Other arguments
    as :func:`host_advance`. Returns the number of exchanges completed (< k1 - k0 on a fault).
    """
    dt = n_sub * h
    for k in range(k0, k1):
        row = record[k - k0]
        ok = host_advance(k, n_sub, h, fb[0], fb[1], xe, pe, xb, pb, modes,
                          pbf, xbf, wbf, pbr, xbr, wbr, work, u, row, counters, sc_t, sc_v)
        if not ok:
            return k - k0
        # command_k was written to the row by host_advance (host outputs at t_k)
        tau_vd = ecvt_advance(xc, pc, row[S_TAU_EN], row[S_W_VD], row[S_THR], row[S_T], dt, hc,
                              wc)
        if not (math.isfinite(tau_vd) and math.isfinite(xc[0]) and math.isfinite(xc[1])):
            counters[C_FAULT] = 1
            counters[C_FAULT_K] = k
            return k - k0
        fb[0] = xc[0]
        fb[1] = tau_vd
    return k1 - k0


# -- cost per substructure ---------------------------------------------------------------------
# numba has no clock, so the cost of each substructure is measured by replaying a run's recorded
# interface inputs (row k held over exchange k, as in the run) through that substructure's kernel
# alone, timed around one compiled call per substructure.
@njit(cache=True)
def _replay_engine(record, n_sub, h, xe, pe, work, u, sc_t, sc_v):
    """Engine alone: the run's crank-speed feedback held per exchange, throttle per host step."""
    acc = 0.0
    for k in range(record.shape[0]):
        w_en = record[k, S_W_EN]
        acc += engine_torque(xe, w_en, pe)
        for j in range(n_sub):
            t = (k * n_sub + j) * h
            u[0] = w_en
            u[1] = scenario_inputs(sc_t, sc_v, t)[0]
            _engine_step(t, xe, u, pe, h, work)
    return acc


@njit(cache=True)
def _replay_body(record, n_sub, h, xb, pb, work, u):
    """Body alone: the run's eCVT torque and brake torques held per exchange."""
    acc = 0.0
    for k in range(record.shape[0]):
        acc += output_shaft_speed(xb, pb)
        u[0] = record[k, S_TAU_VD]
        u[1] = record[k, S_TAU_RW]
        u[2] = record[k, S_TAU_FW]
        for j in range(n_sub):
            _body_step((k * n_sub + j) * h, xb, u, pb, h, work)
    return acc


@njit(cache=True)
def _replay_brakes(record, n_sub, h, modes, pbf, xbf, wbf, pbr, xbr, wbr, counters,
                   sc_t, sc_v):
    """Both brakes alone: the scenario's force per host step, the run's wheel speeds per
    exchange."""
    acc = 0.0
    for k in range(record.shape[0]):
        for j in range(n_sub):
            _, force_f, force_r = scenario_inputs(sc_t, sc_v, (k * n_sub + j) * h)
            acc += _brake(modes[0], pbf, xbf, wbf, force_f, record[k, S_W_FW], h, counters,
                          C_CLAMP_FRONT)
            acc += _brake(modes[1], pbr, xbr, wbr, force_r, record[k, S_W_RW], h, counters,
                          C_CLAMP_REAR)
    return acc


@njit(cache=True)
def _replay_ecvt(record, dt, xc, pc, hc, wc):
    """The eCVT model alone (offline only): the run's commands held per exchange."""
    acc = 0.0
    for k in range(record.shape[0]):
        acc += ecvt_advance(xc, pc, record[k, S_TAU_EN], record[k, S_W_VD], record[k, S_THR],
                            record[k, S_T], dt, hc, wc)
    return acc


BrakeSpec = tuple[str, "BrakeParameters | FloatArray | None"]


#: compute per compiled call of :meth:`HybridModel.run` at most [s]: Python (signal handlers,
#: progress, the recorder) runs only between calls
MAX_CALL_S = 0.2
#: exchanges in the first call, before the cost of one is known
FIRST_CALL_EXCHANGES = 10


def _next_call_size(m: int, elapsed_s: float, most: int) -> int:
    """Exchanges in the next compiled call: aimed at half of :data:`MAX_CALL_S` from the last
    call's cost (``m`` exchanges in ``elapsed_s``), growing at most 4x a call, in [1, most]."""
    if elapsed_s <= 0.0:
        return min(most, 4 * m)
    return max(1, min(most, 4 * m, int(m * 0.5 * MAX_CALL_S / elapsed_s)))


class HybridModel:
    """Engine + body + two brakes (FOM or ROM each), stepped against the eCVT.

    Parameters
    ----------
    prototype : PrototypeParameters
        Table 2 parameters (M, K/Z of tires and suspension, J, mu).
    brakes_front, brakes_rear : (str, object)
        ``("fom", None)`` (the efficient FOM of the preset :data:`models.brake.FRONT_BRAKE` /
        ``REAR_BRAKE``), ``("fom", BrakeParameters)``, the same with ``"fom-reference"`` (the
        1 us all-RK4 reference FOM at ``BrakeParameters.step``) ``("rom", packed)`` with a packed
        static ROM or
        ``("narx", packed)`` with a packed dynamic ROM (:mod:`models.rom.narx`).
    exchange_period : float
        eCVT exchange period T [s] (default 1 ms), a multiple of ``host_step``.
    host_step : float
        Host RK4 step h [s] (default 0.1 ms), a multiple of the FOM brakes' own step.
    engine, ecvt, body : EngineParameters, EcvtParameters, BodyParameters
        Substructure constants (keyword-only; defaults are the calibrated ones).
    scenario : Scenario, optional
        Driving inputs (keyword-only; default :func:`models.scenario.paper_scenario`). The
        recorded ``F_br`` is the front brake force.

    Attributes
    ----------
    k : int
        Index of the next exchange (time ``k T``).
    ecvt : Ecvt
        The offline bench model (used by :meth:`run`).

    Examples
    --------
    >>> from models.parameters import PrototypeParameters
    >>> m = HybridModel(PrototypeParameters.nominal())  # FOM brakes
    >>> rec = m.run(0.01)
    >>> rec.shape
    (11, 13)
    """

    def __init__(self, prototype: PrototypeParameters,
                 brakes_front: BrakeSpec = ("fom", None), brakes_rear: BrakeSpec = ("fom", None),
                 exchange_period: float = 1e-3, host_step: float = 1e-4, *,
                 engine: EngineParameters | None = None, ecvt: EcvtParameters | None = None,
                 body: BodyParameters | None = None, scenario: Scenario | None = None) -> None:
        if not isinstance(prototype, PrototypeParameters):
            raise TypeError(f"prototype: expected PrototypeParameters, got {type(prototype)!r}")
        if not (isinstance(host_step, (int, float)) and math.isfinite(host_step)
                and 1e-6 <= host_step <= 1e-3):
            raise ValueError(f'"host_step": expected within [1e-06, 0.001] s, got {host_step!r}')
        if not (isinstance(exchange_period, (int, float)) and math.isfinite(exchange_period)):
            raise ValueError(f'"exchange_period": expected a finite number of seconds, got '
                             f"{exchange_period!r}")
        n_sub = whole_steps(exchange_period, host_step)
        if n_sub == 0:
            raise ValueError(f'"exchange_period": expected a positive multiple of host_step='
                             f"{host_step} s, got {exchange_period!r}")
        self.prototype = prototype
        self.scenario = scenario if scenario is not None else paper_scenario()
        if not isinstance(self.scenario, Scenario):
            raise TypeError(f"scenario: expected Scenario, got {type(scenario)!r}")
        self._sc_t, self._sc_v = self.scenario.times, self.scenario.values
        self.host_step = float(host_step)
        self.n_sub = int(n_sub)
        self.exchange_period = self.n_sub * self.host_step
        self.engine_params = engine or EngineParameters()
        self.ecvt_params = ecvt or EcvtParameters()
        self.body_params = body or BodyParameters()
        self.pe = self.engine_params.as_array(prototype.mu)
        self.pb = self.body_params.as_array(prototype)
        self.modes = np.zeros(2, dtype=np.int64)
        slots = []
        for i, (name, spec, preset) in enumerate((("brakes_front", brakes_front, FRONT_BRAKE),
                                                  ("brakes_rear", brakes_rear, REAR_BRAKE))):
            mode, p = _brake_slot(name, spec, preset, self.host_step)
            self.modes[i] = mode
            slots.append(p)
        self.pbf, self.pbr = slots
        #: brake FMUs, reset with the model (their state lives in the FMU)
        specs = (brakes_front, brakes_rear)
        self._fmus: list[Any] = [spec[1] for spec, mode in zip(specs, self.modes, strict=True)
                                 if mode == MODE_FMU]
        self.ecvt = Ecvt(self.ecvt_params, prototype.J, step=self.host_step)
        #: the offline eCVT's RK4 stages and held inputs (models.ecvt.ecvt_workspace)
        self._ecvt_work = ecvt_workspace()
        self._work = rk4_workspace(BODY_STATES)
        self._u = np.zeros(3)
        self._row = np.zeros(N_SIGNALS)
        self._fb = np.zeros(2)
        self.counters: IntArray = np.zeros(N_COUNTERS, dtype=np.int64)
        self.reset()
        self._warm_up()
        if self._fmus:  # the warm-up stepped them
            self.reset()

    # -- state ----------------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to t = 0: idle engine, clutch open, body at static equilibrium, brakes released."""
        self.xe = np.zeros(ENGINE_STATES)
        self.xb = body_initial_state(self.pb)
        self.xbf, self.wbf = _brake_state(self.modes[0], self.pbf)
        self.xbr, self.wbr = _brake_state(self.modes[1], self.pbr)
        for fmu in self._fmus:
            fmu.reset()
        self.ecvt.reset()
        w_en, tau_vd = self.ecvt.outputs()
        # settled idle torque: the governor's demand at the idle speed
        self.xe[:] = engine_initial_state(self.pe, w_en)
        self._fb[0] = w_en
        self._fb[1] = tau_vd
        self.counters[:] = 0
        self.k = 0

    def _warm_up(self) -> None:
        """Compile (or load from cache) every kernel on throw-away copies of the state."""
        rec = np.zeros((1, N_SIGNALS))
        run_offline(0, 1, self.n_sub, self.host_step, self.xe.copy(), self.pe, self.xb.copy(),
                    self.pb, self.modes, self.pbf, self.xbf.copy(), self.wbf.copy(), self.pbr,
                    self.xbr.copy(), self.wbr.copy(), self._work, self._u,
                    self.ecvt.state.copy(), self.ecvt.p, self.ecvt.step, self._ecvt_work,
                    self._fb.copy(), rec, np.zeros(N_COUNTERS, dtype=np.int64), self._sc_t,
                    self._sc_v)
        host_command(self.xe, self.pe, self.xb, self.pb, 0.0, 0.0, self._sc_t, self._sc_v)

    @property
    def time(self) -> float:
        """Host time t_k = k T [s]."""
        return self.k * self.n_sub * self.host_step

    def counter_dict(self) -> dict[str, int]:
        """``rom_clamps_front``, ``rom_clamps_rear`` (host steps with a clamped ROM input),
        ``rom_excursions_front``, ``rom_excursions_rear`` (host steps with a ROM output clamped
        to its output limits) and
        ``fault`` (1 after a NaN/Inf)."""
        c = self.counters
        return {"rom_clamps_front": int(c[C_CLAMP_FRONT]), "rom_clamps_rear": int(c[C_CLAMP_REAR]),
                "rom_excursions_front": int(c[C_EXCURSION_FRONT]),
                "rom_excursions_rear": int(c[C_EXCURSION_REAR]), "fault": int(c[C_FAULT])}

    # -- real-time host path --------------------------------------------------------------------
    def host_outputs(self) -> dict[str, float]:
        """Body outputs at t_k: ``v`` [m/s], ``x`` [m], ``w_vd, w_rw, w_fw`` [rad/s]."""
        xb = self.xb
        return {"v": float(xb[_BODY_V]), "x": float(xb[_BODY_X]),
                "w_vd": float(output_shaft_speed(xb, self.pb)), "w_rw": float(xb[_BODY_WR]),
                "w_fw": float(xb[_BODY_WF])}

    def host_command(self, w_en: float) -> tuple[float, float, float]:
        """Command_k for the bench: ``(tau_en [N m], w_vd [rad/s], thr [-])`` at t_k, given the
        crank speed feedback ``w_en`` [rad/s] (the engine torque feeds it through via mu)."""
        tau_en, w_vd, thr = host_command(self.xe, self.pe, self.xb, self.pb, float(w_en),
                                         self.time, self._sc_t, self._sc_v)
        return float(tau_en), float(w_vd), float(thr)

    def advance_host(self, w_en: float, tau_vd: float, k: int | None = None) -> FloatArray:
        """Advance the host over [t_k, t_k+1] with feedback ``(w_en, tau_vd)`` held.

        Returns the recorded row at t_k (shape (13,), :data:`SIGNALS`); the array is reused by
        the next call (copy it to keep it). ``k`` defaults to the internal exchange counter; if
        given it must equal it (a guard against skipped exchanges).

        Raises
        ------
        ValueError
            If ``k`` is not the next exchange index.
        NumericalFault
            If a NaN/Inf appeared in the host state (the model is then unusable until reset).
        """
        if k is not None and k != self.k:
            raise ValueError(f'advance_host "k": expected the next exchange {self.k}, got {k}')
        ok = host_advance(self.k, self.n_sub, self.host_step, float(w_en), float(tau_vd),
                          self.xe, self.pe, self.xb, self.pb, self.modes, self.pbf, self.xbf,
                          self.wbf, self.pbr, self.xbr, self.wbr, self._work, self._u, self._row,
                          self.counters, self._sc_t, self._sc_v)
        if not ok:
            raise NumericalFault(f"host: non-finite state at exchange {self.k} "
                                 f"(t = {self.time:.4f} s, feedback w_en={w_en!r}, "
                                 f"tau_vd={tau_vd!r})")
        self.k += 1
        return self._row

    # -- offline --------------------------------------------------------------------------------
    def run(self, duration: float, record: FloatArray | None = None, *, chunk: float = 1.0,
            on_chunk: Callable[[int, FloatArray], bool | None] | None = None) -> FloatArray:
        """Offline hybrid simulation for ``duration`` [s] from the current state.

        Parameters
        ----------
        duration : float
            Simulated time [s], a multiple of the exchange period.
        record : ndarray, shape (n + 1, 13), optional
            Output buffer (n = duration / T); allocated when None.
        chunk : float
            Simulated seconds between ``on_chunk`` calls (progress granularity). A chunk runs
            as one compiled call or several: each takes at most about :data:`MAX_CALL_S` of
            compute (sized from the last call's cost), so that Python, and with it a signal
            handler, runs at least that often however slow the substructures are.
        on_chunk : callable(rows_done, record) -> bool | None, optional
            Called after each chunk; returning True stops the run early (abort hook).

        Returns
        -------
        ndarray, shape (n + 1, 13)
            Row i holds the signals at t = (k_start + i) T; the last row is the state at the end.

        Raises
        ------
        ValueError
            Bad ``duration``/``chunk`` or a ``record`` of the wrong shape.
        NumericalFault
            NaN/Inf in the host or eCVT state; the message names the time.
        """
        if not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0):
            raise ValueError(f'run "duration": expected a positive number of seconds, got '
                             f"{duration!r}")
        n = whole_steps(duration, self.exchange_period)
        if n == 0:
            raise ValueError(f'run "duration": expected a multiple of the exchange period '
                             f"{self.exchange_period} s, got {duration!r}")
        if record is None:
            record = np.zeros((n + 1, N_SIGNALS))
        elif record.shape != (n + 1, N_SIGNALS) or record.dtype != np.float64:
            raise ValueError(f'run "record": expected float64 shape {(n + 1, N_SIGNALS)}, got '
                             f"{record.dtype} {record.shape}")
        if not (isinstance(chunk, (int, float)) and chunk > 0):
            raise ValueError(f'run "chunk": expected a positive number of seconds, got {chunk!r}')
        per_chunk = max(1, round(chunk / self.exchange_period))
        done = 0
        m_next = min(per_chunk, FIRST_CALL_EXCHANGES)
        boundary = min(n, per_chunk)  # where the next chunk ends (on_chunk is called there)
        while done < n:
            m = min(m_next, boundary - done)
            k0 = self.k
            started = time.perf_counter()
            got = run_offline(k0, k0 + m, self.n_sub, self.host_step, self.xe, self.pe, self.xb,
                              self.pb, self.modes, self.pbf, self.xbf, self.wbf, self.pbr,
                              self.xbr, self.wbr, self._work, self._u, self.ecvt.state,
                              self.ecvt.p, self.ecvt.step, self._ecvt_work, self._fb,
                              record[done:done + m], self.counters, self._sc_t, self._sc_v)
            m_next = _next_call_size(m, time.perf_counter() - started, per_chunk)
            self.k += int(got)
            done += int(got)
            if got < m:
                raise NumericalFault(f"hybrid run: non-finite state at exchange "
                                     f"{int(self.counters[C_FAULT_K])} (t = "
                                     f"{self.counters[C_FAULT_K] * self.exchange_period:.4f} s)")
            if done < boundary:
                continue
            boundary = min(n, done + per_chunk)
            if on_chunk is not None and on_chunk(done, record):
                return record[:done]
        self.final_row(record[n], float(self._fb[0]), float(self._fb[1]), record[n - 1])
        return record

    def final_row(self, row: FloatArray, w_en: float, tau_vd: float,
                  previous: FloatArray) -> None:
        """Fill ``row`` with the signals at the end of a run, t_k, without advancing: the last
        row of every recording (offline and over the bus).

        Parameters
        ----------
        row : ndarray, shape (13,), :data:`SIGNALS`
            Receives the row.
        w_en, tau_vd : float
            The eCVT's outputs at t_k [rad/s], [N m] (the feedback the host holds at the end).
        previous : ndarray, shape (13,)
            Row k - 1: the brake torques are held from it (they belong to an interval).
        """
        tau_en, w_vd, thr = self.host_command(w_en)
        out = self.host_outputs()
        row[S_T] = self.time
        row[S_V], row[S_X] = out["v"], out["x"]
        row[S_W_EN], row[S_W_VD] = w_en, w_vd
        row[S_W_RW], row[S_W_FW] = out["w_rw"], out["w_fw"]
        row[S_TAU_EN], row[S_TAU_VD] = tau_en, tau_vd
        row[S_TAU_RW], row[S_TAU_FW] = previous[S_TAU_RW], previous[S_TAU_FW]
        row[S_THR], row[S_F_BR] = thr, scenario_inputs(self._sc_t, self._sc_v, self.time)[1]

    # -- cost per substructure ------------------------------------------------------------------
    def substructure_us(self, record: FloatArray, *, ecvt: bool = False) -> dict[str, float]:
        """Mean cost [us per exchange] of ``engine``, ``body``, ``brakes`` (and ``ecvt``).

        Replays the run's recorded interface inputs (``record``, rows of :data:`SIGNALS`, one per
        exchange; a partial run's rows are fine) through each substructure's compiled kernel
        alone, from the initial state, on copies (the model is not touched), and times each
        replay. Row k's inputs are held over exchange k as in the run; the brakes see the
        scenario's force at every host step, as in the run. ``ecvt=True`` adds the offline eCVT
        model (the bench's cost is not the host's). The `substructure_us` field of the
        `hil simulate --json` and `hil-host --json` summaries.
        """
        rows = np.ascontiguousarray(record, dtype=np.float64)
        if rows.ndim != 2 or rows.shape[1] != N_SIGNALS:
            raise ValueError(f'substructure_us "record": expected shape (n, {N_SIGNALS}), got '
                             f"{rows.shape}")
        n = rows.shape[0]
        if n == 0:
            names = ("engine", "body", "brakes", *(("ecvt",) if ecvt else ()))
            return dict.fromkeys(names, math.nan)
        h, n_sub = self.host_step, self.n_sub
        u = np.zeros(3)
        xbf, wbf = _brake_state(self.modes[0], self.pbf)
        xbr, wbr = _brake_state(self.modes[1], self.pbr)
        xe = engine_initial_state(self.pe, float(rows[0, S_W_EN]))
        replays: dict[str, Callable[[FloatArray], float]] = {
            "engine": lambda r: _replay_engine(r, n_sub, h, xe, self.pe, self._work, u, self._sc_t,
                                              self._sc_v),
            "body": lambda r: _replay_body(r, n_sub, h, body_initial_state(self.pb), self.pb,
                                           self._work, u),
            "brakes": lambda r: _replay_brakes(r, n_sub, h, self.modes, self.pbf, xbf, wbf,
                                               self.pbr, xbr, wbr,
                                               np.zeros(N_COUNTERS, dtype=np.int64),
                                               self._sc_t, self._sc_v),
        }
        if ecvt:
            xc = self.ecvt.state.copy()
            replays["ecvt"] = lambda r: _replay_ecvt(r, self.exchange_period, xc, self.ecvt.p,
                                                     self.ecvt.step, self._ecvt_work.copy())
        out = {}
        for name, replay in replays.items():
            replay(rows[:0])  # compile or load outside the timed call
            t0 = time.perf_counter()
            replay(rows)
            out[name] = (time.perf_counter() - t0) / n * 1e6
        return out


def _brake_slot(name: str, spec: BrakeSpec, preset: BrakeParameters, host_step: float
                ) -> tuple[int, FloatArray]:
    """(mode, parameter-or-packed array) of one brake slot, checked."""
    if not (isinstance(spec, tuple) and len(spec) == 2 and isinstance(spec[0], str)):
        raise ValueError(f'"{name}": expected ("fom" | "fom-reference", None | BrakeParameters) '
                         f'or ("rom", packed), got {spec!r}')
    kind, value = spec[0].lower(), spec[1]
    if kind not in SLOT_KINDS:
        raise ValueError(f'"{name}": unknown brake kind {spec[0]!r}; expected one of '
                         f"{list(SLOT_KINDS)}")
    mode = SLOT_KINDS[kind]
    if mode == MODE_FMU:
        packed = getattr(value, "packed", None)
        if not (isinstance(packed, np.ndarray) and packed.shape == (7,)
                and packed[0] == FMU_SLOT_KIND and callable(getattr(value, "reset", None))):
            raise ValueError(f'"{name}": the fmu slot takes an opened brake FMU '
                             f"(hil.substructures.brake_fmu.FmuBrake), got {type(value).__name__}")
        return mode, packed
    packed_checks = {MODE_ROM: (check_packed, "ROM"), MODE_NARX: (check_narx_packed, "NARX ROM")}
    if mode in packed_checks:
        check, what = packed_checks[mode]
        try:
            # a BrakeParameters or None here is the caller's error: check raises, reported below
            return mode, check(value)  # type: ignore[arg-type]
        except (TypeError, ValueError) as err:
            raise ValueError(f'"{name}": invalid packed {what}: {err}') from err
    params = preset if value is None else value
    if not isinstance(params, BrakeParameters):
        raise ValueError(f'"{name}": the FOM slot takes None or BrakeParameters, got '
                         f"{type(value).__name__}")
    if mode == MODE_FOM_EFFICIENT:  # same model; its own (hydraulic) step
        params = efficient_parameters(params)
    step = params.step
    if not whole_steps(host_step, step):
        raise ParameterError(f'"{name}": host_step {host_step} s must be a multiple of the '
                             f"brake FOM step {step} s", field="step")
    return mode, params.as_array()


def _brake_state(mode: int, p: FloatArray) -> tuple[FloatArray, FloatArray]:
    if mode in (MODE_FOM, MODE_FOM_EFFICIENT):
        x = brake_initial_state(p)
        return x, rk4_workspace(int(brake_n_states(p)))
    if mode == MODE_NARX:
        return narx_state(p), np.zeros((5, 1))
    if mode == MODE_FMU:
        return np.zeros(FMU_STATE_SIZE), np.zeros((5, 1))
    return np.zeros(1), np.zeros((5, 1))
