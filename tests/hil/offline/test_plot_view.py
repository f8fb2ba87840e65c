"""`hil plot` draws a PNG of any recording; `hil view --save` re-logs one into Rerun."""

from __future__ import annotations

import numpy as np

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
