"""Tests of hil.link.contract: the DBC, the compiled codec against cantools, E2E checks,
quantisation."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from hil.link.contract import (
    Check,
    Contract,
    ContractError,
    E2EReceiver,
    Reason,
    Request,
    State,
    crc8_sae_j1850,
    load_contract,
)
from hil.link.errors import HilError

N_RANDOM = 2000


@pytest.fixture(scope="module")
def contract() -> Contract:
    return load_contract()


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20240611)


def _random_values(frame, rng, *, in_range=True):
    """Random application values for one frame (physical in nominal range, ints in range)."""
    values = []
    for name in frame.signals:
        lay = frame.layouts[name]
        if lay.is_physical:
            lo, hi = (lay.minimum, lay.maximum) if in_range else (lay.coding_min, lay.coding_max)
            values.append(float(rng.uniform(lo, hi)))
        else:
            values.append(int(rng.integers(int(lay.minimum), int(lay.maximum) + 1)))
    return values


def _cantools_encode(contract, frame, values, alive):
    """cantools encoding with our CRC put in (cantools knows nothing of E2E)."""
    msg = contract.db.get_message_by_frame_id(frame.frame_id)
    payload = dict(zip(frame.signals, values, strict=True))
    payload.update(crc=0, alive=alive)
    data = bytearray(msg.encode(payload, scaling=True, strict=True))
    return msg, data


# ---------------------------------------------------------------------------- DBC and CRC
def test_crc8_sae_j1850_check_value():
    # the catalogue check value of CRC-8/SAE-J1850
    assert crc8_sae_j1850(b"123456789") == 0x4B
    assert crc8_sae_j1850(b"") == 0x00


def test_packaged_dbc_layout(contract):
    assert contract.version == 2
    assert set(contract.frames) == {
        "HostSession",
        "HostControl",
        "HostCommand",
        "BenchFeedback",
        "HostStatus",
        "BenchStatus",
    }
    assert contract.command.signals == ("seq", "tau_en", "w_vd", "thr")
    assert contract.feedback.signals == ("seq", "w_en", "tau_vd")
    assert contract.command.sender == "Host" and contract.feedback.sender == "Bench"
    data_ids = [f.data_id for f in contract.frames.values()]
    assert len(set(data_ids)) == len(data_ids)
    for msg in contract.db.messages:
        assert msg.length == 8 and not msg.is_extended_frame and not msg.is_fd
    assert contract.dbc_text().startswith('VERSION "rths-motorcycle-contract-2"')
    assert load_contract() is contract  # compiled once per process


def test_enums_mirror_dbc_choices(contract):
    for frame, sig, enum in (
        ("HostStatus", "state", State),
        ("BenchStatus", "reason", Reason),
        ("HostControl", "request", Request),
    ):
        choices = contract.db.get_message_by_name(frame).get_signal_by_name(sig).choices
        assert {int(k): str(v) for k, v in choices.items()} == {
            int(m): m.name.lower() for m in enum
        }


def test_unknown_frame_name_lists_choices(contract):
    with pytest.raises(KeyError, match="expected one of"):
        contract["Nope"]


def test_broken_dbc_lists_every_problem(contract):
    text = contract.dbc_text()
    text = text.replace(' SG_ crc : 0|8@1+ (1,0) [0|255] "" Bench',
                        ' SG_ chk : 0|8@1+ (1,0) [0|255] "" Bench', 1)
    text = text.replace('VAL_ 257 w_en 4194303 "SNA" ;', "")
    text = text.replace('BA_ "E2EDataID" BO_ 1809 5905;', 'BA_ "E2EDataID" BO_ 1809 5904;')
    with pytest.raises(ContractError) as info:
        Contract.from_string(text)
    err = info.value
    assert isinstance(err, HilError) and isinstance(err, ValueError)
    joined = " | ".join(err.problems)
    assert 'Frame "HostControl": expected signal "crc" at 0|8' in joined
    assert 'Signal "w_en" in frame "BenchFeedback": a scaled signal needs an SNA value' in joined
    assert "E2EDataID 5904 already used by HostStatus" in joined
    assert len(err.problems) == 3


def test_unparsable_dbc_is_a_contract_error(contract):
    text = contract.dbc_text().replace("BO_ 256 HostCommand: 8 Host", "BO_ 256 HostCommand: 7 Host")
    with pytest.raises(ContractError, match="does not fit") as info:
        Contract.from_string(text)
    assert info.value.__cause__ is not None


# ---------------------------------------------------------------------------- vs cantools
@pytest.mark.parametrize(
    "name", ["HostControl", "HostCommand", "BenchFeedback", "HostStatus", "BenchStatus"]
)
def test_encode_matches_cantools(contract, rng, name):
    frame = contract[name]
    for i in range(N_RANDOM):
        values = _random_values(frame, rng)
        alive = i % 16
        ours = frame.encode(*values, alive=alive)
        _, theirs = _cantools_encode(contract, frame, values, alive)
        # cantools has no CRC: compare everything but byte 0, then check our CRC byte
        assert ours[1:] == bytes(theirs[1:]), (values, ours.hex(), theirs.hex())
        data_id = frame.data_id
        assert ours[0] == crc8_sae_j1850(bytes([data_id & 0xFF, data_id >> 8]) + ours[1:])


@pytest.mark.parametrize(
    "name", ["HostControl", "HostCommand", "BenchFeedback", "HostStatus", "BenchStatus"]
)
def test_decode_matches_cantools_on_random_payloads(contract, rng, name):
    """Random raw words (CRC fixed up), whole coding range: identical physical values."""
    frame = contract[name]
    msg = contract.db.get_message_by_frame_id(frame.frame_id)
    data_id = bytes([frame.data_id & 0xFF, frame.data_id >> 8])
    for _ in range(N_RANDOM):
        body = bytes(rng.integers(0, 256, 7, dtype=np.uint8))
        data = bytes([crc8_sae_j1850(data_id + body)]) + body
        check, alive, values = frame.decode(data)
        ref = msg.decode(data, decode_choices=False, scaling=True)
        assert alive == ref["alive"]
        assert check in (Check.OK, Check.OUT_OF_RANGE, Check.NAN_CODED)
        expect = Check.OK
        for name_, value in zip(frame.signals, values, strict=True):
            lay = frame.layouts[name_]
            raw = msg.decode(data, decode_choices=False, scaling=False)[name_]
            if lay.is_physical and raw == lay.sna_raw:
                assert math.isnan(value)
                expect = Check.NAN_CODED
                continue
            assert value == ref[name_]  # bit-exact: same formula raw * scale + offset
            if not lay.minimum <= value <= lay.maximum and expect < Check.OUT_OF_RANGE:
                expect = Check.OUT_OF_RANGE
        assert check == expect


def test_decode_roundtrip_dict(contract):
    data = contract.feedback.encode_dict({"seq": 7, "w_en": 100.0, "tau_vd": -12.5}, alive=5)
    check, alive, values = contract.feedback.decode_dict(data)
    assert (check, alive) == (Check.OK, 5)
    assert values == {"seq": 7, "w_en": 100.0, "tau_vd": -12.5}  # binary scales: exact


def test_encode_dict_reports_all_problems(contract):
    with pytest.raises(ContractError) as info:
        contract.command.encode_dict({"seq": 1, "tau_en": 0.0, "bogus": 1})
    assert len(info.value.problems) == 3  # w_vd, thr missing; bogus unknown


# ---------------------------------------------------------------------------- quantisation
def test_quantisation_error_bound(contract, rng):
    """|decode(encode(x)) - x| <= scale/2, and scale/2 is < 1e-4 of every nominal range."""
    for frame in (contract.command, contract.feedback):
        for name in frame.signals:
            lay = frame.layouts[name]
            if not lay.is_physical:
                continue
            half = lay.scale / 2
            assert half / (lay.maximum - lay.minimum) < 1e-4, name
            idx = frame.signals.index(name)
            worst = 0.0
            for _ in range(N_RANDOM):
                values = _random_values(frame, rng)
                _, _, out = frame.decode(frame.encode(*values))
                worst = max(worst, abs(out[idx] - values[idx]))
            assert worst <= half * (1 + 1e-9), (name, worst, half)


def test_quantisation_nrmse_on_realistic_signals(contract):
    """NRMSE (RMSE / (max - min) of the reference) of a 45 s, 1 kHz trajectory < 0.02 %.

    The trajectories use only a fraction of each nominal range (as the scenario does).
    """
    t = np.arange(45_000) * 1e-3
    shape = np.clip(np.sin(np.pi * t / 45.0), 0, None)
    trajectories = {
        "tau_en": 20.0 * shape - 2.0,
        "w_vd": 150.0 * shape,
        "thr": 0.5 * np.clip((t - 5) / 4, 0, 1) * np.clip((17 - t) / 4, 0, 1),
        "w_en": 90.0 + 400.0 * shape,
        "tau_vd": 60.0 * shape - 5.0,
    }
    for frame in (contract.command, contract.feedback):
        for name in frame.signals:
            if name == "seq":
                continue
            ref = trajectories[name]
            idx = frame.signals.index(name)
            args = [0.0] * len(frame.signals)
            got = np.empty_like(ref)
            for i, x in enumerate(ref):
                args[0] = i
                args[idx] = float(x)
                got[i] = frame.decode(frame.encode(*args))[2][idx]
            nrmse = np.sqrt(np.mean((got - ref) ** 2)) / (ref.max() - ref.min()) * 100
            assert nrmse < 0.02, (name, nrmse)  # [%]; the end-to-end budget is 0.05 %


def test_zero_is_exact(contract):
    _, _, values = contract.command.decode(contract.command.encode(0, 0.0, 0.0, 0.0))
    assert values == (0, 0.0, 0.0, 0.0)


# ---------------------------------------------------------------------------- special values
def test_nan_inf_and_saturation(contract):
    cmd = contract.command
    lay = cmd.layouts["tau_en"]
    check, _, values = cmd.decode(cmd.encode(0, math.nan, 1.0, 0.5))
    assert check == Check.NAN_CODED and math.isnan(values[1])
    check, _, values = cmd.decode(cmd.encode(0, math.inf, 1.0, 0.5))
    assert check == Check.OUT_OF_RANGE and values[1] == lay.coding_max
    check, _, values = cmd.decode(cmd.encode(0, -1e300, 1.0, 0.5))
    assert check == Check.OUT_OF_RANGE and values[1] == lay.coding_min
    # just outside the nominal range, inside the coding range: represented, flagged
    check, _, values = cmd.decode(cmd.encode(0, 100.5, 1.0, 0.5))
    assert check == Check.OUT_OF_RANGE and values[1] == pytest.approx(100.5, abs=lay.scale)
    # NaN dominates out of range
    check, _, _ = cmd.decode(cmd.encode(0, 500.0, math.nan, 0.5))
    assert check == Check.NAN_CODED


def test_integer_signals_wrap(contract):
    _, _, values = contract.command.decode(contract.command.encode(256 + 5, 0.0, 0.0, 0.0))
    assert values[0] == 5
    check, _, values = contract.host_status.decode(contract.host_status.encode(9, 0, 1, 0, 0, 0))
    assert check == Check.OUT_OF_RANGE and values[0] == 9  # state 9 is no State


# ---------------------------------------------------------------------------- E2E
@pytest.fixture
def bench_rx(contract) -> E2EReceiver:
    return contract.bench_receiver()


def _cmd(contract, alive, seq=0, tau=1.0):
    return contract.command.encode(seq, tau, 10.0, 0.2, alive=alive)


def test_e2e_ok_sequence(contract, bench_rx):
    tx = contract.command.sender_state()
    for k in range(40):  # wraps the alive counter twice
        check, frame, values = bench_rx.check(0x100, tx.pack(k, 1.0, 10.0, 0.2))
        assert check == Check.OK and frame is contract.command and values[0] == k
    assert bench_rx.lost == 0 and bench_rx.counts[Check.OK] == 40


def test_e2e_unknown_id(contract, bench_rx):
    assert bench_rx.check(0x7FF, bytes(8)) == (Check.UNKNOWN_ID, None, None)
    assert bench_rx.check(0x123, bytes(8))[0] == Check.UNKNOWN_ID


def test_e2e_bad_length(contract, bench_rx):
    assert bench_rx.check(0x100, _cmd(contract, 0)[:7])[0] == Check.BAD_LENGTH
    assert bench_rx.check(0x100, _cmd(contract, 0) + b"\0")[0] == Check.BAD_LENGTH


@pytest.mark.parametrize("bit", [0, 7, 8, 13, 30, 63])
def test_e2e_bad_crc_any_single_bit(contract, bench_rx, bit):
    data = bytearray(_cmd(contract, 3))
    data[bit // 8] ^= 1 << (bit % 8)
    assert bench_rx.check(0x100, bytes(data)) == (Check.BAD_CRC, contract.command, None)


def test_e2e_data_id_separates_frames(contract):
    """Same payload bytes under another frame's ID fail the CRC (data ID folded in)."""
    rx = contract.host_receiver()
    data = contract.bench_status.encode(1, 0, 0, 0, 0, 0)
    assert rx.check(contract.bench_status.frame_id, data)[0] == Check.OK
    rx2 = contract.bench_receiver()
    assert rx2.check(contract.host_status.frame_id, data)[0] == Check.BAD_CRC


def test_e2e_stale_counter_repeat_and_resync(contract, bench_rx):
    assert bench_rx.check(0x100, _cmd(contract, 4))[0] == Check.OK
    assert bench_rx.check(0x100, _cmd(contract, 4))[0] == Check.STALE_COUNTER  # repeated
    assert bench_rx.check(0x100, _cmd(contract, 5))[0] == Check.OK
    assert bench_rx.check(0x100, _cmd(contract, 3))[0] == Check.STALE_COUNTER  # old: resync
    # a restarted sender's next frame carries new values and is taken; the same bytes as a frame
    # already used are a replay and stay stale
    assert bench_rx.check(0x100, _cmd(contract, 4))[0] == Check.STALE_COUNTER
    assert bench_rx.check(0x100, _cmd(contract, 4, seq=1))[0] == Check.OK


def test_e2e_skipped_counter_accepted_and_counted(contract, bench_rx):
    assert bench_rx.check(0x100, _cmd(contract, 14))[0] == Check.OK
    check, _, values = bench_rx.check(0x100, _cmd(contract, 1))  # 15, 0 lost (wraps)
    assert check == Check.SKIPPED_COUNTER and check <= Check.SKIPPED_COUNTER  # accepted
    assert values is not None and bench_rx.lost == 2
    assert bench_rx.check(0x100, _cmd(contract, 2))[0] == Check.OK


def test_e2e_skipped_counter_rejected_by_policy(contract):
    rx = contract.bench_receiver(accept_skipped=False, max_delta=2)
    assert rx.check(0x100, _cmd(contract, 0))[0] == Check.OK
    assert rx.check(0x100, _cmd(contract, 2))[0] == Check.STALE_COUNTER
    assert rx.check(0x100, _cmd(contract, 6))[0] == Check.STALE_COUNTER  # beyond max_delta


def test_e2e_out_of_range_and_nan_after_counter(contract, bench_rx):
    assert bench_rx.check(0x100, _cmd(contract, 0))[0] == Check.OK
    assert bench_rx.check(0x100, _cmd(contract, 1, tau=150.0))[0] == Check.OUT_OF_RANGE
    assert bench_rx.check(0x100, _cmd(contract, 2, tau=math.nan))[0] == Check.NAN_CODED
    assert bench_rx.check(0x100, _cmd(contract, 3))[0] == Check.OK  # counter kept in step
    assert bench_rx.counts[Check.OUT_OF_RANGE] == 1 and bench_rx.counts[Check.NAN_CODED] == 1


def test_e2e_receiver_validates_max_delta(contract):
    with pytest.raises(ValueError, match=re.escape("max_delta: expected 1..14, got 15")):
        contract.host_receiver(max_delta=15)


def test_check_severity_order():
    accepted = [c for c in Check if c <= Check.SKIPPED_COUNTER]
    assert accepted == [Check.OK, Check.SKIPPED_COUNTER]


def test_a_new_session_never_shares_a_frame_s_crc_start_with_no_session(monkeypatch) -> None:
    """1 random session in ~256 per frame would give that frame its no-session CRC start: then
    the host's CONFIGURE would pass a bench that had refused the session. Such draws are
    redrawn."""
    from hil.link.contract import e2e

    contract = load_contract()
    control = contract.control
    colliding = next(s for s in range(1, 100_000)
                     if control.crc_start(s) == control.crc_start(e2e.NO_SESSION))
    draws = iter([colliding - 1, 0x1234ABCD - 1])  # randbelow(...) + 1 is the session
    monkeypatch.setattr(e2e.secrets, "randbelow", lambda _n: next(draws))
    session = e2e.new_session_id(contract.frames.values())
    assert session == 0x1234ABCD  # the colliding draw was refused
    assert all(f.crc_start(session) != f.crc_start(e2e.NO_SESSION)
               for f in contract.frames.values())
