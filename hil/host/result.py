"""What a host run produced: :class:`HostResult`, whose :meth:`~HostResult.summary` is the
`hil-host --json` object."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class HostResult:
    """What a host run produced (the `hil-host --json` object is :meth:`summary`)."""

    steps: int
    complete: bool
    reason: str
    delays: dict[str, Any]
    frames_sent: int
    frames_received: int
    frames_rejected: int
    #: frames that never arrived: E2E counter gaps seen by either node (the bench reports its
    #: count in BenchStatus every 10 periods, so losses after its last status are not in it)
    frames_lost: int
    sched: str
    sync: str
    pacing: str
    brakes: str
    counters: dict[str, int]
    signals: dict[str, np.ndarray]
    #: ``frames_lost`` by direction: ``host_to_bench`` (the bench's count), ``bench_to_host``
    frames_lost_by_direction: dict[str, int] = field(default_factory=dict)
    #: commands the bench never echoed: lost, or (free sync) overtaken by a newer command before
    #: the bench's tick, as after a stall; the last command of the run excluded
    commands_unanswered: int = 0
    detection_periods: int = 0
    #: at a feedback-timeout stop: the oldest unanswered command's wait the rule measured (the
    #: host's own stalls excused) [ms], and the stall time it excused [ms]; 0 otherwise
    detection_ms: float = 0.0
    stall_excused_ms: float = 0.0
    #: an incomplete run: the host's own stall the stop followed [ms], when it lasted the
    #: bench's watchdog and the bench answered nothing sent after it (the silence was the
    #: host's); 0 otherwise
    own_stall_ms: float = 0.0
    #: steal time per CPU over the exchanges [ms] (hil.link.steal: the hypervisor's, on a VM)
    cpu_steal_ms: dict[str, float] = field(default_factory=dict)
    bench_state: str = ""
    #: last exchange whose command got a valid feedback (-1: none)
    last_answered: int = -1
    #: exchange at which the loop stopped (n when complete)
    stop_exchange: int = 0
    #: the feedback stream as the host saw it: received (after host-side injection), accepted,
    #: rejected (by E2E verdict), plus injected faults
    feedback: dict[str, int] = field(default_factory=dict)
    faults: dict[str, Any] = field(default_factory=dict)
    #: the supervision limits in force (feedback timeout, bench watchdog, compensation)
    supervision: dict[str, Any] = field(default_factory=dict)
    #: mean cost per exchange of each host substructure [us] (HybridModel.substructure_us)
    substructure_us: dict[str, float] = field(default_factory=dict)
    #: where an exchange's time went: p50/p99 of each phase of the loop [us]
    #: (hil.host.loop.HOST_PHASES; ``total``: wake-up to the end of the bookkeeping)
    phases_us: dict[str, Any] = field(default_factory=dict)
    #: where the loop thread ran (hil.link.affinity.LoopCore.placement)
    cpu: str = "not pinned"
    #: recorder calls that found no quiet window of the loop in time and went ahead anyway
    #: (hil.host.quiet.QuietWindow.forced: each may delay a tick by the call's length)
    writer_calls_forced: int = 0
    #: the spawned bench's own ``--json`` summary (its phases included); empty otherwise
    bench_summary: dict[str, Any] = field(default_factory=dict)
    #: what made the run (hil.host.recording.metadata), the same as in every recording
    metadata: dict[str, Any] = field(default_factory=dict)
    #: the bus as the host's checks saw it (hil.link.session.SessionLink.bus_report): verdict
    #: counts, foreign frames of host IDs, a mode mismatch, other nodes named on evidence
    bus: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        d = self.delays
        return {
            "steps": self.steps,
            "complete": self.complete,
            **({"reason": self.reason} if self.reason else {}),
            "brakes": self.brakes,
            "sync": self.sync,
            "pacing": self.pacing,
            "sched": self.sched,
            "deadline_misses": d["deadline_misses"],
            "frames_sent": self.frames_sent,
            "frames_received": self.frames_received,
            "frames_lost": self.frames_lost,
            "frames_lost_by_direction": self.frames_lost_by_direction,
            "commands_unanswered": self.commands_unanswered,
            "frames_rejected": self.frames_rejected,
            "frames_late": d["late"],
            "rtt_us": d["rtt_us"],
            "feedback_age_periods": d["feedback_age_periods"],
            "compute_us": d["compute_us"],
            "lateness_us": d["lateness_us"],
            "counters": self.counters,
            "substructure_us": self.substructure_us,
            "phases_us": self.phases_us,
            "cpu": self.cpu,
            "writer_calls_forced": self.writer_calls_forced,
            **({"bench_summary": self.bench_summary} if self.bench_summary else {}),
            "bench_state": self.bench_state,
            "detection_periods": self.detection_periods,
            "detection_ms": self.detection_ms,
            "stall_excused_ms": self.stall_excused_ms,
            "own_stall_ms": self.own_stall_ms,
            "cpu_steal_ms": self.cpu_steal_ms,
            "last_answered_exchange": self.last_answered,
            "stop_exchange": self.stop_exchange,
            "feedback": self.feedback,
            "checks": d["checks"],
            "supervision": self.supervision,
            **({"faults": self.faults} if self.faults else {}),
            "bus": self.bus,
            "metadata": self.metadata,
        }
