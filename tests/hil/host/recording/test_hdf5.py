"""The HDF5 recorder keeps everything it was given and says whether the run completed."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from hil.host.recording.hdf5 import Hdf5Recorder, RecorderError, read_recording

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


# -- self-describing layout ---------------------------------------------------------------------
def test_t_is_a_dimension_scale_attached_to_every_signal(tmp_path) -> None:
    path = tmp_path / "run.h5"
    with Hdf5Recorder(path, UNITS, {"seed": 3, "ok": True, "nested": {"a": [1, 2]}},
                      descriptions={"v": "vehicle speed"}) as rec:
        rec.add_group("delays", {"t": "s", "rtt_us": "us"}, {"rtt_us": "round trip"})
        rec.append(np.column_stack([np.arange(4) * 1e-3, np.ones(4)]))
        rec.append_group("delays", {"t": np.arange(3) * 1e-3, "rtt_us": np.full(3, 200.0)})
        rec.close(complete=True)
    with h5py.File(path) as f:
        assert f["t"].is_scale
        assert f["v"].dims[0][0] == f["t"]
        assert f["v"].attrs["description"] == "vehicle speed"
        # the delays have their own time vector, of their own length
        assert f["delays/t"].is_scale and f["delays/t"].shape == (3,)
        assert f["delays/rtt_us"].dims[0][0] == f["delays/t"]
        # native types: no enum, no JSON for flat values; nested values under a *_json name
        assert f.attrs["complete"].dtype == np.uint8 and f.attrs["complete"] == 1
        assert isinstance(f.attrs["seed"], np.integer)
        assert "nested_json" in f.attrs and "nested" not in f.attrs
    _, attrs = read_recording(path)
    assert attrs["ok"] is True and attrs["nested"] == {"a": [1, 2]}


# -- write errors: recordings that never lie -----------------------------------------------------
class _FailingWrites:
    """Make the n-th dataset write (and every later one) raise OSError(EIO)."""

    def __init__(self, monkeypatch, after: int) -> None:
        import hil.host.recording.hdf5 as mod

        self.calls = 0
        original = mod._put

        def put(ds, start, values):
            self.calls += 1
            if self.calls > after:
                raise OSError(5, "Input/output error")
            original(ds, start, values)

        monkeypatch.setattr(mod, "_put", put)


def test_write_error_keeps_exactly_the_rows_appended_before_it(tmp_path, monkeypatch) -> None:
    path = tmp_path / "run.h5"
    rec = Hdf5Recorder(path, UNITS, {"brakes": "pce"}, flush_every=1)
    block = np.column_stack([np.arange(6) * 1e-3, np.arange(6.0)])
    rec.append(block[:3])
    _FailingWrites(monkeypatch, after=1)  # the next block fails half-way (t written, v not)
    with pytest.raises(RecorderError, match="Input/output error"):
        rec.append(block[3:5])
    with pytest.raises(RecorderError, match="earlier write error"):  # and stays stopped
        rec.append(block[5:])
    rec.close(complete=True, reason="")  # a run that believes it completed
    monkeypatch.undo()
    data, attrs = read_recording(path)
    np.testing.assert_array_equal(data["v"], block[:5, 1])  # both blocks handed over, no more
    np.testing.assert_array_equal(data["t"], block[:5, 0])
    assert attrs["complete"] is False
    assert "recording failed after 5 rows" in attrs["incomplete_reason"]
    assert attrs["brakes"] == "pce"


def test_rewrite_failure_leaves_no_file(tmp_path, monkeypatch) -> None:
    import hil.host.recording.hdf5 as mod

    path = tmp_path / "run.h5"
    rec = Hdf5Recorder(path, UNITS, {})
    _FailingWrites(monkeypatch, after=0)
    with pytest.raises(RecorderError):
        rec.append(np.ones((2, 2)))

    def broken(*args, **kwargs):
        raise OSError(5, "Input/output error")

    monkeypatch.setattr(mod, "_create_table", broken)
    with pytest.raises(RecorderError, match="no file left"):
        rec.close(complete=False, reason="bench lost")
    assert not path.exists()


@pytest.mark.parametrize("interrupted_call", [1, 2])  # before the first column, between two
def test_a_ctrl_c_inside_an_append_leaves_every_counted_row_whole(tmp_path,
                                                                  interrupted_call) -> None:
    path = tmp_path / "run.h5"
    calls = {"n": 0}

    def gate() -> None:  # the recorder calls it before each column's write
        calls["n"] += 1
        if calls["n"] == 2 + interrupted_call:  # the second append, at that column
            raise KeyboardInterrupt

    block = np.column_stack([np.arange(10) * 1e-3 + 1e-3, np.linspace(1, 2, 10)])
    rec = Hdf5Recorder(path, UNITS, {}, gate=gate)
    rec.append(block[:4])
    with pytest.raises(KeyboardInterrupt):
        rec.append(block[4:])
    assert rec.rows == 10
    rec.close(complete=False, reason="KeyboardInterrupt: SIGINT")
    data, attrs = read_recording(path)
    np.testing.assert_array_equal(data["t"], block[:, 0])  # no zeros where t was not written
    np.testing.assert_array_equal(data["v"], block[:, 1])
    assert attrs["complete"] is False and "SIGINT" in attrs["incomplete_reason"]
