"""Brake FMUs in the host loop: `--brakes fmu:FRONT.fmu,REAR.fmu`.

A brake FMU has two real inputs, the brake force [N] and the wheel speed [rad/s], and one real
output, the brake torque [N m]. They are matched by name (force: ``F_br``, ``F_br_fw`` /
``F_br_rw``; speed: ``w_fw`` / ``w_rw``, ``omega``; torque: ``tau_fw`` / ``tau_rw``, ``tau``), or,
when the names are others, taken in declaration order if the FMU has exactly two real inputs and
one real output. The host kernel steps the FMU at every host step through the FMU's own C entry
points (:mod:`models.cstep`), so an FMU with a C binary costs its ctypes-free call only; a
pythonfmu FMU works the same way at the price of its embedded interpreter.
"""

from __future__ import annotations

import atexit
import ctypes
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from hil.link.errors import ConfigError
from hil.substructures.base import SubstructureError
from hil.substructures.fmu import FmuInfo, FmuSubstructure, read_fmu_info
from models._typing import FloatArray

PREFIX = "fmu:"
_NAMES = {
    "front": (("F_br", "F_br_fw", "F"), ("w_fw", "omega", "w"), ("tau_fw", "tau")),
    "rear": (("F_br", "F_br_rw", "F"), ("w_rw", "omega", "w"), ("tau_rw", "tau")),
}
_OPEN: list[FmuBrake] = []


def parse_fmu_brakes(spec: str) -> tuple[tuple[str, str], tuple[str, str]]:
    """``"fmu:front.fmu,rear.fmu"`` -> ``(("fmu", "front.fmu"), ("fmu", "rear.fmu"))``.

    Raises
    ------
    ConfigError
        (field ``--brakes``) not two files, or a file that is missing.
    """
    paths = [p.strip() for p in spec.removeprefix(PREFIX).split(",")]
    if len(paths) != 2 or not all(paths):
        raise ConfigError(f"expected fmu:FRONT.fmu,REAR.fmu, got {spec!r}", field="--brakes")
    missing = [p for p in paths if not Path(p).is_file()]
    if missing:
        raise ConfigError(f"expected existing FMU files, not found: {missing}", field="--brakes")
    return ("fmu", paths[0]), ("fmu", paths[1])


def brake_variables(info: FmuInfo, side: str) -> tuple[list[str], str]:
    """(force, speed) input names and the torque output name of a brake FMU."""
    real = {"Real", "Float64"}
    inputs = [v.name for v in info.variables if v.causality == "input" and v.type in real]
    outputs = [v.name for v in info.variables if v.causality == "output" and v.type in real]
    found = []
    for candidates, pool in zip(_NAMES[side], (inputs, inputs, outputs), strict=True):
        found.append(next((c for c in candidates if c in pool), None))
    if all(found):
        return [str(found[0]), str(found[1])], str(found[2])
    if len(inputs) == 2 and len(outputs) == 1:
        return inputs, outputs[0]
    raise ConfigError(f"FMU {info.file_name}: expected a {side} brake (inputs force and wheel "
                      f"speed, output torque, e.g. F_br, {_NAMES[side][1][0]} -> "
                      f"{_NAMES[side][2][0]}), found inputs {inputs} and outputs {outputs}",
                      field="--brakes")


class FmuBrake:
    """One brake FMU opened for the host kernel: :attr:`packed` is its slot array.

    Parameters
    ----------
    path : str or Path
    side : {"front", "rear"}

    Attributes
    ----------
    sub : FmuSubstructure
    packed : ndarray, shape (7,)
        The slot array of :mod:`models.cstep` (addresses of the FMI entry points, the instance
        and the value references).
    """

    def __init__(self, path: str | Path, side: str) -> None:
        info = read_fmu_info(path)
        if not info.fmi_version.startswith("2"):
            raise ConfigError(f"FMU {info.file_name}: the host kernel steps FMI 2.0 brakes; this "
                              f"one is FMI {info.fmi_version}", field="--brakes")
        inputs, output = brake_variables(info, side)
        self.sub = FmuSubstructure(path, inputs, [output], instance_name=f"{side}_brake")
        self.side = side
        vr_in, vr_out = self.sub.value_references
        self._vr_in = np.asarray(vr_in, dtype=np.uint32)
        self._vr_out = np.asarray(vr_out, dtype=np.uint32)
        dll = self.sub.slave.dll
        addr = [ctypes.cast(getattr(dll, name), ctypes.c_void_p).value
                for name in ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal")]
        comp = self.sub.slave.component
        comp_addr = comp.value if isinstance(comp, ctypes.c_void_p) else int(comp)
        from models.cstep import FMU_SLOT_KIND  # noqa: PLC0415  (numba intrinsics: only here)

        self.packed: FloatArray = np.array(
            [FMU_SLOT_KIND, *addr, comp_addr, self._vr_in.ctypes.data, self._vr_out.ctypes.data],
            dtype=np.float64)
        _OPEN.append(self)

    def reset(self) -> None:
        """Back to the FMU's initial state (a fresh co-simulation from t = 0)."""
        self.sub.reset()

    def close(self) -> None:
        """Release the FMU (idempotent)."""
        self.sub.close()
        if self in _OPEN:
            _OPEN.remove(self)


def open_slot(slot: tuple[str, Any], side: str) -> tuple[str, Any]:
    """A slot ``("fmu", path)`` opened as ``("fmu", FmuBrake)``; any other slot unchanged."""
    kind, value = slot
    if kind != "fmu" or isinstance(value, FmuBrake):
        return slot
    try:
        return "fmu", FmuBrake(value, side)
    except SubstructureError as err:
        raise ConfigError(str(err), field="--brakes") from err


@contextmanager
def opened_slots(slots: tuple[tuple[str, Any], tuple[str, Any]]
                 ) -> Iterator[tuple[tuple[str, Any], tuple[str, Any]]]:
    """The (front, rear) slots with their FMUs open for the block, closed after it."""
    front = open_slot(slots[0], "front")
    mine = [front] if front is not slots[0] else []
    try:
        rear = open_slot(slots[1], "rear")
        if rear is not slots[1]:
            mine.append(rear)
        yield front, rear
    finally:
        for slot in mine:
            slot[1].close()


@atexit.register
def _close_all() -> None:  # brakes a one-shot command opened for the life of the process
    for brake in list(_OPEN):
        brake.close()
