"""FMUs as substructures: reading what an FMU declares, and stepping it through FMPy.

Only what the FMU publishes is used: its variables (name, causality, value reference, unit), its
GUID / instantiation token, and its co-simulation interface. FMI 2.0 and 3.0 co-simulation FMUs
are supported (``fmpy.fmi2.FMU2Slave`` / ``fmpy.fmi3.FMU3Slave``).
"""

from __future__ import annotations

import atexit
import hashlib
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hil.substructures.base import Substructure, SubstructureError
from models._typing import FloatArray


@dataclass(frozen=True)
class FmuVariable:
    """One model variable as the FMU declares it.

    Attributes
    ----------
    name : str
    value_reference : int
    causality : str
        ``input``, ``output``, ``parameter``, ``local``, ...
    type : str
        ``Real``, ``Float64``, ``Integer``, ``Boolean``, ...
    unit : str
        Declared unit ("" when none).
    start : str or None
        Declared start value (as text).
    """

    name: str
    value_reference: int
    causality: str
    type: str
    unit: str
    start: str | None


@dataclass(frozen=True)
class FmuInfo:
    """What identifies an FMU and what it exposes (recorded in every artifact built from it).

    Attributes
    ----------
    path : str
    file_name : str
    model_name : str
    fmi_version : str
        ``2.0`` or ``3.0``.
    guid : str
        GUID (FMI 2) or instantiation token (FMI 3).
    sha256 : str
        Of the ``.fmu`` file.
    model_identifier : str
        Of the co-simulation interface.
    variables : tuple of FmuVariable
    """

    path: str
    file_name: str
    model_name: str
    fmi_version: str
    guid: str
    sha256: str
    model_identifier: str
    variables: tuple[FmuVariable, ...]

    def variable(self, name: str) -> FmuVariable:
        """The variable called ``name``; ValueError naming the FMU and what it has."""
        for var in self.variables:
            if var.name == name:
                return var
        have = sorted(v.name for v in self.variables if v.causality in ("input", "output"))
        raise ValueError(f"FMU {self.file_name}: no variable {name!r}; its inputs and outputs "
                         f"are {have}") from None

    def names(self, causality: str) -> list[str]:
        """Names of the variables of one causality, in declaration order."""
        return [v.name for v in self.variables if v.causality == causality]

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready summary: identity and the inputs/outputs/parameters with their units."""
        return {"file": self.file_name, "model_name": self.model_name,
                "fmi_version": self.fmi_version, "guid": self.guid, "sha256": self.sha256,
                "variables": [{"name": v.name, "causality": v.causality, "unit": v.unit}
                              for v in self.variables
                              if v.causality in ("input", "output", "parameter")]}


def file_sha256(path: str | Path) -> str:
    """SHA-256 (hex) of a file, read in chunks."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def read_fmu_info(path: str | Path) -> FmuInfo:
    """Read an FMU's model description (FMPy) and hash the file.

    Raises
    ------
    SubstructureError
        Missing file, not an FMU, or no co-simulation interface.
    """
    import fmpy  # noqa: PLC0415  (FMPy only when an FMU is used)

    p = Path(path)
    if not p.is_file():
        raise SubstructureError(f"FMU {p}: expected an existing .fmu file, found nothing",
                                source=str(p))
    try:
        md = fmpy.read_model_description(str(p))
    except Exception as err:  # FMPy raises plain exceptions for broken zips and XML
        raise SubstructureError(f"FMU {p}: expected a readable FMU ({type(err).__name__}: "
                                f"{err})", source=str(p)) from err
    if md.coSimulation is None:
        raise SubstructureError(f"FMU {p}: expected a co-simulation interface, found "
                                "model exchange only", source=str(p))
    guid = md.guid if md.fmiVersion.startswith("2") else md.instantiationToken
    variables = tuple(
        FmuVariable(name=v.name, value_reference=int(v.valueReference),
                    causality=str(v.causality), type=str(v.type),
                    unit=_unit(v), start=None if v.start is None else str(v.start))
        for v in md.modelVariables)
    return FmuInfo(path=str(p), file_name=p.name, model_name=str(md.modelName),
                   fmi_version=str(md.fmiVersion), guid=str(guid), sha256=file_sha256(p),
                   model_identifier=str(md.coSimulation.modelIdentifier), variables=variables)


#: FMU SHA-256 -> the directory it is unpacked in, for the life of the process: an FMU's shared
#: library stays loaded once opened (unloading and loading again a library that embeds an
#: interpreter, as pythonfmu's does, crashes), so every instance of one FMU shares one copy
_EXTRACTED: dict[str, str] = {}


#: FMU SHA-256 -> terminated instances kept for reuse (reset, never freed: freeing an instance
#: of a pythonfmu FMU and instantiating it again crashes the process)
_IDLE: dict[str, list[tuple[Any, Any, Any]]] = {}
#: FMU SHA-256 -> instances ever created in this process
_LIVE: dict[str, int] = {}


def _is_pythonfmu(unzip: str) -> bool:
    return (Path(unzip) / "resources" / "slavemodule.txt").is_file()


def _extracted(info: FmuInfo) -> str:
    import fmpy  # noqa: PLC0415

    where = _EXTRACTED.get(info.sha256)
    if where is None or not Path(where).is_dir():
        where = fmpy.extract(info.path)
        _EXTRACTED[info.sha256] = where
        if len(_EXTRACTED) == 1:
            atexit.register(_remove_extracted)
    return where


def _remove_extracted() -> None:
    for where in _EXTRACTED.values():
        shutil.rmtree(where, ignore_errors=True)
    _EXTRACTED.clear()


def _unit(v: Any) -> str:
    if getattr(v, "unit", None):
        return str(v.unit)
    declared = getattr(v, "declaredType", None)
    return str(declared.unit) if declared is not None and getattr(declared, "unit", None) else ""


class FmuSubstructure(Substructure):
    """A co-simulation FMU stepped through FMPy: ``setReal`` inputs, ``doStep``, ``getReal``.

    Parameters
    ----------
    source : str or Path
        The ``.fmu`` file.
    inputs, outputs : sequence of str
        Variable names; each must be a real variable of causality input (output) in the FMU.
    start_values : mapping of str to float or None
        Parameters (or inputs) set before initialisation.
    instance_name : str

    Attributes
    ----------
    info : FmuInfo
    """

    def __init__(self, source: str | Path, inputs: Sequence[str], outputs: Sequence[str], *,
                 start_values: Mapping[str, float] | None = None,
                 instance_name: str = "hil") -> None:
        super().__init__(str(source), inputs, outputs)
        self.info = read_fmu_info(source)
        problems = []
        for name, want in [*((n, "input") for n in inputs), *((n, "output") for n in outputs)]:
            try:
                var = self.info.variable(name)
            except ValueError as err:
                problems.append(str(err))
                continue
            if var.causality != want or var.type not in ("Real", "Float64"):
                problems.append(f"{name}: expected a real {want}, found a {var.type} "
                                f"{var.causality}")
        starts = dict(start_values or {})
        for name in starts:
            if name not in {v.name for v in self.info.variables}:
                problems.append(f"start value {name!r}: no such variable")
        if problems:
            raise SubstructureError(f"FMU {self.info.file_name}: " + "; ".join(problems),
                                    source=self.source)
        self._vr_in = [self.info.variable(n).value_reference for n in inputs]
        self._vr_out = [self.info.variable(n).value_reference for n in outputs]
        self._starts = [(self.info.variable(n), v) for n, v in starts.items()]
        self._instance_name = instance_name
        self._unzip: str | None = None
        self._slave: Any = None
        self._raw: RawCalls | None = None
        self._open()

    def _open(self) -> None:
        self._unzip = _extracted(self.info)
        idle = _IDLE.get(self.info.sha256)
        try:
            if idle:
                self._slave, self._set, self._get = idle.pop()
                self._closed = False
                self._reset_internal()
                return
            if _LIVE.get(self.info.sha256, 0) and _is_pythonfmu(self._unzip):
                raise SubstructureError(
                    f"FMU {self.info.file_name}: a pythonfmu FMU runs one instance per process "
                    "(a second one crashes its embedded interpreter); open the second one in "
                    "another process", source=self.source)
            self._slave, self._set, self._get = self._new_slave()
            self._slave.instantiate()
            _LIVE[self.info.sha256] = _LIVE.get(self.info.sha256, 0) + 1
            self._closed = False
            self._initialise()
        except SubstructureError:
            raise
        except Exception as err:
            self._closed = False
            self.close()
            raise SubstructureError(f"FMU {self.info.file_name}: could not be instantiated "
                                    f"({type(err).__name__}: {err})",
                                    source=self.source) from err

    def _new_slave(self) -> tuple[Any, Any, Any]:
        kwargs = {"unzipDirectory": self._unzip,
                  "modelIdentifier": self.info.model_identifier,
                  "instanceName": self._instance_name}
        if self.info.fmi_version.startswith("3"):
            from fmpy.fmi3 import FMU3Slave  # noqa: PLC0415

            slave3 = FMU3Slave(instantiationToken=self.info.guid, **kwargs)
            return slave3, slave3.setFloat64, slave3.getFloat64
        from fmpy.fmi2 import FMU2Slave  # noqa: PLC0415

        slave2 = FMU2Slave(guid=self.info.guid, **kwargs)
        return slave2, slave2.setReal, slave2.getReal

    def _initialise(self) -> None:
        if self.info.fmi_version.startswith("3"):
            self._slave.enterInitializationMode(startTime=0.0)
        else:
            self._slave.setupExperiment(startTime=0.0)
            self._slave.enterInitializationMode()
        for var, value in self._starts:
            self._set_start(var, value)
        self._slave.exitInitializationMode()

    def _set_start(self, var: FmuVariable, value: float) -> None:
        vr = [var.value_reference]
        if var.type in ("Real", "Float64"):
            self._set(vr, [float(value)])
        elif var.type in ("Integer", "Int32", "Int64", "Enumeration"):
            setter = getattr(self._slave, "setInteger", None) or self._slave.setInt32
            setter(vr, [int(value)])
        elif var.type == "Boolean":
            self._slave.setBoolean(vr, [bool(value)])
        else:
            raise SubstructureError(f"FMU {self.info.file_name}: start value of {var.name}: "
                                    f"expected a Real, Integer or Boolean variable, found "
                                    f"{var.type}", source=self.source)

    @property
    def value_references(self) -> tuple[list[int], list[int]]:
        """(input, output) value references, in the order of ``u`` and ``y``."""
        return list(self._vr_in), list(self._vr_out)

    @property
    def slave(self) -> Any:
        """The FMPy slave (for callers that need the raw FMI calls)."""
        return self._slave

    def _reset_internal(self) -> None:
        try:
            self._slave.reset()
        except Exception as err:
            raise SubstructureError(f"FMU {self.info.file_name}: fmi2Reset failed "
                                    f"({type(err).__name__}: {err})", source=self.source) from err
        self._initialise()

    def _step_internal(self, t: float, h: float, u: FloatArray) -> FloatArray:
        if self._raw is None:
            self._raw = RawCalls(self)
        status = self._raw.step(t, h, u)
        if status > 1:  # fmi2OK 0, fmi2Warning 1; Discard, Error, Fatal, Pending are failures
            raise SubstructureError(f"FMU {self.info.file_name}: setReal/doStep/getReal at "
                                    f"t={t:.9g} s, h={h:g} s returned status {status}",
                                    source=self.source)
        return self._raw.y.copy()

    def outputs(self) -> FloatArray:
        """The current outputs without stepping."""
        return np.asarray(self._get(self._vr_out), dtype=np.float64)

    def _close_internal(self) -> None:
        if self._slave is not None:  # terminated and kept for the next instance (see _IDLE)
            try:
                self._slave.terminate()
            except Exception:
                pass
            _IDLE.setdefault(self.info.sha256, []).append((self._slave, self._set, self._get))
            self._slave = None
            self._raw = None
        self._unzip = None


class RawCalls:
    """The three FMI calls of one co-simulation step, straight on the FMU's shared library.

    FMPy's wrappers convert lists to ctypes arrays and log every call (~20-70 us per step);
    this keeps preallocated ctypes arrays and calls ``fmi2SetReal``/``fmi2DoStep``/
    ``fmi2GetReal`` (FMI 3: ``fmi3SetFloat64``/``fmi3DoStep``/``fmi3GetFloat64``) of the
    library FMPy loaded, on the instance FMPy created. ``y`` is a numpy view of the output array.
    """

    def __init__(self, sub: FmuSubstructure) -> None:
        import ctypes  # noqa: PLC0415

        vr_in, vr_out = sub.value_references
        slave = sub.slave
        self._component = slave.component
        self._n_in, self._n_out = len(vr_in), len(vr_out)
        self._vr_in = (ctypes.c_uint32 * self._n_in)(*vr_in)
        self._vr_out = (ctypes.c_uint32 * self._n_out)(*vr_out)
        self._u = (ctypes.c_double * self._n_in)()
        self._y = (ctypes.c_double * self._n_out)()
        #: the outputs of the last step (a view of the ctypes array)
        self.y = np.ctypeslib.as_array(self._y)
        dll = slave.dll
        self._fmi3 = sub.info.fmi_version.startswith("3")
        if self._fmi3:
            self._set, self._do, self._get = (dll.fmi3SetFloat64, dll.fmi3DoStep,
                                              dll.fmi3GetFloat64)
            self._event = ctypes.c_bool()
            self._terminate = ctypes.c_bool()
            self._early = ctypes.c_bool()
            self._last = ctypes.c_double()
            self._do.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double,
                                 ctypes.c_bool, ctypes.POINTER(ctypes.c_bool),
                                 ctypes.POINTER(ctypes.c_bool), ctypes.POINTER(ctypes.c_bool),
                                 ctypes.POINTER(ctypes.c_double)]
        else:
            self._set, self._do, self._get = dll.fmi2SetReal, dll.fmi2DoStep, dll.fmi2GetReal
            self._do.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_double,
                                 ctypes.c_int]
        for fn in (self._set, self._get):
            fn.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_uint32), ctypes.c_size_t,
                           ctypes.POINTER(ctypes.c_double)]
        for fn in (self._set, self._do, self._get):
            fn.restype = ctypes.c_int

    def step(self, t: float, h: float, u: FloatArray) -> int:
        """Set ``u``, step ``[t, t + h]``, get the outputs into :attr:`y`; the worst status."""
        for i in range(self._n_in):
            self._u[i] = u[i]
        status = self._set(self._component, self._vr_in, self._n_in, self._u)
        if self._fmi3:
            status = max(status, self._do(self._component, t, h, True, self._event,
                                          self._terminate, self._early, self._last))
        else:
            status = max(status, self._do(self._component, t, h, 1))
        return int(max(status, self._get(self._component, self._vr_out, self._n_out, self._y)))
