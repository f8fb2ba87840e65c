"""`--inject SPEC`: parsing, seeded reproducibility, and what each fault does to a frame stream."""

from __future__ import annotations

import subprocess
import sys
import time

import can
import pytest

from hil.link.contract import Check
from hil.link.faults import FaultInjector


def _frames(contract, n: int) -> list[can.Message]:
    tx = contract.feedback.sender_state()
    return [can.Message(arbitration_id=contract.feedback.frame_id, is_extended_id=False,
                        data=tx.pack(i, 100.0 + i * 1e-3, 10.0)) for i in range(n)]


def _fates(inj: FaultInjector, frames, *, interleave_incoming: bool = False) -> list[list[bytes]]:
    out = []
    for i, msg in enumerate(frames):
        if interleave_incoming and i % 3 == 0:
            inj.incoming(msg, 0.0)
        out.append([bytes(m.data) for m in inj.outgoing(msg, 0.0)])
    return out


def test_spec_parsing() -> None:
    inj = FaultInjector.from_spec("drop=0.01, corrupt=0.001,duplicate=0.001,reorder=0.001,"
                                  "delay_ms=5@20s,stall_ms=50@10s,crash@12s", seed=7)
    assert (inj.drop, inj.corrupt, inj.duplicate, inj.reorder) == (0.01, 0.001, 0.001, 0.001)
    assert inj.delay_ms == (5.0, 20.0) and inj.stall_ms == (50.0, 10.0)
    assert inj.crash_at == 12.0 and inj.seed == 7 and inj.active
    assert not FaultInjector.from_spec("").active
    with pytest.raises(ValueError) as exc:
        FaultInjector.from_spec("drop=1.5,bogus=1,delay_ms=5,crash@soon,drop=0.1")
    message = str(exc.value)
    for part in ("drop: expected a probability in [0, 1]", "'bogus=1': expected one of",
                 "delay_ms: expected D@Ts", "'crash@soon': expected a time like 12s",
                 "drop: given more than once"):
        assert part in message


def test_seeded_and_reproducible(contract) -> None:
    frames = _frames(contract, 5000)
    spec = "drop=0.05,corrupt=0.05,duplicate=0.05,reorder=0.05"
    a = _fates(FaultInjector.from_spec(spec, seed=3), frames)
    b = _fates(FaultInjector.from_spec(spec, seed=3), frames)
    c = _fates(FaultInjector.from_spec(spec, seed=4), frames)
    assert a == b and a != c
    # the outgoing faults do not depend on what the node received in between
    d = _fates(FaultInjector.from_spec(spec, seed=3), frames, interleave_incoming=True)
    assert a == d


def test_fault_rates_and_what_the_receiver_sees(contract) -> None:
    n = 20000
    frames = _frames(contract, n)
    inj = FaultInjector.from_spec("drop=0.02,corrupt=0.02,duplicate=0.02", seed=1)
    rx = contract.host_receiver()
    for msg in frames:
        for m in inj.outgoing(msg, 0.0):
            rx.check(m.arbitration_id, bytes(m.data))
    c = inj.counters
    for count in (c.dropped, c.corrupted, c.duplicated):
        assert 0.015 * n < count < 0.025 * n
    assert inj.count("out", "dropped", contract.feedback.frame_id) == c.dropped
    # CRC8 catches every single-bit flip (a duplicated corrupted frame fails twice); every
    # other duplicate repeats a counter
    assert c.corrupted <= rx.counts[Check.BAD_CRC] <= c.corrupted + c.duplicated
    stale = rx.counts[Check.STALE_COUNTER]
    assert c.duplicated - c.corrupted <= stale <= c.duplicated


def test_reorder_and_delay(contract) -> None:
    frames = _frames(contract, 4)
    inj = FaultInjector(reorder=1.0)
    assert [len(inj.outgoing(m, 0.0)) for m in frames[:2]] == [0, 2]
    inj = FaultInjector.from_spec("delay_ms=20@1s")
    assert inj.outgoing(frames[0], 0.5) == [frames[0]]
    assert inj.outgoing(frames[1], 1.0) == []  # held back, the node is not blocked
    assert inj.outgoing(frames[2], 1.001) == [frames[2]]  # not yet due
    time.sleep(0.03)
    assert inj.outgoing(frames[3], 1.002) == [frames[3], frames[1]]  # released late
    assert inj.counters.delayed == 1


def test_incoming_drop_and_corrupt(contract) -> None:
    frames = _frames(contract, 2000)
    inj = FaultInjector(drop=0.1, corrupt=0.1, seed=5)
    seen = [inj.incoming(m, 0.0) for m in frames]
    assert sum(m is None for m in seen) == inj.incoming_counters.dropped > 100
    bad = [m for m, orig in zip(seen, frames, strict=True) if m is not None and m.data != orig.data]
    assert len(bad) == inj.incoming_counters.corrupted > 100


@pytest.mark.timeout(60)
def test_crash_is_a_sigkill() -> None:
    code = ("import can; from hil.link.faults import FaultInjector; "
            "i = FaultInjector.from_spec('crash@1s'); m = can.Message(data=b'1'); "
            "i.outgoing(m, 0.5); print('alive', flush=True); i.outgoing(m, 1.0); print('no')")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=50, check=False)
    assert proc.returncode == -9 and proc.stdout.strip() == "alive"


# -- the wrapping bus both nodes use ------------------------------------------------------------
def test_the_wrapping_bus_applies_the_same_faults_as_the_injector(contract) -> None:
    from hil.link.bus import open_bus
    from hil.link.faults import FaultInjectingBus

    frames = _frames(contract, 400)
    spec = "drop=0.1,corrupt=0.1,duplicate=0.1"
    direct = FaultInjector.from_spec(spec, seed=9)
    expected = [bytes(m.data) for f in frames for m in direct.outgoing(f, 0.0)]
    with open_bus("virtual:faults-out") as raw_rx, \
            FaultInjectingBus(open_bus("virtual:faults-out"),
                              FaultInjector.from_spec(spec, seed=9), lambda: 0.0) as tx:
        for f in frames:
            tx.send(f)
        got = []
        while (msg := raw_rx.recv(0.2)) is not None:
            got.append(bytes(msg.data))
    assert got == expected and tx.injector.counters.as_dict() == direct.counters.as_dict()


def test_the_wrapping_bus_faults_what_it_receives_and_reports_it(contract) -> None:
    from hil.link.bus import open_bus
    from hil.link.faults import FaultInjectingBus

    frames = _frames(contract, 300)
    faults = []
    with open_bus("virtual:faults-in") as raw_tx, \
            FaultInjectingBus(open_bus("virtual:faults-in"), FaultInjector(drop=0.5, seed=2),
                              lambda: 0.0,
                              on_incoming_fault=lambda a, b: faults.append((a, b))) as rx:
        for f in frames:
            raw_tx.send(f)
        got = 0
        while rx.recv(0.2) is not None:
            got += 1
    dropped = rx.injector.incoming_counters.dropped
    assert got + dropped == len(frames) and 100 < dropped < 200
    assert len(faults) == dropped and all(b is None for _, b in faults)
    assert rx.bus._is_shutdown  # closing the wrapper closed the wrapped bus


def test_the_wrapping_bus_times_events_by_the_node_s_clock(contract) -> None:
    from hil.link.bus import open_bus
    from hil.link.faults import FaultInjectingBus

    now = [0.5]
    frames = _frames(contract, 3)
    with FaultInjectingBus(open_bus("virtual:faults-t"), FaultInjector.from_spec("delay_ms=50@1s"),
                           lambda: now[0], incoming=False) as tx, \
            open_bus("virtual:faults-t") as rx:
        tx.send(frames[0])
        assert rx.recv(0.5) is not None
        now[0] = 1.0
        tx.send(frames[1])  # held back
        assert rx.recv(0.1) is None
        assert tx.injector.counters.delayed == 1


def test_closing_the_wrapped_bus_closes_the_wrapper() -> None:
    from hil.link.bus import open_bus
    from hil.link.faults import FaultInjectingBus

    raw = open_bus("virtual:faults-close")
    wrapper = FaultInjectingBus(raw, FaultInjector(), lambda: 0.0)
    raw.shutdown()  # its owner's `with`
    assert wrapper._is_shutdown
    wrapper.shutdown()  # idempotent
