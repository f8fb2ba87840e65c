"""EcvtNode: the free-mode watchdog counts time from the bench's reply; safe stop ramps the
torque to zero. Time is a fake clock here (the deterministic twins of tests/faults)."""

from __future__ import annotations

import can
import pytest

from hil.link.bus import open_bus
from hil.link.contract import Request, State, load_contract
from hil.link.contract.repetition import REQUEST_REPEATS
from vps_emulator.node import EcvtNode


class FakeClock:
    """Stands in for ``time.perf_counter_ns`` in the watchdog module."""

    def __init__(self) -> None:
        self.ns = 1_000_000_000

    def perf_counter_ns(self) -> int:
        return self.ns

    def advance_ms(self, ms: float) -> None:
        self.ns += round(ms * 1e6)


@pytest.fixture
def clock(monkeypatch):
    fake = FakeClock()
    monkeypatch.setattr("vps_emulator.watchdog.time", fake)
    return fake


@pytest.fixture
def wired(clock):
    c = load_contract()
    with open_bus("virtual:node-test") as node_bus, open_bus("virtual:node-test") as peer:
        node = EcvtNode(node_bus, mode="free", ramp_periods=2)
        yield c, node, peer


def _drain(peer, c):
    out = []
    while (msg := peer.recv(0.0)) is not None:
        codec = c.by_id[msg.arbitration_id]
        out.append((codec.name, codec.decode(bytes(msg.data))[2]))
    return out


def _started(c, node, watchdog_periods, session=0):
    """CONFIGURE (1 kHz) and START; returns a function that sends command ``seq``."""
    ctl, cmd = c.control.sender_state(session), c.command.sender_state(session)
    for request in (Request.CONFIGURE, Request.START):
        for _ in range(REQUEST_REPEATS):
            node.on_message(can.Message(arbitration_id=c.control.frame_id, is_extended_id=False,
                                        data=ctl.pack(int(request), 0.003, 1000,
                                                      watchdog_periods, c.version)))
    node.ecvt.advance = lambda *a: (150.0, 40.0)  # a loaded driveline: 40 N m out
    node.ecvt.outputs = lambda: (150.0, 40.0)

    def command(seq):
        node.on_message(can.Message(arbitration_id=c.command.frame_id, is_extended_id=False,
                                    data=cmd.pack(seq, 10.0, 50.0, 0.2)))
    return command


@pytest.mark.parametrize("watchdog_periods", [1, 3, 5])
def test_watchdog_counts_time_and_ramps(wired, clock, watchdog_periods) -> None:
    c, node, peer = wired
    command = _started(c, node, watchdog_periods)
    command(0)
    node.free_tick()  # fresh command: a normal step, its reply starts the silence
    _drain(peer, c)
    for missed in range(1, watchdog_periods):
        clock.advance_ms(1.0)
        node.free_tick()  # held command: still stepping
        assert node.state == State.RUNNING, missed
    clock.advance_ms(1.0)
    node.free_tick()  # watchdog_periods periods of time after the reply
    assert node.state == State.SAFE_STOP
    assert node.counters.safe_stop_periods == watchdog_periods
    node.free_tick()
    frames = _drain(peer, c)
    fb = [v[2] for name, v in frames if name == "BenchFeedback"]
    # held-command steps at 40 N m, then 40 -> 20 -> 0 N m over ramp_periods = 2
    assert fb == [40.0] * (watchdog_periods - 1) + [20.0, 0.0]
    status = [v for name, v in frames if name == "BenchStatus"]
    assert status[0][0] == State.SAFE_STOP and status[-1][0] == State.SAFE_STOP
    assert node.counters.ramp_done_periods == 2 and node.output_torque_scale == 0.0


def test_a_bench_stall_and_its_catch_up_ticks_do_not_trip_it(wired, clock) -> None:
    """The bench itself stalls 40 ms (10 x its 3 ms watchdog) while the host keeps sending; it
    wakes, drains the queued commands, then runs its catch-up ticks microseconds apart: none of
    that is silence of the host. A host that really stops is then caught 3 ms after the reply."""
    c, node, _ = wired
    command = _started(c, node, 3)
    command(0)
    node.free_tick()
    clock.advance_ms(40.0)  # the bench process was not scheduled
    for seq in range(1, 41):  # what the host sent meanwhile, drained before the tick
        command(seq)
    for _ in range(40):  # catch-up ticks, 1 us apart, no new command among them
        node.free_tick()
        clock.advance_ms(0.001)
    assert node.state == State.RUNNING
    # the bench ticks on time again; the host sends nothing
    _assert_safe_stop_after(node, clock, running_ms=(1.0, 1.0, 0.9), stop_ms=0.2)


def _assert_safe_stop_after(node, clock, running_ms, stop_ms, periods=3) -> None:
    """The host silent: the bench still RUNNING after each of ``running_ms``, in safe stop
    (``periods`` periods of silence) after ``stop_ms`` more."""
    for ms in running_ms:
        clock.advance_ms(ms)
        node.free_tick()
        assert node.state == State.RUNNING
    clock.advance_ms(stop_ms)
    node.free_tick()
    assert node.state == State.SAFE_STOP and node.counters.safe_stop_periods == periods


def test_a_machine_wide_stall_does_not_trip_it(wired, clock) -> None:
    """Host and bench both stop for 56 ms (a VM stall: nothing is queued when the bench wakes):
    not the host's silence. A host that then really stops is caught 3 ms after the bench's next
    reply, as without the stall (the demo's false stop of 2026-12-16, exchange 17565)."""
    c, node, _ = wired
    command = _started(c, node, 3)
    command(0)
    node.free_tick()
    clock.advance_ms(1.0)
    node.free_tick()
    clock.advance_ms(56.0)  # nobody ran: no command queued
    node.free_tick()
    assert node.state == State.RUNNING
    command(1)  # the host resumes
    clock.advance_ms(1.0)
    node.free_tick()
    _assert_safe_stop_after(node, clock, running_ms=(1.0, 1.0), stop_ms=1.0)


def test_start_grace_is_generous_and_time_based(wired, clock) -> None:
    """No command yet after START: the bench waits START_GRACE_S (30 s), not 2 s."""
    from vps_emulator.watchdog import START_GRACE_S

    c, node, _ = wired
    _started(c, node, 3)
    clock.advance_ms(START_GRACE_S * 1e3 - 1.0)
    assert not node.check_watchdog() and node.state == State.RUNNING
    clock.advance_ms(2.0)
    assert node.check_watchdog() and node.state == State.SAFE_STOP


def test_an_offer_refused_while_running_is_answered_in_the_offering_session(wired) -> None:
    from hil.link.contract import Check, Reason
    from hil.link.session import offer_stamp

    c, node, peer = wired
    offer = c.session_offer.sender_state()

    def offer_session(session):
        node.on_message(can.Message(arbitration_id=c.session_offer.frame_id,
                                    is_extended_id=False, data=offer.pack(session, offer_stamp())))

    offer_session(0x1111)
    _started(c, node, 3, 0x1111)
    assert node.state == State.RUNNING
    while peer.recv(0.0) is not None:
        pass
    offer_session(0x2222)  # a second host's offer
    assert node.state == State.RUNNING and node.link.session == 0x1111
    msg = peer.recv(0.5)
    assert msg.arbitration_id == c.bench_status.frame_id
    check, _, values = c.bench_status.decode(bytes(msg.data), c.bench_status.crc_start(0x2222))
    assert check == Check.OK
    assert (State(values[0]), Reason(values[1])) == (State.RUNNING, Reason.SESSION_INVALID)
    assert node.counters.offers_refused == 1


def _control(c, ctl, request, version=None):
    return can.Message(arbitration_id=c.control.frame_id, is_extended_id=False,
                       data=ctl.pack(int(request), 0.003, 1000, 3,
                                     c.version if version is None else version))


def test_a_lone_control_frame_changes_nothing(wired) -> None:
    """One CONFIGURE of another contract version, then one STOP and one RESET, each passing every
    check but alone: what a random frame that passes the 8-bit CRC is. Before, the first faulted
    the bench (contract_mismatch) and a STOP ended a --exit-on-stop bench; now a request is
    acted on when two of its repeated frames agree (hil.link.contract.repetition)."""
    c, node, _ = wired
    ctl = c.control.sender_state()
    node.on_message(_control(c, ctl, Request.CONFIGURE, version=c.version + 1))
    node.on_message(_control(c, ctl, Request.STOP))
    node.on_message(_control(c, ctl, Request.RESET))
    assert node.state == State.INIT and not node.stop_requested
    assert node.counters.checks == {"ok": 3}


def test_a_repeated_request_is_acted_on_with_one_frame_lost(wired) -> None:
    c, node, _ = wired
    ctl = c.control.sender_state()
    first = _control(c, ctl, Request.CONFIGURE)
    _lost = _control(c, ctl, Request.CONFIGURE)
    node.on_message(first)
    assert node.state == State.INIT
    node.on_message(_control(c, ctl, Request.CONFIGURE))  # two apart: the same repetition
    assert node.state == State.READY


def test_random_frames_on_the_control_id_never_change_the_bench(wired) -> None:
    """20 000 random HostControl payloads (about 78 pass the CRC of no session, a dozen pass every
    check): the bench stays in INIT; then, configured by its host, stays READY under 20 000
    more, stopped by none. Before, the first accepted CONFIGURE faulted it (another version)."""
    import numpy as np

    c, node, _ = wired
    rng = np.random.default_rng(11)

    def noise() -> None:
        for _ in range(20_000):
            node.on_message(can.Message(arbitration_id=c.control.frame_id, is_extended_id=False,
                                        data=rng.integers(0, 256, 8, np.uint8).tobytes()))
    def accepted() -> int:
        return sum(node.counters.checks.get(name, 0) for name in ("ok", "skipped_counter"))
    noise()
    assert node.state == State.INIT and accepted() >= 5
    ctl = c.control.sender_state()
    for _ in range(REQUEST_REPEATS):
        node.on_message(_control(c, ctl, Request.CONFIGURE))
    assert node.state == State.READY
    before = accepted()
    noise()
    assert node.state == State.READY and not node.stop_requested and accepted() - before >= 5


def test_a_stray_command_before_the_host_s_first_is_not_applied(wired) -> None:
    """A command that passes E2E and the range check while a started bench waits for its host
    (seq 142, alive 8: a random frame that passed the CRC). Applied, it ended the start grace
    and the watchdog stopped the bench 3 ms later, before the host's first command; a run
    starts on one of the host's first commands (seq k, alive k)."""
    c, node, _ = wired
    command = _started(c, node, 3)
    stray = c.command.encode(142, 10.0, 50.0, 0.2, alive=8)
    node.on_message(can.Message(arbitration_id=c.command.frame_id, is_extended_id=False,
                                data=stray))
    assert node.counters.applied == 0 and node.awaiting_first_command
    command(0)
    assert node.counters.applied == 1
