"""Lost feedback: the host holds the last valid value, tracks its age, and stops on the N-th
exchange in a row without fresh feedback (``max_feedback_loss = N``, default 3).

One process (bench in a thread, virtual bus, free sync, real-time pacing); the losses are
deterministic (:class:`DropFrames` on the bench's feedback stream). Feedback stream index i
answers command i - 1 (index 0 is the bench's outputs at t_0).
"""

from __future__ import annotations

import numpy as np
import pytest

from hil.host.loop import Host, HostConfig, feedback_overdue_ns
from hil.host.recording.hdf5 import read_recording
from tests.faults.conftest import DropFrames
from tests.hil.conftest import bench_in_thread


def _config(channel: str, n_loss: int, **kw) -> HostConfig:
    return HostConfig(bus=f"virtual:{channel}", brakes="pce", duration=0.6, pacing="realtime",
                      sync="free", max_feedback_loss=n_loss, watchdog_periods=20, **kw)


@pytest.mark.realtime  # exact ages in a free-running real-time pair: a stall shifts them
@pytest.mark.timeout(60)
def test_lost_feedback_is_held_and_aged(virtual_channel, contract, linear_rom_slots) -> None:
    drops = DropFrames(contract.feedback.frame_id, drop={300, 301, 302, 303})
    with bench_in_thread(virtual_channel, mode="free", pacing="realtime", injector=drops), \
            Host(_config(virtual_channel, 8), linear_rom_slots) as host:
        result = host.run()
    assert result.complete, result.reason
    assert drops.dropped == [300, 301, 302, 303]
    age = host.stats.age[:result.steps - 1]
    # commands 299..302 got no feedback: exchanges 300..303 ran on the held feedback of 298
    assert age[300:304].tolist() == [2, 3, 4, 5]
    assert result.summary()["feedback_age_periods"]["max"] >= 5
    w_en, tau_vd = result.signals["w_en"], result.signals["tau_vd"]
    held = np.flatnonzero(age > 1)
    assert set(range(300, 304)) <= set(held.tolist())
    for k in held:  # the held value is exactly the previous exchange's one
        assert w_en[k] == w_en[k - 1] and tau_vd[k] == tau_vd[k - 1]
    # four feedback frames never arrived: counter gaps on the bench-to-host stream, and four
    # commands without a reply
    assert result.frames_lost_by_direction["bench_to_host"] >= 4
    assert result.frames_lost >= 4 and result.commands_unanswered >= 4


@pytest.mark.realtime
@pytest.mark.timeout(60)
@pytest.mark.parametrize("n_loss", [3, 8])
def test_n_consecutive_losses_stop_the_run(virtual_channel, contract, linear_rom_slots,
                                           tmp_path, n_loss) -> None:
    drops = DropFrames(contract.feedback.frame_id, drop_from=300)
    out = tmp_path / "run.h5"
    with bench_in_thread(virtual_channel, mode="free", pacing="realtime", injector=drops), \
            Host(_config(virtual_channel, n_loss, out=out), linear_rom_slots) as host:
        result = host.run()
    assert not result.complete
    assert f"({n_loss} periods)" in result.reason
    assert result.last_answered == 298  # the last feedback delivered answers command 298
    assert result.detection_periods == n_loss
    assert result.stop_exchange == result.last_answered + 1 + n_loss
    assert result.steps == result.stop_exchange  # no exchange integrated after the stop
    data, attrs = read_recording(out)
    assert attrs["complete"] is False and "no valid feedback" in attrs["incomplete_reason"]
    assert data["t"].shape == (result.steps,)


@pytest.mark.parametrize("n_loss", [3, 8])
def test_n_losses_stop_at_exactly_the_nth_exchange(n_loss) -> None:
    """The deterministic twin: the supervision rule on an exact schedule of sends."""
    config = HostConfig(max_feedback_loss=n_loss)
    period = round(config.period_s * 1e9)
    send_ns = np.arange(400, dtype=np.int64) * period + 20_000  # each command 20 us into its tick
    answered = 298
    stops = [k for k in range(299, 400)
             if feedback_overdue_ns(send_ns, answered, k, k * period + 30_000)
             > config.feedback_timeout_ns]
    assert stops[0] == answered + 1 + n_loss


def test_a_host_stall_is_not_a_lost_bench() -> None:
    """No command sent during the host's own 40 ms stall: nothing is overdue after it."""
    period = 1_000_000
    send_ns = np.arange(100, dtype=np.int64) * period
    send_ns[50:] += 40 * period  # commands 50.. left 40 ms late
    # feedback for 49 arrived during the stall; at exchange 50 (40 ms late) nothing is overdue
    assert feedback_overdue_ns(send_ns, 49, 50, 90 * period) == 0
