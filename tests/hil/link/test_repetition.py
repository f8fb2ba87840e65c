"""Tests of hil.link.contract.repetition: state-changing events believed in agreement."""

from __future__ import annotations

import numpy as np
import pytest

from hil.link.contract import Check, load_contract
from hil.link.contract.codec import alive_counter
from hil.link.contract.repetition import REQUEST_REPEATS, STATE_CHANGE_REPEATS, Agreement


@pytest.mark.parametrize(("step", "agrees"), [(0, False), (1, True), (2, True), (3, False),
                                              (15, False)])
def test_counters_agree_within_one_repetition(step, agrees) -> None:
    agreement = Agreement(REQUEST_REPEATS)
    agreement.agrees(14, "stop")
    assert agreement.agrees((14 + step) % 16, "stop") is agrees


def test_what_the_frames_say_must_be_the_same_and_of_one_session() -> None:
    agreement = Agreement(STATE_CHANGE_REPEATS)
    agreement.agrees(3, ("fault", "watchdog"))
    assert not agreement.agrees(4, ("fault", "config_invalid"))
    assert agreement.agrees(5, ("fault", "config_invalid"))
    agreement.reset()
    assert not agreement.agrees(6, ("fault", "config_invalid"))


def test_a_stray_between_two_frames_of_a_repetition_costs_nothing() -> None:
    agreement = Agreement(REQUEST_REPEATS)
    said = [agreement.agrees(alive, what) for alive, what in
            [(0, "configure"), (9, "noise"), (1, "configure"), (2, "configure")]]
    assert said == [False, False, False, True]


def test_random_control_frames_never_agree() -> None:
    """400 000 random HostControl payloads through a bench's receiver in a session (about 3 100
    pass the CRC, 47 every check): none agrees with the frame accepted before it."""
    contract = load_contract()
    rx = contract.bench_receiver(session=0x5EED_1234)
    agreement = Agreement(REQUEST_REPEATS)
    rng = np.random.default_rng(3)
    fid = contract.control.frame_id
    accepted = agreed = 0
    for data in rng.integers(0, 256, (400_000, 8), np.uint8):
        pdu = data.tobytes()
        check, _, values = rx.check(fid, pdu)
        if check <= Check.SKIPPED_COUNTER:
            accepted += 1
            agreed += agreement.agrees(alive_counter(pdu), tuple(values))
    assert accepted > 40 and agreed == 0
