"""The 45 s driving scenario of the case study: throttle, brake force and road profile.

The source's printed Eqs. 10-12 are garbled; its text and Figure 3 describe continuous
trapezoids, read as follows (``docs/models.md`` discusses the reading):

* throttle ``thr(t)`` [-]: 0 before 5 s, linear ramp to 0.5 over 5-9 s, 0.5 until 13 s,
  linear ramp back to 0 over 13-17 s, 0 after.
* brake force ``F_br(t)`` [N], the same on front and rear: 0 before 20 s, ramp to 50 N over
  20-25 s, 50 N until 32 s, ramp back to 0 over 32-37 s, 0 after.
* road height ``h(x)`` [m]: 0 on 0 <= x <= 2 m, ``0.02 (cos(2 pi x / 3) - 1)`` elsewhere
  (so the road is continuous at x = 2 m only up to a small step the source also has;
  the waviness has a 3 m wavelength and 4 cm peak to peak). No wind.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from numba import njit

from models._typing import FloatArray
from models.errors import ParameterError

#: duration of the source's scenario [s]
SCENARIO_DURATION_S = 45.0
#: half-open throttle plateau [-]
THROTTLE_PLATEAU = 0.5
#: brake force plateau [N]
BRAKE_FORCE_PLATEAU_N = 50.0
#: road waviness amplitude [m] and wavelength [m]
ROAD_AMPLITUDE_M = 0.02
ROAD_WAVELENGTH_M = 3.0
#: flat run-up [m]
ROAD_FLAT_UNTIL_M = 2.0


@njit(cache=True)
def trapezoid(t, t_rise, t_top, t_fall, t_end, height):
    """Continuous trapezoid: 0, linear rise on [t_rise, t_top), plateau, linear fall to t_end."""
    if t < t_rise or t > t_end:
        return 0.0
    if t < t_top:
        return height * (t - t_rise) / (t_top - t_rise)
    if t <= t_fall:
        return height
    return height * (t_end - t) / (t_end - t_fall)


@njit(cache=True)
def throttle(t):
    """Throttle opening thr(t) [-] at time t [s]."""
    return trapezoid(t, 5.0, 9.0, 13.0, 17.0, THROTTLE_PLATEAU)


@njit(cache=True)
def brake_force(t):
    """Brake lever/pedal force F_br(t) [N] at time t [s], front and rear alike."""
    return trapezoid(t, 20.0, 25.0, 32.0, 37.0, BRAKE_FORCE_PLATEAU_N)


@njit(cache=True)
def road_height(x):
    """Road height h(x) [m] at longitudinal position x [m]."""
    if 0.0 <= x <= ROAD_FLAT_UNTIL_M:
        return 0.0
    return ROAD_AMPLITUDE_M * (math.cos(2.0 * math.pi * x / ROAD_WAVELENGTH_M) - 1.0)


@njit(cache=True)
def road_slope(x):
    """dh/dx [-] at position x [m] (for the vertical input velocity h' * v)."""
    if 0.0 <= x <= ROAD_FLAT_UNTIL_M:
        return 0.0
    k = 2.0 * math.pi / ROAD_WAVELENGTH_M
    return -ROAD_AMPLITUDE_M * k * math.sin(k * x)


def throttle_series(t: FloatArray) -> FloatArray:
    """Vectorised :func:`throttle`, ``t`` shape (n,) [s] -> shape (n,) [-]."""
    return np.array([throttle(float(ti)) for ti in np.asarray(t, dtype=float)])


def brake_force_series(t: FloatArray) -> FloatArray:
    """Vectorised :func:`brake_force`, ``t`` shape (n,) [s] -> shape (n,) [N]."""
    return np.array([brake_force(float(ti)) for ti in np.asarray(t, dtype=float)])


def road_height_series(x: FloatArray) -> FloatArray:
    """Vectorised :func:`road_height`, ``x`` shape (n,) [m] -> shape (n,) [m]."""
    return np.array([road_height(float(xi)) for xi in np.asarray(x, dtype=float)])


# --------------------------------------------------------------------------------------------
# Scenarios as data: tabulated, linearly interpolated input series (docs/scenarios.md)
# --------------------------------------------------------------------------------------------
#: columns of a scenario table, in order: throttle [-], front and rear brake force [N]
SCENARIO_COLUMNS: tuple[str, ...] = ("thr", "F_br_front", "F_br_rear")
#: longest scenario accepted [s]
MAX_SCENARIO_DURATION_S = 3600.0
#: most breakpoints a scenario table may have (one per 3.6 ms over the longest scenario)
MAX_SCENARIO_ROWS = 1_000_000
#: largest scenario file read [bytes]: checked before reading (MAX_SCENARIO_ROWS of ~40 bytes)
MAX_SCENARIO_BYTES = 64 * 2**20
#: Table 1 box of the brake force [N] and the throttle range [-] that a scenario must respect
FORCE_BOX_N = (0.0, BRAKE_FORCE_PLATEAU_N)
THROTTLE_BOX = (0.0, 1.0)


@njit(cache=True)
def scenario_inputs(times, values, t):
    """(thr [-], F_front [N], F_rear [N]) at time ``t`` [s], linearly interpolated.

    ``times`` (n,) strictly increasing from 0, ``values`` (n, 3) in :data:`SCENARIO_COLUMNS`
    order; the last row is held after the end. The interpolant is written
    ``(v0 (t1 - t) + v1 (t - t0)) / (t1 - t0)``, and a flat segment returns its value
    unchanged: on the ``paper`` table this is the same floating-point expression as
    :func:`trapezoid`, so the tabulated scenario reproduces it to the last bit (tested).
    """
    n = times.shape[0]
    if t >= times[n - 1]:
        return values[n - 1, 0], values[n - 1, 1], values[n - 1, 2]
    if t <= times[0]:
        return values[0, 0], values[0, 1], values[0, 2]
    i = np.searchsorted(times, t, side="right") - 1
    t0 = times[i]
    t1 = times[i + 1]
    out0 = _segment(values[i, 0], values[i + 1, 0], t0, t1, t)
    out1 = _segment(values[i, 1], values[i + 1, 1], t0, t1, t)
    out2 = _segment(values[i, 2], values[i + 1, 2], t0, t1, t)
    return out0, out1, out2


@njit(cache=True)
def _segment(v0, v1, t0, t1, t):
    """Linear interpolation on one segment (flat segments exact)."""
    if v0 == v1:
        return v0
    return (v0 * (t1 - t) + v1 * (t - t0)) / (t1 - t0)


@dataclass(frozen=True)
class Scenario:
    """Driving inputs as a table: throttle and brake forces at breakpoints, linear in between.

    Parameters
    ----------
    name : str
        ``paper``, a named manoeuvre (:data:`MANOEUVRES`) or the CSV file it came from.
    times : ndarray, shape (n,)
        Breakpoints [s], strictly increasing, ``times[0] == 0``, at most
        :data:`MAX_SCENARIO_DURATION_S`.
    values : ndarray, shape (n, 3)
        ``thr`` [-] in [0, 1], ``F_br_front`` and ``F_br_rear`` [N] in the Table 1 box [0, 50].
    description : str
        What the manoeuvre exercises (documentation).

    The road stays the source's wavy profile (:func:`road_height`) for every scenario.
    """

    name: str
    times: FloatArray
    values: FloatArray
    description: str = ""

    def __post_init__(self) -> None:
        times = np.ascontiguousarray(self.times, dtype=np.float64)
        values = np.ascontiguousarray(self.values, dtype=np.float64)
        problems = table_problems(times, values)
        if problems:
            raise ParameterError(f"scenario {self.name!r}: " + "; ".join(problems),
                                 field="scenario")
        times.flags.writeable = False
        values.flags.writeable = False
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "values", values)

    @property
    def duration(self) -> float:
        """Last breakpoint [s]."""
        return float(self.times[-1])

    def inputs(self, t: FloatArray) -> FloatArray:
        """Inputs at times ``t`` (n,) [s] -> shape (n, 3) (:data:`SCENARIO_COLUMNS` order)."""
        ts = np.atleast_1d(np.asarray(t, dtype=float))
        return np.array([scenario_inputs(self.times, self.values, float(ti)) for ti in ts])


def table_problems(times: FloatArray, values: FloatArray) -> list[str]:
    """What is wrong with a scenario table (empty: fine); rows named from 0."""
    if times.ndim != 1 or times.shape[0] < 2 or values.shape != (times.shape[0], 3):
        shapes = f"{times.shape} and {values.shape}"
        return [f"expected times (n >= 2,) and values (n, 3), got {shapes}"]
    problems = []
    if not (np.isfinite(times).all() and np.isfinite(values).all()):
        problems.append("every breakpoint and value must be finite")
    elif times[0] != 0.0 or not np.all(np.diff(times) > 0.0):
        problems.append("times must start at 0 and increase strictly")
    elif times[-1] > MAX_SCENARIO_DURATION_S:
        problems.append(f"duration {times[-1]:g} s exceeds {MAX_SCENARIO_DURATION_S:g} s")
    else:
        for j, (lo, hi) in enumerate((THROTTLE_BOX, FORCE_BOX_N, FORCE_BOX_N)):
            if values[:, j].min() < lo or values[:, j].max() > hi:
                problems.append(f"{SCENARIO_COLUMNS[j]} must lie in [{lo:g}, {hi:g}]")
    return problems


def _table(rows: list[tuple[float, float, float, float]]) -> tuple[FloatArray, FloatArray]:
    """Breakpoint rows ``(t, thr, F_front, F_rear)`` -> (times, values)."""
    a = np.array(rows, dtype=np.float64)
    return a[:, 0], a[:, 1:]


def paper_scenario() -> Scenario:
    """The source's 45 s scenario (:func:`throttle`, :func:`brake_force`) as a table."""
    f = BRAKE_FORCE_PLATEAU_N
    thr = THROTTLE_PLATEAU
    times, values = _table([
        (0.0, 0.0, 0.0, 0.0), (5.0, 0.0, 0.0, 0.0), (9.0, thr, 0.0, 0.0), (13.0, thr, 0.0, 0.0),
        (17.0, 0.0, 0.0, 0.0), (20.0, 0.0, 0.0, 0.0), (25.0, 0.0, f, f), (32.0, 0.0, f, f),
        (37.0, 0.0, 0.0, 0.0), (SCENARIO_DURATION_S, 0.0, 0.0, 0.0)])
    return Scenario("paper", times, values,
                    "the source's throttle and brake trapezoids (10 N/s brake ramps)")


#: run-up shared by the manoeuvres at speed: the paper's throttle trapezoid (5-17 s)
_RUN_UP = [(0.0, 0.0, 0.0, 0.0), (5.0, 0.0, 0.0, 0.0), (9.0, THROTTLE_PLATEAU, 0.0, 0.0),
           (13.0, THROTTLE_PLATEAU, 0.0, 0.0), (17.0, 0.0, 0.0, 0.0)]


def emergency_stop_scenario() -> Scenario:
    """Cruise (12.6 m/s), then both brakes 0 -> 50 N in 40 ms at 18 s, held to standstill.

    The box maximum decelerates the nominal prototype by only ~0.8 m/s^2 (the Table 1 forces
    are small), so the stop takes ~16 s; the scenario ends at 40 s, at rest.
    """
    f = BRAKE_FORCE_PLATEAU_N
    times, values = _table([*_RUN_UP, (18.0, 0.0, 0.0, 0.0), (18.04, 0.0, f, f),
                            (40.0, 0.0, f, f)])
    return Scenario("emergency-stop", times, values,
                    "force step to the box maximum within 50 ms from cruising speed, held "
                    "until standstill: the hydraulic lag and the pad take-up dominate")


def abs_modulation_scenario(frequency_hz: float = 7.0, n_pulses: int = 21) -> Scenario:
    """Cruise, then ``n_pulses`` force pulses 10 -> 50 -> 10 N at ``frequency_hz`` from 18 s.

    Each period: 15 ms ramp up, hold, 15 ms ramp down, hold at 10 N (duty 50 %); released
    after the last pulse, coasting to 26 s.
    """
    period = 1.0 / frequency_hz
    ramp = 0.015
    rows = [*_RUN_UP, (18.0, 0.0, 0.0, 0.0), (18.0 + ramp, 0.0, 10.0, 10.0)]
    t0 = 18.0 + ramp
    for k in range(n_pulses):
        s = t0 + k * period
        rows += [(s + 0.5 * period - ramp, 0.0, 10.0, 10.0),
                 (s + 0.5 * period, 0.0, 50.0, 50.0),
                 (s + period - ramp, 0.0, 50.0, 50.0),
                 (s + period, 0.0, 10.0, 10.0)]
    end = t0 + n_pulses * period
    rows += [(end + ramp, 0.0, 0.0, 0.0), (26.0, 0.0, 0.0, 0.0)]
    times, values = _table(rows)
    return Scenario("abs-modulation", times, values,
                    f"{frequency_hz:g} Hz force pulses 10-50 N at speed (ABS-like modulation): "
                    "the pulse edges are shorter than the hydraulic lag")


def creep_stop_scenario() -> Scenario:
    """Low-speed creep: small throttle to a few m/s, coast, gentle brake into standstill."""
    times, values = _table([(0.0, 0.0, 0.0, 0.0), (2.0, 0.0, 0.0, 0.0), (4.0, 0.2, 0.0, 0.0),
                            (8.0, 0.2, 0.0, 0.0), (9.0, 0.0, 0.0, 0.0), (10.0, 0.0, 0.0, 0.0),
                            (12.0, 0.0, 8.0, 8.0), (25.0, 0.0, 8.0, 8.0)])
    return Scenario("creep-stop", times, values,
                    "walking-pace creep braked by a light force into standstill: wheel "
                    "speeds cross the Stribeck region (|w r| < 0.1 m/s)")


#: named scenarios: name -> factory
SCENARIOS = {"paper": paper_scenario, "emergency-stop": emergency_stop_scenario,
             "abs-modulation": abs_modulation_scenario, "creep-stop": creep_stop_scenario}


def named_scenario(name: str) -> Scenario:
    """The named scenario ``name`` (:data:`SCENARIOS`); ParameterError naming the choices."""
    try:
        return SCENARIOS[name]()
    except KeyError:
        raise ParameterError(f"scenario: unknown name {name!r}; expected one of "
                             f"{sorted(SCENARIOS)} or a CSV file", field="scenario") from None


def parse_scenario_csv(text: str | Iterable[str], source: str = "<csv>") -> Scenario:
    """A :class:`Scenario` from CSV with header ``t,thr,F_br`` or ``t,thr,F_br_front,F_br_rear``
    (s, -, N): a string, or lines as an open text file yields them (read as a stream by the
    :mod:`csv` module: quoted cells, a UTF-8 byte-order mark before the header).

    Raises ParameterError naming ``source``, the line (from 1, the header is line 1) and the
    column of the first problem: missing column, unparsable or non-finite value (a number is
    written in ASCII digits, ``1_0`` is not one), time not increasing (or not starting at 0),
    value outside the Table 1 box, duration over an hour, more than
    :data:`MAX_SCENARIO_ROWS` data rows (reading stops there).
    """
    reader = csv.reader(io.StringIO(text) if isinstance(text, str) else text)
    header = [c.strip().lstrip("\ufeff").strip() for c in next(reader, [])]
    columns = _csv_columns(header, source)
    rows: list[list[float]] = []
    for cells in reader:
        if not any(c.strip() for c in cells):
            continue
        if len(rows) == MAX_SCENARIO_ROWS:
            raise ParameterError(f"{source}: line {reader.line_num}: more than "
                                 f"{MAX_SCENARIO_ROWS} data rows; expected at most that many "
                                 f"breakpoints (the table is interpolated linearly)",
                                 field="scenario")
        rows.append(_csv_row([c.strip() for c in cells], header, columns, source,
                             reader.line_num, rows))
    if len(rows) < 2:
        raise ParameterError(f"{source}: expected at least 2 data rows, got {len(rows)}",
                             field="scenario")
    a = np.array(rows)
    return Scenario(source, a[:, 0], a[:, 1:], f"read from {source}")


def _csv_columns(header: list[str], source: str) -> list[int]:
    """Indices of t, thr, F_front, F_rear in the header (F_br serves both brakes)."""
    need = ["t", "thr"]
    brakes = ["F_br_front", "F_br_rear"] if "F_br_front" in header else ["F_br", "F_br"]
    for name in need + brakes:
        if name not in header:
            raise ParameterError(
                f"{source}: line 1: missing column {name!r}; expected header t,thr,F_br or "
                f"t,thr,F_br_front,F_br_rear, got {','.join(header)!r}", field="scenario")
    return [header.index(name) for name in need + brakes]


def _csv_row(cells: list[str], header: list[str], columns: list[int],
             source: str, number: int, previous: list[list[float]]) -> list[float]:
    """One checked data row [t, thr, F_front, F_rear]."""
    boxes = [(0.0, MAX_SCENARIO_DURATION_S), THROTTLE_BOX, FORCE_BOX_N, FORCE_BOX_N]
    row = []
    for j, (col, (lo, hi)) in enumerate(zip(columns, boxes, strict=True)):
        name = header[col]
        where = f"{source}: line {number}, column {col + 1} ({name})"
        if col >= len(cells) or not cells[col]:
            raise ParameterError(f"{where}: missing value", field="scenario")
        cell = cells[col]
        value = _number(cell)
        if value is None:
            raise ParameterError(f"{where}: not a number: {cell!r}", field="scenario")
        if not math.isfinite(value):
            raise ParameterError(f"{where}: not finite: {cell!r}", field="scenario")
        if not lo <= value <= hi:
            raise ParameterError(f"{where}: {cell} outside [{lo:g}, {hi:g}]",
                                 field="scenario")
        if j == 0 and (value <= previous[-1][0] if previous else value != 0.0):
            expected = (f"> {previous[-1][0]:.12g} (time must increase)" if previous
                        else "0")
            raise ParameterError(f"{where}: expected {expected}, got {cell}", field="scenario")
        row.append(value)
    return row


def _number(cell: str) -> float | None:
    """The value of a CSV cell written as a plain number (ASCII, no ``_`` separators, which
    :class:`float` would accept), else None; ``nan``/``inf`` parse (and are refused later)."""
    if "_" in cell or not cell.isascii():
        return None
    try:
        return float(cell)
    except ValueError:
        return None
