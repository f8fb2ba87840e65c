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


def _genuine_then(contract, k: int = 3):
    """A bench receiver in SESSION after ``k`` genuine commands; the host's sender, and the
    counter of its last frame."""
    rx = contract.bench_receiver(session=SESSION)
    host = contract.command.sender_state(SESSION)
    for j in range(k):
        assert rx.check(contract.command.frame_id, host.pack(j, 1.0, 2.0, 0.5))[0] == Check.OK
    return rx, host, (host.alive - 1) & 15


def _stray(contract, alive: int, values=(3, 1.0, 2.0, 0.5)) -> bytes:
    """A frame that passes the current session's CRC with counter ``alive``: what random bytes give
    once in 256."""
    return contract.command.encode(*values, alive=alive, crc=contract.command.crc_start(SESSION))


@pytest.mark.parametrize("ahead", range(2, 8))
def test_a_stray_accepted_with_a_skip_costs_no_genuine_frame(contract, ahead: int) -> None:
    """Values in range, counter 2..max_delta ahead: accepted (SKIPPED_COUNTER) and the
    reference moved to it; the genuine next frame is then 10..15 behind the reference, and it
    was refused (in lockstep: the host waited 5 s, "bench lost")."""
    rx, host, last = _genuine_then(contract)
    fid = contract.command.frame_id
    assert rx.check(fid, _stray(contract, (last + ahead) & 15))[0] == Check.SKIPPED_COUNTER
    verdicts = [rx.check(fid, host.pack(k, 1.0, 2.0, 0.5))[0] for k in range(3, 40)]
    assert set(verdicts) == {Check.OK}, verdicts
    assert not rx.second_sender


def test_a_stray_on_the_genuine_next_counter_costs_no_genuine_frame(contract) -> None:
    """Values in range, the counter the genuine frame will carry: accepted; the genuine frame
    then has the reference's counter (other bytes) and was refused as stale. A repeat of the
    same frame still is stale."""
    rx, host, last = _genuine_then(contract)
    fid = contract.command.frame_id
    stray = _stray(contract, (last + 1) & 15, (9, 5.0, 7.0, 0.25))
    assert rx.check(fid, stray)[0] == Check.OK
    genuine = host.pack(3, 1.0, 2.0, 0.5)
    assert rx.check(fid, genuine)[0] == Check.OK
    assert rx.check(fid, genuine)[0] == Check.STALE_COUNTER
    assert rx.check(fid, host.pack(4, 1.0, 2.0, 0.5))[0] == Check.OK


def test_a_used_stray_then_a_refused_one_cost_no_genuine_frame(contract) -> None:
    """A stray accepted with a skip, then one with refused values continuing it (a HostControl
    stream between START and STOP meets about 1.5 of them): the genuine frame after them
    still continues the last genuine one (the run's closing STOP was refused: bench left
    RUNNING)."""
    rx, host, last = _genuine_then(contract)
    fid = contract.command.frame_id
    assert rx.check(fid, _stray(contract, (last + 3) & 15))[0] == Check.SKIPPED_COUNTER
    wild = _stray(contract, (last + 4) & 15, (3, *_wild_command(contract)))
    assert rx.check(fid, wild)[0] == Check.OUT_OF_RANGE
    assert rx.check(fid, host.pack(3, 1.0, 2.0, 0.5))[0] == Check.OK
    assert rx.check(fid, host.pack(4, 1.0, 2.0, 0.5))[0] == Check.OK


def test_two_strays_with_consecutive_counters_cost_no_genuine_frame(contract) -> None:
    """Two strays out of sequence with consecutive counters look like a sender that
    restarted: the reference moves to them, and the genuine next frame was refused."""
    rx, host, last = _genuine_then(contract)
    fid = contract.command.frame_id
    assert rx.check(fid, _stray(contract, (last + 8) & 15))[0] == Check.STALE_COUNTER
    assert rx.check(fid, _stray(contract, (last + 9) & 15, (4, 1.0, 2.0, 0.5)))[0] == Check.OK
    verdicts = [rx.check(fid, host.pack(k, 1.0, 2.0, 0.5))[0] for k in range(3, 40)]
    assert all(v <= Check.SKIPPED_COUNTER for v in verdicts), verdicts  # accepted, every one


G = None  # a genuine frame in a schedule below


@pytest.mark.parametrize("schedule", [
    (2, 3, G, 5),  # replayed: a skip, a stray continuing it, the genuine frame, another skip
    (7, G, G, G, 4, G, 3, 8),
])
def test_strays_around_the_genuine_stream_are_no_second_sender(contract, schedule) -> None:
    """Strays (offsets from the genuine last counter before them) that skip the current stream
    ahead, interleaved with genuine frames as a noise thread sends them: the genuine stream
    went on on a new head while a stray kept the old one followed, and its own hits there read
    as a second sender within 8 frames; every later frame was SECOND_SENDER (the bench faulted
    with second_node, or the host refused every feedback)."""
    rx, host, last = _genuine_then(contract, 20)
    fid = contract.command.frame_id
    k = 20
    for offset in schedule:
        if offset is G:
            rx.check(fid, host.pack(k, 1.0, 2.0, 0.5))
            k += 1
        else:
            rx.check(fid, _stray(contract, (last + offset) & 15, (3, *_wild_command(contract))))
    verdicts = [rx.check(fid, host.pack(j, 1.0, 2.0, 0.5))[0] for j in range(k, k + 40)]
    assert Check.SECOND_SENDER not in verdicts and not rx.second_sender, verdicts


@pytest.mark.parametrize("ahead", [1, 3, 6])
def test_a_second_sender_a_few_counters_ahead_is_still_found(contract, ahead: int) -> None:
    """The other side of the fixes above: a second sender whose counters run a few ahead of
    ours, interleaved with them, is still a second sender."""
    rx, host, last = _genuine_then(contract)
    fid = contract.command.frame_id
    other = contract.command.sender_state(SESSION)
    other.alive = (last + ahead) & 15
    verdicts = []
    for k in range(3, 40):
        verdicts.append(rx.check(fid, other.pack(k, 5.0, 7.0, 0.25))[0])
        verdicts.append(rx.check(fid, host.pack(k, 1.0, 2.0, 0.5))[0])
    assert rx.second_sender == {fid}
