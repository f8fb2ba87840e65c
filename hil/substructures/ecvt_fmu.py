"""The bench's eCVT as an FMU: `vps-emulator --fmu ECVT.fmu [--map FILE]`.

The FMU's variables are matched to the CAN contract's signals by name: inputs ``tau_en``
[N m] and ``w_vd`` [rad/s] (and ``thr`` [-] when the FMU has it), outputs ``w_en`` [rad/s] and
``tau_vd`` [N m]; a real parameter ``crank_inertia`` [kg m^2], when present, is set from the
host's CONFIGURE (the prototype's J). A mapping file (JSON object, contract name -> FMU variable
name, e.g. ``{"tau_en": "EngineTorque", "w_en": "CrankSpeed"}``) renames any of them.
"""

from __future__ import annotations

import json
from pathlib import Path

from hil.link.errors import ConfigError
from hil.substructures.base import SubstructureError
from hil.substructures.fmu import FmuSubstructure, read_fmu_info

#: contract names: (required inputs, optional inputs, outputs, optional parameter)
REQUIRED_INPUTS = ("tau_en", "w_vd")
OPTIONAL_INPUTS = ("thr",)
OUTPUTS = ("w_en", "tau_vd")
INERTIA = "crank_inertia"
_NAMES = (*REQUIRED_INPUTS, *OPTIONAL_INPUTS, *OUTPUTS, INERTIA)


def read_map(path: Path | None) -> dict[str, str]:
    """The mapping file (contract name -> FMU variable); ConfigError (``--map``) naming what is
    wrong."""
    if path is None:
        return {}
    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as err:
        raise ConfigError(f"expected a readable JSON object, got {path} ({err})",
                          field="--map") from err
    if not isinstance(doc, dict) or not all(isinstance(v, str) for v in doc.values()):
        raise ConfigError(f"expected a JSON object of names, got {doc!r}", field="--map")
    unknown = sorted(set(doc) - set(_NAMES))
    if unknown:
        raise ConfigError(f"unknown contract names {unknown}; expected some of {list(_NAMES)}",
                          field="--map")
    return {str(k): str(v) for k, v in doc.items()}


class FmuEcvt:
    """An eCVT FMU with the interface of :class:`models.ecvt.Ecvt` (advance, outputs, reset)."""

    def __init__(self, path: Path, crank_inertia: float, names: dict[str, str] | None = None
                 ) -> None:
        try:
            info = read_fmu_info(path)
        except SubstructureError as err:
            raise ConfigError(str(err), field="--fmu") from err
        rename = {n: (names or {}).get(n, n) for n in _NAMES}
        have = {v.name: v for v in info.variables}
        missing = [rename[n] for n in (*REQUIRED_INPUTS, *OUTPUTS) if rename[n] not in have]
        if missing:
            raise ConfigError(f"FMU {info.file_name}: no variables {missing} (inputs "
                              f"{info.names('input')}, outputs {info.names('output')}); map "
                              "them with --map", field="--fmu")
        self._inputs = [n for n in (*REQUIRED_INPUTS, *OPTIONAL_INPUTS) if rename[n] in have]
        starts = {rename[INERTIA]: float(crank_inertia)} if rename[INERTIA] in have else {}
        try:
            self.sub = FmuSubstructure(path, [rename[n] for n in self._inputs],
                                       [rename[n] for n in OUTPUTS], start_values=starts,
                                       instance_name="ecvt")
        except SubstructureError as err:
            raise ConfigError(str(err), field="--fmu") from err
        self._n = 0
        self._out = tuple(float(v) for v in self.sub.outputs())

    def reset(self) -> None:
        """Back to the FMU's initial state."""
        self.sub.reset()
        self._n = 0
        self._out = tuple(float(v) for v in self.sub.outputs())

    def outputs(self) -> tuple[float, float]:
        """``(w_en [rad/s], tau_vd [N m])`` as of the last advance."""
        return self._out[0], self._out[1]

    def advance(self, tau_en: float, w_vd: float, thr: float, dt: float) -> tuple[float, float]:
        """One step of ``dt`` [s] with the inputs held; ``(w_en, tau_vd)`` at its end."""
        values = {"tau_en": tau_en, "w_vd": w_vd, "thr": thr}
        y = self.sub.step(self._n * dt, dt, [values[n] for n in self._inputs])
        self._n += 1
        self._out = (float(y[0]), float(y[1]))
        return self._out

    def close(self) -> None:
        self.sub.close()


class FmuEcvtFactory:
    """``factory(crank_inertia) -> FmuEcvt``: one live instance (the previous one is closed
    when the host configures a new session)."""

    def __init__(self, path: Path, map_file: Path | None = None) -> None:
        self.path = Path(path)
        self.names = read_map(map_file)
        self._live: FmuEcvt | None = None
        FmuEcvt(self.path, 0.0115, self.names).close()  # every problem named before serving

    def __call__(self, crank_inertia: float) -> FmuEcvt:
        self.close()
        self._live = FmuEcvt(self.path, crank_inertia, self.names)
        return self._live

    def close(self) -> None:
        if self._live is not None:
            self._live.close()
            self._live = None
