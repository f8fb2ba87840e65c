"""`hil fmu export-model`: the project's own models packed as FMI 2.0 co-simulation FMUs.

Built with pythonfmu: the FMU calls the project's own numba kernels through a slave class of
:mod:`hil.offline.fmu_slaves`, so there is one implementation of each model (no C port that
could drift from it). The price is that the FMU needs Python with this package and pythonfmu
installed where it runs, and FMPy's ctypes plus the embedded interpreter cost about 20 us per
step; ROMs exported with `hil rom export` are plain C and need neither.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from hil.link.errors import ConfigError

#: exported model -> (slave module class, model identifier, preset line)
MODELS: dict[str, tuple[str, str, str]] = {
    "brake-front": ("BrakeSlave", "brake_front", 'BRAKE = "front"'),
    "brake-rear": ("BrakeSlave", "brake_rear", 'BRAKE = "rear"'),
    "ecvt": ("EcvtSlave", "ecvt", ""),
}

_SCRIPT = '''"""FMU entry point of the {model} model of rths-motorcycle (needs it installed)."""

from hil.offline.fmu_slaves import {base}


class {identifier}({base}):
    {preset}
'''


def export_model(model: str, to: str | Path) -> Path:
    """Write the FMU of ``model`` (``brake-front``, ``brake-rear`` or ``ecvt``) to ``to``.

    Raises
    ------
    ConfigError
        Unknown model (field ``MODEL``) or a target that does not end in ``.fmu`` (``--to``).
    """
    from pythonfmu.builder import FmuBuilder  # noqa: PLC0415  (the build tool, only here)

    if model not in MODELS:
        raise ConfigError(f"expected one of {sorted(MODELS)}, got {model!r}", field="MODEL")
    target = Path(to)
    if target.suffix != ".fmu":
        raise ConfigError(f"expected a file name ending in .fmu, got {str(target)!r}",
                          field="--to")
    target.parent.mkdir(parents=True, exist_ok=True)
    base, identifier, preset = MODELS[model]
    with tempfile.TemporaryDirectory(prefix="hil-fmu-") as tmp:
        script = Path(tmp) / f"{identifier}.py"
        script.write_text(_SCRIPT.format(model=model, base=base, identifier=identifier,
                                         preset=preset or "pass"), encoding="utf-8")
        built = FmuBuilder.build_FMU(script, dest=target)
    return Path(built)
