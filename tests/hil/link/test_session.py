"""Tests of hil.link.session: what a node's checks say about the other nodes on the bus."""

from __future__ import annotations

from hil.link.auth import Authenticator
from hil.link.contract import load_contract, new_session_id
from hil.link.session import SessionLink

KEY = bytes(range(32))


def _host_link(auth=None, session: int | None = None) -> SessionLink:
    contract = load_contract()
    link = SessionLink(contract.host_receiver(), (), auth)
    link.set_session(new_session_id(contract.frames.values()) if session is None else session)
    return link


def _valid_sessions(count: int) -> list[int]:
    """The first ``count`` session identifiers :func:`new_session_id` could draw: tests over
    random frames are reproducible only with the session fixed (it sets the CRC start)."""
    from hil.link.contract import NO_SESSION

    frames = load_contract().frames.values()
    found: list[int] = []
    session = 0
    while len(found) < count:
        session += 1
        if all(f.crc_start(session) != f.crc_start(NO_SESSION) for f in frames):
            found.append(session)
    return found


def test_a_bench_that_never_joined_is_named() -> None:
    contract = load_contract()
    link = _host_link()
    late = contract.bench_status.sender_state()  # no session: a bench started after the offer
    link.check(contract.bench_status.frame_id, late.pack(0, 1, 1, 0, 0, 0))  # INIT, POWER_ON
    report = link.bus_report()
    assert report["other_nodes"] == [
        "a second bench that never joined the current session (its power-on BenchStatus)"]
    assert report["checks"] == {"bad_crc": 1}


def test_a_second_host_in_the_session_is_named() -> None:
    contract = load_contract()
    link = _host_link()
    other = contract.command.sender_state(link.session)
    for k in range(8):
        link.check(contract.command.frame_id, other.pack(k, 0.0, 0.0, 0.0))
    report = link.bus_report()
    assert report["other_nodes"] == ["a second sender of frame 0x100 in the current session"]
    assert report["foreign_frames"] == {"0x100": 8}


def test_modes_that_differ_are_named_on_either_side() -> None:
    contract = load_contract()
    plain_bench = contract.bench_status.sender_state()
    frame = plain_bench.pack(0, 1, 1, 0, 0, 0)
    host = _host_link(Authenticator(KEY, contract))
    host.check(contract.bench_status.frame_id, frame)
    assert "--auth here, not there" in host.mismatch()
    other_key = Authenticator(bytes(32), contract)
    host.check(contract.bench_status.frame_id,
               other_key.protect(contract.bench_status.frame_id, frame))
    plain_host = _host_link()
    plain_host.check(contract.bench_status.frame_id,
                     other_key.protect(contract.bench_status.frame_id, frame))
    assert "--auth there, not here" in plain_host.mismatch()
    keyed = _host_link(Authenticator(KEY, contract))
    keyed.check(contract.bench_status.frame_id,
                other_key.protect(contract.bench_status.frame_id, frame))
    assert "keys differ" in keyed.mismatch()
    assert not _host_link().mismatch()


def test_noise_is_never_taken_for_another_mode() -> None:
    import numpy as np

    contract = load_contract()
    rng = np.random.default_rng(6)
    session = _valid_sessions(1)[0]
    keyed, plain = _host_link(Authenticator(KEY, contract), session), _host_link(session=session)
    for _ in range(2000):
        keyed.check(contract.feedback.frame_id, rng.integers(0, 256, 8, np.uint8).tobytes())
        plain.check(contract.feedback.frame_id, rng.integers(0, 256, 20, np.uint8).tobytes())
    # 2 registers in 256 pass as genuine: ~16 each; a mismatch is named on a handful
    assert keyed.modes["plain"] < 40 and plain.modes["authenticated"] < 40


def test_the_mode_decision_needs_a_counter_stream_not_lucky_frames() -> None:
    """Random 8-byte frames at an authenticated host pass the plain CRC now and then (about 16
    of 2000 on one ID) and are counted, but their alive counters are random: the evidence a
    decision rests on stays below the host's threshold, in each of 50 sessions (a run of
    MODE_EVIDENCE takes ~1e-5 per session). A plain bench's status stream builds it at once."""
    import numpy as np

    from hil.host.loop import MODE_EVIDENCE

    contract = load_contract()
    rng = np.random.default_rng(6)
    counted, strongest = 0, 0
    for session in _valid_sessions(50):
        keyed = _host_link(Authenticator(KEY, contract), session)
        for _ in range(2000):
            keyed.check(contract.feedback.frame_id, rng.integers(0, 256, 8, np.uint8).tobytes())
        counted += keyed.modes["plain"]
        strongest = max(strongest, keyed.mode_evidence)
    assert counted > 50 * 8 and 2 <= strongest < MODE_EVIDENCE
    sender = contract.bench_status.sender_state()
    stream = _host_link(Authenticator(KEY, contract))
    for _ in range(MODE_EVIDENCE):
        stream.check(contract.bench_status.frame_id, sender.pack(0, 1, 1, 0, 0, 0))
    assert stream.mode_evidence == MODE_EVIDENCE and "--auth here, not there" in stream.mismatch()
