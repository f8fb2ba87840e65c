"""`hil compare`: the project's NRMSE per signal, max error and its time, a difference plot; and
`--split`, which separates the real-time coupling error from the ROM error."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hil import cli
from hil.host.recording.hdf5 import Hdf5Recorder
from hil.host.signals import SIGNAL_UNITS
from hil.offline.compare import compare_signals, parse_window, split_errors
from hil.offline.simulate import simulate
from models.parameters import PrototypeParameters
from models.rom.metrics import nrmse_pct
from tests.hil.offline._linear_roms import save_linear_roms, slots_of


def _recording(path, t, **signals) -> None:
    names = ["t", *signals]
    with Hdf5Recorder(path, {n: SIGNAL_UNITS[n] for n in names}, {"source": "test"}) as rec:
        rec.append(np.column_stack([t, *signals.values()]))
        rec.close(complete=True)


def test_nrmse_is_the_projects_and_the_max_error_is_located() -> None:
    t = np.arange(101) * 0.01
    ref = np.sin(t)
    other = ref + np.where(np.isclose(t, 0.37), 0.2, 0.0)
    c = compare_signals({"t": t, "v": ref}, {"t": t, "v": other}, signals=["v"])
    s = c.signals[0]
    assert s.nrmse_pct == nrmse_pct(ref, other)
    assert s.max_error == pytest.approx(0.2) and s.t_max_error == pytest.approx(0.37)


def test_window_and_a_coarser_other_grid() -> None:
    t = np.arange(1001) * 1e-3
    coarse = t[::10]
    c = compare_signals({"t": t, "v": 2 * t}, {"t": coarse, "v": 2 * coarse}, signals=["v"],
                        window=parse_window("0.2:0.5"))
    assert c.window == (pytest.approx(0.2), pytest.approx(0.5)) and c.t.size == 301
    assert c.signals[0].nrmse_pct == pytest.approx(0.0, abs=1e-12)  # linear: interp exact


def test_cli_json_plot_and_refusals(tmp_path, capsys) -> None:
    t = np.arange(200) * 1e-3
    a, b = tmp_path / "a.h5", tmp_path / "b.h5"
    _recording(a, t, v=t, w_fw=np.cos(t))
    _recording(b, t, v=t + 1e-3, w_fw=np.cos(t))
    png = tmp_path / "diff.png"
    assert cli.main(["compare", str(a), str(b), "--json", "--plot", str(png)]) == 0
    doc = json.loads(capsys.readouterr().out)
    by_name = {s["name"]: s for s in doc["signals"]}
    assert by_name["v"]["nrmse_pct"] == pytest.approx(nrmse_pct(t, t + 1e-3))
    assert by_name["w_fw"]["max_error"] == 0.0
    assert png.read_bytes()[:4] == b"\x89PNG"
    assert cli.main(["compare", str(a), str(b), "--signals", "tau_fw"]) == 2
    assert "--signals: signal(s) ['tau_fw'] not in both runs" in capsys.readouterr().err
    assert cli.main(["compare", str(a)]) == 2
    assert cli.main(["compare", str(a), str(b), "--window", "5"]) == 2
    assert "--window: expected T0:T1" in capsys.readouterr().err


def test_split_of_an_offline_rom_run_has_no_coupling_error(tmp_path, monkeypatch,
                                                          capsys) -> None:
    """The offline run with the same brakes is the run itself: coupling error exactly 0, and
    the whole error against the FOM is the ROM's."""
    paths = save_linear_roms(tmp_path / "roms")
    import hil.offline.simulate as offline

    real = offline.brake_slots
    monkeypatch.setattr(offline, "brake_slots", lambda brakes, *a, **k: slots_of(paths)
                        if brakes == "pce" else real(brakes, *a, **k))
    run = tmp_path / "run.h5"
    simulate(PrototypeParameters.nominal(), "pce", duration=24.0, out=run, profile=False,
             attrs={"prototype_label": "nominal", "seed": 0})
    split = split_errors(run, roms_dir=tmp_path / "roms")
    coupling, rom, total = split.coupling.nrmse(), split.rom.nrmse(), split.total.nrmse()
    assert all(value == 0.0 for value in coupling.values() if np.isfinite(value))
    assert rom["tau_fw"] > 0.1 and rom["tau_fw"] == total["tau_fw"]
    assert cli.main(["compare", str(run), "--split", "--roms", str(tmp_path / "roms")]) == 0
    out = capsys.readouterr().out
    assert "coupling" in out and "tau_fw" in out
