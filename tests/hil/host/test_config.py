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


def test_a_real_can_bus_that_cannot_carry_the_rate_is_refused() -> None:
    """Two 8-byte frames per exchange at 5 kHz need 1.48x a classic 1 Mbit/s bus."""
    with pytest.raises(HostConfigError) as err:
        HostConfig(bus="socketcan:can0", rate_hz=5000.0).validate(names=FLAGS)
    assert err.value.field == "--exchange-rate"
    assert "1 Mbit/s classic CAN" in str(err.value) and "cannot carry" in str(err.value)
    HostConfig(bus="socketcan:can0", rate_hz=1000.0).validate()  # 30 %: accepted
    HostConfig(bus="socketcan:can0,fd=true", rate_hz=5000.0).validate()  # CAN FD carries it


def test_a_simulated_bus_is_told_what_a_real_one_would_carry() -> None:
    config = HostConfig(bus="udp_multicast:ff01::7079:7468:6f6e,port=47100", rate_hz=5000.0)
    config.validate()  # no bit timing: not refused
    load, real = config.bus_budget()
    assert not real and load.load > 1.0 and "cannot carry" in load.verdict()
    load, real = HostConfig(bus="socketcan:can0,bitrate=500000", rate_hz=1250.0).bus_budget()
    assert real and load.kind == "0.5 Mbit/s classic CAN" and 0.7 < load.load <= 1.0
    assert "little margin" in load.verdict()


def test_a_cpu_outside_the_allowed_ones_is_refused_naming_the_flag() -> None:
    with pytest.raises(HostConfigError, match=r"--cpu: expected auto\|none or one of the CPUs"):
        HostConfig(cpu="99").validate(names=FLAGS)
    with pytest.raises(HostConfigError, match="--cpu"):
        HostConfig(cpu="first").validate(names=FLAGS)
    HostConfig(cpu="auto").validate()
    assert HostConfig(cpu="none").loop_cpus() is None
    assert HostConfig(cpu="auto", pacing="fast", sync="lockstep").loop_cpus() is None
