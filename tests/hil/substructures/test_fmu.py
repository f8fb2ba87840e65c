"""FMUs driven through FMPy: identity, stepping, errors."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from hil.substructures import open_substructure
from hil.substructures.base import SubstructureError
from hil.substructures.fmu import FmuSubstructure, read_fmu_info

pytestmark = pytest.mark.pythonfmu_inprocess


def test_info_identifies_the_fmu(brake_front_fmu):
    info = read_fmu_info(brake_front_fmu)
    assert info.fmi_version == "2.0"
    assert info.sha256 == hashlib.sha256(brake_front_fmu.read_bytes()).hexdigest()
    assert info.names("input") == ["F_br", "w_fw"]
    assert info.names("output") == ["tau_fw"]
    assert len(info.guid) >= 32
    with pytest.raises(ValueError, match=r"no variable 'tau_rw'.*tau_fw"):
        info.variable("tau_rw")


def test_brake_fmu_steps_like_the_native_kernel(brake_front_fmu):
    from models.brake import FRONT_BRAKE, Brake

    native = Brake(FRONT_BRAKE)
    forces = np.concatenate([np.zeros(30), np.linspace(0.0, 40.0, 120), np.full(50, 40.0)])
    with FmuSubstructure(brake_front_fmu, ["F_br", "w_fw"], ["tau_fw"],
                         start_values={"efficient": 0}) as fmu:
        got = [fmu.step(k * 1e-4, 1e-4, [f, 30.0])[0] for k, f in enumerate(forces)]
        fmu.reset()
        again = fmu.step(0.0, 1e-4, [forces[0], 30.0])[0]
    want = [native.advance(f, 30.0, 1e-4) for f in forces]
    assert got == want  # the same kernel, the same steps: bit for bit
    assert max(want) > 20.0 and again == want[0]


def test_efficient_scheme_is_the_default_and_takes_any_speed(brake_front_fmu):
    with open_substructure("fmu", str(brake_front_fmu), ["F_br", "w_fw"], ["tau_fw"]) as fmu:
        y = [fmu.step(k * 1e-3, 1e-3, [30.0, 180.0])[0] for k in range(200)]
    assert np.isfinite(y).all() and y[-1] > 10.0


def test_unknown_or_misused_variables_are_named(brake_front_fmu):
    with pytest.raises(SubstructureError, match="no variable 'speed'") as err:
        FmuSubstructure(brake_front_fmu, ["F_br", "speed"], ["tau_fw"])
    assert err.value.source == str(brake_front_fmu)
    with pytest.raises(SubstructureError, match="tau_fw: expected a real input"):
        FmuSubstructure(brake_front_fmu, ["tau_fw"], ["tau_fw"])
    with pytest.raises(SubstructureError, match="start value 'mass'"):
        FmuSubstructure(brake_front_fmu, ["F_br"], ["tau_fw"], start_values={"mass": 1.0})


def test_step_checks_shape_and_finiteness(lag_fmu):
    with FmuSubstructure(lag_fmu, ["u", "v"], ["y"]) as fmu:
        with pytest.raises(ValueError, match="number of inputs 2"):
            fmu.step(0.0, 1e-3, [1.0])
        with pytest.raises(ValueError, match="finite inputs"):
            fmu.step(0.0, 1e-3, [np.nan, 0.0])
    with pytest.raises(SubstructureError, match="after close"):
        fmu.step(0.0, 1e-3, [1.0, 0.0])


def test_missing_file_and_unknown_kind(tmp_path):
    with pytest.raises(SubstructureError, match=r"expected an existing \.fmu file"):
        read_fmu_info(tmp_path / "none.fmu")
    (tmp_path / "bad.fmu").write_bytes(b"not a zip")
    with pytest.raises(SubstructureError, match="expected a readable FMU"):
        read_fmu_info(tmp_path / "bad.fmu")
    with pytest.raises(ValueError, match="unknown substructure kind 'ssp'"):
        open_substructure("ssp", "x", ["a"], ["b"])


def test_ecvt_fmu_matches_the_bench_model(ecvt_fmu):
    from models.ecvt import Ecvt, EcvtParameters

    native = Ecvt(EcvtParameters(), crank_inertia=0.0115)
    with FmuSubstructure(ecvt_fmu, ["tau_en", "w_vd", "thr"], ["w_en", "tau_vd"],
                         start_values={"crank_inertia": 0.0115}) as fmu:
        for k in range(300):
            u = [8.0, 0.1 * k, 0.6]
            got = fmu.step(k * 1e-3, 1e-3, u)
            want = native.advance(*u, 1e-3)
            assert tuple(got) == want
