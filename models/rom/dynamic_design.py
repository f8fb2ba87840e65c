"""Dynamic experimental design of the NARX brake ROMs: seeded random input sequences, FOM runs.

The static design (:mod:`models.rom.design`) holds each point until the brake settles; a dynamic
ROM needs transients instead. A dynamic design is one long, seeded, random brake-force sequence
at the host step, made of segments drawn from the manoeuvres that matter (docs/rom.md, dynamic
ROMs):

* ``hold``   - a level drawn uniformly from the Table 1 force box, reached by a ramp of random
  duration (log-uniform 1 ms - 2 s: from a step to the source's slow ramps);
* ``release`` - back to 0 N (again by a random ramp) and held 20-300 ms, so that the take-up of
  the running clearance from the released brake is sampled many times;
* ``pulses`` - square pulses between two random levels at 2-15 Hz with 5-20 ms edges (ABS-like);
* ``noise``  - band-limited random force (cut-off 0.5-20 Hz, clipped to the box).

The wheel speed sequence is a separate random walk over the Table 1 speed box (smooth segments
of 50 ms - 2 s towards random targets, with holds at and near 0 rad/s), so that the identified
friction curve sees the Stribeck region and standstill. Both are fed to the FOM
(:func:`models.brake.brake_advance`, at its own step, inputs held per host step); the design
records the torque and the pad clamp force, which the NARX ROMs use as their identified
internal signal. Nothing here does I/O except the explicit cache of :func:`build_dynamic_design`.
"""

from __future__ import annotations

import hashlib
import json
import math
import zipfile
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from numba import njit

from models._typing import FloatArray
from models.brake import (
    FRONT_BRAKE,
    FRONT_DESIGN_BOUNDS,
    REAR_BRAKE,
    REAR_DESIGN_BOUNDS,
    BrakeParameters,
    brake_advance,
    brake_initial_state,
    brake_n_states,
)
from models.errors import ParameterError
from models.integrate import rk4_workspace

#: part of every dynamic-design hash; bump when the meaning of a design changes
DYNAMIC_DESIGN_VERSION = 1
#: sample time of the sequences = the host step [s]
DESIGN_STEP_S = 1.0e-4


@dataclass(frozen=True)
class DynamicDesign:
    """A dynamic experimental design evaluated with the FOM.

    Attributes
    ----------
    force, omega : ndarray, shape (n,)
        Inputs held over each host step [N], [rad/s].
    torque : ndarray, shape (n,)
        FOM brake torque at the end of each step [N m].
    clamp : ndarray, shape (n,)
        Pad clamp force at the end of each step [N] (the FOM's contact law).
    step : float
        Sample time [s].
    brake : str
        ``front`` or ``rear``.
    hash : str
        :func:`dynamic_design_hash` of the design.
    """

    force: FloatArray
    omega: FloatArray
    torque: FloatArray
    clamp: FloatArray
    step: float
    brake: str
    hash: str


def brake_preset(brake: str) -> tuple[BrakeParameters, FloatArray]:
    """(FOM parameters, Table 1 box) of ``front`` or ``rear``."""
    if brake == "front":
        return FRONT_BRAKE, FRONT_DESIGN_BOUNDS
    if brake == "rear":
        return REAR_BRAKE, REAR_DESIGN_BOUNDS
    raise ParameterError(f'brake: expected "front" or "rear", got {brake!r}', field="brake")


def _ramp_to(out: list[float], level: float, n_ramp: int) -> None:
    """Append a linear ramp from the last value to ``level`` over ``n_ramp`` samples."""
    start = out[-1] if out else 0.0
    out.extend(start + (level - start) * np.arange(1, n_ramp + 1) / n_ramp)


def _lowpass_noise(rng: np.random.Generator, n: int, cutoff_hz: float, dt: float) -> FloatArray:
    """Unit-variance white noise through a 2nd-order critically damped low-pass filter."""
    a = math.exp(-2.0 * math.pi * cutoff_hz * dt)
    w = rng.standard_normal(n)
    y1 = np.zeros(n)
    y2 = np.zeros(n)
    s1 = s2 = 0.0
    for i in range(n):
        s1 = a * s1 + (1.0 - a) * w[i]
        s2 = a * s2 + (1.0 - a) * s1
        y1[i], y2[i] = s1, s2
    return y2 / max(float(np.std(y2)), 1e-12)


def force_sequence(duration: float, f_max: float, seed: int,
                   dt: float = DESIGN_STEP_S) -> FloatArray:
    """Seeded random brake-force sequence [N] in [0, ``f_max``] of ``duration`` [s] (module doc)."""
    rng = np.random.default_rng([seed, 1])
    n_total = round(duration / dt)
    out: list[float] = [0.0]
    while len(out) < n_total:
        kind = rng.choice(4, p=[0.35, 0.25, 0.2, 0.2])
        n_ramp = max(1, int(10 ** rng.uniform(-3.0, math.log10(2.0)) / dt))
        if kind == 0:  # hold at a random level
            _ramp_to(out, rng.uniform(0.0, f_max), n_ramp)
            out.extend([out[-1]] * int(rng.uniform(0.02, 0.5) / dt))
        elif kind == 1:  # release and rest
            _ramp_to(out, 0.0, n_ramp)
            out.extend([0.0] * int(rng.uniform(0.02, 0.3) / dt))
        elif kind == 2:  # square pulses
            lo, hi = np.sort(rng.uniform(0.0, f_max, 2))
            period = 1.0 / rng.uniform(2.0, 15.0)
            edge = max(1, int(rng.uniform(0.005, 0.02) / dt))
            half = max(edge + 1, int(0.5 * period / dt))
            for _ in range(int(rng.integers(3, 12))):
                _ramp_to(out, hi, edge)
                out.extend([hi] * (half - edge))
                _ramp_to(out, lo, edge)
                out.extend([lo] * (half - edge))
        else:  # band-limited noise around a random mean
            n = int(rng.uniform(0.3, 2.0) / dt)
            noise = _lowpass_noise(rng, n, rng.uniform(0.5, 20.0), dt)
            level = rng.uniform(0.2, 0.8) * f_max + rng.uniform(0.1, 0.4) * f_max * noise
            _ramp_to(out, float(np.clip(level[0], 0.0, f_max)), max(1, int(0.01 / dt)))
            out.extend(np.clip(level, 0.0, f_max))
    forces: FloatArray = np.clip(np.asarray(out[:n_total]), 0.0, f_max)
    return forces


def omega_sequence(duration: float, w_max: float, seed: int,
                   dt: float = DESIGN_STEP_S) -> FloatArray:
    """Seeded random wheel-speed sequence [rad/s] in [0, ``w_max``] (module doc)."""
    rng = np.random.default_rng([seed, 2])
    n_total = round(duration / dt)
    out: list[float] = [float(rng.uniform(0.0, w_max))]
    while len(out) < n_total:
        u = rng.uniform()
        if u < 0.15:
            target = 0.0
        elif u < 0.35:
            target = float(10 ** rng.uniform(-2.0, 0.7))  # 0.01-5 rad/s: the Stribeck region
        else:
            target = float(rng.uniform(0.0, w_max))
        _ramp_to(out, target, max(1, int(rng.uniform(0.05, 2.0) / dt)))
        out.extend([target] * int(rng.uniform(0.0, 0.3) / dt))
    return np.asarray(out[:n_total])


@njit(cache=True)
def _run_fom(p, forces, omegas, dt, x, work, contact):
    """FOM over a piecewise-constant sequence: (torque [N m], clamp force [N]) at step ends.

    ``contact`` = (clamp index, clearance [m], pad stiffness [N/m], pad damping [N s/m]): the
    clamp force is the FOM's one-sided contact law ``max(0, k (x_p - c) + d v_p)``, x_p > c.
    """
    n = forces.shape[0]
    i = int(contact[0])
    tau = np.empty(n)
    clamp = np.empty(n)
    for k in range(n):
        tau[k] = brake_advance(x, p, forces[k], omegas[k], dt, work)
        pen = x[i] - contact[1]
        clamp[k] = max(0.0, contact[2] * pen + contact[3] * x[i + 1]) if pen > 0.0 else 0.0
    return tau, clamp


def run_fom(params: BrakeParameters, forces: FloatArray, omegas: FloatArray,
            dt: float = DESIGN_STEP_S) -> tuple[FloatArray, FloatArray]:
    """FOM torque [N m] and pad clamp force [N] for inputs held per ``dt`` [s], from the
    released brake at rest."""
    p = params.as_array()
    n = int(brake_n_states(p))
    x = brake_initial_state(p)
    contact = np.array([2 * params.n_segments, params.running_clearance, params.pad_stiffness,
                        params.pad_damping])
    torque_clamp: tuple[FloatArray, FloatArray] = _run_fom(
        p, np.ascontiguousarray(forces, dtype=float), np.ascontiguousarray(omegas, dtype=float),
        float(dt), x, rk4_workspace(n), contact)
    return torque_clamp


def dynamic_design_hash(brake: str, duration: float, seed: int) -> str:
    """SHA-256 (16 hex) of what defines a dynamic design: version, brake, FOM, length, seed."""
    params, bounds = brake_preset(brake)
    key = {"version": DYNAMIC_DESIGN_VERSION, "brake": brake, "params": asdict(params),
           "bounds": bounds.tolist(), "duration": float(duration), "seed": int(seed),
           "step": DESIGN_STEP_S}
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]


def evaluate_dynamic_design(brake: str, duration: float = 60.0, seed: int = 0) -> DynamicDesign:
    """Draw the sequences and run the FOM (no cache). ``duration`` [s] of simulated inputs."""
    if not (math.isfinite(duration) and 1.0 <= duration <= 3600.0):
        raise ParameterError(f'duration: expected a number of seconds in [1, 3600], got '
                             f"{duration!r}", field="duration")
    params, bounds = brake_preset(brake)
    forces = force_sequence(duration, float(bounds[0, 1]), seed)
    omegas = omega_sequence(duration, float(bounds[1, 1]), seed)
    torque, clamp = run_fom(params, forces, omegas)
    return DynamicDesign(forces, omegas, torque, clamp, DESIGN_STEP_S, brake,
                         dynamic_design_hash(brake, duration, seed))


def build_dynamic_design(brake: str, duration: float = 60.0, seed: int = 0,
                         cache_dir: Path | None = None) -> DynamicDesign:
    """:func:`evaluate_dynamic_design`, cached as ``dyn-<brake>-<hash>.npz`` in ``cache_dir``
    (a corrupt or mismatching cache file is recomputed and overwritten)."""
    digest = dynamic_design_hash(brake, duration, seed)
    path = None if cache_dir is None else Path(cache_dir) / f"dyn-{brake}-{digest}.npz"
    if path is not None and path.exists():
        try:
            with np.load(path) as z:
                if str(z["hash"]) == digest:
                    return DynamicDesign(z["force"], z["omega"], z["torque"], z["clamp"],
                                         float(z["step"]), brake, digest)
        except (OSError, KeyError, ValueError, zipfile.BadZipFile):
            pass
    design = evaluate_dynamic_design(brake, duration, seed)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.npz")
        np.savez(tmp, force=design.force, omega=design.omega, torque=design.torque,
                 clamp=design.clamp, step=design.step, hash=digest)
        tmp.replace(path)
    return design
