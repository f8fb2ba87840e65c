"""Invalid frames are rejected, counted and never applied, in both directions.

Frames are crafted with the contract codec and put on a virtual bus between the genuine ones of
a lockstep run (deterministic): the tampered run must reproduce the clean run bit for bit, and
the receiver's verdict counts must match what was inserted.
"""

from __future__ import annotations

import math

import can
import numpy as np
import pytest

from hil.host.loop import Host, HostConfig
from hil.link.contract import Request, implied_crc_register
from tests.faults.conftest import Tamper, after_exchange
from tests.hil.conftest import bench_in_thread

DURATION = 0.3
#: a value no genuine frame carries: if it shows up in the host's record, a bad frame was used
W_SENTINEL, TAU_SENTINEL = 500.0, 123.0


def _config(channel: str) -> HostConfig:
    return HostConfig(bus=f"virtual:{channel}", brakes="pce", duration=DURATION, pacing="fast",
                      sync="lockstep", lockstep_timeout=5.0)


def _run(channel, slots, *, bench_injector=None, host_injector=None, during=None):
    with bench_in_thread(channel, injector=bench_injector) as node, \
            Host(_config(channel), slots, injector=host_injector) as host:
        if during is None:
            result = host.run()
        else:
            with after_exchange(host, *during):
                result = host.run()
        # let the bench thread consume the final STOP before reading its counters
    return result, node


@pytest.fixture(scope="module")
def reference(linear_rom_slots):
    result, node = _run("rej-ref", linear_rom_slots)
    assert result.complete, result.reason
    return result, node


@pytest.mark.timeout(60)
def test_host_rejects_bad_feedback(contract, linear_rom_slots, reference) -> None:
    ref, _ = reference
    bad = (None, W_SENTINEL, TAU_SENTINEL)  # None: the genuine frame's seq (it would be used)
    plan = {
        40: [("unknown_id", bad)],
        60: [("bad_length", bad)],
        80: [("bad_crc", bad)],
        100: [("stale", bad)],
        120: [("old", bad)],
        140: [("out_of_range", (None, 1500.0, TAU_SENTINEL))],
        160: [("nan", (None, math.nan, TAU_SENTINEL))],
        180: [("nan", (None, 100.0, math.nan))],
        200: [("skip", (3,))],
    }
    tamper = _SeqFiller(contract.feedback, plan)
    result, _ = _run("rej-host", linear_rom_slots, bench_injector=tamper)
    assert result.complete, result.reason
    checks = result.summary()["checks"]
    # the unknown ID never reaches the host's checks: its bus passes the contract's IDs only
    # (can_filters: the cheapest rejection, before any Python of the host's runs)
    assert "unknown_id" not in checks
    assert checks["bad_length"] == 1
    assert checks["bad_crc"] == 1
    # one 4 behind is stale; the repeated counter with other bytes passes the counter check (it
    # may be the genuine frame after a stray took its counter) and plausibility refuses it
    assert checks["stale_counter"] == 1 and checks["implausible"] == 1
    assert checks["out_of_range"] == 1
    assert checks["nan_coded"] == 2
    # accepted after a gap (contract policy, AUTOSAR "OK, some lost"): after "skip"; the "old"
    # frame moved no counter reference, so the genuine frame after it is simply OK
    assert checks["skipped_counter"] == 1
    assert result.feedback["rejected"] == 7  # every rejected frame with the feedback ID
    assert result.frames_rejected == 7
    # never applied: the host's trajectory is the clean one, bit for bit
    for name, values in ref.signals.items():
        assert np.array_equal(values, result.signals[name], equal_nan=True), name
    w_en, tau_vd = result.signals["w_en"], result.signals["tau_vd"]
    assert np.all(np.isfinite(w_en)) and np.all(np.isfinite(tau_vd))
    assert not np.any(w_en == W_SENTINEL) and w_en.max() < 1200.0
    assert not np.any(tau_vd == TAU_SENTINEL)


@pytest.mark.timeout(60)
def test_bench_rejects_bad_commands_and_control(contract, linear_rom_slots, reference) -> None:
    ref, ref_node = reference
    bad = (None, 90.0, 900.0, 1.0)  # applied, this would spin the driveline up
    plan = {
        30: [("unknown_id", bad)],
        50: [("bad_length", bad)],
        70: [("bad_crc", bad)],
        90: [("stale", bad)],
        110: [("old", bad)],
        130: [("out_of_range", (None, 130.0, 100.0, 0.5))],
        150: [("nan", (None, math.nan, 100.0, 0.5))],
        170: [("nan", (None, 10.0, 100.0, math.nan))],
    }
    tamper = _SeqFiller(contract.command, plan)
    ctl = contract.control
    channel = "rej-bench"
    host_ref: list[Host] = []

    def rogue_control() -> None:
        # STOP requests that must not stop the bench: bad CRC, wrong length, and a replay of
        # the host's last control frame (its counter, the current session) carrying STOP
        host = host_ref[0]
        last_alive = (host._tx_ctl.alive - 1) & 15
        stop = ctl.encode(int(Request.STOP), 0.003, 1000, 3, contract.version, alive=last_alive,
                          crc=ctl.crc_start(host.link.session))
        crc_bad = bytes([stop[0] ^ 0xFF]) + stop[1:]
        # sent through the host's own bus client: a host never receives its own frames, so
        # these reach the bench only (from another node, the host would stop: another host)
        for data in (crc_bad, stop[:6], stop):
            host.bus.send(can.Message(arbitration_id=ctl.frame_id, data=data,
                                      is_extended_id=False))

    with bench_in_thread(channel) as node, \
            Host(_config(channel), linear_rom_slots, injector=tamper) as host:
        host_ref.append(host)
        with after_exchange(host, 200, rogue_control):
            result = host.run()
    assert result.complete, result.reason
    c = node.counters
    assert c.checks["unknown_id"] == 1
    assert c.checks["bad_length"] == 2  # one command, one control
    assert c.checks["bad_crc"] == 2
    # command 4 behind is stale; the command repeat with other bytes passes the counter check
    # (see the host's test) and plausibility refuses it. The control replay passes it too (its
    # counter is an anchor's, with other bytes), but a lone request is never acted on
    # (hil.link.contract.repetition): the run completed
    assert c.checks["stale_counter"] == 1 and c.checks["implausible"] == 1
    assert c.checks["out_of_range"] == 1
    assert c.checks["nan_coded"] == 2
    assert c.commands_rejected == 7
    assert c.rejected == 10
    # never applied: one step per genuine command, the same trajectory as the clean run
    n = round(DURATION * 1000)
    assert c.applied == ref_node.counters.applied == n
    for name, values in ref.signals.items():
        assert np.array_equal(values, result.signals[name], equal_nan=True), name


class _SeqFiller(Tamper):
    """Tamper whose crafted values take the genuine frame's seq where given as None."""

    def outgoing(self, msg, t):
        if msg.arbitration_id == self.codec.frame_id and self.index in self.plan:
            _, _, values = self.codec.decode(bytes(msg.data), implied_crc_register(msg.data))
            self.plan[self.index] = [
                (kind, (values[0], *bad[1:]) if bad and bad[0] is None else bad)
                for kind, bad in self.plan[self.index]]
        return super().outgoing(msg, t)
