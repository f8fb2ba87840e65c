"""The host's configuration: validated completely, problems named by field."""

from __future__ import annotations

import pytest

from hil.commands.host import FLAGS, in_flag_words
from hil.host.config import HostConfig, HostConfigError
from models.rom.configs import BRAKE_CONFIGS


@pytest.mark.parametrize("brakes", BRAKE_CONFIGS)
def test_every_brake_configuration_is_accepted(brakes) -> None:
    """The host takes its brake names from models.rom.configs (fom-reference included)."""
    HostConfig(brakes=brakes).validate()
    with pytest.raises(ValueError, match=r"brakes: expected fom\|fom-reference\|"):
        HostConfig(brakes="nope").validate()


def test_bad_configuration_names_the_field() -> None:
    with pytest.raises(ValueError, match=r"rate_hz: the period 1/rate must be a whole multiple"):
        HostConfig(rate_hz=3333.0).validate()
    with pytest.raises(ValueError, match=r"spawn_vps: a virtual bus links one process only"):
        HostConfig(bus="virtual:x", spawn_vps=True).validate()
    # the contract's 16-bit period_us [50, 50000] us and the 0.1 ms host step: [20, 10000] Hz
    with pytest.raises(ValueError, match=r"rate_hz: expected \[20, 10000\] Hz"):
        HostConfig(rate_hz=10.0).validate()
    with pytest.raises(ValueError, match=r"watchdog_ms: expected \(0, 255\] ms"):
        HostConfig(watchdog_ms=300.0).validate()
    with pytest.raises(ValueError, match=r"compensate: expected none\|linear\|quadratic"):
        HostConfig(compensate="cubic").validate()


def test_every_problem_is_listed_once() -> None:
    config = HostConfig(brakes="nope", duration=-1.0, pacing="slow", lockstep_timeout=0.0)
    with pytest.raises(HostConfigError) as err:
        config.validate()
    assert [name for name, _ in err.value.problems] == [
        "brakes", "duration", "pacing", "lockstep_timeout"]
    assert err.value.field == "brakes"
    assert config.problems() == err.value.problems


def test_the_command_line_names_its_flags(tmp_path) -> None:
    """hil-host reports a configuration problem under the flag that set the field, and a
    clash of two outputs names the other one's flag too."""
    same = tmp_path / "x.rrd"
    config = HostConfig(rate_hz=3333.0, inject_bench="drop=0.1", rerun_file=same,
                        log_frames=same)
    with pytest.raises(HostConfigError) as err:
        config.validate(names=FLAGS)
    text = in_flag_words(err.value)
    assert text.startswith("--exchange-rate: the period 1/rate must be a whole multiple")
    assert "; --inject-vps: only for a spawned bench" in text
    assert f"; --log-frames: {same} is also the --rerun file" in text
    assert err.value.field == "--exchange-rate"
    with pytest.raises(HostConfigError, match=r"log_frames: .* is also the rerun_file file"):
        config.validate()


def test_every_field_with_a_flag_is_mapped() -> None:
    from dataclasses import fields

    names = {f.name for f in fields(HostConfig)}
    assert set(FLAGS) <= names
