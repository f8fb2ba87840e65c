"""Sessions end to end (host loop + bench node on a virtual bus): replays, forgeries, second nodes.

Each case fails without sessions and plausibility: a STOP replayed from an old frame log takes
the bench RUNNING -> READY (reported "bench lost"); a second emulator's feedback is half accepted
and the run called complete; forged feedback jumps are applied; there is no authenticated mode.
"""

from __future__ import annotations

import contextlib
import os
import time

import can
import numpy as np
import pytest

from hil.host.loop import BenchLostError, Host, HostConfig, HostResult
from hil.link.auth import Authenticator, load_key
from hil.link.bus import open_bus
from hil.link.contract import Reason, Request, State, load_contract
from hil.link.contract.repetition import REQUEST_REPEATS
from tests.faults.conftest import Tamper, after_exchange, wait_for
from tests.hil.conftest import bench_in_thread
from vps_emulator.node import EcvtNode

pytestmark = pytest.mark.timeout(90)
DURATION = 0.4


def _config(channel: str, **kw) -> HostConfig:
    return HostConfig(bus=f"virtual:{channel}", brakes="pce", duration=DURATION, pacing="fast",
                      sync="lockstep", lockstep_timeout=5.0, start_timeout=10.0, **kw)


def _bench(channel: str, auth=None, injector=None):
    """A lockstep bench on ``virtual:<channel>`` in a thread (tests/hil/conftest.py)."""
    return bench_in_thread(channel, auth=auth, injector=injector)


class _Recorder(can.Listener):
    """The frames on the bus, as a frame log holds them."""

    def __init__(self) -> None:
        self.frames: list[can.Message] = []

    def on_message_received(self, msg: can.Message) -> None:
        self.frames.append(msg)


def _run_with_a_third_node(channel: str, at: int, act, linear_rom_slots
                           ) -> tuple[HostResult, EcvtNode, tuple[State, Reason]]:
    """One run against a bench on ``virtual:<channel>``; after exchange ``at``, ``act(host,
    tap)`` sends from a third node on the bus. Returns the result, the bench node, and the
    bench's state and reason as the host left it (read before the bench thread is stopped:
    stopping it is an operator stop, which the bench reports as reason ``operator_stop``)."""
    tap = open_bus(f"virtual:{channel}")
    try:
        with _bench(channel) as node:
            with Host(_config(channel), linear_rom_slots) as host:
                with after_exchange(host, at, lambda: act(host, tap)):
                    result = host.run()
            # the host's closing STOP is handled in the bench thread: let it arrive
            wait_for(lambda: node.state != State.RUNNING, 5.0)
            ended = (node.state, node.reason)
    finally:
        tap.shutdown()
    return result, node, ended


#: the two runs' session identifiers, pinned: with random ones, 1 pair in 256 shares a frame's
#: 8-bit CRC start register, and then the old frames pass the CRC (the residual risk of the plain
#: mode, docs/security.md; --auth closes it), which made this test fail about once in a hundred
PINNED_SESSIONS = (0x0BAD_C0DE, 0x5EED_1234)


def test_stop_replayed_from_an_earlier_session_does_not_stop_the_bench(linear_rom_slots,
                                                                         monkeypatch):
    contract = load_contract()
    for frame in (contract.control, contract.command):  # the pinned pair is a distinguishable one
        first_start, second_start = (frame.crc_start(s) for s in PINNED_SESSIONS)
        assert first_start != second_start
    sessions = iter(PINNED_SESSIONS)
    monkeypatch.setattr("hil.host.loop.new_session_id", lambda *_: next(sessions))
    channel = "e2e-replay"
    tap = open_bus(f"virtual:{channel}")
    log = _Recorder()
    notifier = can.Notifier(tap, [log])
    try:
        with _bench(channel) as node:
            with Host(_config(channel), linear_rom_slots) as first:
                assert first.run().complete

            def stops() -> list[can.Message]:
                return [m for m in list(log.frames)
                        if m.arbitration_id == contract.control.frame_id
                        and contract.control.decode(bytes(m.data), contract.control.crc_start(
                            first.link.session))[2][0] == Request.STOP]

            # the notifier thread logs asynchronously: the STOP sent at close may come in late
            assert wait_for(lambda: bool(stops()), 5.0)  # the old log holds the first run's STOP
            old = [m for m in list(log.frames) if m.arbitration_id in (
                contract.control.frame_id, contract.command.frame_id)]

            def replay() -> None:
                for msg in old:  # every control frame and command of the old run, STOP included
                    tap.send(can.Message(arbitration_id=msg.arbitration_id, data=msg.data,
                                         is_extended_id=False))

            with Host(_config(channel), linear_rom_slots) as second, \
                    after_exchange(second, 100, replay):
                result = second.run()
    finally:
        notifier.stop()
        tap.shutdown()
    assert result.complete, result.reason
    assert (first.link.session, second.link.session) == PINNED_SESSIONS
    checks = node.counters.checks
    assert checks.get("bad_crc", 0) + checks.get("wrong_session", 0) >= len(old) - 1
    assert checks.get("wrong_session", 0) > 0


def test_second_emulator_on_the_bus_stops_the_run_naming_it(linear_rom_slots):
    """Without the second-sender check: complete=true with 3892 of 9978 feedback frames from the
    other bench."""
    channel = "e2e-two-benches"
    with _bench(channel), _bench(channel), Host(_config(channel), linear_rom_slots) as host:
        try:  # found during the handshake (raised) or at the first exchanges (the result)
            result = host.run()
            assert not result.complete
            reason = result.reason
        except BenchLostError as err:
            reason = str(err)
    assert "a second bench is on bus" in reason or "second_node" in reason, reason


def _late_ready(frames: int):
    """A second bench's READY in our session (its answer to our CONFIGURE, late), ``frames``
    times with its counter going on, from a third node mid-run."""
    contract = load_contract()

    def act(host: Host, tap: can.BusABC) -> None:
        frame = contract.bench_status
        tx = frame.sender_state(host.link.session)
        for heartbeat in range(frames):
            data = tx.pack(int(State.READY), int(Reason.HOST_REQUEST), heartbeat, 0, 0, 0)
            tap.send(can.Message(arbitration_id=frame.frame_id, data=data, is_extended_id=False))
    return act


def test_a_lone_ready_from_a_third_node_is_counted_and_not_taken_for_ours(linear_rom_slots):
    """One READY in our session from another node: our bench counts a foreign frame of its
    own ID (one frame is no evidence of a second bench); the host does not stop with "left
    running" (the genuine bench's next status says RUNNING)."""
    result, node, _ = _run_with_a_third_node("e2e-late-ready", 100, _late_ready(1),
                                          linear_rom_slots)
    assert result.complete, result.reason
    assert node.counters.checks.get("foreign_frame") == 1 and node.state == State.READY


def test_a_second_bench_s_ready_stream_is_a_second_bench(linear_rom_slots, monkeypatch):
    """Enough frames of one sender in our session: our bench reports second_node; the host
    waits for that instead of stopping at once with "left running"."""
    # the bench here is a thread of the host's process, behind the host's GIL on a shared
    # machine: the host's 20 ms wait for the bench's word lost that race under a loaded test
    # run, so the wait is long here; what is tested is that the host waits and then names it
    monkeypatch.setattr("hil.host.loop.LEFT_RUNNING_CONFIRM_NS", 2_000_000_000)
    threshold = load_contract().bench_receiver().evidence.rule.threshold
    result, node, _ = _run_with_a_third_node("e2e-late-readies", 100, _late_ready(threshold),
                                          linear_rom_slots)
    assert not result.complete
    assert "second_node" in result.reason and "left running" not in result.reason, result.reason
    assert node.state == State.FAULT


def test_idle_emulator_joining_mid_run_does_not_disturb_it(linear_rom_slots):
    """A bench started later has no session (it never saw our offer): its status frames are of
    another session to us, ours to it; it never runs, the run goes on."""
    channel = "e2e-two-benches-late"
    ref: list[contextlib.ExitStack] = []

    def second_bench() -> None:
        stack = contextlib.ExitStack()
        stack.enter_context(_bench(channel)).send_status()  # as vps-emulator does at start
        ref.append(stack)

    try:
        with _bench(channel), Host(_config(channel), linear_rom_slots) as host, \
                after_exchange(host, 100, second_bench):
            result = host.run()
    finally:
        for stack in ref:
            stack.close()
    assert result.complete, result.reason
    # it is named all the same (before: nothing said a second bench was there)
    assert result.bus["other_nodes"] == [
        "a second bench that never joined the current session (its power-on BenchStatus)"]
    assert "never joined" in str(result.summary()["bus"])


def test_second_host_in_another_session_does_not_disturb_the_run(linear_rom_slots):
    """Its frames fail our session's CRC: the bench ignores them, the run goes on (and a second
    host that starts later is refused before it sends anything: tests/vps_emulator)."""
    contract = load_contract()
    channel = "e2e-two-hosts"
    other = open_bus(f"virtual:{channel}")

    def other_host() -> None:  # another host's command stream (its own session)
        tx = contract.command.sender_state(0x5EC0DD)
        for k in range(5):
            other.send(can.Message(arbitration_id=contract.command.frame_id,
                                   data=tx.pack(k, 0.0, 0.0, 0.0), is_extended_id=False))

    try:
        with _bench(channel) as node, Host(_config(channel), linear_rom_slots) as host, \
                after_exchange(host, 50, other_host):
            result = host.run()
    finally:
        other.shutdown()
    assert result.complete, result.reason
    assert host.other_session_frames == 5 and node.counters.applied == round(DURATION * 1000)


def _intruder(frames: int):
    """A node that knows the session (a forger) and sends ``frames`` HostStatus frames in it:
    someone commands *our* bench."""
    contract = load_contract()

    def act(host: Host, other: can.BusABC) -> None:
        tx = contract.host_status.sender_state(host.link.session)
        for _ in range(frames):
            other.send(can.Message(arbitration_id=contract.host_status.frame_id,
                                   data=tx.pack(2, 0, 1, 0, 0, 0), is_extended_id=False))
    return act


def test_host_frames_in_our_session_from_another_node_stop_the_run(linear_rom_slots):
    rule = load_contract().host_receiver().evidence.rule
    result, _, _ = _run_with_a_third_node("e2e-same-session", 50, _intruder(rule.threshold),
                                       linear_rom_slots)
    assert not result.complete
    assert "another node sends host frames in this run's session" in result.reason


def test_one_host_frame_in_our_session_is_counted_not_a_stop(linear_rom_slots):
    """One CRC-passing frame is what random bytes give once in 256: counted, not a second host
    (before the evidence rule it stopped the run)."""
    result, _, _ = _run_with_a_third_node("e2e-one-frame", 50, _intruder(1), linear_rom_slots)
    assert result.complete, result.reason
    assert result.bus["foreign_frames"] == {"0x710": 1}
    assert result.bus["checks"].get("foreign_frame") == 1


def _noise_frames(frame_ids, per_id: int, seed: int) -> list[tuple[int, bytes]]:
    """The random frames, in the order they are sent (``per_id`` rounds over ``frame_ids``)."""
    rng = np.random.default_rng(seed)
    return [(fid, rng.integers(0, 256, 8, np.uint8).tobytes())
            for _ in range(per_id) for fid in frame_ids]


def _noise(frame_ids, per_id: int, seed: int):
    frames = _noise_frames(frame_ids, per_id, seed)

    def act(host: Host, other: can.BusABC) -> None:
        for fid, data in frames:
            other.send(can.Message(arbitration_id=fid, is_extended_id=False, data=data))
    return act


def test_random_frames_on_every_frame_id_are_counted_and_the_run_completes(linear_rom_slots):
    """Random payloads on every host and bench frame ID (about 1 in 256 passes the CRC): before
    the evidence rule the host stopped ("another node sends host frames") or the bench faulted
    (second_node) at the first that passed; later a stray that passed took the genuine stream's
    counter slot (or its plausibility reference, or its stream head) and the next genuine
    command or feedback was refused: in lockstep, "bench did not answer command k". Then a
    HostControl frame of the noise that passed the CRC as a STOP or RESET was acted on (15.6 %
    of sessions let one of this noise through; the sessions had to be pinned): a request is now
    acted on only when two of its repeated frames agree (hil.link.contract.repetition), so the
    session is the host's own random one. Which stray takes which counter slot varies from run
    to run (the noise thread interleaves with the exchanges as it is scheduled)."""
    contract = load_contract()
    ids = sorted(contract.by_id)
    result, node, ended = _run_with_a_third_node("e2e-noise", 50, _noise(ids, 400, 23),
                                                 linear_rom_slots)
    assert result.complete, result.reason
    host_own = {f"0x{c.frame_id:03X}" for c in contract.frames.values() if c.sender == "Host"}
    assert set(result.bus["foreign_frames"]) == host_own
    assert sum(result.bus["foreign_frames"].values()) == 400 * len(host_own)
    assert result.bus["other_nodes"] == []
    assert ended == (State.READY, Reason.HOST_REQUEST)
    assert node.counters.checks.get("bad_crc", 0) > 300


def test_a_lone_fault_status_in_the_session_is_not_believed(linear_rom_slots):
    """BenchStatus frames that pass every check of the session and say FAULT, each alone (their
    counters never one or two apart): what random frames that pass the CRC look like. Before, the
    host believed the first it accepted ("bench entered fault ... at exchange 100"); a state
    change is now believed when two status frames in a row agree, as the bench repeats it."""
    contract = load_contract()
    status = contract.bench_status

    def lone_faults(host: Host, other: can.BusABC) -> None:
        for alive in (0, 8, 3, 11, 6):  # consecutive ones 5 or 8 apart: no two agree
            data = status.encode(int(State.FAULT), int(Reason.CONFIG_INVALID), 1, 0, 0, 0,
                                 alive=alive, crc=status.crc_start(host.link.session))
            other.send(can.Message(arbitration_id=status.frame_id, data=data,
                                   is_extended_id=False))

    result, node, _ = _run_with_a_third_node("e2e-lone-fault", 100, lone_faults,
                                             linear_rom_slots)
    assert result.complete, result.reason
    assert node.counters.applied == round(DURATION * 1000)


def test_a_stray_feedback_before_the_bench_answers_costs_nothing(linear_rom_slots, monkeypatch):
    """A frame of the feedback ID in the run's session reaches the host before the bench's
    answer to command -1 (what a random frame that passes the CRC is, on a bus with another
    sender): its alive counter 5 made the genuine answer's 0 'stale' and the lockstep host
    waited out its start timeout ("bench did not reach running"). Feedback before the bench's
    first answer is not the bench's: the receiver starts its stream at the genuine frame."""
    contract = load_contract()
    session = PINNED_SESSIONS[1]
    monkeypatch.setattr("hil.host.loop.new_session_id", lambda *_: session)
    feedback = contract.feedback
    stray = feedback.encode(100, 1500.0, 10.0, alive=5, crc=feedback.crc_start(session))
    channel = "e2e-stray-feedback"
    tap = open_bus(f"virtual:{channel}")
    try:
        with _bench(channel) as node, Host(_config(channel), linear_rom_slots) as host:
            tap.send(can.Message(arbitration_id=feedback.frame_id, data=stray,
                                 is_extended_id=False))
            result = host.run()
    finally:
        tap.shutdown()
    assert result.complete, result.reason
    assert node.counters.applied == round(DURATION * 1000)


def test_bench_leaving_running_is_reported_as_what_it_did(linear_rom_slots):
    """A STOP the host did not send (from a node that knows the session): not 'bench lost'."""
    contract = load_contract()
    channel = "e2e-left-running"
    ref: list[Host] = []

    def stop_from_inside() -> None:  # repeated as a host repeats it: the bench acts on it
        host = ref[0]
        for k in range(REQUEST_REPEATS):
            data = contract.control.encode(int(Request.STOP), 0.003, 1000, 3, contract.version,
                                           alive=host._tx_ctl.alive + k,
                                           crc=contract.control.crc_start(host.link.session))
            host.bus.send(can.Message(arbitration_id=contract.control.frame_id, data=data,
                                      is_extended_id=False))

    with _bench(channel) as node, Host(_config(channel), linear_rom_slots) as host:
        ref.append(host)
        with after_exchange(host, 100, stop_from_inside):
            result = host.run()
    assert not result.complete
    assert "bench left running" in result.reason and "ready (host_request)" in result.reason, \
        result.reason
    assert "bench lost" not in result.reason
    assert node.state == State.READY


def test_forged_feedback_jump_is_refused(linear_rom_slots):
    """Forged feedback made w_en jump 167 -> 900 rad/s in one exchange. Here a frame
    in the session, with a fresh counter (it passes E2E), goes out just before the genuine
    feedback of exchange 100 (the bench's own injector puts it there, so it is deterministic
    and the bench does not take it for a second bench)."""
    contract = load_contract()
    channel = "e2e-forged-feedback"
    forged = Tamper(contract.feedback, {100: [("out_of_range", (99, 900.0, 10.0))]})
    with _bench(channel, injector=forged), Host(_config(channel), linear_rom_slots) as host:
        result = host.run()
    assert forged.inserted == {"out_of_range": 1}
    assert result.complete, result.reason
    assert host.fb_implausible == 1
    assert result.summary()["checks"]["implausible"] == 1
    assert result.signals["w_en"].max() < 900.0


@pytest.fixture
def key_file(tmp_path):
    path = tmp_path / "bench.key"
    path.write_text(os.urandom(32).hex())
    path.chmod(0o600)
    return path


def test_authenticated_run_completes_and_plain_frames_do_nothing(linear_rom_slots, key_file):
    contract = load_contract()
    channel = "e2e-auth"
    rogue = open_bus(f"virtual:{channel}")
    ref: list[Host] = []

    def forge() -> None:  # plain frames with the right session and counters: no MAC
        host = ref[0]
        data = contract.control.encode(int(Request.STOP), 0.003, 1000, 3, contract.version,
                                       alive=host._tx_ctl.alive,
                                       crc=contract.control.crc_start(host.link.session))
        rogue.send(can.Message(arbitration_id=contract.control.frame_id, data=data,
                               is_extended_id=False))

    auth = Authenticator(load_key(key_file), contract)
    try:
        with _bench(channel, auth=auth) as node, \
                Host(_config(channel, auth=key_file), linear_rom_slots) as host:
            ref.append(host)
            with after_exchange(host, 100, forge):
                result = host.run()
    finally:
        rogue.shutdown()
    assert result.complete, result.reason
    assert node.counters.checks.get("bad_length", 0) >= 1  # the plain STOP, refused
    assert node.counters.applied == round(DURATION * 1000)


def test_auth_key_problems_refused_before_anything_starts(tmp_path, linear_rom_slots):
    from hil.link.errors import ConfigError

    loose = tmp_path / "loose.key"
    loose.write_text("00" * 32)
    loose.chmod(0o644)
    with pytest.raises(ConfigError, match=r"auth.*readable by group or others"):
        _config("e2e-auth-bad", auth=loose).validate()


def test_forged_bench_status_of_no_session_does_not_stop_the_host(linear_rom_slots):
    """One forged BenchStatus SAFE_STOP (no session) never stops the host ("watchdog")."""
    contract = load_contract()
    channel = "e2e-forged-status"
    rogue = open_bus(f"virtual:{channel}")
    tx = contract.bench_status.sender_state()  # a naive forger: no session

    def forge() -> None:
        for _ in range(5):
            rogue.send(can.Message(arbitration_id=contract.bench_status.frame_id,
                                   data=tx.pack(int(State.SAFE_STOP), 3, 1, 0, 0, 0),
                                   is_extended_id=False))

    try:
        with _bench(channel), Host(_config(channel), linear_rom_slots) as host, \
                after_exchange(host, 100, forge):
            result = host.run()
    finally:
        rogue.shutdown()
    assert result.complete, result.reason
    checks = result.summary()["checks"]
    assert checks.get("bad_crc", 0) + checks.get("wrong_session", 0) == 5


def test_a_refused_session_stops_the_host_with_that_reason(linear_rom_slots, monkeypatch):
    """A bench refuses a stale offer (issued an hour off its clock): it answers in the offering
    host's session, and the host stops at once with "bench refused the session", not after its
    start timeout with "bench did not reach ready"."""
    channel = "e2e-refused"
    with _bench(channel) as node:
        monkeypatch.setattr("hil.host.loop.offer_stamp", lambda: (int(time.time()) + 3600) % 65536)
        with Host(_config(channel), linear_rom_slots) as host:
            # the refusal's reason, not the start timeout's ("did not reach ready"): stopped
            # on the bench's answer, without a wall-clock bound in the test
            with pytest.raises(BenchLostError, match="bench refused the session on virtual:"
                                                     "e2e-refused: the offer was stale"):
                host.run()
        assert node.counters.offers_refused >= 1 and node.state == State.INIT


def _other_key(tmp_path):
    path = tmp_path / "other.key"
    path.write_text(os.urandom(32).hex())
    path.chmod(0o600)
    return path


@pytest.mark.parametrize(("host_key", "bench_key", "words"), [
    ("other", "bench", "the nodes' --auth keys differ"),
    (None, "bench", "--auth there, not here"),
    ("bench", None, "--auth here, not there"),
])
def test_a_mode_mismatch_is_named_on_both_sides_within_the_handshake(
        linear_rom_slots, key_file, tmp_path, caplog, host_key, bench_key, words):
    """Before: a 30 s wait, then "bench did not reach ready ... (is vps-emulator running on
    that bus?)", and the bench said nothing about the frames it refused."""
    from hil.link.errors import ConfigError

    keys = {"bench": key_file, "other": _other_key(tmp_path), None: None}
    channel = f"e2e-mode-{host_key}-{bench_key}"
    bench_auth = Authenticator(load_key(keys[bench_key]), load_contract()) if bench_key else None
    started = time.monotonic()
    with caplog.at_level("WARNING", logger="vps_emulator.node"), \
            _bench(channel, auth=bench_auth), \
            Host(_config(channel, auth=keys[host_key]), linear_rom_slots) as host, \
            pytest.raises(ConfigError, match="runs another mode") as info:
        host.run()
    assert time.monotonic() - started < 10.0  # the start timeout: named well before it
    mirrored = {"the nodes' --auth keys differ": "keys differ",
                "--auth there, not here": "--auth here, not there",
                "--auth here, not there": "--auth there, not here"}
    assert words in str(info.value) and info.value.field == "auth"
    assert mirrored[words] in caplog.text  # the bench's side, in its log
