"""The verdict on a run as a real-time hybrid test: VALID, VALID WITH WARNINGS or INVALID.

A run is judged on stated criteria, each a figure of the run against a warning and an invalidity
limit (``figure > limit``; None: no such limit). The worst status of any criterion decides:

=========================  ======================================  =========  =========
criterion                  figure                                  warn if >  invalid >
=========================  ======================================  =========  =========
``exchanges_missing``      exchanges planned but not run           --         0
``deadline_miss_rate``     ticks later than one period [%]         0.5        5
``feedback_age_max``       oldest feedback used [periods]          2          --
``frames_lost``            frames lost / frames expected [%]       0          1
``supervision_events``     E2E-rejected frames + unanswered cmds   0          --
``rom_<input>_outside``    share of time outside the box [%]       0          50
``rom_<input>_excursion``  worst excursion / box width [%]         0          --
=========================  ======================================  =========  =========

The real-time criteria (deadline misses, feedback age, frames, supervision) do not apply to an
offline run (``n/a``). A ROM input is outside its *training box* (the design box stored in the
artifact) when the recorded signal leaves it: the compiled ROM then clamps the input to the box
(it never extrapolates) and the kernels count the clamped host steps (``rom_clamps_*``). The
share and the worst excursion are computed here from the recorded inputs on the exchange grid
(wheel speeds from the recording, brake forces from the scenario) and the artifact's box.
An excursion has no invalidity limit by default: what a clamped input costs depends on the
model's slope beyond its box, which the verdict cannot know; `hil compare RUN.h5 --split`
measures it against the FOM. A ROM outside its box for more than half the run is no longer
the model that was trained and validated: INVALID.

The limits are a :class:`VerdictLimits` (a run file's ``[verdict]`` table, docs/verdict.md).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from hil.link.errors import ConfigError
from hil.offline.provenance import amend_recording
from models._typing import FloatArray
from models.scenario import paper_scenario

VALID = "VALID"
WARNINGS = "VALID WITH WARNINGS"
INVALID = "INVALID"
#: criterion statuses, best first
STATUSES = ("ok", "n/a", "warning", "invalid")
_OVERALL = {"ok": VALID, "n/a": VALID, "warning": WARNINGS, "invalid": INVALID}
#: recorded signal of each brake's wheel speed, and the scenario column of its force
WHEEL_SIGNALS = {"front": "w_fw", "rear": "w_rw"}
FORCE_COLUMNS = {"front": 1, "rear": 2}


@dataclass(frozen=True)
class VerdictLimits:
    """Warning and invalidity limits of every criterion (a figure above a limit trips it).

    ``None`` means no such limit. Every field can be set in a run file's ``[verdict]`` table.
    """

    exchanges_missing_invalid: float | None = 0.0
    deadline_miss_rate_warn: float | None = 0.5
    deadline_miss_rate_invalid: float | None = 5.0
    feedback_age_max_warn: float | None = 2.0
    feedback_age_max_invalid: float | None = None
    frames_lost_warn: float | None = 0.0
    frames_lost_invalid: float | None = 1.0
    supervision_events_warn: float | None = 0.0
    supervision_events_invalid: float | None = None
    rom_outside_warn: float | None = 0.0
    rom_outside_invalid: float | None = 50.0
    rom_excursion_warn: float | None = 0.0
    rom_excursion_invalid: float | None = None

    @classmethod
    def from_mapping(cls, table: Mapping[str, Any], where: str = "verdict") -> VerdictLimits:
        """Limits from a mapping (a TOML table); one ConfigError listing every problem."""
        known = {f.name for f in fields(cls)}
        problems = [f"{where}.{key}: unknown limit; expected one of {sorted(known)}"
                    for key in table if key not in known]
        values: dict[str, float | None] = {}
        for key, value in table.items():
            if key not in known:
                continue
            ok = value is None or (isinstance(value, (int, float)) and not isinstance(value, bool)
                                   and math.isfinite(value) and value >= 0)
            if not ok:
                problems.append(f"{where}.{key}: expected a number >= 0, got {value!r}")
            else:
                values[key] = None if value is None else float(value)
        if problems:
            raise ConfigError("; ".join(problems), field=where)
        return cls(**values)

    def limits(self, criterion: str) -> tuple[float | None, float | None]:
        """(warn, invalid) of a criterion; ROM criteria share the ``rom_outside`` /
        ``rom_excursion`` limits."""
        if criterion.startswith("rom_"):
            criterion = "rom_" + criterion.rsplit("_", 1)[1]
        return getattr(self, f"{criterion}_warn", None), getattr(self, f"{criterion}_invalid")


@dataclass(frozen=True)
class Criterion:
    """One criterion of the verdict: its figure, its limits and what it trips."""

    name: str
    #: the run's figure (None: does not apply to this run)
    figure: float | None
    unit: str
    warn_above: float | None
    invalid_above: float | None
    detail: str = ""

    @property
    def status(self) -> str:
        if self.figure is None:
            return "n/a"
        if self.invalid_above is not None and self.figure > self.invalid_above:
            return "invalid"
        if self.warn_above is not None and self.figure > self.warn_above:
            return "warning"
        return "ok"

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "status": self.status, "figure": self.figure,
                "unit": self.unit, "warn_above": self.warn_above,
                "invalid_above": self.invalid_above, **({"detail": self.detail}
                                                        if self.detail else {})}

    def line(self) -> str:
        """``name  figure unit  (warn > w, invalid > i)  status: detail``."""
        shown = "n/a" if self.figure is None else f"{_num(self.figure)} {self.unit}".rstrip()
        limits = ", ".join(f"{k} > {_num(v)}" for k, v in (("warn", self.warn_above),
                                                           ("invalid", self.invalid_above))
                           if v is not None)
        text = f"{self.name:<28} {shown:<18} ({limits or 'no limit'})  {self.status}"
        return f"{text}: {self.detail}" if self.detail else text


@dataclass(frozen=True)
class Verdict:
    """The verdict on one run (:func:`judge`)."""

    criteria: tuple[Criterion, ...]

    @property
    def status(self) -> str:
        """VALID, VALID WITH WARNINGS or INVALID: the worst criterion decides."""
        worst = max((c.status for c in self.criteria), key=STATUSES.index, default="ok")
        return _OVERALL[worst]

    def tripped(self) -> list[Criterion]:
        """The criteria that warn or invalidate, worst first."""
        bad = [c for c in self.criteria if c.status in ("warning", "invalid")]
        return sorted(bad, key=lambda c: -STATUSES.index(c.status))

    def headline(self) -> str:
        """``VALID WITH WARNINGS (rom_front_w_fw_outside 12.1 %, ...)`` on one line."""
        bad = self.tripped()
        if not bad:
            return self.status
        names = ", ".join(f"{c.name} {_num(c.figure)} {c.unit}".rstrip() for c in bad)
        return f"{self.status} ({names})"

    def lines(self) -> list[str]:
        return [f"verdict: {self.headline()}", *(f"  {c.line()}" for c in self.criteria)]

    def to_dict(self) -> dict[str, Any]:
        """The ``verdict`` object of the ``--json`` summaries and the recording attribute."""
        return {"status": self.status, "criteria": [c.to_dict() for c in self.criteria]}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Verdict:
        return cls(tuple(Criterion(c["name"], c["figure"], c["unit"], c["warn_above"],
                                   c["invalid_above"], c.get("detail", ""))
                         for c in d["criteria"]))


@dataclass(frozen=True)
class RomInput:
    """One input of one brake ROM: its training box and its recorded values."""

    brake: str
    #: input name as the artifact states it (``F_br_fw``, ``w_fw``, ...)
    name: str
    unit: str
    low: float
    high: float
    t: FloatArray
    values: FloatArray
    #: host steps the kernel clamped this brake's ROM (either input), if known
    clamps: int | None = None


@dataclass(frozen=True)
class RunFacts:
    """What the verdict looks at, gathered from a summary or a recording."""

    exchanges_planned: int
    exchanges_done: int
    reason: str = ""
    #: real-time figures (None for an offline run)
    deadline_misses: int | None = None
    feedback_age_max: float | None = None
    frames_received: int | None = None
    frames_lost: int | None = None
    supervision_events: int | None = None
    rom_inputs: tuple[RomInput, ...] = field(default_factory=tuple)


def judge(facts: RunFacts, limits: VerdictLimits | None = None) -> Verdict:
    """The verdict on a run from its facts and the limits (default :class:`VerdictLimits`).

    Examples
    --------
    >>> v = judge(RunFacts(exchanges_planned=1000, exchanges_done=1000))
    >>> v.status
    'VALID'
    >>> judge(RunFacts(exchanges_planned=1000, exchanges_done=400, reason="bench lost")).status
    'INVALID'
    """
    lim = limits or VerdictLimits()

    def crit(name: str, figure: float | None, unit: str, detail: str = "") -> Criterion:
        return Criterion(name, figure, unit, *lim.limits(name), detail=detail)

    done = facts.exchanges_done
    rt = facts.deadline_misses is not None
    criteria = [
        crit("exchanges_missing", max(facts.exchanges_planned - done, 0), "",
             facts.reason),
        crit("deadline_miss_rate", _pct(facts.deadline_misses, done) if rt else None, "%",
             f"{facts.deadline_misses} of {done} ticks" if rt else "offline run"),
        crit("feedback_age_max", facts.feedback_age_max, "periods",
             "" if rt else "offline run"),
        crit("frames_lost", _frames_lost_pct(facts), "%",
             f"{facts.frames_lost} lost, {facts.frames_received} received"
             if facts.frames_lost is not None else ("not recorded" if rt else "offline run")),
        crit("supervision_events", None if facts.supervision_events is None
             else float(facts.supervision_events), "",
             "E2E-rejected frames + commands never answered" if rt else "offline run"),
    ]
    for rom in facts.rom_inputs:
        criteria.extend(_rom_criteria(rom, crit))
    return Verdict(tuple(criteria))


def _rom_criteria(rom: RomInput, crit: Any) -> list[Criterion]:
    ex = excursion(rom)
    box = f"box [{_num(rom.low)}, {_num(rom.high)}] {rom.unit}"
    clamps = "" if rom.clamps is None else f"; kernel clamps of the {rom.brake} ROM: " \
                                           f"{rom.clamps} host steps"
    where = "inside its " + box
    if ex["share_pct"] > 0:
        where = (f"worst {_num(ex['worst_value'])} {rom.unit} at t = {ex['worst_t']:.3f} s, "
                 f"{_num(ex['worst_excursion'])} {rom.unit} outside the {box}{clamps}")
    prefix = f"rom_{rom.brake}_{rom.name}"
    return [crit(f"{prefix}_outside", ex["share_pct"], "% of time", where),
            crit(f"{prefix}_excursion", ex["excursion_pct"], "% of box width",
                 f"{_num(ex['worst_excursion'])} {rom.unit} beyond the {box}")]


def excursion(rom: RomInput) -> dict[str, float]:
    """Share of the recorded samples outside the box [%], worst excursion (value, distance
    outside [input unit], distance / box width [%], time [s])."""
    v = np.asarray(rom.values, dtype=np.float64)
    finite = np.isfinite(v)
    outside = np.where(v > rom.high, v - rom.high, np.where(v < rom.low, rom.low - v, 0.0))
    outside[~finite] = 0.0
    n = int(np.count_nonzero(finite))
    i = int(np.argmax(outside)) if v.size else 0
    worst = float(outside[i]) if v.size else 0.0
    return {"share_pct": 100.0 * np.count_nonzero(outside > 0) / n if n else 0.0,
            "worst_value": float(v[i]) if v.size else math.nan,
            "worst_excursion": worst,
            "excursion_pct": 100.0 * worst / (rom.high - rom.low),
            "worst_t": float(rom.t[i]) if v.size else math.nan}


def rom_inputs(t: FloatArray, signals: Mapping[str, FloatArray], scenario: Any,
               artifacts: Mapping[str, Path | str],
               counters: Mapping[str, int] | None = None) -> tuple[RomInput, ...]:
    """The ROM inputs of a run: per brake with a ROM artifact, its force (from the scenario's
    table at the recorded times) and its wheel speed (recorded), with the artifact's box."""
    from models.rom.store import load_rom  # noqa: PLC0415  models.rom costs 1.5-4 s; only ROM runs need it

    scenario = scenario if scenario is not None else paper_scenario()
    out: list[RomInput] = []
    t = np.asarray(t, dtype=np.float64)
    for brake, path in sorted(artifacts.items()):
        if brake not in WHEEL_SIGNALS or not Path(path).is_file():
            continue
        meta = load_rom(Path(path)).metadata
        force = np.interp(t, scenario.times, scenario.values[:, FORCE_COLUMNS[brake]])
        series = (force, np.asarray(signals[WHEEL_SIGNALS[brake]], dtype=np.float64))
        clamps = None if counters is None else counters.get(f"rom_clamps_{brake}")
        for (lo, hi), name, unit, values in zip(meta["bounds"], meta["input_names"],
                                                 meta["input_units"], series, strict=True):
            out.append(RomInput(brake, name, unit, float(lo), float(hi), t, values[:t.size],
                                clamps))
    return tuple(out)


def facts_from_summary(summary: Mapping[str, Any], *, rom: tuple[RomInput, ...] = ()
                       ) -> RunFacts:
    """Facts of a run from its ``--json`` summary (``hil simulate`` or ``hil-host``)."""
    meta = summary.get("metadata", {})
    period = float(meta.get("exchange_period_s") or summary.get("exchange_period_s", 1e-3))
    duration = float(meta.get("duration_s") or summary.get("duration_s", 0.0))
    planned = round(duration / period)
    common: dict[str, Any] = {"exchanges_planned": planned,
                              "exchanges_done": int(summary.get("steps", 0)),
                              "reason": str(summary.get("reason", "")), "rom_inputs": rom}
    if "deadline_misses" not in summary:  # offline
        return RunFacts(**common)
    age = (summary.get("feedback_age_periods") or {}).get("max")
    return RunFacts(**common, deadline_misses=int(summary["deadline_misses"]),
                    feedback_age_max=None if age is None else float(age),
                    frames_received=_int_or_none(summary.get("frames_received")),
                    frames_lost=_int_or_none(summary.get("frames_lost")),
                    supervision_events=int(summary.get("frames_rejected", 0))
                    + int(summary.get("commands_unanswered", 0)))


def facts_from_recording(data: Mapping[str, FloatArray], attrs: Mapping[str, Any],
                         scenario: Any = None) -> RunFacts:
    """Facts of a run from a recording's signals and attributes (:func:`read_recording`).

    The recording holds the delay summary (``delays``) but not every frame counter of a real-time
    run: ``frames_lost`` is taken from the stored ``summary`` attribute when there is one.
    """
    period = float(attrs.get("exchange_period_s", 1e-3))
    planned = round(float(attrs.get("duration_s", 0.0)) / period)
    done = max(int(np.asarray(data.get("t", np.empty(0))).size) - 1, 0)
    rom: tuple[RomInput, ...] = ()
    artifacts = {key[4:-5]: value for key, value in attrs.items()
                 if key.startswith("rom_") and key.endswith("_path") and value}
    if scenario is not None and artifacts:
        rom = rom_inputs(data["t"], data, scenario, artifacts, attrs.get("counters"))
    reason = "" if attrs.get("complete") else str(attrs.get("incomplete_reason", ""))
    delays = attrs.get("delays")
    if not delays:
        return RunFacts(planned, done if attrs.get("complete") else min(done, planned - 1),
                        reason, rom_inputs=rom)
    age = (delays.get("feedback_age_periods") or {}).get("max")
    return RunFacts(planned, int(delays.get("exchanges", done)), reason,
                    deadline_misses=int(delays.get("deadline_misses", 0)),
                    feedback_age_max=None if age is None else float(age),
                    frames_received=_int_or_none(attrs.get("frames_received")),
                    frames_lost=_int_or_none(attrs.get("frames_lost")),
                    supervision_events=int(delays.get("rejected", 0))
                    + int(delays.get("unanswered", 0)), rom_inputs=rom)


def stamp_recording(path: Path, verdict: Verdict) -> bool:
    """Store the verdict in an HDF5 recording: the ``verdict`` attribute (``verdict_json``)
    and ``verdict_status``. False for a recording of another format."""
    return amend_recording(Path(path), verdict=verdict.to_dict(), verdict_status=verdict.status)


def _pct(part: int | None, whole: int) -> float | None:
    if part is None:
        return None
    return 100.0 * part / whole if whole else 0.0


def _frames_lost_pct(facts: RunFacts) -> float | None:
    if facts.frames_lost is None or facts.frames_received is None:
        return None
    expected = facts.frames_lost + facts.frames_received
    return 100.0 * facts.frames_lost / expected if expected else 0.0


def _int_or_none(value: Any) -> int | None:
    return None if value is None else int(value)


def _num(value: float | None) -> str:
    """A figure for people: 3 significant digits, no exponent for ordinary sizes."""
    if value is None:
        return "n/a"
    if value == 0 or (1e-3 <= abs(value) < 1e6):
        return f"{value:.4g}" if abs(value) < 1e4 else f"{value:.0f}"
    return f"{value:.3g}"


def judge_run(summary: Mapping[str, Any], signals: Mapping[str, FloatArray], scenario: Any,
              artifacts: Mapping[str, Path | str],
              limits: VerdictLimits | Mapping[str, Any] | None = None) -> Verdict:
    """The verdict on a run from its ``--json`` summary, its recorded signals, its scenario
    and the ROM artifacts it used (``{brake: path}``; empty for FOM brakes)."""
    if limits is not None and not isinstance(limits, VerdictLimits):
        limits = VerdictLimits.from_mapping(limits)
    rom = rom_inputs(signals["t"], signals, scenario, artifacts, summary.get("counters"))
    return judge(facts_from_summary(summary, rom=rom), limits)
