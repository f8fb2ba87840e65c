"""Output paths: refused before anything starts, and nothing created then; no output ever
replaces an input, under any name."""

from __future__ import annotations

import os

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


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """A short real recording (50 exchanges of `hil simulate`)."""
    path = tmp_path_factory.mktemp("rec") / "in.h5"
    assert cli.main(["simulate", "--duration", "0.05", "--quiet", "--out", str(path)]) == 0
    return path


def _alias(tmp_path, target, name: str, kind: str):
    alias = tmp_path / name
    if kind == "symlink":
        alias.symlink_to(target)
    else:
        os.link(target, alias)
    return alias


@pytest.mark.parametrize("kind", ["symlink", "hardlink"])
@pytest.mark.parametrize("command", ["plot", "plot --against", "view --save", "export --to"])
def test_no_output_replaces_an_input(command, kind, recording, tmp_path, capsys) -> None:
    before = recording.read_bytes()
    if command == "plot":
        out = _alias(tmp_path, recording, "alias.png", kind)
        argv = ["plot", str(recording), "--out", str(out)]
    elif command == "plot --against":
        ref = tmp_path / "ref.h5"
        ref.write_bytes(before)
        out = _alias(tmp_path, ref, "alias.png", kind)
        argv = ["plot", str(recording), "--against", str(ref), "--out", str(out)]
    elif command == "view --save":
        out = _alias(tmp_path, recording, "alias.rrd", kind)
        argv = ["view", str(recording), "--save", str(out)]
    else:
        out = _alias(tmp_path, recording, "alias.mf4", kind)
        argv = ["export", str(recording), "--to", str(out)]
    target = ref if command == "plot --against" else recording
    code, err = _run(cli.main, [*argv, "--overwrite"], capsys)
    assert code == 2, err
    assert "an output never replaces an input" in err and str(target) in err, err
    assert target.read_bytes() == before
    assert out.samefile(target) and out.is_symlink() == (kind == "symlink")


@pytest.mark.parametrize(("command", "option", "suffix"), [
    ("simulate", "--out", ".h5"), ("host", "--out", ".h5"), ("host", "--rerun", ".rrd"),
    ("host", "--log-frames", ".blf")])
def test_run_outputs_never_replace_the_scenario(command, option, suffix, tmp_path,
                                                capsys) -> None:
    csv = tmp_path / "manoeuvre.csv"
    csv.write_text("t,thr,F_br\n0,0,0\n0.05,0.2,0\n")
    before = csv.read_bytes()
    alias = tmp_path / f"run{suffix}"
    alias.symlink_to(csv)
    argv = ["--scenario", str(csv), option, str(alias), "--overwrite", "--quiet"]
    if command == "host":
        code, err = _run(host_cli.main, ["--bus", "virtual:inputs", *argv], capsys)
    else:
        code, err = _run(cli.main, ["simulate", *argv], capsys)
    assert code == 2 and option in err and "the --scenario input" in err, err
    assert csv.read_bytes() == before


def test_simulate_out_never_replaces_a_rom_artifact(tmp_path, capsys) -> None:
    from hil.commands._common import rom_artifacts

    roms = tmp_path / "roms"
    roms.mkdir()
    artifact = rom_artifacts("pce", roms)["front"]
    artifact.write_bytes(b"an artifact")
    code, err = _run(cli.main, ["simulate", "--brakes", "pce", "--roms", str(roms), "--out",
                                str(roms / "sub" / ".." / artifact.name), "--overwrite",
                                "--quiet"], capsys)
    assert code == 2 and "--roms front artifact input" in err, err
    assert artifact.read_bytes() == b"an artifact"


@pytest.mark.parametrize("command", ["simulate", "host"])
def test_a_name_too_long_is_refused_in_one_line(command, tmp_path, capsys) -> None:
    out = tmp_path / ("r" * 300 + ".h5")
    argv = ["--duration", "0.05", "--out", str(out), "--quiet"]
    main = host_cli.main if command == "host" else cli.main
    code, err = _run(main, argv if command == "host" else ["simulate", *argv], capsys)
    assert code == 2, err
    assert "--out" in err and "at most 255" in err and "Traceback" not in err, err
    assert len(err.splitlines()) == 1, err
