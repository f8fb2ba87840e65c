"""The prototype parameter set of the source's Table 2, its bounds, and seeded LHS sampling.

Every parameter is uniform on ``mean +- sqrt(3) std`` (the source's choice). Values are stored in
SI; the engine's viscous friction ``mu`` is tabled in N m per (rev/min) and converted here once
(0.001 N m/rpm = 9.549e-3 N m s/rad).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, fields
from typing import Any

import numpy as np
from scipy.stats import qmc

from models._typing import FloatArray
from models.errors import ParameterError

#: N m/(rev/min) -> N m s/rad
RPM_TO_RAD_S = 2.0 * math.pi / 60.0
NM_PER_RPM_TO_NM_S_PER_RAD = 1.0 / RPM_TO_RAD_S


@dataclass(frozen=True)
class ParameterSpec:
    """One row of Table 2: name, description, mean and std in SI, unit (SI) and the source's
    unit."""

    name: str
    description: str
    mean: float
    std: float
    unit: str

    @property
    def low(self) -> float:
        """Lower bound of the uniform distribution, mean - sqrt(3) std."""
        return self.mean - math.sqrt(3.0) * self.std

    @property
    def high(self) -> float:
        """Upper bound of the uniform distribution, mean + sqrt(3) std."""
        return self.mean + math.sqrt(3.0) * self.std


_MU = NM_PER_RPM_TO_NM_S_PER_RAD
#: Table 2, in SI.
PARAMETER_TABLE: tuple[ParameterSpec, ...] = (
    ParameterSpec("K_rt", "vertical stiffness rear tire", 58570.0, 11714.0, "N/m"),
    ParameterSpec("Z_rt", "vertical damping rear tire", 11650.0, 3495.0, "N s/m"),
    ParameterSpec("K_ft", "vertical stiffness front tire", 25000.0, 5000.0, "N/m"),
    ParameterSpec("Z_ft", "vertical damping front tire", 2134.0, 640.2, "N s/m"),
    ParameterSpec("K_rs", "stiffness rear suspension", 125000.0, 25000.0, "N/m"),
    ParameterSpec("Z_rs", "damping rear suspension", 10000.0, 3000.0, "N s/m"),
    ParameterSpec("K_fs", "stiffness front suspension", 19000.0, 3800.0, "N/m"),
    ParameterSpec("Z_fs", "damping front suspension", 1250.0, 375.0, "N s/m"),
    ParameterSpec("M", "motorcycle mass", 300.0, 6.0, "kg"),
    ParameterSpec("J", "engine moment of inertia", 0.0115, 0.0023, "kg m^2"),
    ParameterSpec("mu", "engine coefficient of viscous friction", 0.001 * _MU, 0.00005 * _MU,
                  "N m s/rad"),
)
SPECS: dict[str, ParameterSpec] = {s.name: s for s in PARAMETER_TABLE}


@dataclass(frozen=True)
class PrototypeParameters:
    """One motorcycle prototype (Table 2), SI units.

    Construction checks every value against its Table 2 bounds; ``allow_out_of_bounds=True``
    skips that check (for sensitivity studies outside the design space) but still rejects
    non-finite and non-positive values.
    """

    K_rt: float  #: [N/m]
    Z_rt: float  #: [N s/m]
    K_ft: float  #: [N/m]
    Z_ft: float  #: [N s/m]
    K_rs: float  #: [N/m]
    Z_rs: float  #: [N s/m]
    K_fs: float  #: [N/m]
    Z_fs: float  #: [N s/m]
    M: float  #: [kg]
    J: float  #: [kg m^2]
    mu: float  #: [N m s/rad]
    allow_out_of_bounds: bool = dataclasses.field(default=False, compare=False, repr=False)

    def __post_init__(self) -> None:
        problems = []
        for spec in PARAMETER_TABLE:
            value = getattr(self, spec.name)
            if not isinstance(value, (int, float, np.floating, np.integer)) or not math.isfinite(
                float(value)
            ):
                problems.append(f'parameter "{spec.name}": expected a finite number, got {value!r}')
            elif float(value) <= 0.0:
                problems.append(f'parameter "{spec.name}": expected > 0 {spec.unit}, got {value}')
            elif not self.allow_out_of_bounds and not (
                spec.low * (1 - 1e-12) <= float(value) <= spec.high * (1 + 1e-12)
            ):
                problems.append(
                    f'parameter "{spec.name}" ({spec.description}): expected within '
                    f"[{spec.low:.6g}, {spec.high:.6g}] {spec.unit}, got {value:.6g}"
                )
        if problems:
            first = next(s.name for s in PARAMETER_TABLE if f'"{s.name}"' in problems[0])
            raise ParameterError("; ".join(problems), field=first)

    @classmethod
    def nominal(cls) -> PrototypeParameters:
        """The nominal prototype: every parameter at its Table 2 mean."""
        means: dict[str, Any] = {s.name: s.mean for s in PARAMETER_TABLE}
        return cls(**means)

    @classmethod
    def from_dict(cls, values: dict[str, float], *, allow_out_of_bounds: bool = False
                  ) -> PrototypeParameters:
        """Build from a mapping; unknown or missing names raise :class:`ParameterError`."""
        unknown = sorted(set(values) - set(SPECS))
        missing = sorted(set(SPECS) - set(values))
        if unknown or missing:
            raise ParameterError(
                f"prototype parameters: unknown {unknown}, missing {missing}; "
                f"expected exactly {sorted(SPECS)}",
                field=(unknown or missing)[0],
            )
        return cls(**{k: float(v) for k, v in values.items()},
                   allow_out_of_bounds=allow_out_of_bounds)

    def to_dict(self) -> dict[str, float]:
        """Parameter values by name (SI)."""
        return {s.name: float(getattr(self, s.name)) for s in PARAMETER_TABLE}

    def to_json(self) -> str:
        """JSON of :meth:`to_dict` (stored as the ``prototype`` attribute of recordings)."""
        return json.dumps(self.to_dict(), sort_keys=True)


def sample_prototypes(n: int, seed: int) -> list[PrototypeParameters]:
    """``n`` prototypes by Latin-hypercube sampling of Table 2 (scipy.stats.qmc, seeded).

    The same ``(n, seed)`` always gives the same prototypes.
    """
    if not isinstance(n, (int, np.integer)) or n < 1:
        raise ParameterError(f"prototypes: expected an integer >= 1, got {n!r}", field="n")
    sampler = qmc.LatinHypercube(d=len(PARAMETER_TABLE), seed=np.random.default_rng(seed))
    unit = sampler.random(int(n))
    low = np.array([s.low for s in PARAMETER_TABLE])
    high = np.array([s.high for s in PARAMETER_TABLE])
    values: FloatArray = qmc.scale(unit, low, high)
    names = [s.name for s in PARAMETER_TABLE]
    rows: list[dict[str, Any]] = [dict(zip(names, map(float, row), strict=True)) for row in values]
    return [PrototypeParameters(**row) for row in rows]


def resolve_prototype(spec: str | int, seed: int = 0, n_prototypes: int = 30
                      ) -> PrototypeParameters:
    """``"nominal"`` -> the means; an integer ``INDEX`` -> prototype INDEX of the seeded LHS of
    ``n_prototypes`` (the study's sample)."""
    if isinstance(spec, str) and spec.strip().lower() == "nominal":
        return PrototypeParameters.nominal()
    try:
        index = int(spec)
    except (TypeError, ValueError):
        raise ParameterError(
            f'prototype: expected "nominal" or an index in [0, {n_prototypes - 1}], got {spec!r}',
            field="prototype",
        ) from None
    if not 0 <= index < n_prototypes:
        raise ParameterError(
            f"prototype: expected an index in [0, {n_prototypes - 1}], got {index}",
            field="prototype",
        )
    return sample_prototypes(n_prototypes, seed)[index]


def field_names() -> list[str]:
    """Table 2 parameter names in table order."""
    return [f.name for f in fields(PrototypeParameters) if f.name in SPECS]
