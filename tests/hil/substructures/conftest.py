"""FMUs for the FMI tests: the project's brake as an FMU, and one this project did not write."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

#: a model written by "someone else": a first-order lag (time constant 50 ms) towards a static
#: nonlinearity with a dead zone (exactly 0 for u <= 1), scaled by a second input
LAG_SOURCE = '''
import math
from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class LagModel(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.v = 0.0
        self.y = 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input, start=0.0))
        self.register_variable(Real("v", causality=Fmi2Causality.input, start=0.0))
        self.register_variable(Real("y", causality=Fmi2Causality.output))

    def exit_initialization_mode(self):
        self.y = 0.0

    def do_step(self, current_time, step_size):
        live = 3.0 * math.tanh(0.5 * (self.u - 1.0)) * (1.0 + 0.3 * self.v)
        target = 0.0 if self.u <= 1.0 else live
        self.y = target + (self.y - target) * math.exp(-step_size / 0.05)
        return True
'''


def lag_map(u, v):
    """The lag FMU's own static map (its settled output), for checks."""
    import numpy as np

    return np.where(u <= 1.0, 0.0, 3.0 * np.tanh(0.5 * (u - 1.0)) * (1.0 + 0.3 * v))


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fmus")


@pytest.fixture(scope="session")
def lag_fmu(fmu_dir: Path) -> Path:
    """A pythonfmu FMU this project did not write (built from ``LAG_SOURCE``)."""
    from pythonfmu.builder import FmuBuilder

    src = fmu_dir / "lag_src"
    src.mkdir()
    script = src / "lag_model.py"
    script.write_text(LAG_SOURCE, encoding="utf-8")
    return Path(FmuBuilder.build_FMU(script, dest=fmu_dir / "lag.fmu"))


@pytest.fixture(scope="session")
def brake_front_fmu(fmu_dir: Path) -> Path:
    """The project's front brake FOM exported as an FMU (`hil fmu export-model`)."""
    from hil.offline.model_fmus import export_model

    return export_model("brake-front", fmu_dir / "brake_front.fmu")


@pytest.fixture(scope="session")
def ecvt_fmu(fmu_dir: Path) -> Path:
    from hil.offline.model_fmus import export_model

    return export_model("ecvt", fmu_dir / "ecvt.fmu")


def needs_c_compiler() -> None:
    """Skip (with the reason) when no C compiler is on PATH."""
    import os

    cc = os.environ.get("CC") or "gcc"
    if shutil.which(cc) is None:
        pytest.skip(f"needs a C compiler ({cc!r} not on PATH) to build ROM FMUs")
