"""Brake ROM inputs outside the design box are clamped and counted; a NaN in the host state is
a fault that ends the run with a reason, never a silent continue."""

from __future__ import annotations

import numpy as np
import pytest

from hil.host.loop import Host, HostConfig
from hil.host.recording.hdf5 import read_recording
from hil.offline.simulate import simulate
from models.brake import FRONT_DESIGN_BOUNDS, REAR_DESIGN_BOUNDS
from models.errors import NumericalFault
from models.hybrid import HybridModel
from models.parameters import PrototypeParameters
from models.rom.evaluator import evaluate_packed
from models.rom.pce import PolynomialChaos
from tests.hil.conftest import bench_in_thread


def _linear_rom(bounds, gain: float = 0.5) -> np.ndarray:
    b = np.asarray(bounds, dtype=float)
    X = b[:, 0] + np.random.default_rng(0).random((20, 2)) * (b[:, 1] - b[:, 0])
    return PolynomialChaos(bounds=b, degree=1).fit(X, gain * X[:, 0] + 0.01 * X[:, 1]).to_packed()


def test_evaluator_clamps_to_the_design_box() -> None:
    packed = _linear_rom(FRONT_DESIGN_BOUNDS)
    (f_lo, f_hi), (w_lo, w_hi) = FRONT_DESIGN_BOUNDS
    _inside, c_in = evaluate_packed(packed, (f_lo + f_hi) / 2, (w_lo + w_hi) / 2)
    assert c_in == 0
    for force, omega, edge in (
            (f_hi * 10, (w_lo + w_hi) / 2, (f_hi, (w_lo + w_hi) / 2)),
            (f_lo - 100.0, w_hi + 1e3, (f_lo, w_hi))):
        torque, clamped = evaluate_packed(packed, force, omega)
        assert clamped == 1
        assert torque == pytest.approx(evaluate_packed(packed, *edge)[0], rel=1e-12)
    assert evaluate_packed(packed, np.nan, 1.0)[1] == -1  # a non-finite input is a fault


def test_hybrid_model_counts_clamped_rom_inputs() -> None:
    # design boxes that exclude standstill (omega >= 5 rad/s): every host step at the start
    # of the scenario (wheels at rest) is outside and clamped
    front = np.array(FRONT_DESIGN_BOUNDS, dtype=float)
    rear = np.array(REAR_DESIGN_BOUNDS, dtype=float)
    front[1, 0] = rear[1, 0] = 5.0
    model = HybridModel(PrototypeParameters.nominal(), ("rom", _linear_rom(front)),
                        ("rom", _linear_rom(rear)))
    model.run(0.2)
    counters = model.counter_dict()
    host_steps = 200 * model.n_sub
    assert counters["rom_clamps_front"] == host_steps
    assert counters["rom_clamps_rear"] == host_steps
    assert counters["fault"] == 0


def test_nan_in_host_state_is_a_fault() -> None:
    model = HybridModel(PrototypeParameters.nominal(), ("rom", _linear_rom(FRONT_DESIGN_BOUNDS)),
                        ("rom", _linear_rom(REAR_DESIGN_BOUNDS)))
    model.xb[3] = np.nan
    with pytest.raises(NumericalFault, match="non-finite state at exchange 0"):
        model.advance_host(100.0, 0.0)
    model.reset()
    with pytest.raises(NumericalFault, match="non-finite"):
        model.advance_host(np.nan, 0.0)  # a NaN feedback (never accepted from the bus)


def _rom_slots():
    return (("rom", _linear_rom(FRONT_DESIGN_BOUNDS)), ("rom", _linear_rom(REAR_DESIGN_BOUNDS)))


def test_corrupt_rom_is_refused_at_construction() -> None:
    packed = _linear_rom(FRONT_DESIGN_BOUNDS).copy()
    packed[-1] = np.nan
    with pytest.raises(ValueError, match=r'"brakes_front": invalid packed ROM: .*non-finite'):
        HybridModel(PrototypeParameters.nominal(), ("rom", packed), _rom_slots()[1])


class _NanAtStart(HybridModel):
    """A model whose body state holds a NaN from t = 0 (as a diverged integration would)."""

    def reset(self) -> None:
        super().reset()
        self.xb[3] = np.nan


def test_offline_run_ends_incomplete_on_nan(tmp_path, monkeypatch) -> None:
    monkeypatch.setattr("models.hybrid.HybridModel", _NanAtStart)
    result = simulate(PrototypeParameters.nominal(), "pce", duration=0.1, slots=_rom_slots(),
                      out=tmp_path / "sim.h5")
    assert not result.complete and result.reason.startswith("NumericalFault")
    _, attrs = read_recording(tmp_path / "sim.h5")
    assert attrs["complete"] is False and "NumericalFault" in attrs["incomplete_reason"]


@pytest.mark.timeout(60)
def test_host_run_ends_incomplete_on_nan(virtual_channel, tmp_path) -> None:
    config = HostConfig(bus=f"virtual:{virtual_channel}", brakes="pce", duration=0.2,
                        pacing="fast", sync="lockstep", out=tmp_path / "run.h5")
    with bench_in_thread(virtual_channel), Host(config, _rom_slots()) as host:
        host.model.xb[3] = np.nan
        result = host.run()
    assert not result.complete
    assert result.reason.startswith("NumericalFault: host: non-finite state at exchange 0")
    assert result.steps == 0
    _, attrs = read_recording(tmp_path / "run.h5")
    assert attrs["complete"] is False and attrs["incomplete_reason"] == result.reason
