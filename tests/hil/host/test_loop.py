"""The host over the bus: lockstep reproduces the offline run; outputs and summaries."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from hil.host.loop import HOST_PHASES, Host, HostConfig
from hil.host.recording.hdf5 import read_recording
from hil.host.signals import TABLE4_SIGNALS
from hil.link.bus import AUTO_GROUP, AUTO_PORT
from hil.offline.simulate import simulate
from models.parameters import PrototypeParameters
from models.rom.metrics import nrmse_pct
from tests.hil.conftest import bench_in_thread

FOM = (("fom", None), ("fom", None))
#: the scenario's launch: clutch engagement at ~6.8 s, acceleration, ratio change
LAUNCH_S = 9.0

JSON_FIELDS = ("steps", "complete", "deadline_misses", "frames_sent", "frames_received",
               "frames_lost", "frames_rejected", "rtt_us", "feedback_age_periods",
               "compute_us", "lateness_us")


@pytest.fixture(scope="module")
def offline_launch():
    return simulate(PrototypeParameters.nominal(), "fom", duration=LAUNCH_S, slots=FOM)


@pytest.mark.slow  # the whole 45 s scenario (~20 s); tests/hil/test_testing.py runs 6 s of it
@pytest.mark.timeout(300)
def test_lockstep_over_virtual_bus_reproduces_offline(virtual_channel, tmp_path,
                                                      linear_rom_slots) -> None:
    """The whole 45 s scenario: launch, cruise, braking, coasting (ROM-cost brakes)."""
    offline = simulate(PrototypeParameters.nominal(), "pce", duration=45.0, slots=linear_rom_slots)
    config = HostConfig(bus=f"virtual:{virtual_channel}", brakes="pce", duration=45.0,
                        pacing="fast", sync="lockstep", out=tmp_path / "bus.h5")
    with bench_in_thread(virtual_channel), Host(config, linear_rom_slots) as host:
        result = host.run()
    assert result.complete, result.reason
    summary = result.summary()
    for key in JSON_FIELDS:
        assert key in summary
    assert summary["frames_lost"] == 0 and summary["frames_rejected"] == 0
    assert summary["feedback_age_periods"]["max"] == 1  # lockstep: always the fresh feedback
    assert offline.signals["v"].max() > 12.0  # the run really drives and brakes
    assert offline.signals["tau_fw"].max() > 20.0
    for name in (*TABLE4_SIGNALS, "tau_rw", "tau_fw"):
        ref, bus = offline.signals[name], result.signals[name]
        assert ref.shape == bus.shape
        assert nrmse_pct(ref, bus) < 0.1, name
    data, attrs = read_recording(tmp_path / "bus.h5")
    assert attrs["complete"] is True
    assert data["t"].shape == offline.signals["t"].shape
    assert data["v"][-1] == pytest.approx(result.signals["v"][-1])


@pytest.mark.timeout(300)
def test_two_processes_over_the_auto_bus(offline_launch, tmp_path) -> None:
    """hil-host spawns vps-emulator; the pair gets the auto group on a port of its own."""
    out = tmp_path / "run.h5"
    proc = subprocess.run(
        [sys.executable, "-m", "hil.commands.host", "--bus", "auto", "--spawn-vps", "--sync",
         "lockstep", "--pacing", "fast", "--brakes", "fom", "--duration", str(LAUNCH_S),
         "--out", str(out), "--json", "--quiet"],
        capture_output=True, text=True, timeout=280, check=False)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["complete"] is True
    assert summary["steps"] == round(LAUNCH_S * 1000) + 1
    # the bench's power-on status (sent before it joins our session) is an announcement, not a
    # rejected frame; nothing else fails its checks on a clean bus
    assert summary["frames_rejected"] == 0 and set(summary["checks"]) == {"ok"}, summary
    # where the exchanges' time went, phase by phase; lockstep waits for each reply
    phases = summary["phases_us"]
    assert list(phases) == [*HOST_PHASES, "total"]
    assert all(p["p50"] >= 0 and p["p99"] >= p["p50"] for p in phases.values()), phases
    assert phases["reply_wait"]["p50"] > 0
    assert summary["writer_calls_forced"] == 0  # fast pacing: no quiet windows to wait for
    assert phases["total"]["p50"] >= phases["model"]["p50"] + phases["reply_wait"]["p50"]
    # the spawned bench's own summary: it stepped once per command and stopped on our STOP
    bench = summary["bench_summary"]
    assert bench["steps"] == round(LAUNCH_S * 1000) and bench["state"] == "ready", bench
    assert bench["exit_code"] == 0
    # the auto bus carries CAN FD: every tenth exchange's two frames went as one each way
    containers = round(LAUNCH_S * 1000) // 10
    assert summary["bus"]["containers"] == {"sent": containers, "received": containers}
    assert bench["containers"] == {"sent": containers, "received": containers}
    data, attrs = read_recording(out)
    assert attrs["complete"] is True and attrs["source"] == "hil-host"
    assert attrs["bus"].startswith(f"udp_multicast:{AUTO_GROUP},port=")
    assert not attrs["bus"].endswith(f"port={AUTO_PORT}")  # not the shared auto port
    assert f"hil-host: bus {attrs['bus']}" in proc.stderr
    assert offline_launch.signals["v"].max() > 2.0  # the window covers the launch
    for name in TABLE4_SIGNALS:
        assert nrmse_pct(offline_launch.signals[name], data[name]) < 0.1, name


@pytest.mark.realtime
@pytest.mark.timeout(120)
def test_realtime_free_run_summary(virtual_channel, tmp_path, linear_rom_slots) -> None:
    """A short real-time run with a free-running bench: every exchange accounted for.

    A wall-clock verdict (the run completes only if no stall outlasts the loss limit): the
    ``realtime`` marker; its deterministic twin is
    :func:`test_lockstep_run_accounts_for_every_frame`."""
    config = HostConfig(bus=f"virtual:{virtual_channel}", brakes="pce", duration=1.0,
                        pacing="realtime", sync="free", max_feedback_loss=50,
                        watchdog_periods=50,
                        rerun_file=tmp_path / "run.rrd", log_frames=tmp_path / "frames.blf")
    with bench_in_thread(virtual_channel, mode="free", pacing="realtime") as bench, \
            Host(config, linear_rom_slots) as host:
        result = host.run()
    s = result.summary()
    assert result.complete, result.reason
    # the free-running bench's periods that stepped, phase by phase
    bench_phases = bench.phases.summary()
    assert list(bench_phases) == ["receive", "model", "send", "total"]
    assert bench.phases.periods >= 900 and bench_phases["model"]["p50"] > 0, bench_phases
    assert s["steps"] == 1001
    assert s["frames_sent"] >= 1000
    # every command is either answered, still in flight, or counted as unanswered
    assert s["commands_unanswered"] + result.delays["answered"] + 1 >= 1000
    # nothing is lost on an in-process bus: unanswered commands were overtaken, not lost
    assert s["frames_lost"] == 0
    assert (tmp_path / "run.rrd").stat().st_size > 0
    import can

    frames = list(can.BLFReader(str(tmp_path / "frames.blf")))
    assert len(frames) >= s["frames_sent"]
    # HostStatus (0x710) every 10 exchanges, as the DBC's GenMsgCycleTime says
    status = [f for f in frames if f.arbitration_id == 0x710]
    assert len(status) == 100


@pytest.mark.timeout(120)
def test_lockstep_run_accounts_for_every_frame(virtual_channel, tmp_path,
                                               linear_rom_slots) -> None:
    """The deterministic twin of the real-time summary test: fast lockstep, every command
    answered, every frame in the log, HostStatus every 10 exchanges."""
    import can

    config = HostConfig(bus=f"virtual:{virtual_channel}", brakes="pce", duration=1.0,
                        pacing="fast", sync="lockstep", log_frames=tmp_path / "frames.blf")
    with bench_in_thread(virtual_channel), Host(config, linear_rom_slots) as host:
        result = host.run()
    s = result.summary()
    assert result.complete, result.reason
    assert s["steps"] == 1001 and s["frames_lost"] == 0 and s["commands_unanswered"] == 0
    assert result.delays["answered"] == 1000
    frames = list(can.BLFReader(str(tmp_path / "frames.blf")))
    assert len(frames) >= s["frames_sent"]
    assert len([f for f in frames if f.arbitration_id == 0x710]) == 100


@pytest.mark.timeout(120)
def test_on_an_fd_bus_each_direction_is_one_frame_per_exchange(tmp_path) -> None:
    """The frame log of a run on the auto bus (CAN FD): while running, the host's status rides
    in a container frame with every tenth command, and the bench's with every tenth feedback;
    what the containers carry is the contract's frames, valid."""
    import can

    from hil.link.container import BENCH_CONTAINER_ID, HOST_CONTAINER_ID, unpack_container
    from hil.link.contract import Check, load_contract

    log = tmp_path / "frames.blf"
    proc = subprocess.run(
        [sys.executable, "-m", "hil.commands.host", "--spawn-vps", "--sync", "lockstep",
         "--pacing", "fast", "--brakes", "fom", "--duration", "1", "--log-frames", str(log),
         "--json", "--quiet"], capture_output=True, text=True, timeout=100, check=False)
    assert proc.returncode == 0, proc.stderr
    frames = list(can.BLFReader(str(log)))
    by_id: dict[int, list[can.Message]] = {}
    for f in frames:
        by_id.setdefault(f.arbitration_id, []).append(f)
    contract = load_contract()
    assert 0x710 not in by_id  # no HostStatus of its own while running
    assert len(by_id[0x100]) == 900 and len(by_id[HOST_CONTAINER_ID]) == 100
    summary = json.loads(proc.stdout)
    assert len(by_id[BENCH_CONTAINER_ID]) == 100  # and a feedback or two apart: start, stop
    assert len(by_id[0x101]) + 100 == summary["bench_summary"]["feedback_sent"]
    assert all(f.is_fd and len(f.data) == 24 for f in by_id[HOST_CONTAINER_ID])
    # the frames are checked in the run's session, as the nodes checked them
    _, _, offer = contract.session_offer.decode_dict(bytes(by_id[0x81][-1].data))
    assert offer is not None
    host_rx = contract.host_receiver(session=offer["session"])
    bench_rx = contract.bench_receiver(session=offer["session"])
    inner = [unpack_container(bytes(f.data)) for f in by_id[HOST_CONTAINER_ID]]
    assert {tuple(fid for fid, _ in frames) for frames in inner} == {(0x100, 0x710)}
    bench_inner = [unpack_container(bytes(f.data)) for f in by_id[BENCH_CONTAINER_ID]]
    assert {tuple(fid for fid, _ in frames) for frames in bench_inner} == {(0x101, 0x711)}

    def stream(ids: set[int], container_id: int) -> list[tuple[int, bytes]]:
        """The frames of ``ids`` in the order they were on the bus, containers opened, from the
        first of the lowest ID on (the exchange frame: before it, the bench's power-on status
        has no session yet)."""
        first = next(i for i, f in enumerate(frames) if f.arbitration_id == min(ids))
        out: list[tuple[int, bytes]] = []
        for f in frames[first:]:
            if f.arbitration_id == container_id:
                out += unpack_container(bytes(f.data))
            elif f.arbitration_id in ids:
                out.append((f.arbitration_id, bytes(f.data)))
        return out

    # every frame of the running streams passes the receiving node's checks, alive counters
    # included: a contained frame is the frame it would have been apart
    assert {bench_rx.check(*frame)[0] for frame in stream({0x100}, HOST_CONTAINER_ID)} \
        == {Check.OK}
    assert {host_rx.check(*frame)[0] for frame in stream({0x101, 0x711}, BENCH_CONTAINER_ID)} \
        == {Check.OK}
    # the host took the bench's status from the containers and refused nothing
    assert summary["bench_state"] == "running" and set(summary["checks"]) == {"ok"}


def test_host_cli_exit_code_2_on_bad_bus(tmp_path) -> None:
    proc = subprocess.run([sys.executable, "-m", "hil.commands.host", "--bus", "nosuch:thing",
                           "--duration", "0.1", "--quiet"], capture_output=True, text=True,
                          timeout=120, check=False)
    assert proc.returncode == 2
    assert "--bus" in proc.stderr and "nosuch" in proc.stderr
    assert proc.stdout == ""  # nothing ran


@pytest.mark.timeout(120)
def test_delayed_feedback_is_aged_exactly_in_lockstep(virtual_channel, linear_rom_slots) -> None:
    """The deterministic twin of the real-time hold/age test: a fixed emulated delay of 2
    exchanges gives feedback age 3 at every exchange once the line is full, with or without
    compensation (the predictor itself: test_compensation.py)."""
    for compensate in ("none", "linear"):
        config = HostConfig(bus=f"virtual:{virtual_channel}-{compensate}", brakes="pce",
                            duration=0.3, pacing="fast", sync="lockstep",
                            feedback_delay_periods=2, compensate=compensate)
        with bench_in_thread(f"{virtual_channel}-{compensate}"), \
                Host(config, linear_rom_slots) as host:
            result = host.run()
        assert result.complete, result.reason
        assert (host.stats.age[3:300] == 3).all()
        assert result.summary()["supervision"]["compensate"] == compensate



class _StallHost:
    """The pieces of a Host its own-stall bookkeeping reads, with Host's methods."""

    _excuse_own_stall = Host._excuse_own_stall
    _own_stall_before_stop_ns = Host._own_stall_before_stop_ns
    _own_stall_note = Host._own_stall_note

    def __init__(self, period_ns: int = 200_000, watchdog_periods: int = 250) -> None:
        from types import SimpleNamespace

        import numpy as np

        self.period_ns = period_ns
        self._wait_from_ns = np.zeros(100, np.int64)
        self.config = SimpleNamespace(bench_watchdog_periods=watchdog_periods)


@pytest.mark.parametrize(("events", "stall_ms"), [
    # (wake-up gap [ms] | "answered": the bench answered the newest command sent)
    ((0.2, 60.0, 0.2), 60.0),                    # over the watchdog (50 ms), nothing answered
    ((0.2, 60.0, 5.0, 0.2), 60.0),               # a shorter stall in the catch-up hides nothing
    ((0.2, 49.0, 0.2), 0.0),                     # under the watchdog: not why the bench stopped
    ((0.2, 60.0, 0.2, "answered"), 0.0),         # the bench answered a command sent after it
    ((60.0, 0.2, "answered", 5.0, 0.2), 0.0),    # ... and a later, short stall is not it either
])
def test_a_stop_names_the_hosts_own_stall_only_when_it_explains_the_silence(
        events, stall_ms) -> None:
    from hil.host.loop import _LoopState

    host, loop = _StallHost(), _LoopState(w_en=0.0, tau_vd=0.0)
    now, k = 1_000_000_000, 0
    host._excuse_own_stall(loop, k, now)
    for event in events:
        if event == "answered":
            loop.answered = k
            continue
        k += 1
        now += round(event * 1e6)
        host._excuse_own_stall(loop, k, now)
    assert host._own_stall_before_stop_ns(loop) == round(stall_ms * 1e6)
    note = host._own_stall_note(loop)
    assert (f"had not run for {stall_ms:.1f} ms" in note) if stall_ms else note == ""
