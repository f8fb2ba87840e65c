"""The project's own models as pythonfmu co-simulation slaves (what `hil fmu export-model` packs).

Each slave steps the very kernel the project runs natively (``models.brake.brake_advance``,
``models.ecvt.Ecvt``), so an FMU of it answers exactly what the native model answers for the
same inputs and steps: the FMU is the way to test the black-box tool chain on a known answer.
The FMUs carry this module's name, not its code: they run where this package is installed.
"""

from __future__ import annotations

from typing import Any

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real

from models.parameters import SPECS

__all__ = ["BrakeSlave", "EcvtSlave"]

#: exported model name -> (brake preset, wheel-speed input, torque output)
BRAKE_VARIABLES = {"front": ("w_fw", "tau_fw"), "rear": ("w_rw", "tau_rw")}


class BrakeSlave(Fmi2Slave):
    """A brake FOM: lever force ``F_br`` [N] and wheel speed [rad/s] in, brake torque [N m] out.

    Parameter ``efficient`` (Integer, default 1): 1 = the efficient scheme the host runs as
    ``fom`` (exact bristles, hydraulic RK4 at 50 us: any wheel speed); 0 = the reference scheme
    (RK4 of every state at 1 us, the one the native static ROM design uses; stable for
    ``|omega| <= BrakeParameters.max_stable_omega``, ~95 rad/s front).
    """

    BRAKE = "front"
    author = "rths-motorcycle"
    description = "hydraulic disc brake FOM (models.brake)"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        speed, torque = BRAKE_VARIABLES[self.BRAKE]
        self._speed, self._torque = speed, torque
        self.F_br = 0.0
        setattr(self, speed, 0.0)
        setattr(self, torque, 0.0)
        self.efficient = 1
        self.register_variable(Real("F_br", causality=Fmi2Causality.input,
                                    description="brake lever force [N]", start=0.0))
        self.register_variable(Real(speed, causality=Fmi2Causality.input,
                                    description="wheel speed [rad/s]", start=0.0))
        self.register_variable(Real(torque, causality=Fmi2Causality.output,
                                    description="brake torque [N m]"))
        self.register_variable(Integer("efficient", causality=Fmi2Causality.parameter,
                                       variability=Fmi2Variability.fixed,
                                       description="1 efficient (default), 0 reference RK4 at 1 us",
                                       start=1))
        self._state: Any = None

    def exit_initialization_mode(self) -> None:
        from models import brake  # noqa: PLC0415  (numba kernels: only when instantiated)
        from models.integrate import rk4_workspace  # noqa: PLC0415

        params = brake.FRONT_BRAKE if self.BRAKE == "front" else brake.REAR_BRAKE
        if self.efficient:
            params = brake.efficient_parameters(params)
        p = params.as_array()
        x = brake.brake_initial_state(p)
        advance = brake.brake_advance_efficient if self.efficient else brake.brake_advance
        self._state = (advance, p, x, rk4_workspace(x.shape[0]))
        setattr(self, self._torque, 0.0)

    def do_step(self, current_time: float, step_size: float) -> bool:
        advance, p, x, work = self._state
        tau = advance(x, p, float(self.F_br), float(getattr(self, self._speed)),
                      float(step_size), work)
        setattr(self, self._torque, float(tau))
        return True


class EcvtSlave(Fmi2Slave):
    """The eCVT bench model: ``tau_en`` [N m], ``w_vd`` [rad/s], ``thr`` [-] in; ``w_en``
    [rad/s], ``tau_vd`` [N m] out; parameter ``crank_inertia`` [kg m^2] (the prototype's J).
    Steps must be multiples of 0.1 ms (its internal RK4 step)."""

    author = "rths-motorcycle"
    description = "eCVT bench model (models.ecvt)"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.tau_en = 0.0
        self.w_vd = 0.0
        self.thr = 0.0
        self.w_en = 0.0
        self.tau_vd = 0.0
        self.crank_inertia = float(SPECS["J"].mean)
        for name, what in (("tau_en", "engine torque [N m]"),
                           ("w_vd", "output-shaft speed [rad/s]"),
                           ("thr", "throttle position [-]")):
            self.register_variable(Real(name, causality=Fmi2Causality.input, description=what,
                                        start=0.0))
        for name, what in (("w_en", "crankshaft speed [rad/s]"),
                           ("tau_vd", "output-shaft torque [N m]")):
            self.register_variable(Real(name, causality=Fmi2Causality.output, description=what))
        self.register_variable(Real("crank_inertia", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.fixed,
                                    description="prototype crankshaft inertia J [kg m^2]"))
        self._ecvt: Any = None

    def exit_initialization_mode(self) -> None:
        from models.ecvt import Ecvt, EcvtParameters  # noqa: PLC0415

        self._ecvt = Ecvt(EcvtParameters(), crank_inertia=float(self.crank_inertia))
        self.w_en, self.tau_vd = self._ecvt.outputs()

    def do_step(self, current_time: float, step_size: float) -> bool:
        self.w_en, self.tau_vd = self._ecvt.advance(float(self.tau_en), float(self.w_vd),
                                                    min(max(float(self.thr), 0.0), 1.0),
                                                    float(step_size))
        return True
