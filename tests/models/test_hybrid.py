"""Hybrid model: the Figure 4 behaviour, the exchange contract, faults and the checked API.

The 45 s scenario runs once (module fixture) with ROM-like static brakes (a degree-1 PCE in the
force, 34 / 24 N m at 50 N: the FOM presets' settled torques), because the FOM brakes sub-step at
1 us and cost tens of seconds per run; the FOM slot is exercised by a short run.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from models.errors import NumericalFault
from models.hybrid import (
    C_FAULT,
    MODE_FOM,
    MODE_FOM_EFFICIENT,
    SIGNALS,
    HybridModel,
    host_advance,
)
from models.parameters import RPM_TO_RAD_S, PrototypeParameters, sample_prototypes
from models.rom.evaluator import pack_pce

COL = {name: i for i, name in enumerate(SIGNALS)}
#: Table 1 bounds [rad/s] and the margin kept below them
W_RW_MAX = 470.0 * RPM_TO_RAD_S
W_FW_MAX = 490.0 * RPM_TO_RAD_S
MARGIN = 0.97


def static_rom(torque_at_50: float, w_hi: float) -> np.ndarray:
    """Packed degree-1 PCE: tau = torque_at_50 * F / 50 N on the Table 1 box, any speed."""
    half = 0.5 * torque_at_50
    return pack_pce([[0.0, 50.0], [0.0, w_hi]], [[0, 0], [1, 0]], [half, half / math.sqrt(3.0)])


ROM_F = ("rom", static_rom(34.0, W_FW_MAX))
ROM_R = ("rom", static_rom(24.0, W_RW_MAX))


def _model(proto: PrototypeParameters | None = None) -> HybridModel:
    return HybridModel(proto or PrototypeParameters.nominal(), ROM_F, ROM_R)


@pytest.fixture(scope="module")
def nominal_run() -> tuple[HybridModel, np.ndarray]:
    m = _model()
    return m, m.run(45.0)


def _at(rec: np.ndarray, t: float, name: str) -> float:
    return float(rec[round(t / 1e-3), COL[name]])


def test_record_layout(nominal_run: tuple[HybridModel, np.ndarray]) -> None:
    m, rec = nominal_run
    assert rec.shape == (45001, len(SIGNALS))
    np.testing.assert_allclose(rec[:, COL["t"]], np.arange(45001) * 1e-3, atol=1e-12)
    assert np.all(np.isfinite(rec))
    assert m.counter_dict() == {"rom_clamps_front": 0, "rom_clamps_rear": 0,
                                "rom_excursions_front": 0, "rom_excursions_rear": 0, "fault": 0}


def test_figure4_behaviour(nominal_run: tuple[HybridModel, np.ndarray]) -> None:
    _, rec = nominal_run
    t = rec[:, COL["t"]]
    v = rec[:, COL["v"]]
    # at rest until 5 s, clutch open at idle
    assert np.max(np.abs(v[t <= 5.0])) < 1e-6
    assert np.max(np.abs(rec[t <= 5.0, COL["tau_vd"]])) < 1e-9
    assert np.all(np.abs(rec[t <= 5.0, COL["w_en"]] / RPM_TO_RAD_S - 1600.0) < 5.0)
    # accelerates 5-17 s: speed rises to its peak near the end of the throttle phase
    peak = int(np.argmax(v))
    assert 13.0 <= v[peak] <= 16.0
    assert 15.0 <= t[peak] <= 17.5
    assert _at(rec, 8.0, "v") < _at(rec, 11.0, "v") < _at(rec, 14.0, "v") < v[peak]
    # coasts 17-20 s, brakes 20-37 s with v > 0 throughout, almost stopped at 45 s
    assert _at(rec, 17.0, "v") > _at(rec, 20.0, "v") > _at(rec, 30.0, "v") > _at(rec, 37.0, "v")
    assert v[(t >= 20.0) & (t <= 37.0)].min() > 0.5
    assert 0.05 < _at(rec, 45.0, "v") < 1.5
    # wheel speeds within the Table 1 design box, with margin
    assert rec[:, COL["w_rw"]].max() <= MARGIN * W_RW_MAX
    assert rec[:, COL["w_fw"]].max() <= MARGIN * W_FW_MAX
    assert rec[:, COL["w_rw"]].min() > -1e-3 and rec[:, COL["w_fw"]].min() > -1e-3


def test_brake_torques_only_while_braking(nominal_run: tuple[HybridModel, np.ndarray]) -> None:
    _, rec = nominal_run
    t = rec[:, COL["t"]]
    outside = (t < 20.0) | (t > 37.0)
    for name in ("tau_rw", "tau_fw"):
        assert np.max(np.abs(rec[outside, COL[name]])) < 1e-9
        assert np.max(np.abs(rec[(t > 21.0) & (t < 36.0), COL[name]])) > 5.0


def test_brake_deceleration_at_50N(nominal_run: tuple[HybridModel, np.ndarray]) -> None:
    """Brake force alone decelerates the bike by ~0.65 m/s^2 at 50 N (mild, see model notes)."""
    _, rec = nominal_run
    i = round(28.0 / 1e-3)
    proto = PrototypeParameters.nominal()
    decel = (rec[i, COL["tau_fw"]] / 0.288 + rec[i, COL["tau_rw"]] / 0.30) / proto.M
    assert 0.6 <= decel <= 1.0
    # total deceleration in the plateau (brakes + rolling + air)
    v = rec[:, COL["v"]]
    total = (v[round(26.0 / 1e-3)] - v[round(31.0 / 1e-3)]) / 5.0
    assert 0.65 <= total <= 1.1


def test_python_exchange_loop_equals_run_offline() -> None:
    """advance_host + Ecvt.advance in Python (what the real-time host and bench do) reproduce
    the compiled offline loop exactly: the Jacobi contract of docs/architecture.md."""
    a = _model()
    rec = a.run(0.3)
    b = _model()
    bench = b.ecvt
    rows = []
    for k in range(300):
        w_en, tau_vd = bench.outputs()
        tau_en, w_vd, thr = b.host_command(w_en)
        row = b.advance_host(w_en, tau_vd, k).copy()
        assert (row[COL["tau_en"]], row[COL["w_vd"]], row[COL["thr"]]) == (tau_en, w_vd, thr)
        bench.advance(tau_en, w_vd, thr, 1e-3)
        rows.append(row)
    np.testing.assert_array_equal(np.array(rows), rec[:300])


def test_fom_brake_slot_runs() -> None:
    """("fom", None) is the efficient FOM; "fom-reference" the 1 us all-RK4 one."""
    m = HybridModel(PrototypeParameters.nominal())
    rec = m.run(0.005)
    assert rec.shape == (6, len(SIGNALS))
    assert np.all(rec[:, COL["tau_fw"]] == 0.0)
    assert m.modes.tolist() == [MODE_FOM_EFFICIENT, MODE_FOM_EFFICIENT]
    ref = HybridModel(PrototypeParameters.nominal(), ("fom-reference", None),
                      ("fom-reference", None))
    assert ref.modes.tolist() == [MODE_FOM, MODE_FOM]
    np.testing.assert_array_equal(ref.run(0.005), rec)  # released brakes: identical zeros


def test_nan_is_a_fault_not_a_continue() -> None:
    m = _model()
    with pytest.raises(NumericalFault, match="exchange 0"):
        m.advance_host(math.nan, 0.0)
    assert m.counters[C_FAULT] == 1


def test_kernel_returns_false_on_nan() -> None:
    m = _model()
    ok = host_advance(0, m.n_sub, m.host_step, 170.0, math.inf, m.xe, m.pe, m.xb, m.pb, m.modes,
                      m.pbf, m.xbf, m.wbf, m.pbr, m.xbr, m.wbr, m._work, m._u,
                      np.zeros(len(SIGNALS)), m.counters, m._sc_t, m._sc_v)
    assert not ok
    assert m.counters[C_FAULT] == 1


def test_chunked_run_with_abort_hook() -> None:
    m = _model()
    seen: list[int] = []

    def hook(done: int, rec: np.ndarray) -> bool:
        seen.append(done)
        return done >= 200

    rec = m.run(0.5, chunk=0.1, on_chunk=hook)
    assert seen == [100, 200]
    assert rec.shape == (200, len(SIGNALS))
    assert m.k == 200


def test_api_errors() -> None:
    proto = PrototypeParameters.nominal()
    with pytest.raises(ValueError, match='"brakes_front": unknown brake kind'):
        HybridModel(proto, ("pce", None), ROM_R)
    with pytest.raises(ValueError, match='"brakes_rear": invalid packed ROM'):
        HybridModel(proto, ROM_F, ("rom", np.zeros(3)))
    with pytest.raises(ValueError, match='"exchange_period": expected a positive multiple'):
        HybridModel(proto, ROM_F, ROM_R, exchange_period=1.05e-3)
    m = _model()
    with pytest.raises(ValueError, match='"duration": expected a multiple'):
        m.run(0.0105)
    with pytest.raises(ValueError, match='"record": expected float64 shape'):
        m.run(0.01, record=np.zeros((3, 13)))
    with pytest.raises(ValueError, match='"k": expected the next exchange 0, got 5'):
        m.advance_host(170.0, 0.0, 5)


def test_worst_lhs_prototype_stays_in_the_design_box() -> None:
    """The fastest of the 30 LHS prototypes (index 8: light, low J and mu), accelerating phase."""
    m = _model(sample_prototypes(30, seed=0)[8])
    rec = m.run(17.5)
    assert rec[:, COL["w_rw"]].max() <= 0.98 * W_RW_MAX
    assert rec[:, COL["w_fw"]].max() <= 0.98 * W_FW_MAX


@pytest.mark.slow
def test_all_lhs_prototypes_stay_in_the_design_box() -> None:
    for i, proto in enumerate(sample_prototypes(30, seed=0)):
        rec = _model(proto).run(20.0)
        assert rec[:, COL["w_rw"]].max() <= 0.98 * W_RW_MAX, i
        assert rec[:, COL["w_fw"]].max() <= 0.98 * W_FW_MAX, i


def test_kernels_run_without_jit() -> None:
    """NUMBA_DISABLE_JIT=1: every kernel runs as plain Python (one exchange of each path)."""
    code = textwrap.dedent("""
        import math
        import numpy as np
        from models.parameters import PrototypeParameters
        from models.hybrid import HybridModel
        from models.rom.evaluator import pack_pce
        rom = pack_pce([[0.0, 50.0], [0.0, 52.0]], [[0, 0], [1, 0]], [17.0, 17.0 / math.sqrt(3)])
        m = HybridModel(PrototypeParameters.nominal(), ("rom", rom), ("rom", rom))
        rec = m.run(0.002)
        assert rec.shape == (3, 13) and np.all(np.isfinite(rec))
        w_en, tau_vd = m.ecvt.outputs()
        row = m.advance_host(w_en, tau_vd)
        m.ecvt.advance(row[7], row[4], row[11], 1e-3)
        print("ok")
    """)
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=300, check=False)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().endswith("ok")
