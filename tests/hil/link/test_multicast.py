"""Tests of hil.link.multicast: the frame ID read from a datagram, filtering before unpacking."""

from __future__ import annotations

import can
import pytest
from can.interfaces.udp_multicast.utils import pack_message

from hil.link.bus import open_bus, private_spec
from hil.link.multicast import OwnFrameFilterBus, peek_arbitration_id


@pytest.mark.parametrize("arb_id", [0, 0x7F, 0x80, 0xFF, 0x100, 0x7FF, 0xFFFF, 0x1FFFFFFF])
def test_the_frame_id_is_read_without_unpacking(arb_id) -> None:
    msg = can.Message(arbitration_id=arb_id, data=b"\x01\x02",
                      is_extended_id=arb_id > 0x7FF, timestamp=1234.5)
    assert peek_arbitration_id(pack_message(msg)) == arb_id


def test_a_foreign_layout_is_left_to_the_unpacker() -> None:
    assert peek_arbitration_id(b"\x81\xa1x\x01") is None
    assert peek_arbitration_id(b"") is None


@pytest.mark.timeout(30)
def test_filtered_frames_never_reach_the_receiver_and_are_counted() -> None:
    spec = private_spec()
    if spec.interface != "udp_multicast":
        pytest.skip("private bus is not udp_multicast here")
    keep = [{"can_id": 0x101, "can_mask": 0x7FF}]
    with open_bus(spec, can_filters=keep) as rx, open_bus(spec) as noise:
        assert isinstance(rx, OwnFrameFilterBus)
        for arb_id in (0x300, 0x301, 0x101, 0x302):
            noise.send(can.Message(arbitration_id=arb_id, data=b"\x00" * 8,
                                   is_extended_id=False))
        got = rx.recv(2.0)
        assert got is not None and got.arbitration_id == 0x101
        assert rx.recv(0.3) is None
        assert rx.filtered == 3


def test_the_interfaces_are_python_can_plugins() -> None:
    assert {"hil-remote", "hil-udp-multicast"} <= set(can.VALID_INTERFACES)
