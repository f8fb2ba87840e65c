"""EcvtNode: the free-mode watchdog counts periods; safe stop ramps the torque to zero."""

from __future__ import annotations

import can
import pytest

from hil.link.bus import open_bus
from hil.link.contract import Request, State, load_contract
from vps_emulator.node import EcvtNode


@pytest.fixture
def wired():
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


@pytest.mark.parametrize("watchdog_periods", [1, 3, 5])
def test_watchdog_counts_periods_and_ramps(wired, watchdog_periods) -> None:
    c, node, peer = wired
    ctl, cmd = c.control.sender_state(), c.command.sender_state()

    def control(request):
        node.on_message(can.Message(arbitration_id=c.control.frame_id, is_extended_id=False,
                                    data=ctl.pack(int(request), 0.003, 1000, watchdog_periods,
                                                  c.version)))

    control(Request.CONFIGURE)
    control(Request.START)
    node.ecvt.advance = lambda *a: (150.0, 40.0)  # a loaded driveline: 40 N m out
    node.ecvt.outputs = lambda: (150.0, 40.0)
    node.on_message(can.Message(arbitration_id=c.command.frame_id, is_extended_id=False,
                                data=cmd.pack(0, 10.0, 50.0, 0.2)))
    node.free_tick()  # fresh command: a normal step
    _drain(peer, c)
    for missed in range(1, watchdog_periods):
        node.free_tick()  # held command: still stepping
        assert node.state == State.RUNNING, missed
    node.free_tick()  # the watchdog_periods-th period without a command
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
