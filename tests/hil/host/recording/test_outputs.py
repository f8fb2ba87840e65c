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
