"""Tests of hil.link.datagram: a frame's udp_multicast datagram from its template, read back
from it, and which buses lend their direct sender and receiver."""

from __future__ import annotations

import dataclasses
import threading
import time

import can
import numpy as np
import pytest
from can.interfaces.udp_multicast.utils import pack_message, unpack_message

from hil.link.bus import open_bus, private_spec
from hil.link.datagram import (
    DatagramTemplate,
    DatagramTemplates,
    direct_receiver,
    direct_sender,
    frame_receiver,
)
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
        assert template.data_of(datagram) == data


def test_a_template_reads_back_only_datagrams_of_its_layout() -> None:
    template = DatagramTemplate(0x123, 8)
    datagram = template.pack(bytes(range(8)), 2.5)
    others = [
        DatagramTemplate(0x124, 8).pack(bytes(range(8)), 2.5),  # another ID
        DatagramTemplate(0x123, 8, is_fd=True).pack(bytes(range(8)), 2.5),  # FD
        DatagramTemplate(0x123, 8, is_extended_id=True).pack(bytes(range(8)), 2.5),
        pack_message(can.Message(arbitration_id=0x123, data=bytes(range(8)),
                                 is_extended_id=False, channel="x")),  # a channel named
        pack_message(can.Message(arbitration_id=0x123, data=bytes(range(8)), is_fd=True,
                                 bitrate_switch=True, is_extended_id=False)),
        datagram[:-1], datagram + b"\x00"]
    assert template.data_of(datagram) == bytes(range(8))
    assert [template.data_of(other) for other in others] == [None] * len(others)


def test_the_templates_learn_a_received_layout_from_python_cans_unpacking() -> None:
    templates = DatagramTemplates(capacity=2)
    msgs = [can.Message(arbitration_id=i, data=bytes([i]) * 8, is_extended_id=False)
            for i in (0x10, 0x11, 0x12)]
    datagrams = [pack_message(m) for m in msgs]
    assert templates.parse(datagrams[0]) is None  # nothing learnt yet
    templates.learn(unpack_message(datagrams[0]), datagrams[0])
    template, data = templates.parse(datagrams[0])
    assert (template.arbitration_id, data) == (0x10, bytes([0x10]) * 8)
    assert templates.parse(datagrams[1]) is None  # another ID: another layout
    remote = can.Message(arbitration_id=0x13, is_remote_frame=True, dlc=8,
                         is_extended_id=False)
    templates.learn(remote, pack_message(remote))  # not a data frame: never a template
    assert templates.parse(pack_message(remote)) is None
    for m, d in zip(msgs[1:], datagrams[1:], strict=True):  # the third starts the memory over
        templates.learn(m, d)
    assert templates.parse(datagrams[0]) is None and templates.parse(datagrams[2]) is not None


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
        assert direct_receiver(faulted) is None and direct_receiver(virtual) is None
        assert direct_receiver(rx) is not None
        data = bytes(range(8))
        tx.send(can.Message(arbitration_id=0x321, data=data, is_extended_id=False,
                            timestamp=12.5))
        send_frame(0x321, data, 12.5)
        send_frame(0x322, bytes(range(20)), 0.0, is_fd=True)
        got = [rx.recv(2.0) for _ in range(3)]
    assert [(m.arbitration_id, bytes(m.data), m.is_fd) for m in got] == [
        (0x321, data, False), (0x321, data, False), (0x322, bytes(range(20)), True)]


@pytest.mark.timeout(30)
def test_the_direct_receiver_hands_over_what_recv_hands_over() -> None:
    spec = private_spec()
    if spec.interface != "udp_multicast":
        pytest.skip("private bus is not udp_multicast here")
    frames = [(0x321, bytes(range(8)), False), (0x322, bytes(range(20)), True),
              (0x321, bytes(range(8, 16)), False), (0x7FF, b"", False),
              (0x322, bytes(range(20, 40)), True)]
    with open_bus(spec) as tx, open_bus(spec) as by_message, open_bus(spec) as by_frame:
        recv_frame = direct_receiver(by_frame)
        for arb_id, data, is_fd in frames:
            tx.send(can.Message(arbitration_id=arb_id, data=data, is_fd=is_fd,
                                is_extended_id=False))
        tx.send(can.Message(arbitration_id=0x330, is_remote_frame=True, dlc=4,
                            is_extended_id=False))  # python-can's unpacking, every time
        messages = [by_message.recv(2.0) for _ in range(len(frames) + 1)]
        got = []
        while len(got) < len(messages):
            frame = recv_frame()
            if frame is not None:
                got.append(frame)
        assert recv_frame() is None  # nothing more queued: a look without waiting
        # own copies never come back, by either path
        by_frame.send(can.Message(arbitration_id=0x100, data=bytes(8), is_extended_id=False))
        by_frame.send_frame(0x100, bytes(8), 0.0)
        tx.send(can.Message(arbitration_id=0x101, data=bytes(8), is_extended_id=False))
        assert by_frame.recv(2.0).arbitration_id == 0x101
        assert recv_frame() is None
        # a wait: an own copy does not end it, a peer's frame does
        later = threading.Timer(0.05, tx.send_frame, (0x102, bytes(8), 0.0))
        later.start()
        by_frame.send_frame(0x100, bytes(8), 0.0)
        waited = recv_frame(5.0)
        later.join()
        assert waited is not None and waited[0] == 0x102
        by_frame.send_frame(0x100, bytes(8), 0.0)
        assert recv_frame(0.05) is None
    assert [(f[0], f[1]) for f in got] == [(m.arbitration_id, bytes(m.data)) for m in messages]
    for (_, _, stamp), m in zip(got, messages, strict=True):  # kernel receive times, both
        assert abs(stamp - m.timestamp) < 1.0


@pytest.mark.timeout(30)
def test_the_direct_receiver_keeps_the_filters_and_a_classic_bus_refuses_fd() -> None:
    spec = private_spec()
    if spec.interface != "udp_multicast":
        pytest.skip("private bus is not udp_multicast here")
    with open_bus(spec) as tx, open_bus(spec) as rx:
        rx.set_filters([{"can_id": 0x200, "can_mask": 0x7F0}])
        recv_frame = direct_receiver(rx)
        for arb_id in (0x100, 0x205, 0x100, 0x20A):
            tx.send_frame(arb_id, bytes(8), 0.0)
        deadline = time.monotonic() + 2.0
        got = []
        while len(got) < 2 and time.monotonic() < deadline:
            frame = recv_frame()
            if frame is not None:
                got.append(frame[0])
        assert got == [0x205, 0x20A]
    classic = dataclasses.replace(spec, options={**spec.options, "fd": False})
    with open_bus(spec) as tx, open_bus(classic) as rx:
        recv_frame = direct_receiver(rx)
        tx.send_frame(0x300, bytes(12), 0.0, is_fd=True)
        tx.send_frame(0x301, bytes(8), 0.0)
        assert rx.recv(2.0).arbitration_id == 0x301  # python-can's path drops the FD one too
        tx.send_frame(0x300, bytes(12), 0.0, is_fd=True)
        tx.send_frame(0x301, bytes(8), 0.0)
        deadline = time.monotonic() + 2.0
        frame = None
        while frame is None and time.monotonic() < deadline:
            frame = recv_frame()
        assert frame is not None and frame[0] == 0x301


@pytest.mark.timeout(30)
def test_a_frame_log_gets_every_message_and_the_same_frames() -> None:
    spec = private_spec()
    if spec.interface != "udp_multicast":
        pytest.skip("private bus is not udp_multicast here")
    with open_bus(spec) as tx, open_bus(spec) as rx, open_bus("virtual:frames") as virtual, \
            open_bus("virtual:frames") as peer:
        assert frame_receiver(rx) == direct_receiver(rx)  # nothing to log: the direct one
        logged: list[can.Message] = []
        receive = frame_receiver(rx, logged.append)
        tx.send_frame(0x123, bytes(range(8)), 0.0)
        frame = receive(2.0)
        assert frame is not None and frame[:2] == (0x123, bytes(range(8)))
        assert [(m.arbitration_id, bytes(m.data)) for m in logged] == [frame[:2]]
        assert receive(0.0) is None and len(logged) == 1
        peer.send(can.Message(arbitration_id=0x7, data=b"ab", is_extended_id=False))
        assert frame_receiver(virtual)(2.0)[:2] == (0x7, b"ab")  # a bus without one: recv
