"""Sessions, second senders, plausibility and the authenticated mode, at the codec level.

Every test here fails on a contract whose frames carry no session, which ignores a node's own
frame IDs from elsewhere as ``UNKNOWN_ID``, half accepts interleaved counter streams, or checks
no rate of change.
"""

from __future__ import annotations

import os
import stat

import numpy as np
import pytest

from hil.link.auth import AUTH_FRAME_LENGTH, OFFER_WINDOW_MS, Authenticator, AuthKeyError, load_key
from hil.link.contract import NO_SESSION, Check, Request, implied_crc_register, load_contract
from hil.link.contract.plausibility import MAX_SEQ_GAP, Plausibility, RateLimits, check_rate

SESSION_A, SESSION_B = 0x1234ABCD, 0x0BADCAFE
CONFIG = (0.003, 1000, 3)  # crank inertia [kg m^2], period [us], watchdog periods


@pytest.fixture(scope="module")
def contract():
    return load_contract()


def _session_log(contract, session, n_commands=40, rng=None):
    """The frames a host puts on the bus in one session, as a frame log holds them."""
    offer = contract.session_offer.sender_state()
    ctl = contract.control.sender_state(session)
    cmd = contract.command.sender_state(session)
    frames = [(contract.session_offer.frame_id, offer.pack(session, 1000))]
    for req in (Request.CONFIGURE, Request.START):
        frames.append((contract.control.frame_id, ctl.pack(int(req), *CONFIG, contract.version)))
    for k in range(n_commands):
        frames.append((contract.command.frame_id, cmd.pack(k, 5.0, 100.0, 0.2)))
    frames.append((contract.control.frame_id, ctl.pack(int(Request.STOP), *CONFIG,
                                                      contract.version)))
    return frames


def _bench_rx_in(contract, session, n_commands=10):
    """A bench receiver in ``session`` that has seen CONFIGURE, START and some commands."""
    rx = contract.bench_receiver(session=session)
    for fid, data in _session_log(contract, session, n_commands)[1:-1]:
        assert rx.check(fid, data)[0] == Check.OK
    return rx


# ---------------------------------------------------------------------------- sessions
def test_session_frames_accepted_in_their_session(contract):
    rx = contract.bench_receiver(session=SESSION_A)
    log = _session_log(contract, SESSION_A)
    assert rx.check(*log[0])[0] == Check.OK  # the offer is checked without a session
    assert [rx.check(fid, data)[0] for fid, data in log[1:]] == [Check.OK] * (len(log) - 1)


def test_replayed_stop_from_earlier_session_rejected(contract):
    """Every STOP (and every frame) of an old log is refused in a new session."""
    old_log = _session_log(contract, SESSION_A)
    rx = _bench_rx_in(contract, SESSION_B)
    verdicts = [rx.check(fid, data)[0] for fid, data in old_log[1:]]
    assert all(v in (Check.BAD_CRC, Check.WRONG_SESSION) for v in verdicts), verdicts
    # from the 4th failure of a stream on, recognised as another session's (the commands)
    commands = [v for (fid, _), v in zip(old_log[1:], verdicts, strict=True)
                if fid == contract.command.frame_id]
    assert commands[3:] == [Check.WRONG_SESSION] * (len(commands) - 3), commands


def test_replay_rejection_rate_over_random_sessions(contract):
    """The plain mode's residual: a frame of another session passes only if the two sessions give
    the same CRC start register for its ID (p = 1/256) and its counter fits (7/16)."""
    rng = np.random.default_rng(7)
    accepted = 0
    trials = 2000
    stop_id = contract.control.frame_id
    for _ in range(trials):
        old, new = (int(x) for x in rng.integers(1, 2**32, size=2))
        stop = _session_log(contract, old, n_commands=1)[-1][1]
        rx = _bench_rx_in(contract, new, n_commands=1)
        accepted += rx.check(stop_id, stop)[0] <= Check.SKIPPED_COUNTER
    assert accepted <= 0.01 * trials  # expected 2000 / 455 = 4.4; without E2E: every one


def test_crc_start_differs_per_session_and_none(contract):
    fb = contract.feedback
    starts = {fb.crc_start(s) for s in (NO_SESSION, SESSION_A, SESSION_B)}
    assert len(starts) == 3
    with pytest.raises(ValueError, match="session"):
        fb.crc_start(2**32)


def test_implied_register_recovers_the_session_start(contract):
    fb = contract.feedback
    data = fb.encode(3, 150.0, 20.0, alive=5, crc=fb.crc_start(SESSION_A))
    assert implied_crc_register(data) == fb.crc_start(SESSION_A)


def test_bit_errors_stay_bad_crc(contract):
    rx = contract.host_receiver(session=SESSION_A)
    tx = contract.feedback.sender_state(SESSION_A)
    rng = np.random.default_rng(3)
    verdicts = []
    for _ in range(200):
        data = bytearray(tx.pack(0, 150.0, 20.0))
        bit = int(rng.integers(64))
        data[bit // 8] ^= 1 << (bit % 8)
        verdicts.append(rx.check(contract.feedback.frame_id, bytes(data))[0])
    assert verdicts.count(Check.BAD_CRC) >= 0.9 * len(verdicts)
    assert Check.OK not in verdicts and Check.SKIPPED_COUNTER not in verdicts


def test_session_less_frames_are_wrong_session(contract):
    """A node without the session (contract 1, or one that missed the offer) is recognised."""
    rx = contract.host_receiver(session=SESSION_A)
    tx = contract.bench_status.sender_state()
    verdicts = [rx.check(contract.bench_status.frame_id, tx.pack(2, 0, k, 0, 0, 0))[0]
                for k in range(6)]
    assert verdicts == [Check.BAD_CRC] * 3 + [Check.WRONG_SESSION] * 3


def test_duplicated_corruption_is_not_another_session(contract):
    rx = contract.host_receiver(session=SESSION_A)
    tx = contract.feedback.sender_state(SESSION_A)
    bad = bytearray(tx.pack(0, 150.0, 2.0))
    bad[3] ^= 4
    verdicts = [rx.check(contract.feedback.frame_id, bytes(bad))[0] for _ in range(6)]
    assert verdicts == [Check.BAD_CRC] * 6


# ---------------------------------------------------------------------------- second senders
def test_own_frame_id_from_the_bus_is_a_second_sender(contract):
    """A bench that receives BenchFeedback of one sender, enough of it (the evidence rule),
    knows another bench is on the bus; of another session, that it is a replay or another
    run."""
    threshold = contract.bench_receiver().evidence.rule.threshold
    rx = contract.bench_receiver(session=SESSION_A)
    old = contract.feedback.sender_state(SESSION_B)
    verdicts = [rx.check(contract.feedback.frame_id, old.pack(k, 101.0, 1.0))[0]
                for k in range(threshold)]
    assert verdicts == [Check.BAD_CRC] * (threshold - 1) + [Check.WRONG_SESSION]  # a replay
    assert not rx.second_sender
    other = contract.feedback.sender_state(SESSION_A)
    verdicts = [rx.check(contract.feedback.frame_id, other.pack(k, 101.0, 1.0))[0]
                for k in range(threshold)]
    assert verdicts == [Check.FOREIGN_FRAME] * (threshold - 1) + [Check.SECOND_SENDER]
    assert rx.second_sender == {contract.feedback.frame_id}


@pytest.mark.parametrize("offset", range(16))
@pytest.mark.parametrize("pattern", ["alternate", "random"])
def test_interleaved_counter_streams_detected(contract, offset, pattern):
    """Two benches answering one host: their feedback counters interleave."""
    rng = np.random.default_rng(offset)
    rx = contract.host_receiver(session=SESSION_A)
    a, b = (contract.feedback.sender_state(SESSION_A) for _ in range(2))
    b.alive = offset
    fid = contract.feedback.frame_id
    verdicts = []
    for k in range(64):
        pick = (k % 2 == 0) if pattern == "alternate" else bool(rng.random() < 0.5)
        tx, w = (a, 150.0) if pick else (b, 151.0)
        verdicts.append(rx.check(fid, tx.pack(k, w, 2.0))[0])
    first = verdicts.index(Check.SECOND_SENDER)
    assert first < 48, verdicts
    assert set(verdicts[first:]) == {Check.SECOND_SENDER}  # sticky until reset
    rx.reset()
    assert rx.check(fid, a.pack(0, 150.0, 2.0))[0] == Check.OK


def test_one_sender_under_faults_is_never_a_second_sender(contract):
    """Drop, duplicate and reorder at 5 % each (the injector's worst test setting) over 50 000
    frames never look like a second sender."""
    rng = np.random.default_rng(11)
    rx = contract.host_receiver(session=SESSION_A)
    tx = contract.feedback.sender_state(SESSION_A)
    fid = contract.feedback.frame_id
    held = None
    for k in range(50_000):
        data = tx.pack(k, 150.0 + (k % 100) * 0.01, 2.0)
        r = rng.random(3)
        if r[0] < 0.05:
            continue
        out = [data, data] if r[1] < 0.05 else [data]
        if held is not None:
            out.append(held)
            held = None
        elif r[2] < 0.05:
            held = out.pop(0)
        for frame in out:
            assert rx.check(fid, frame)[0] != Check.SECOND_SENDER, k


def test_peer_restart_is_not_a_second_sender(contract):
    rx = contract.host_receiver(session=SESSION_A)
    fid = contract.feedback.frame_id
    tx = contract.feedback.sender_state(SESSION_A)
    for k in range(20):
        rx.check(fid, tx.pack(k, 150.0, 2.0))
    tx.alive = 9  # restarted somewhere else in its counter
    verdicts = [rx.check(fid, tx.pack(k, 150.0, 2.0))[0] for k in range(40)]
    assert Check.SECOND_SENDER not in verdicts


# ---------------------------------------------------------------------------- plausibility
def test_feedback_jump_refused(contract):
    """Forged feedback that makes w_en jump 167 -> 900 rad/s in one exchange is refused."""
    plaus = Plausibility(contract.feedback, 1e-3)
    assert plaus.check((10, 167.0, 12.0)) == (Check.OK, None)
    assert plaus.check((11, 900.0, 12.0)) == (Check.IMPLAUSIBLE, "w_en")
    assert plaus.check((12, 167.5, 12.1)) == (Check.OK, None)  # reference kept the last good one
    assert plaus.refused == {"w_en": 1}


def test_a_stray_that_passed_plausibility_does_not_refuse_the_genuine_stream(contract):
    """A random frame that passed E2E with values near enough (w_en within a 16-period
    allowance: half of random feedback) became the reference, and the genuine frames after it
    were refused against it: in lockstep the host waited for an answer it had refused."""
    plaus = Plausibility(contract.feedback, 1e-3)
    assert plaus.check((10, 167.0, 12.0)) == (Check.OK, None)
    assert plaus.check((200, 486.0, 300.0)) == (Check.OK, None)  # the stray: 16 periods' worth
    assert plaus.check((11, 165.5, 12.1)) == (Check.OK, None)  # against the frame before it
    assert plaus.check((12, 165.0, 12.2)) == (Check.OK, None)
    assert plaus.check((13, 900.0, 12.2)) == (Check.IMPLAUSIBLE, "w_en")  # a jump still is not


def test_forged_command_refused(contract):
    """A forged command tau_en = 100 N m, thr = 1 is never applied."""
    plaus = Plausibility(contract.command, 1e-3)
    assert plaus.check((0, 10.0, 200.0, 0.2))[0] == Check.OK
    assert plaus.check((1, 100.0, 200.0, 1.0)) == (Check.IMPLAUSIBLE, "tau_en")


def test_lost_frames_widen_the_allowance(contract):
    plaus = Plausibility(contract.feedback, 1e-3)
    plaus.check((250, 167.0, 12.0))
    # 30 rad/s in one exchange is too fast; after 10 lost exchanges (seq wraps) it is not
    assert check_rate(contract.feedback, (0, 167.0, 12.0), (1, 197.0, 12.0), 1e-3,
                      RateLimits()) == "w_en"
    assert plaus.check((4, 197.0, 12.0)) == (Check.OK, None)
    # but no frame may claim a longer gap than MAX_SEQ_GAP to widen its allowance: 21 periods
    # of the largest w_en rate after a 26-period gap are refused ...
    far = 4 + MAX_SEQ_GAP + 10
    assert plaus.check((far, 197.0 + 20_000 * 21e-3, 12.0)) == (Check.IMPLAUSIBLE, "w_en")
    # ... while a genuine frame after that gap (a host stall and its catch-up burst) passes, and
    # the reference moves on (before: refused as "seq", every later frame too: "bench lost")
    assert plaus.check((far, 198.0, 12.0)) == (Check.OK, None)
    assert plaus.check((far + 1, 198.5, 12.0)) == (Check.OK, None)


def test_genuine_fast_trajectory_passes(contract):
    """Signals moving at the largest rates of the scenario (prototype 19) never trip."""
    t = np.arange(0, 5.0, 1e-3)
    w_en = 300 + 1019 / (2 * np.pi * 2) * np.sin(2 * np.pi * 2 * t)  # peak rate 1019 rad/s^2
    tau_vd = 20 + 670 / (2 * np.pi * 5) * np.sin(2 * np.pi * 5 * t)
    plaus = Plausibility(contract.feedback, 1e-3)
    for k in range(len(t)):
        assert plaus.check((k % 256, w_en[k], tau_vd[k]))[0] == Check.OK


def test_random_frames_rarely_pass_e2e_and_never_plausibility(contract):
    """Random 0x100 frames (without checks, 2 of 2000 were applied). E2E alone still lets about
    1/455 through (CRC8 + 4-bit counter: the plain mode's limit); the rate check stops them."""
    rng = np.random.default_rng(5)
    rx = _bench_rx_in(contract, SESSION_A, n_commands=5)
    plaus = Plausibility(contract.command, 1e-3)
    plaus.check((4, 5.0, 100.0, 0.2))
    passed_e2e = applied = 0
    for _ in range(20_000):
        data = bytes(rng.integers(0, 256, size=8, dtype=np.uint8))
        check, _, values = rx.check(contract.command.frame_id, data)
        if check <= Check.SKIPPED_COUNTER:
            passed_e2e += 1
            applied += plaus.check(values)[0] == Check.OK
    assert passed_e2e < 20_000 / 200
    assert applied == 0


# ---------------------------------------------------------------------------- authenticated mode
KEY = bytes(range(32))


@pytest.fixture
def pair(contract):
    host, bench = Authenticator(KEY, contract), Authenticator(KEY, contract)
    host.set_session(SESSION_A)
    bench.set_session(SESSION_A)
    return host, bench


def test_auth_round_trip_and_fd_length(contract, pair):
    host, bench = pair
    fid = contract.command.frame_id
    for k in range(20):
        pdu = contract.command.encode(k, 5.0, 100.0, 0.2, alive=k & 15)
        frame = host.protect(fid, pdu)
        assert len(frame) == AUTH_FRAME_LENGTH
        assert bench.verify(fid, frame) == (Check.OK, pdu)


def test_auth_any_bit_flip_refused(contract, pair):
    host, bench = pair
    fid = contract.command.frame_id
    frame = host.protect(fid, contract.command.encode(0, 5.0, 100.0, 0.2))
    for bit in range(8 * AUTH_FRAME_LENGTH):
        bad = bytearray(frame)
        bad[bit // 8] ^= 1 << (bit % 8)
        assert bench.verify(fid, bytes(bad))[0] in (Check.BAD_MAC, Check.BAD_FRESHNESS)
    assert bench.verify(fid, frame)[0] == Check.OK


def test_auth_replay_and_reorder_refused(contract, pair):
    host, bench = pair
    fid = contract.control.frame_id
    frames = [host.protect(fid, contract.control.encode(int(Request.STOP), *CONFIG, 2, alive=i))
              for i in range(3)]
    assert bench.verify(fid, frames[1])[0] == Check.OK
    assert bench.verify(fid, frames[1])[0] == Check.BAD_FRESHNESS  # repeat
    assert bench.verify(fid, frames[0])[0] == Check.BAD_FRESHNESS  # older
    assert bench.verify(fid, frames[2])[0] == Check.OK


def test_auth_other_session_and_key_refused(contract, pair):
    _, bench = pair
    fid = contract.command.frame_id
    pdu = contract.command.encode(0, 5.0, 100.0, 0.2)
    old = Authenticator(KEY, contract, session=SESSION_B)
    assert bench.verify(fid, old.protect(fid, pdu))[0] == Check.BAD_MAC
    forger = Authenticator(bytes(32), contract, session=SESSION_A)
    assert bench.verify(fid, forger.protect(fid, pdu))[0] == Check.BAD_MAC
    assert bench.verify(fid, pdu)[0] == Check.BAD_LENGTH  # a plain frame in authenticated mode


def test_auth_old_session_offer_refused(contract, pair):
    host, bench = pair
    fid = contract.session_offer.frame_id
    pdu = contract.session_offer.encode(SESSION_B, 0)
    now = 1_800_000_000_000
    offer = host.protect(fid, pdu, now_ms=now)
    assert bench.verify(fid, offer, now_ms=now + 5)[0] == Check.OK
    late = host.protect(fid, pdu, now_ms=now + 10)
    assert bench.verify(fid, late, now_ms=now + OFFER_WINDOW_MS + 1000)[0] == Check.BAD_FRESHNESS
    fresh = Authenticator(KEY, contract)  # a bench started later, replaying the first offer
    assert fresh.verify(fid, offer, now_ms=now + 3_600_000)[0] == Check.BAD_FRESHNESS


def test_key_file_rules(tmp_path):
    path = tmp_path / "key"
    path.write_text(KEY.hex())
    os.chmod(path, 0o600)
    assert load_key(path) == KEY
    os.chmod(path, 0o644)
    with pytest.raises(AuthKeyError, match="readable by group or others"):
        load_key(path)
    os.chmod(path, stat.S_IRUSR)
    path.chmod(0o600)
    path.write_bytes(b"short")
    with pytest.raises(AuthKeyError, match=r"16\.\.64 bytes"):
        load_key(path)
    with pytest.raises(AuthKeyError, match="cannot read"):
        load_key(tmp_path / "missing")


@pytest.mark.timeout(10)
def test_a_device_key_file_is_refused_before_anything_is_read() -> None:
    """/dev/zero would be read until memory runs out: refused as no regular file at once."""
    with pytest.raises(AuthKeyError, match="expected a regular file"):
        load_key("/dev/zero")


@pytest.mark.timeout(10)
def test_a_fifo_key_file_is_refused_without_waiting_for_a_writer(tmp_path) -> None:
    fifo = tmp_path / "key.fifo"
    os.mkfifo(fifo, 0o600)
    with pytest.raises(AuthKeyError, match="expected a regular file"):
        load_key(fifo)


def test_a_large_key_file_is_refused_by_its_size_without_reading_it(tmp_path, monkeypatch) -> None:
    from hil.link import auth

    path = tmp_path / "key"
    path.write_bytes(b"0" * 10_000)
    path.chmod(0o600)
    reads = []
    monkeypatch.setattr(auth.os, "read", lambda fd, n: reads.append(n) or b"")
    with pytest.raises(AuthKeyError, match=r"at most 136 bytes .* got 10000"):
        load_key(path)
    assert not reads
