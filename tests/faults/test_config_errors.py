"""Configuration errors end before any run starts: exit code 2 and one message naming the field
and what is allowed (`hil-host`, `hil simulate`, `vps-emulator`, called in-process)."""

from __future__ import annotations

import signal
import socket

import numpy as np
import pytest

from hil import cli
from hil.commands import host as host_cli
from vps_emulator import __main__ as vps_main


@pytest.fixture
def closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(autouse=True)
def _keep_sigterm():
    handler = signal.getsignal(signal.SIGTERM)
    yield
    signal.signal(signal.SIGTERM, handler)


def _run(main, argv, capsys) -> tuple[int, str]:
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse: exit 2 with "argument --x: ..."
        code = exc.code
    err = capsys.readouterr().err.strip()
    return code, err


def _unwritable() -> str:
    return "/proc/hil-no-such-dir/out.h5"


@pytest.mark.timeout(60)
@pytest.mark.parametrize(("argv", "field", "allowed"), [
    (["--bus", "nosuch:thing"], "--bus", "INTERFACE one of"),
    (["--bus", "remote:ws://127.0.0.1:{port}/"], "--bus", "cannot open bus"),
    (["--bus", "virtual:x", "--spawn-vps"], "--spawn-vps", "links one process only"),
    (["--duration", "50"], "--duration", "expected a value in (0, 45]"),
    (["--rate", "3333"], "--exchange-rate", "whole multiple"),
    (["--exchange-rate", "3333"], "--exchange-rate", "whole multiple"),
    (["--prototype", "99"], "--prototype", "expected an index in [0, 29]"),
    (["--out", _unwritable()], "--out", "not writable"),
    (["--log-frames", "frames.txt"], "--log-frames", "expected a .blf"),
    (["--inject", "drop=2,crash@x"], "--inject", "expected a probability in [0, 1]"),
    (["--inject-vps", "drop=0.1"], "--inject-vps", "only for a spawned bench"),
    (["--max-feedback-loss", "0"], "--max-feedback-loss", "expected [1, 1000]"),
    (["--watchdog-periods", "300"], "--watchdog-periods", "expected [1, 255]"),
    (["--cpu", "99"], "--cpu", "expected auto|none or one of the CPUs"),
    (["--brakes", "pce", "--roms", "/proc/hil-roms"], "--roms", "not writable"),
    (["--brakes", "pce", "--roms", "/etc/hostname"], "--roms", "expected a directory"),
])
def test_hil_host_config_errors(argv, field, allowed, closed_port, capsys) -> None:
    argv = [a.format(port=closed_port) for a in argv]
    code, err = _run(host_cli.main, [*argv, "--quiet"], capsys)
    assert code == 2, err
    assert len(err.splitlines()) == 1 or err.startswith("usage:"), err
    assert field in err and allowed in err, err


@pytest.mark.parametrize(("argv", "field", "allowed"), [
    (["--exchange-period", "0.00015"], "--exchange-period", "whole multiple of the 0.1 ms"),
    (["--duration", "0"], "--duration", "expected a value in (0, 45]"),
    (["--prototype", "x"], "--prototype", 'expected "nominal" or an index'),
    (["--out", _unwritable()], "--out", "not writable"),
    (["--brakes", "rom"], "--brakes", "expected one of ['fom', 'fom-reference'"),
])
def test_hil_simulate_config_errors(argv, field, allowed, capsys) -> None:
    code, err = _run(cli.main, ["simulate", *argv, "--quiet"], capsys)
    assert code == 2, err
    assert field in err and allowed in err, err


def test_hil_rom_corrupt_file(tmp_path, capsys) -> None:
    bad = tmp_path / "front-pce.rom.npz"
    bad.write_bytes(b"not a rom")
    code, err = _run(cli.main, ["rom", "sobol", str(bad)], capsys)
    assert code == 2 and "FILE" in err, err


@pytest.mark.parametrize(("argv", "field", "allowed"), [
    (["--bus", "nosuch:thing"], "--bus", "INTERFACE one of"),
    (["--bus", "remote:ws://127.0.0.1:{port}/"], "--bus", "remote:ws://127.0.0.1"),
    (["--inject", "drop=0.1,drop=0.2"], "--inject", "given more than once"),
    (["--inject", "stall_ms=0@1s"], "--inject", "D in (0, 60000] ms"),
    (["--lockstep-timeout", "0"], "--lockstep-timeout", "expected (0, 60] s"),
    (["--ramp-periods", "0"], "--ramp-periods", "expected [1, 1000]"),
    (["--mode", "sometimes"], "--mode", "invalid choice"),
    (["--cpus", "0,99"], "--cpus", "comma-separated list of the CPUs this process may use"),
    (["--cpus", "zero"], "--cpus", "comma-separated list of the CPUs this process may use"),
])
def test_vps_emulator_config_errors(argv, field, allowed, closed_port, capsys) -> None:
    argv = [a.format(port=closed_port) for a in argv]
    code, err = _run(vps_main.main, argv, capsys)
    assert code == 2, err
    assert field in err and allowed in err, err
    assert np.isfinite(code)
