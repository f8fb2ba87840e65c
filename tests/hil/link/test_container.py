"""Tests of hil.link.container: an exchange's frames in one CAN FD frame, unpacked back into the
contract's frames, each checked on its own."""

from __future__ import annotations

import pytest

from hil.link.container import (
    BENCH_CONTAINER_ID,
    HOST_CONTAINER_ID,
    ContainerReceiver,
    container_length,
    pack_container,
    unpack_container,
)
from hil.link.contract import Check, load_contract
from hil.link.errors import ContractError


def _exchange_frames() -> list[tuple[int, bytes]]:
    """A real command and host status, as the host packs them."""
    contract = load_contract()
    command = contract.command.sender_state().pack(7, 12.5, 300.0, 0.4)
    status = contract.host_status.sender_state().pack(2, 0, 1, 0, 0, 0)
    return [(contract.command.frame_id, command), (contract.host_status.frame_id, status)]


def test_a_container_unpacks_into_the_frames_it_was_packed_from_in_order() -> None:
    frames = [(0x100, bytes(range(8))), (0x710, bytes(range(8, 16))), (0x101, b"\xff" * 16)]
    data = pack_container(frames)
    assert len(data) == container_length([8, 8, 16]) == 48  # 44 bytes, padded to an FD length
    assert data[44:] == bytes(4)
    assert unpack_container(data) == frames


def test_the_headers_are_autosar_short_headers() -> None:
    data = pack_container([(0x100, bytes(8)), (0x710, bytes(8))])
    assert data[:4] == b"\x00\x01\x00\x08"  # 24-bit ID, 8-bit length, big-endian
    assert data[12:16] == b"\x00\x07\x10\x08"


def test_what_no_can_fd_frame_carries_is_refused_naming_the_sizes() -> None:
    with pytest.raises(ContractError,
                       match=r"72 bytes of frames and headers, more than a CAN FD frame carries "
                             r"\(64\)"):
        pack_container([(0x100, bytes(32)), (0x101, bytes(32))])
    with pytest.raises(ContractError, match=r"expected an ID in 1\.\.0xFFFFFF and 1\.\.255 bytes"):
        pack_container([(0x100, b"")])


def test_a_header_that_claims_more_than_the_frame_has_is_refused() -> None:
    data = bytearray(pack_container([(0x100, bytes(8)), (0x710, bytes(8))]))
    data[15] = 30  # the second frame claims 30 bytes, 8 are left
    with pytest.raises(ContractError, match="0x710 at byte 12 claims 30 bytes, 8 left"):
        unpack_container(bytes(data))


def _feeder(frames):
    queue = list(frames)
    return lambda timeout=0.0: queue.pop(0) if queue else None


def test_the_receiver_hands_over_contained_frames_one_by_one_with_the_container_time() -> None:
    inner = _exchange_frames()
    plain = (0x711, bytes(8), 1.0)
    receive = ContainerReceiver(_feeder([plain, (BENCH_CONTAINER_ID, pack_container(inner), 2.5),
                                         plain]))
    got = [receive(0.0) for _ in range(5)]
    assert got == [plain, (*inner[0], 2.5), (*inner[1], 2.5), plain, None]
    assert receive.containers == 1


def test_a_container_that_does_not_unpack_passes_as_it_came_and_is_refused_by_the_checks() -> None:
    bad = (HOST_CONTAINER_ID, b"\x00\x01\x00\x3f" + bytes(20), 1.0)  # claims 63 bytes
    receive = ContainerReceiver(_feeder([bad]))
    assert receive(0.0) == bad and receive.containers == 0
    check, _, _ = load_contract().bench_receiver().check(bad[0], bad[1])
    assert check == Check.UNKNOWN_ID


def test_each_contained_frame_is_checked_on_its_own() -> None:
    """A corrupted byte in the container fails the one frame it is in, not its neighbour."""
    data = bytearray(pack_container(_exchange_frames()))
    data[12 + 4 + 5] ^= 0x10  # inside the status frame
    rx = load_contract().bench_receiver()
    receive = ContainerReceiver(_feeder([(HOST_CONTAINER_ID, bytes(data), 0.0)]))
    checks = [rx.check(*receive(0.0)[:2])[0] for _ in range(2)]
    assert checks == [Check.OK, Check.BAD_CRC]
