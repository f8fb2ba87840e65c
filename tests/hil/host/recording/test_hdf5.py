"""The HDF5 recorder keeps everything it was given and says whether the run completed."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from hil.host.recording.hdf5 import Hdf5Recorder, read_recording

UNITS = {"t": "s", "v": "m/s"}


def test_complete_run_round_trip(tmp_path) -> None:
    path = tmp_path / "run.h5"
    block = np.column_stack([np.arange(10) * 1e-3, np.linspace(0, 1, 10)])
    with Hdf5Recorder(path, UNITS, {"brakes": "fom", "prototype": {"M": 300.0}}) as rec:
        rec.append(block[:4])
        rec.append(block[4:])
        rec.close(complete=True)
    data, attrs = read_recording(path)
    np.testing.assert_array_equal(data["v"], block[:, 1])
    assert attrs["complete"] is True
    assert attrs["brakes"] == "fom"
    assert attrs["prototype"] == {"M": 300.0}
    with h5py.File(path) as f:
        assert f["t"].attrs["units"] == "s"


def test_error_keeps_rows_and_marks_incomplete(tmp_path) -> None:
    path = tmp_path / "run.h5"
    with pytest.raises(RuntimeError), Hdf5Recorder(path, UNITS, {}) as rec:
        rec.append(np.ones((3, 2)))
        raise RuntimeError("bench lost")
    data, attrs = read_recording(path)
    assert data["t"].shape == (3,)
    assert attrs["complete"] is False
    assert "bench lost" in attrs["incomplete_reason"]


def test_file_is_readable_while_open(tmp_path) -> None:
    path = tmp_path / "run.h5"
    rec = Hdf5Recorder(path, UNITS, {}, flush_every=1)
    rec.append(np.ones((5, 2)))
    with h5py.File(path, "r", locking=False) as f:
        assert f["v"].shape == (5,)
        assert bool(f.attrs["complete"]) is False
    rec.close(complete=True)


def test_bad_block_shape(tmp_path) -> None:
    with Hdf5Recorder(tmp_path / "r.h5", UNITS, {}) as rec, pytest.raises(
            ValueError, match=r"shape \(n, 2\), got \(3, 3\)"):
        rec.append(np.ones((3, 3)))
