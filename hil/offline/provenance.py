"""What a recording says about the run that made it: scenario, prototype, ROM artifacts, and the
resolved configuration (the ``config`` attribute; ``hil config show RUN.h5``)."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from hil.link.errors import ConfigError
from models.errors import ParameterError
from models.parameters import PrototypeParameters, resolve_prototype
from models.scenario import SCENARIOS, Scenario, named_scenario, parse_scenario_csv

#: what recordings made before scenarios were data state as their scenario: the paper one
PAPER_DESCRIPTION = ("motorcycle-45s: throttle trapezoid 5-17 s, brake force trapezoid 20-37 s, "
                     "wavy road")


def run_config(attrs: Mapping[str, Any]) -> dict[str, Any]:
    """The resolved configuration a recording holds (empty for recordings made before it was
    stored)."""
    config = attrs.get("config")
    return dict(config) if isinstance(config, Mapping) else {}


def scenario_of(attrs: Mapping[str, Any], where: str = "recording") -> Scenario:
    """The scenario of a recorded run: the ``scenario`` option of its configuration (a named
    scenario or a CSV file, read again), else the recorded scenario name; older recordings
    that state only the paper scenario's description are the ``paper`` scenario."""
    spec = run_config(attrs).get("scenario") or attrs.get("scenario") or "paper"
    if spec == PAPER_DESCRIPTION:
        spec = "paper"
    return scenario_from_spec(spec, where=f"{where}: its scenario")


def scenario_from_spec(spec: str | Path | Scenario, *, where: str = "scenario") -> Scenario:
    """A scenario from a name (:data:`models.scenario.SCENARIOS`), a CSV file or itself."""
    if isinstance(spec, Scenario):
        return spec
    if str(spec) in SCENARIOS:
        return named_scenario(str(spec))
    path = Path(str(spec))
    if not path.is_file():
        raise ConfigError(f"{where}: expected one of {list(SCENARIOS)} or a CSV file, got "
                          f"{str(spec)!r}", field="scenario")
    try:
        return parse_scenario_csv(path.read_text(encoding="utf-8"), str(path))
    except (ParameterError, UnicodeDecodeError) as err:
        raise ConfigError(f"{where}: {err}", field="scenario") from err


def prototype_of(attrs: Mapping[str, Any]) -> PrototypeParameters:
    """The prototype of a recorded run: its stored parameter set, else label and seed."""
    stored = attrs.get("prototype")
    if isinstance(stored, Mapping):
        return PrototypeParameters.from_dict(dict(stored), allow_out_of_bounds=True)
    return resolve_prototype(str(attrs.get("prototype_label", "nominal")),
                             seed=int(attrs.get("seed", 0)))


def rom_artifacts_of(attrs: Mapping[str, Any]) -> dict[str, Path]:
    """``{brake: artifact path}`` from the ``rom_<brake>_path`` attributes."""
    return {key[len("rom_"):-len("_path")]: Path(str(value)) for key, value in attrs.items()
            if key.startswith("rom_") and key.endswith("_path") and value}


def amend_recording(path: Path, **attrs: Any) -> bool:
    """Add root attributes to a finished HDF5 recording (a mapping as ``NAME_json``, decoded by
    :func:`hil.host.recording.hdf5.decode_attrs`); False for a file of another format (an MF4
    recording is written once, with what the run knew when it started)."""
    import h5py  # noqa: PLC0415  only an amendment needs it

    path = Path(path)
    if path.suffix.lower() not in (".h5", ".hdf5") or not path.is_file():
        return False
    with h5py.File(path, "r+", locking=False) as f:
        for key, value in attrs.items():
            if isinstance(value, (Mapping, list)):
                f.attrs[f"{key}_json"] = json.dumps(value, sort_keys=False, default=str)
            else:
                f.attrs[key] = value
    return True
