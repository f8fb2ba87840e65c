"""`hil plot` draws a PNG of any recording; `hil view --save` re-logs one into Rerun."""

from __future__ import annotations

import numpy as np
import pytest

from hil import cli
from hil.host.recording.hdf5 import Hdf5Recorder
from hil.host.signals import DELAY_UNITS, SIGNAL_UNITS


def _recording(path, *, delays: bool = True, scale: float = 1.0) -> None:
    n = 200
    block = np.column_stack([np.arange(n) * 1e-3] + [scale * np.sin(np.arange(n) / (20 + j))
                                                     for j in range(len(SIGNAL_UNITS) - 1)])
    with Hdf5Recorder(path, SIGNAL_UNITS, {"source": "test", "brakes": "pce"}) as rec:
        if delays:
            rec.add_group("delays", {"t": "s", **DELAY_UNITS})
            rec.append_group("delays", {"t": block[:-1, 0], "rtt_us": np.full(n - 1, 200.0),
                                        "feedback_age": np.ones(n - 1),
                                        "compute_us": np.full(n - 1, 90.0),
                                        "lateness_us": np.full(n - 1, 5.0)})
        rec.append(block)
        rec.close(complete=True)


def test_plot_writes_a_png_beside_the_recording(tmp_path, capsys) -> None:
    run, ref = tmp_path / "run.h5", tmp_path / "ref.h5"
    _recording(run)
    _recording(ref, delays=False, scale=1.1)
    assert cli.main(["plot", str(run), "--against", str(ref)]) == 0
    png = tmp_path / "run.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert capsys.readouterr().out.strip() == str(png)
    assert cli.main(["plot", str(ref), "--out", str(tmp_path / "pics" / "ref.png")]) == 0
    assert (tmp_path / "pics" / "ref.png").stat().st_size > 10_000


def test_plot_of_a_missing_recording_is_a_config_error(tmp_path, capsys) -> None:
    assert cli.main(["plot", str(tmp_path / "none.h5")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_view_saves_an_rrd(tmp_path, capsys) -> None:
    run = tmp_path / "run.h5"
    _recording(run)
    assert cli.main(["view", str(run), "--save", str(tmp_path / "run.rrd")]) == 0
    assert (tmp_path / "run.rrd").stat().st_size > 1000
    assert "200 rows" in capsys.readouterr().out


def _foreign(path) -> None:
    import h5py

    with h5py.File(path, "w") as f:
        f["temperature"] = np.arange(10.0)


def _empty(path) -> None:
    import h5py

    h5py.File(path, "w").close()


def _uneven(path) -> None:
    import h5py

    _recording(path)
    with h5py.File(path, "a") as f:
        del f["v"]
        f["v"] = np.zeros(150)


def _not_hdf5(path) -> None:
    path.write_text("t,v\n0,1\n")


KINDS = {"foreign": (_foreign, "no dataset 't'"), "empty": (_empty, "no dataset 't'"),
         "not-hdf5": (_not_hdf5, "not a readable HDF5 file"),
         "uneven": (_uneven, "dataset 'v' in the root has 150 rows, 't' has 200")}


@pytest.mark.parametrize("kind", sorted(KINDS))
@pytest.mark.parametrize("command", ["plot", "plot --against", "view", "export"])
def test_a_file_that_is_not_a_recording_is_refused_in_one_line(command, kind, tmp_path,
                                                               capsys) -> None:
    make, reason = KINDS[kind]
    bad, good = tmp_path / "bad.h5", tmp_path / "good.h5"
    make(bad)
    _recording(good)
    out = {"plot": tmp_path / "bad.png", "plot --against": tmp_path / "good.png",
           "view": tmp_path / "bad.rrd", "export": tmp_path / "bad.mf4"}[command]
    argv = {"plot": ["plot", str(bad), "--out", str(out)],
            "plot --against": ["plot", str(good), "--against", str(bad), "--out", str(out)],
            "view": ["view", str(bad), "--save", str(out)],
            "export": ["export", str(bad), "--to", str(out)]}[command]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and reason in err and str(bad) in err, err
    assert ("--against" in err) == (command == "plot --against"), err
    assert not out.exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no partials


def test_plot_out_must_be_a_picture(tmp_path, capsys) -> None:
    run = tmp_path / "run.h5"
    _recording(run)
    assert cli.main(["plot", str(run), "--out", str(tmp_path / "x.h5")]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and ".png" in err and "Traceback" not in err
    assert not (tmp_path / "x.h5").exists()


def test_view_without_a_display_says_so_at_once(tmp_path, monkeypatch, capsys) -> None:
    import sys

    run = tmp_path / "run.h5"
    _recording(run)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    assert cli.main(["view", str(run)]) == 2
    err = capsys.readouterr().err.strip()
    assert "no display" in err and "--save" in err and "--connect" in err, err
    assert len(err.splitlines()) == 1, err


def test_failed_export_leaves_nothing_and_keeps_an_older_file(tmp_path, monkeypatch,
                                                              capsys) -> None:
    from hil.host.recording import mf4

    run, out = tmp_path / "run.h5", tmp_path / "run.mf4"
    _recording(run)
    out.write_bytes(b"an older export")

    def fail(self, *args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(mf4.Mf4Recorder, "close", fail)
    assert cli.main(["export", str(run), "--to", str(out), "--overwrite"]) == 2
    assert "No space left" in capsys.readouterr().err
    assert out.read_bytes() == b"an older export"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.h5", "run.mf4"]
