"""Tests of hil.link.datagram: a frame's udp_multicast datagram from its template, and which
buses lend their direct sender."""

from __future__ import annotations

import can
import numpy as np
import pytest
from can.interfaces.udp_multicast.utils import pack_message, unpack_message

from hil.link.bus import open_bus, private_spec
from hil.link.datagram import DatagramTemplate, direct_sender
from hil.link.faults import FaultInjectingBus, FaultInjector


@pytest.mark.parametrize(("arb_id", "length", "is_fd", "extended"), [
    (0x000, 8, False, False), (0x07F, 8, False, False), (0x100, 8, False, False),
    (0x7FF, 0, False, False), (0x123, 20, True, False), (0x710, 64, True, False),
    (0x1FFFFFFF, 8, False, True)])
def test_a_template_packs_the_bytes_python_can_packs(arb_id, length, is_fd, extended) -> None:
    template = DatagramTemplate(arb_id, length, is_fd=is_fd, is_extended_id=extended)
    rng = np.random.default_rng(7)
    for timestamp in (0.0, 1.5, 1.7e9 + rng.random(), 3.25e-7, float(rng.random())):
        data = rng.integers(0, 256, length, dtype=np.uint8).tobytes()
        msg = can.Message(arbitration_id=arb_id, data=data, is_extended_id=extended,
                          is_fd=is_fd, timestamp=timestamp)
        datagram = template.pack(data, timestamp)
        assert datagram == pack_message(msg)
        back = unpack_message(datagram, check=True)
        assert back.equals(msg, timestamp_delta=None) and back.timestamp == timestamp


def test_data_of_another_length_is_refused_with_the_frame_named() -> None:
    template = DatagramTemplate(0x101, 8)
    with pytest.raises(ValueError, match=r"frame 0x101: expected 8 data bytes, got 7"):
        template.pack(bytes(7), 0.0)


@pytest.mark.timeout(30)
def test_the_direct_sender_sends_what_send_sends_and_no_wrapper_lends_it() -> None:
    spec = private_spec()
    if spec.interface != "udp_multicast":
        pytest.skip("private bus is not udp_multicast here")
    with open_bus(spec) as tx, open_bus(spec) as rx, open_bus("virtual:datagram") as virtual:
        send_frame = direct_sender(tx)
        assert send_frame is not None
        # the fault injector must see every frame: it never hands out the bus's own sender
        faulted = FaultInjectingBus(tx, FaultInjector(), lambda: 0.0)
        assert direct_sender(faulted) is None
        assert direct_sender(virtual) is None
        data = bytes(range(8))
        tx.send(can.Message(arbitration_id=0x321, data=data, is_extended_id=False,
                            timestamp=12.5))
        send_frame(0x321, data, 12.5)
        send_frame(0x322, bytes(range(20)), 0.0, is_fd=True)
        got = [rx.recv(2.0) for _ in range(3)]
    assert [(m.arbitration_id, bytes(m.data), m.is_fd) for m in got] == [
        (0x321, data, False), (0x321, data, False), (0x322, bytes(range(20)), True)]
