"""MF4 recordings and the HDF5 -> MF4 export, read back with asammdf itself."""

from __future__ import annotations

import numpy as np
import pytest
from asammdf import MDF

from hil.host.recording.hdf5 import Hdf5Recorder, read_group, read_recording
from hil.host.recording.metadata import run_metadata
from hil.host.recording.mf4 import Mf4Recorder, read_mf4_metadata
from hil.host.signals import DELAY_UNITS, SIGNAL_DESCRIPTIONS, SIGNAL_UNITS
from hil.offline.export import export_mf4

META = run_metadata(source="test", scenario="paper", brakes="pce", seed=7, prototype="3",
                    duration_s=0.01, exchange_period_s=1e-3, bus="virtual:x")


def _write(recorder_cls, path, rows: int = 11, complete: bool = True):
    rng = np.random.default_rng(1)
    signals = rng.normal(size=(rows, len(SIGNAL_UNITS)))
    signals[:, 0] = np.arange(rows) * 1e-3
    delays = {"t": signals[:-1, 0], **{n: rng.normal(size=rows - 1) for n in DELAY_UNITS}}
    rec = recorder_cls(path, SIGNAL_UNITS, META, descriptions=SIGNAL_DESCRIPTIONS)
    rec.add_group("delays", {"t": "s", **DELAY_UNITS})
    rec.append(signals[:5])
    rec.append(signals[5:])
    rec.append_group("delays", delays)
    rec.close(complete=complete, reason="" if complete else "bench lost")
    return signals, delays


def test_mf4_recording_has_units_comments_delays_and_metadata(tmp_path) -> None:
    path = tmp_path / "run.mf4"
    signals, delays = _write(Mf4Recorder, path, complete=False)
    with MDF(path) as mdf:
        for j, name in enumerate(SIGNAL_UNITS):
            if name == "t":
                continue
            sig = mdf.get(name)
            np.testing.assert_array_equal(sig.samples, signals[:, j])
            np.testing.assert_array_equal(sig.timestamps, signals[:, 0])
            assert sig.unit == SIGNAL_UNITS[name]
            assert sig.comment == SIGNAL_DESCRIPTIONS[name]
        rtt = mdf.get("rtt_us")  # on its own master, one row shorter
        np.testing.assert_array_equal(rtt.samples, delays["rtt_us"])
        np.testing.assert_array_equal(rtt.timestamps, delays["t"])
    meta = read_mf4_metadata(path)
    assert meta["complete"] == "False" and meta["incomplete_reason"] == "bench lost"
    assert meta["seed"] == "7" and meta["prototype_label"] == "3"
    assert meta["software_version"] and meta["started_utc"].endswith("+00:00")


def test_export_round_trip_gives_the_hdf5_samples(tmp_path) -> None:
    h5 = tmp_path / "run.h5"
    _write(Hdf5Recorder, h5)
    summary = export_mf4(h5, tmp_path / "run.mf4")
    assert summary["rows"] == 11 and summary["complete"] is True
    data, attrs = read_recording(h5)
    delays = read_group(h5, "delays")
    with MDF(tmp_path / "run.mf4") as mdf:
        for name in SIGNAL_UNITS:
            if name != "t":
                np.testing.assert_array_equal(mdf.get(name).samples, data[name])
                np.testing.assert_array_equal(mdf.get(name).timestamps, data["t"])
                assert mdf.get(name).unit == SIGNAL_UNITS[name]
        for name in DELAY_UNITS:
            np.testing.assert_array_equal(mdf.get(name).samples, delays[name])
    meta = read_mf4_metadata(tmp_path / "run.mf4")
    assert meta["complete"] == "True" and meta["brakes"] == attrs["brakes"]


def test_mf4_needs_a_time_column(tmp_path) -> None:
    with pytest.raises(ValueError, match="'t' column"):
        Mf4Recorder(tmp_path / "x.mf4", {"v": "m/s"}, {})


def test_stand_in_claims_incomplete_until_closed(tmp_path) -> None:
    path = tmp_path / "run.mf4"
    rec = Mf4Recorder(path, {"t": "s", "v": "m/s"}, META)
    assert read_mf4_metadata(path)["complete"] == "False"  # a crash now leaves this
    rec.append(np.ones((2, 2)))
    rec.close(complete=True)
    assert read_mf4_metadata(path)["complete"] == "True"


def test_cli_export_refuses_the_recording_itself_and_keeps_existing(tmp_path, capsys) -> None:
    from hil import cli

    h5 = tmp_path / "run.h5"
    _write(Hdf5Recorder, h5)
    assert cli.main(["export", str(h5), "--to", str(tmp_path / "run.mf4")]) == 0
    assert cli.main(["export", str(h5), "--to", str(tmp_path / "run.mf4")]) == 2  # exists
    assert "--overwrite" in capsys.readouterr().err
    assert cli.main(["export", str(h5), "--to", str(tmp_path / "run.mf4"), "--overwrite"]) == 0
