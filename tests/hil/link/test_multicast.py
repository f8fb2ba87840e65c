"""Tests of hil.link.multicast: the frame ID read from a datagram, filtering before unpacking."""

from __future__ import annotations

import can
import pytest
from can.interfaces.udp_multicast.utils import pack_message

from hil.link.bus import open_bus, private_spec
from hil.link.multicast import MAX_FILTER_VERDICTS, OwnFrameFilterBus, peek_arbitration_id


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


@pytest.mark.timeout(30)
def test_the_filter_verdicts_follow_new_filters_and_stay_bounded() -> None:
    spec = private_spec()
    if spec.interface != "udp_multicast":
        pytest.skip("private bus is not udp_multicast here")
    with open_bus(spec, can_filters=[{"can_id": 0x101, "can_mask": 0x7FF}]) as rx:
        assert isinstance(rx, OwnFrameFilterBus)
        assert rx._filtered_here(0x101) and not rx._filtered_here(0x102)
        for arb_id in range(0x200, 0x200 + 5 * MAX_FILTER_VERDICTS):  # noise of random IDs
            rx._filtered_here(arb_id)
        assert len(rx._verdicts) <= MAX_FILTER_VERDICTS
        rx.set_filters([{"can_id": 0x102, "can_mask": 0x7FF}])
        assert rx._filtered_here(0x102) and not rx._filtered_here(0x101)


def test_the_interfaces_are_python_can_plugins() -> None:
    assert {"hil-remote", "hil-udp-multicast"} <= set(can.VALID_INTERFACES)


def _private_multicast():
    spec = private_spec()
    if spec.interface != "udp_multicast":
        pytest.skip("private bus is not udp_multicast here")
    return spec


def _exchange(a: OwnFrameFilterBus, b: OwnFrameFilterBus, *,
              direct: bool = False) -> tuple[list, list]:
    """Each bus sends one frame (``direct``: by ``send_frame``); what each receives."""
    for bus, arb_id, fill in ((a, 0x101, b"\x0a"), (b, 0x202, b"\x0b")):
        if direct:
            bus.send_frame(arb_id, fill * 8, 0.0)
        else:
            bus.send(can.Message(arbitration_id=arb_id, data=fill * 8, is_extended_id=False))
    seen: tuple[list, list] = ([], [])
    for bus, got in zip((a, b), seen, strict=True):
        msg = bus.recv(2.0)
        while msg is not None:
            got.append(msg.arbitration_id)
            msg = bus.recv(0.2)
    return seen


@pytest.mark.timeout(30)
@pytest.mark.parametrize("direct", [False, True])
def test_the_kernel_drops_a_nodes_own_frames(direct) -> None:
    spec = _private_multicast()
    with open_bus(spec) as a, open_bus(spec) as b:
        assert a.kernel_own_filter and b.kernel_own_filter
        seen_by_a, seen_by_b = _exchange(a, b, direct=direct)
        assert seen_by_a == [0x202] and seen_by_b == [0x101]
        # the copies never reached user space: nothing was recognised there
        assert a.own_dropped == 0 and b.own_dropped == 0


@pytest.mark.timeout(30)
@pytest.mark.parametrize("direct", [False, True])
def test_without_socket_filters_the_copies_are_dropped_in_user_space(monkeypatch,
                                                                     direct) -> None:
    from hil.link import multicast

    def no_filters(sock, port):
        raise OSError("socket filters not supported")

    monkeypatch.setattr(multicast, "refuse_source_port", no_filters)
    spec = _private_multicast()
    with open_bus(spec) as a, open_bus(spec) as b:
        assert not a.kernel_own_filter
        seen_by_a, seen_by_b = _exchange(a, b, direct=direct)
        assert seen_by_a == [0x202] and seen_by_b == [0x101]
        assert a.own_dropped == 1 and b.own_dropped == 1


@pytest.mark.timeout(30)
def test_a_node_with_the_kernel_filter_meets_one_without_it(monkeypatch) -> None:
    """The filter changes the sending port, nothing else: a python-can ``udp_multicast`` peer
    (one socket, its own copies looped back) and a filtered node see each other's frames."""
    from hil.link import multicast

    spec = _private_multicast()
    with open_bus(spec) as filtered:
        monkeypatch.setattr(multicast, "refuse_source_port",
                            lambda sock, port: (_ for _ in ()).throw(OSError("none")))
        with open_bus(spec) as plain:
            assert filtered.kernel_own_filter and not plain.kernel_own_filter
            seen_by_filtered, seen_by_plain = _exchange(filtered, plain)
    assert seen_by_filtered == [0x202] and seen_by_plain == [0x101]


@pytest.mark.timeout(30)
def test_a_look_without_waiting_reads_a_queued_frame_with_its_kernel_time() -> None:
    import time

    spec = _private_multicast()
    with open_bus(spec) as a, open_bus(spec) as b:
        assert b.recv(0.0) is None  # nothing queued: no frame, no wait
        sent = time.time()
        a.send(can.Message(arbitration_id=0x101, data=b"\x0a" * 8, is_extended_id=False))
        deadline = time.monotonic() + 2.0
        got = b.recv(0.0)
        while got is None and time.monotonic() < deadline:
            got = b.recv(0.0)
        assert got is not None and got.arbitration_id == 0x101
        assert sent - 0.01 <= got.timestamp <= time.time()  # the kernel's receive time
        assert b.recv(0.0) is None
