"""Tests of hil.link.contract.e2e: counters, and noise told from a second sender on evidence."""

from __future__ import annotations

import numpy as np
import pytest

from hil.link.contract import (
    Check,
    EvidenceRule,
    SenderEvidence,
    SenderState,
    load_contract,
    new_session_id,
)

SESSION = 0x1234ABCD


@pytest.fixture(scope="module")
def contract():
    return load_contract()


def _noise(rng: np.random.Generator, n: int) -> list[bytes]:
    return [rng.integers(0, 256, size=8, dtype=np.uint8).tobytes() for _ in range(n)]


@pytest.mark.parametrize(("node", "frame"), [("host", "HostCommand"), ("host", "HostControl"),
                                             ("bench", "BenchFeedback"),
                                             ("bench", "BenchStatus")])
def test_random_payloads_on_own_ids_are_counted_never_a_second_sender(contract, node,
                                                                      frame) -> None:
    """Random bytes pass the 8-bit CRC once in 256: such a frame is noise, not a second node."""
    rx = contract.host_receiver() if node == "host" else contract.bench_receiver()
    rx.set_session(SESSION)
    fid = contract[frame].frame_id
    verdicts = [rx.check(fid, data)[0] for data in _noise(np.random.default_rng(3), 3000)]
    assert Check.SECOND_SENDER not in verdicts
    assert not rx.second_sender
    passed = verdicts.count(Check.FOREIGN_FRAME)
    assert 3 <= passed <= 30  # ~3000 / 256 = 12 passed the CRC by chance: counted
    assert rx.counts[Check.FOREIGN_FRAME] == passed
    assert rx.evidence.state(fid) == SenderState.NOISE


def test_a_second_sender_in_the_session_is_confirmed_at_the_threshold(contract) -> None:
    rx = contract.host_receiver(session=SESSION)
    other_host = contract.command.sender_state(SESSION)
    threshold = rx.evidence.rule.threshold
    verdicts = [rx.check(contract.command.frame_id, other_host.pack(k, 1.0, 2.0, 0.5))[0]
                for k in range(threshold + 2)]
    assert verdicts[:threshold - 1] == [Check.FOREIGN_FRAME] * (threshold - 1)
    assert verdicts[threshold - 1:] == [Check.SECOND_SENDER] * 3
    assert rx.second_sender == {contract.command.frame_id}


def test_a_second_sender_among_noise_is_still_confirmed(contract) -> None:
    rx = contract.host_receiver(session=SESSION)
    other_host = contract.command.sender_state(SESSION)
    noise = iter(_noise(np.random.default_rng(4), 1000))
    fid = contract.command.frame_id
    for k in range(40):
        for _ in range(3):  # three noise frames per genuine one
            rx.check(fid, next(noise))
        rx.check(fid, other_host.pack(k, 1.0, 2.0, 0.5))
    assert rx.second_sender == {fid}


def test_another_session_s_sender_is_wrong_session_not_ours(contract) -> None:
    rx = contract.host_receiver(session=SESSION)
    other_run = contract.command.sender_state(SESSION + 1)
    verdicts = {rx.check(contract.command.frame_id, other_run.pack(k, 1.0, 2.0, 0.5))[0]
                for k in range(20)}
    assert verdicts == {Check.BAD_CRC, Check.WRONG_SESSION}
    assert not rx.second_sender


def test_an_own_id_of_another_length_is_refused_before_any_crc(contract) -> None:
    rx = contract.bench_receiver(session=SESSION)
    assert rx.check(contract.feedback.frame_id, b"\x00" * 3)[0] == Check.BAD_LENGTH
    assert not rx.evidence.seen


def test_the_false_alarm_rate_matches_a_simulation_at_a_narrow_crc() -> None:
    """The binomial tail of :meth:`EvidenceRule.false_alarm` against a direct count, on a 3-bit
    'CRC' where false alarms are frequent enough to count."""
    rule = EvidenceRule(window=8, threshold=3, crc_bits=3)
    evidence = SenderEvidence(rule)
    rng = np.random.default_rng(11)
    registers = rng.integers(0, 8, size=200_000)
    hits = sum(evidence.observe(0x100, int(r)) >= rule.threshold for r in registers)
    assert hits / len(registers) == pytest.approx(rule.false_alarm(), rel=0.05)
    known = sum(evidence.observe(0x101, int(r)) >= rule.threshold and r == 5
                for r in registers)
    assert known / len(registers) == pytest.approx(rule.false_alarm(known_register=True),
                                                   rel=0.1)


def test_the_default_rule_s_false_alarm_rates() -> None:
    rule = EvidenceRule()
    assert (rule.window, rule.threshold) == (32, 8)
    assert rule.false_alarm(known_register=True) < 1e-12  # this run's session
    assert rule.false_alarm() < 1e-10  # any session (before the offer)


def test_a_rule_below_two_frames_is_refused() -> None:
    with pytest.raises(ValueError, match="threshold"):
        EvidenceRule(window=8, threshold=1)


def test_a_power_on_status_in_a_session_is_noted_outside_the_session(contract) -> None:
    """A bench that never joined the session (started after the offer): its power-on status is
    right for no session, and the receiver keeps it as evidence."""
    rx = contract.host_receiver(session=new_session_id(contract.frames.values()))
    late_bench = contract.bench_status.sender_state()  # no session
    data = late_bench.pack(0, 1, 1, 0, 0, 0)  # INIT, POWER_ON
    assert rx.check(contract.bench_status.frame_id, data)[0] == Check.BAD_CRC
    assert rx.outside_session == {contract.bench_status.frame_id: data}


def test_a_stray_frame_out_of_sequence_costs_no_genuine_frame(contract) -> None:
    """A frame of random bytes that passed the CRC with a wild counter: refused, and the
    genuine stream goes on (the reference moves only when a second frame continues it)."""
    rx = contract.bench_receiver(session=SESSION)
    host = contract.command.sender_state(SESSION)
    fid = contract.command.frame_id
    assert [rx.check(fid, host.pack(k, 1.0, 2.0, 0.5))[0] for k in range(3)] == [Check.OK] * 3
    stray = contract.command.sender_state(SESSION)
    stray.alive = (host.alive + 9) & 15  # beyond max_delta
    assert rx.check(fid, stray.pack(3, 1.0, 2.0, 0.5))[0] == Check.STALE_COUNTER
    assert rx.check(fid, host.pack(3, 1.0, 2.0, 0.5))[0] == Check.OK


def test_a_sender_that_restarts_costs_one_frame(contract) -> None:
    rx = contract.bench_receiver(session=SESSION)
    host = contract.command.sender_state(SESSION)
    fid = contract.command.frame_id
    for k in range(3):
        rx.check(fid, host.pack(k, 1.0, 2.0, 0.5))
    host.alive = (host.alive + 9) & 15  # a restart: the counter jumps and goes on from there
    verdicts = [rx.check(fid, host.pack(k, 1.0, 2.0, 0.5))[0] for k in range(3, 6)]
    assert verdicts == [Check.STALE_COUNTER, Check.OK, Check.OK]


def test_a_stray_frame_with_refused_values_costs_no_genuine_frame(contract) -> None:
    """A stray frame whose counter fits but whose values are out of range moves the reference;
    the genuine next frame still continues the one before it."""
    rx = contract.bench_receiver(session=SESSION)
    host = contract.command.sender_state(SESSION)
    fid = contract.command.frame_id
    name = next(n for n in contract.command.signals
                if contract.command.layouts[n].is_physical
                and contract.command.layouts[n].coding_max > contract.command.layouts[n].maximum)
    wild = [1.0, 2.0, 0.5]
    wild[contract.command.signals.index(name) - 1] = contract.command.layouts[name].coding_max
    for k in range(3):
        rx.check(fid, host.pack(k, 1.0, 2.0, 0.5))
    stray = contract.command.sender_state(SESSION)
    stray.alive = (host.alive + 4) & 15  # within max_delta: it takes the counter slot
    assert rx.check(fid, stray.pack(3, *wild))[0] == Check.OUT_OF_RANGE
    assert rx.check(fid, host.pack(3, 1.0, 2.0, 0.5))[0] == Check.OK
    assert rx.check(fid, host.pack(4, 1.0, 2.0, 0.5))[0] == Check.OK


def _wild_command(contract) -> list[float]:
    """Command values the receiver refuses as out of range (a physical signal at its coding
    maximum), as random bytes that passed the CRC mostly decode."""
    layouts = contract.command.layouts
    name = next(n for n in contract.command.signals
                if layouts[n].is_physical and layouts[n].coding_max > layouts[n].maximum)
    wild = [1.0, 2.0, 0.5]
    wild[contract.command.signals.index(name) - 1] = layouts[name].coding_max
    return wild


@pytest.mark.parametrize(("first", "second", "second_check"), [
    (6, 14, Check.STALE_COUNTER),  # then one out of sequence
    (3, 11, Check.STALE_COUNTER),
    (4, 8, Check.OUT_OF_RANGE),  # then one refused too, within max_delta of the first
    (1, 11, Check.STALE_COUNTER),  # the first on the genuine next counter
])
def test_two_stray_frames_cost_no_genuine_frame(contract, first: int, second: int,
                                                second_check: Check) -> None:
    """Random frames that pass the 8-bit CRC come in pairs now and then (400 per ID: 1 pair
    in 3 runs). A first stray with refused values takes the counter slot; the second must
    not take the genuine stream's place (its fallback) too, or the genuine next command is
    refused and a lockstep bench's watchdog fires. Offsets are from the genuine last counter."""
    rx = contract.bench_receiver(session=SESSION)
    host = contract.command.sender_state(SESSION)
    fid = contract.command.frame_id
    for k in range(3):
        rx.check(fid, host.pack(k, 1.0, 2.0, 0.5))
    last = (host.alive - 1) & 15
    stray = contract.command.sender_state(SESSION)
    wild = _wild_command(contract)
    stray.alive = (last + first) & 15
    assert rx.check(fid, stray.pack(3, *wild))[0] == Check.OUT_OF_RANGE
    stray.alive = (last + second) & 15
    assert rx.check(fid, stray.pack(3, *wild))[0] == second_check
    verdicts = [rx.check(fid, host.pack(k, 1.0, 2.0, 0.5))[0] for k in range(3, 6)]
    assert verdicts == [Check.OK] * 3


def test_a_refused_frame_reverted_keeps_the_genuine_reference(contract) -> None:
    """A frame the application refuses (implausible: :meth:`E2EReceiver.revert`) right after a
    stray with refused values: the revert restores the reference *and* its fallback, so the
    genuine next frame is accepted."""
    rx = contract.bench_receiver(session=SESSION)
    host = contract.command.sender_state(SESSION)
    fid = contract.command.frame_id
    for k in range(3):
        rx.check(fid, host.pack(k, 1.0, 2.0, 0.5))
    stray = contract.command.sender_state(SESSION)
    stray.alive = (host.alive + 5) & 15
    assert rx.check(fid, stray.pack(3, *_wild_command(contract)))[0] == Check.OUT_OF_RANGE
    forged = contract.command.sender_state(SESSION)
    forged.alive = host.alive  # continues the fallback: accepted by E2E, refused by the node
    assert rx.check(fid, forged.pack(3, 50.0, 2.0, 0.5))[0] == Check.OK
    rx.revert(fid)
    assert rx.check(fid, host.pack(3, 1.0, 2.0, 0.5))[0] == Check.OK
