"""The free-mode serving loop's sync window (vps_emulator.serve, vps_emulator.phase): a tick whose
command is not in yet waits for it, up to the window past its due time, and no longer."""

from __future__ import annotations

import time

import can
import pytest

from hil.link.bus import open_bus
from hil.link.contract import Request, State, load_contract
from hil.link.contract.repetition import REQUEST_REPEATS
from vps_emulator.node import EcvtNode
from vps_emulator.phase import PhaseLock, sync_window_ns
from vps_emulator.serve import _Serving

PERIOD = 200_000  # 5 kHz [ns]


@pytest.fixture
def serving():
    c = load_contract()
    with open_bus("virtual:serve-test") as node_bus:
        node = EcvtNode(node_bus, mode="free")
        ctl = c.control.sender_state()
        for request in (Request.CONFIGURE, Request.START):
            for _ in range(REQUEST_REPEATS):
                node.on_message(can.Message(arbitration_id=c.control.frame_id,
                                            is_extended_id=False,
                                            data=ctl.pack(int(request), 0.003, 5000, 100,
                                                          c.version)))
        cmd = c.command.sender_state()
        frames = [(c.command.frame_id, cmd.pack(seq, 10.0, 50.0, 0.2), time.time())
                  for seq in range(4)]
        serve = _Serving(node, "realtime")
        serve.take(frames[0])  # the run's first command: the stream is on
        assert node.state == State.RUNNING and not node.awaiting_first_command
        serve.phase = PhaseLock(PERIOD)
        serve.applied_at_tick = node.counters.applied
        yield serve, node, frames[1:]


def _scripted(frames, after_polls):
    """A receive that finds nothing for ``after_polls`` looks, then ``frames`` one by one."""
    polls = {"n": 0}
    queue = list(frames)

    def receive(timeout: float = 0.0):
        polls["n"] += 1
        return queue.pop(0) if polls["n"] > after_polls and queue else None
    return receive, polls


def test_a_late_command_is_waited_for_and_taken_by_its_tick(serving) -> None:
    serve, node, frames = serving
    node.receive, polls = _scripted(frames[:1], after_polls=5)
    applied = node.counters.applied
    serve._await_command(time.perf_counter_ns())
    assert node.counters.applied == applied + 1 and polls["n"] == 6
    assert (serve.phase.caught_in_window, serve.phase.window_expired) == (1, 0)
    serve.applied_at_tick = node.counters.applied  # the tick stepped on it
    # the next tick's command in already: no wait, no look
    node.receive, polls = _scripted(frames[1:2], after_polls=0)
    serve.take(node.receive())
    serve._await_command(time.perf_counter_ns())
    assert polls["n"] == 1 and serve.phase.caught_in_window == 1


def test_free_period_steps_once_per_tick_on_the_newest_command(serving) -> None:
    serve, node, frames = serving
    serve.phase = None  # the clock and the lock made on the first period
    serve.first_arrival_ns = time.perf_counter_ns()
    node.receive, _ = _scripted(frames, after_polls=0)  # three commands queued at once
    steps = node.counters.steps
    serve.free_period()  # takes all three: a burst, the newest wins
    assert node.counters.steps == steps + 1
    assert serve.applied_at_tick == node.counters.applied
    assert serve.phase.window_expired == 0  # its command was in
    node.receive, _ = _scripted([], after_polls=0)
    serve.free_period()  # nothing new: this tick waits its window out, then steps anyway
    assert node.counters.steps == steps + 2 and serve.phase.window_expired == 1
    serve.close_clock()


def test_a_tick_waits_the_window_out_and_no_longer(serving) -> None:
    serve, node, _ = serving
    node.receive, polls = _scripted([], after_polls=0)
    window = serve.phase.window_ns
    assert window == sync_window_ns(PERIOD) > 0
    due = time.perf_counter_ns()
    serve._await_command(due)
    waited = time.perf_counter_ns() - due
    assert waited >= window and polls["n"] > 1
    assert (serve.phase.caught_in_window, serve.phase.window_expired) == (0, 1)
    # out of RUNNING (a safe stop): no wait at all
    node.state = State.SAFE_STOP
    before = polls["n"]
    serve._await_command(time.perf_counter_ns())
    assert polls["n"] == before and serve.phase.window_expired == 1


def test_the_hosts_status_that_came_with_the_command_is_checked_after_the_step(serving) -> None:
    """In a container the host's status arrives with the command; informative only, it waits
    until the tick has stepped and replied."""
    serve, node, frames = serving
    c = load_contract()
    serve.phase = None
    serve.first_arrival_ns = time.perf_counter_ns()
    status = (c.host_status.frame_id,
              c.host_status.sender_state().pack(int(State.RUNNING), 0, 1, 0, 0, 0), time.time())
    # the container lands late, after the tick's due time: in its sync window
    queue = [frames[0], status]
    late = {"now": False}
    node.receive = lambda timeout=0.0: queue.pop(0) if late["now"] and queue else None
    await_command = serve._await_command

    def window(due_ns: int) -> None:
        late["now"] = True
        await_command(due_ns)
    serve._await_command = window  # type: ignore[method-assign]
    order = []
    step, on_frame = node.free_tick, node.on_frame
    node.free_tick = lambda: (order.append("step"), step())[1]  # type: ignore[method-assign]
    node.on_frame = lambda fid, data: (order.append(hex(fid)),  # type: ignore[method-assign]
                                       on_frame(fid, data))[1]
    serve.free_period()
    assert order == ["0x100", "step", "0x710"]
    assert node.counters.checks.get("ok", 0) >= 2  # both checked, nothing refused
    serve.close_clock()
