"""Output paths: refused before anything starts, and nothing created then."""

from __future__ import annotations

import psutil
import pytest

from hil import cli
from hil.commands import host as host_cli
from tests.faults.test_config_errors import _keep_sigterm, _run  # noqa: F401 (autouse fixture)


def _children() -> set[int]:
    return {p.pid for p in psutil.Process().children(recursive=True)}


@pytest.mark.parametrize("other", ["--rerun", "--log-frames"])
def test_host_refuses_one_path_for_two_outputs(other, tmp_path, capsys) -> None:
    path = tmp_path / "x.blf" if other == "--log-frames" else tmp_path / "x.rrd"
    before = _children()
    code, err = _run(host_cli.main, ["--spawn-vps", "--out", str(path), other, str(path)],
                     capsys)
    assert code == 2 and f"{other}: {path} is also the --out file" in err
    assert not path.exists()
    assert _children() <= before  # no emulator was spawned


def test_host_refuses_an_existing_directory_before_spawning(tmp_path, capsys) -> None:
    before = _children()
    code, err = _run(host_cli.main, ["--spawn-vps", "--out", str(tmp_path)], capsys)
    assert code == 2 and "--out" in err and "existing directory" in err
    assert _children() <= before  # no emulator was spawned


def test_existing_recording_is_kept_without_overwrite(tmp_path, capsys) -> None:
    out = tmp_path / "run.h5"
    out.write_bytes(b"an earlier run")
    code, err = _run(cli.main, ["simulate", "--duration", "0.01", "--out", str(out)], capsys)
    assert code == 2 and "--overwrite" in err
    assert out.read_bytes() == b"an earlier run"
    code, err = _run(cli.main, ["simulate", "--duration", "0.01", "--out", str(out),
                                "--overwrite", "--quiet"], capsys)
    assert code == 0, err
    assert out.read_bytes()[:8] == b"\x89HDF\r\n\x1a\n"


@pytest.mark.parametrize("argv", [
    ["simulate", "--prototype", "99"],
    ["simulate", "--exchange-period", "0.00015"],
    ["simulate", "--out-of-range-option"],
])
def test_refused_configuration_creates_nothing(argv, tmp_path, capsys) -> None:
    out = tmp_path / "new" / "dir" / "run.h5"
    code, _ = _run(cli.main, [*argv, "--out", str(out)], capsys)
    assert code == 2
    assert not (tmp_path / "new").exists()


def test_host_refused_configuration_creates_nothing(tmp_path, capsys) -> None:
    out = tmp_path / "new" / "run.h5"
    code, err = _run(host_cli.main, ["--brakes", "fom", "--max-feedback-loss", "0",
                                     "--out", str(out), "--log-frames",
                                     str(tmp_path / "f" / "frames.mf4")], capsys)
    assert code == 2 and "--max-feedback-loss" in err
    assert not (tmp_path / "new").exists() and not (tmp_path / "f").exists()


def test_unknown_recording_suffix(tmp_path, capsys) -> None:
    code, err = _run(cli.main, ["simulate", "--out", str(tmp_path / "run.csv")], capsys)
    assert code == 2 and "--out" in err and ".mf4" in err


def test_socketcan_without_af_can_says_so(capsys) -> None:
    import socket

    if hasattr(socket, "AF_CAN"):
        try:
            socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
            pytest.skip("this kernel has SocketCAN")
        except OSError:
            pass
    code, err = _run(host_cli.main, ["--bus", "socketcan:vcan0", "--duration", "1"], capsys)
    assert code == 2 and "--bus" in err
    assert "--bus auto" in err
