"""Tests of hil.link.busload: worst-case frame lengths and the contract's bus load."""

from __future__ import annotations

import pytest

from hil.link.busload import budget, classic_bits, fd_bits
from hil.link.contract import load_contract


def test_classic_frame_lengths_match_the_published_worst_case() -> None:
    # Davis et al. (2007): 8 data bytes, 11-bit ID: 135 bits with worst-case stuffing
    assert classic_bits(8) == 135
    assert [classic_bits(n) for n in range(9)] == [47 + 8 * n + (34 + 8 * n - 1) // 4
                                                    for n in range(9)]
    with pytest.raises(ValueError, match=r"0\.\.8 bytes"):
        classic_bits(9)


def test_fd_lengths_pad_to_the_next_fd_length_and_switch_crc_above_16() -> None:
    assert fd_bits(9) == fd_bits(12)
    nominal16, data16 = fd_bits(16)
    nominal20, data20 = fd_bits(20)
    assert nominal16 == nominal20  # arbitration and trailer do not depend on the data
    assert data20 - data16 == 32 + 8 + 4 + 1  # 4 bytes, their stuff bits, CRC21, one fixed bit
    with pytest.raises(ValueError, match=r"0\.\.64 bytes"):
        fd_bits(65)


def test_the_contract_at_5_khz_needs_fd() -> None:
    contract = load_contract()
    classic = budget(contract, 5000.0)
    fd = budget(contract, 5000.0, data_bitrate=5e6)
    assert classic.load == pytest.approx(2 * 5000 * 135e-6 + 2 * 500 * 135e-6)
    assert classic.load > 1.0 > fd.load
    assert "cannot carry" in classic.verdict() and "cannot" not in fd.verdict()
    assert {f.name for f in classic.frames} == {"HostCommand", "BenchFeedback", "HostStatus",
                                                "BenchStatus"}  # event frames left out


def test_a_rate_of_zero_is_refused() -> None:
    with pytest.raises(ValueError, match="expected > 0"):
        budget(load_contract(), 0.0)


def test_hil_contract_states_that_classic_can_cannot_carry_5_khz_and_fd_can(capsys) -> None:
    from hil.cli import main

    assert main(["contract", "--rate", "5000"]) == 0
    out = capsys.readouterr().out
    assert "bus load 148 % of 1 Mbit/s classic CAN at 5000 Hz: it cannot carry" in out
    assert "bus load 60 % of CAN FD 1/5 Mbit/s at 5000 Hz)" in out
    assert "HostCommand    0x100      8     5000    135.0" in out


def test_hil_contract_json_in_authenticated_mode(capsys) -> None:
    import json

    from hil.cli import main

    assert main(["contract", "--rate", "1000", "--auth", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["chosen"]["kind"] == "CAN FD 1/5 Mbit/s" and doc["other"] is None
    # the frames, and the containers of two with their headers
    assert {f["n_bytes"] for f in doc["chosen"]["frames"]} == {20, 48}


def test_hil_contract_refuses_a_bad_rate(capsys) -> None:
    from hil.cli import main

    with pytest.raises(SystemExit) as info:
        main(["contract", "--rate", "-5"])
    assert info.value.code == 2 and "--rate: expected a value in (0, 20000]" in \
        capsys.readouterr().err


def test_on_can_fd_the_status_frames_ride_in_containers_with_the_exchange_frames() -> None:
    contract = load_contract()
    apart = budget(contract, 5000.0, data_bitrate=5e6)
    together = budget(contract, 5000.0, data_bitrate=5e6, containers=True)
    rows = {f.name: f for f in together.frames}
    assert set(rows) == {"HostCommand", "BenchFeedback", "HostCommand+HostStatus",
                         "BenchFeedback+BenchStatus"}
    assert rows["HostCommand"].per_s + rows["HostCommand+HostStatus"].per_s == 5000.0
    assert rows["HostCommand+HostStatus"].n_bytes == 24  # 2 x (4-byte header + 8)
    assert rows["BenchFeedback+BenchStatus"].frame_id == 0x103
    # one frame's overhead fewer on every tenth exchange of each node
    assert together.load < apart.load
    assert round(apart.load * 100) == 62 and round(together.load * 100) == 60


def test_classic_can_has_no_containers() -> None:
    plain = budget(load_contract(), 1000.0)
    asked = budget(load_contract(), 1000.0, containers=True)
    assert plain == asked


def test_hil_contract_prints_the_containers_on_fd_and_not_with_separate(capsys) -> None:
    from hil.cli import main

    assert main(["contract", "--rate", "5000", "--fd"]) == 0
    out = capsys.readouterr().out
    assert "HostCommand+HostStatus" in out and "bus load 60 % of CAN FD" in out
    assert main(["contract", "--rate", "5000", "--fd", "--separate"]) == 0
    out = capsys.readouterr().out
    assert "+" not in out.split("bus load")[0] and "bus load 62 % of CAN FD" in out
