"""Output paths are checked before anything starts, and the checks create nothing."""

from __future__ import annotations

from pathlib import Path

import pytest

from hil.host.recording.outputs import output_path_problems, recorder_for
from hil.host.recording.rerun import DEFAULT_PANELS, ENTITY_OF, METADATA_ENTITY


def test_same_path_for_two_outputs_is_refused(tmp_path) -> None:
    out = tmp_path / "run.h5"
    problems = output_path_problems({"--out": out, "--rerun": tmp_path / "." / "run.h5"})
    assert problems == [("--rerun", f"{tmp_path / '.' / 'run.h5'} is also the --out file; give "
                                    f"each output its own path")]


def test_existing_directory_is_refused(tmp_path) -> None:
    [(option, message)] = output_path_problems({"--out": tmp_path}, overwrite=True)
    assert option == "--out" and "existing directory" in message


def test_existing_file_is_kept_unless_overwrite(tmp_path) -> None:
    out = tmp_path / "run.h5"
    out.write_bytes(b"precious")
    [(option, message)] = output_path_problems({"--out": out})
    assert option == "--out" and "--overwrite" in message
    assert output_path_problems({"--out": out}, overwrite=True) == []
    assert out.read_bytes() == b"precious"


def test_checks_create_nothing(tmp_path) -> None:
    out = tmp_path / "new" / "deeper" / "run.h5"
    assert output_path_problems({"--out": out}) == []
    assert not (tmp_path / "new").exists()


def test_parent_that_is_a_file(tmp_path) -> None:
    (tmp_path / "file").write_text("x")
    [(_, message)] = output_path_problems({"--out": tmp_path / "file" / "run.h5"})
    assert "is a file, not a directory" in message


def test_recorder_by_suffix() -> None:
    assert recorder_for(Path("a.H5")).__name__ == "Hdf5Recorder"
    assert recorder_for(Path("a.mf4")).__name__ == "Mf4Recorder"
    with pytest.raises(ValueError, match=r"\.h5, \.hdf5, \.mf4"):
        recorder_for(Path("a.csv"))


def test_rerun_panels_one_unit_each_and_every_entity_shown() -> None:
    shown = {path for paths in DEFAULT_PANELS.values() for path in paths}
    assert set(ENTITY_OF.values()) <= shown  # vehicle/x included
    for title in DEFAULT_PANELS:
        unit = title[title.index("[") + 1:title.index("]")]
        assert "," not in unit, title
    assert METADATA_ENTITY.startswith("run/")


def _output_set(tmp_path, paths, rows_final):
    import numpy as np

    from hil.host.recording.outputs import OutputSet
    from hil.host.signals import DELAY_UNITS, SIGNAL_UNITS

    n = 2500
    signals = np.zeros((n + 1, len(SIGNAL_UNITS)))
    signals[:, 0] = np.arange(n + 1) * 1e-3
    delays = np.zeros((n, len(DELAY_UNITS)))
    return OutputSet(paths, signals=signals, signal_names=list(SIGNAL_UNITS), delays=delays,
                     period_s=1e-3, metadata={"source": "test"}, recording_attrs={},
                     final_rows=lambda: rows_final[0]), signals


def test_output_set_without_outputs_drops_frames_and_closes_once(tmp_path) -> None:
    from hil.host.recording.outputs import OutputPaths

    outputs, _ = _output_set(tmp_path, OutputPaths(), [0])
    outputs.log_frame(object())  # no frame log: dropped
    assert outputs.problem() == "" and outputs.recorder is None and outputs.frame_log is None
    outputs.close(rows=0)
    outputs.close(rows=0)


def test_output_set_writes_the_final_rows_and_marks_the_recording(tmp_path) -> None:
    import can

    from hil.host.recording.hdf5 import read_recording
    from hil.host.recording.outputs import OutputPaths

    rows_final = [0]
    paths = OutputPaths(out=tmp_path / "run.h5", log_frames=tmp_path / "frames.blf")
    outputs, signals = _output_set(tmp_path, paths, rows_final)
    for i in range(3):
        outputs.log_frame(can.Message(arbitration_id=0x100 + i, data=b"\x00" * 8))
    rows_final[0] = 1200  # one block is final: the output thread writes it
    outputs.close(rows=2000, complete=False, reason="stopped early", attrs={"frames_sent": 3})
    data, attrs = read_recording(tmp_path / "run.h5")
    assert data["t"].shape == (2000,) and data["t"][-1] == signals[1999, 0]
    assert attrs["complete"] is False and attrs["incomplete_reason"] == "stopped early"
    assert attrs["frames_sent"] == 3
    assert len(list(can.BLFReader(str(tmp_path / "frames.blf")))) == 3
