"""Brake FMUs in the host kernel and the eCVT FMU behind the bench."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hil.link.errors import ConfigError
from hil.substructures.brake_fmu import FmuBrake, brake_variables, opened_slots, parse_fmu_brakes
from hil.substructures.ecvt_fmu import FmuEcvt, FmuEcvtFactory, read_map
from hil.substructures.fmu import read_fmu_info
from tests.hil.substructures.conftest import needs_c_compiler

pytestmark = pytest.mark.pythonfmu_inprocess


@pytest.fixture(scope="module")
def rom_brake_fmus(tmp_path_factory):
    """Front and rear PCE brake artifacts and their exported C FMUs."""
    needs_c_compiler()
    from hil.offline.rom_fmu import export_rom_fmu
    from models.brake import FRONT_DESIGN_BOUNDS, REAR_DESIGN_BOUNDS
    from models.rom.pce import PolynomialChaos
    from models.rom.store import save_rom

    root = tmp_path_factory.mktemp("brakes")
    rng = np.random.default_rng(0)
    packed, fmus = [], []
    for side, bounds, gain in (("front", FRONT_DESIGN_BOUNDS, 0.68),
                               ("rear", REAR_DESIGN_BOUNDS, 0.48)):
        b = np.asarray(bounds)
        X = b[:, 0] + rng.random((40, 2)) * (b[:, 1] - b[:, 0])
        y = np.where(X[:, 0] <= 1.5, 0.0, gain * (X[:, 0] - 1.5) * np.tanh(X[:, 1] / 2.0))
        pce = PolynomialChaos(bounds=b, output_floor=0.0, input_cutoff=1.5, degree=3).fit(X, y)
        path = save_rom(root / f"{side}-pce.rom.npz", pce, brake=side, design_hash="t",
                        metrics={})
        fmus.append(export_rom_fmu(path, root / f"{side}_rom.fmu")["path"])
        packed.append(pce.to_packed())
    return packed, fmus


def test_rom_fmus_in_the_kernel_equal_the_native_rom_slots(rom_brake_fmus):
    from hil.offline.simulate import simulate
    from models.parameters import PrototypeParameters

    packed, fmus = rom_brake_fmus
    proto = PrototypeParameters.nominal()
    native = simulate(proto, "pce", duration=1.0, slots=(("rom", packed[0]), ("rom", packed[1])),
                      profile=False)
    via_fmu = simulate(proto, f"fmu:{fmus[0]},{fmus[1]}", duration=1.0, profile=True)
    for name, values in native.signals.items():
        assert np.array_equal(values, via_fmu.signals[name]), name
    assert via_fmu.complete and via_fmu.substructure_us["brakes"] > 0.0


def test_the_fom_fmu_in_the_kernel_equals_the_native_fom(brake_front_fmu, tmp_path):
    from hil.offline.model_fmus import export_model
    from hil.offline.simulate import simulate
    from models.parameters import PrototypeParameters

    rear = export_model("brake-rear", tmp_path / "brake_rear.fmu")
    proto = PrototypeParameters.nominal()
    native = simulate(proto, "fom", duration=0.2, profile=False)
    via_fmu = simulate(proto, f"fmu:{brake_front_fmu},{rear}", duration=0.2, profile=False)
    for name, values in native.signals.items():
        assert np.array_equal(values, via_fmu.signals[name]), name


def test_brake_fmu_specs_are_checked(tmp_path, lag_fmu, brake_front_fmu):
    with pytest.raises(ConfigError, match=r"--brakes: expected fmu:FRONT\.fmu,REAR\.fmu"):
        parse_fmu_brakes("fmu:only.fmu")
    with pytest.raises(ConfigError, match="not found"):
        parse_fmu_brakes(f"fmu:{tmp_path / 'a.fmu'},{tmp_path / 'b.fmu'}")
    assert brake_variables(read_fmu_info(brake_front_fmu), "front") == (["F_br", "w_fw"],
                                                                         "tau_fw")
    assert brake_variables(read_fmu_info(lag_fmu), "rear") == (["u", "v"], "y")  # by position
    slots = (("fom", None), ("fmu", str(brake_front_fmu)))
    with opened_slots(slots) as live:
        assert live[0] == ("fom", None) and isinstance(live[1][1], FmuBrake)
        assert live[1][1].packed.shape == (7,)
    assert live[1][1].sub._closed


def test_ecvt_fmu_behind_the_bench_matches_the_built_in_ecvt(ecvt_fmu, tmp_path):
    from models.ecvt import Ecvt, EcvtParameters

    factory = FmuEcvtFactory(ecvt_fmu)
    try:
        fmu = factory(0.0115)
        native = Ecvt(EcvtParameters(), crank_inertia=0.0115)
        assert fmu.outputs() == native.outputs()
        for k in range(500):
            u = (6.0 + 0.01 * k, 0.2 * k, 0.7)
            assert fmu.advance(*u, 1e-3) == native.advance(*u, 1e-3)
        fmu.reset()
        native.reset()
        assert fmu.advance(5.0, 1.0, 0.3, 1e-3) == native.advance(5.0, 1.0, 0.3, 1e-3)
    finally:
        factory.close()


def test_ecvt_map_file_renames_and_is_checked(ecvt_fmu, tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"torque": "tau_en"}))
    with pytest.raises(ConfigError, match=r"--map: unknown contract names \['torque'\]"):
        read_map(bad)
    wrong = tmp_path / "wrong.json"
    wrong.write_text(json.dumps({"w_en": "EngineSpeed"}))
    with pytest.raises(ConfigError, match=r"--fmu: .*no variables \['EngineSpeed'\]"):
        FmuEcvt(ecvt_fmu, 0.0115, read_map(wrong))
    same = tmp_path / "same.json"
    same.write_text(json.dumps({"w_en": "w_en", "tau_vd": "tau_vd"}))
    ok = FmuEcvt(ecvt_fmu, 0.0115, read_map(same))
    ok.close()


def test_vps_emulator_refuses_a_bad_fmu(tmp_path, capsys):
    from vps_emulator.__main__ import main

    code = main(["--fmu", str(tmp_path / "none.fmu"), "--bus", "virtual:x", "--json"])
    assert code == 2
    assert "expected an existing .fmu file" in capsys.readouterr().err
