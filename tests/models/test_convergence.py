"""Host step convergence: the 0.1 ms RK4 step of engine and body is justified by halving it."""

from __future__ import annotations

import pytest

from models.hybrid import SIGNALS, HybridModel
from models.parameters import PrototypeParameters
from models.rom.metrics import nrmse_pct

#: launch (clutch engagement, acceleration over the wavy road) and the start of braking
WINDOW_S = 22.0


@pytest.mark.timeout(300)
def test_halving_the_host_step_changes_no_response(linear_rom_slots) -> None:
    runs = {}
    for step in (1e-4, 5e-5):
        model = HybridModel(PrototypeParameters.nominal(), *linear_rom_slots,
                            exchange_period=1e-3, host_step=step)
        runs[step] = model.run(WINDOW_S)
    coarse, fine = runs[1e-4], runs[5e-5]
    assert fine[:, SIGNALS.index("v")].max() > 12.0
    errors = {name: nrmse_pct(fine[:, j], coarse[:, j]) for j, name in enumerate(SIGNALS)
              if name in ("v", "w_rw", "w_fw", "w_en", "w_vd", "tau_en", "tau_vd", "tau_fw")}
    # far below the 0.1 % with which the bus run must reproduce the offline one
    assert max(errors.values()) < 0.01, errors
