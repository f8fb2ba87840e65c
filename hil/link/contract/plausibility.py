"""Plausibility of received values: physical range and rate of change, as pure functions.

The E2E layer (:class:`~hil.link.contract.codec.E2EReceiver`) says a frame arrived intact and in
order; it cannot say the values make sense. A node that sends well-formed nonsense (a forged
frame, a confused peer) passes E2E. Before a value is applied, the receiver checks:

* range: the DBC's nominal ``[min|max]`` (the codec already reports ``OUT_OF_RANGE``);
* sequence: the allowance grows with the ``seq`` gap from the last accepted frame up to
  :data:`MAX_SEQ_GAP` periods and no further (a repeat counts as one period): a frame cannot
  claim a long gap to widen its allowance, and a genuine frame after a longer gap (the host
  stalled 26 ms, caught up in a burst, and the bench answered the newest command) is checked
  against 16 periods of change instead of being refused (refusing it locked the reference: every
  later frame was refused too, and the run stopped "bench lost");
* rate: ``|x_k - x_prev| <= rate_max * dt + 2 * scale``, with ``dt`` the time between the
  two frames from their ``seq`` (``seq`` difference modulo 256 times the exchange period), so
  lost frames widen the allowance instead of tripping it.

This is no security measure (anyone who knows the DBC can send plausible values); it stops
nonsense from a confused or naive node and makes a random frame that slipped through E2E
(about 1 in 455) harmless. See docs/security.md.

Default rate limits (:class:`RateLimits`) are 20x the largest rate seen in the 45 s scenario over
four prototypes (nominal, LHS 0, 7, 19; fom brakes; sampled at the 1 ms exchange):

==========  ===================  ===================
signal      largest seen         limit
==========  ===================  ===================
``tau_en``  25 N m/s             500 N m/s
``w_vd``    601 rad/s^2          12 000 rad/s^2
``thr``     0.125 1/s            10 1/s (full travel in 0.1 s: a throttle actuator's limit)
``w_en``    1 019 rad/s^2        20 000 rad/s^2
``tau_vd``  670 N m/s            50 000 N m/s (the bench's safe-stop ramp: 38 N m in 2 ms)
==========  ===================  ===================

A jump such as ``w_en`` 167 -> 900 rad/s in one 1 ms exchange (7.3e5 rad/s^2) or ``tau_en``
10 -> 100 N m is refused; any genuine trajectory of the scenario passes with a 20x margin.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from hil.link.contract.codec import FrameCodec
from hil.link.contract.e2e import Check

__all__ = ["MAX_SEQ_GAP", "Plausibility", "RateLimits", "check_range", "check_rate"]

#: largest ``seq`` step from the last accepted frame that widens the rate allowance [exchanges]:
#: a forged frame cannot claim more time than that
MAX_SEQ_GAP = 16


def _default_rates() -> dict[str, float]:
    return {"tau_en": 500.0, "w_vd": 12_000.0, "thr": 10.0, "w_en": 20_000.0,
            "tau_vd": 50_000.0}


@dataclass(frozen=True)
class RateLimits:
    """Largest plausible rate of change per signal [signal unit / s].

    Attributes
    ----------
    rates : dict of str to float
        Signal name -> limit; signals not named are not rate-checked.
    """

    rates: Mapping[str, float] = field(default_factory=_default_rates)


def check_range(frame: FrameCodec, values: Sequence[float]) -> str | None:
    """Name of the first physical signal outside the DBC nominal range (or NaN), else None.

    Examples
    --------
    >>> from hil.link.contract import load_contract
    >>> check_range(load_contract().command, (0, 10.0, 100.0, 0.5)) is None
    True
    >>> check_range(load_contract().command, (0, 150.0, 100.0, 0.5))
    'tau_en'
    """
    return _Bounds(frame, RateLimits()).outside_range(values)


def check_rate(frame: FrameCodec, previous: Sequence[float], values: Sequence[float],
               dt: float, limits: RateLimits) -> str | None:
    """Name of the first signal that changed faster than its limit over ``dt`` [s], else None.

    The allowance is ``rate * dt + 2 * scale`` (one raw step of quantisation in each value).

    Examples
    --------
    >>> from hil.link.contract import load_contract
    >>> fb = load_contract().feedback
    >>> check_rate(fb, (0, 167.0, 10.0), (1, 168.0, 10.0), 1e-3, RateLimits()) is None
    True
    >>> check_rate(fb, (0, 167.0, 10.0), (1, 900.0, 10.0), 1e-3, RateLimits())
    'w_en'
    """
    return _Bounds(frame, limits).too_fast(previous, values, dt)


class _Bounds:
    """One frame's range and rate limits, looked up once: the checks run on every received
    frame of both nodes, where a name lookup per signal and value was most of their cost."""

    __slots__ = ("ranges", "rates")

    def __init__(self, frame: FrameCodec, limits: RateLimits) -> None:
        layouts = [(i, name, frame.layouts[name]) for i, name in enumerate(frame.signals)]
        #: (index, name, minimum, maximum) of each physical signal, in signal order
        self.ranges = tuple((i, name, lay.minimum, lay.maximum) for i, name, lay in layouts
                            if lay.is_physical)
        #: (index, name, rate limit, quantisation allowance) of each rate-checked signal
        self.rates = tuple((i, name, limits.rates[name], 2.0 * lay.scale)
                           for i, name, lay in layouts if name in limits.rates)

    def outside_range(self, values: Sequence[float]) -> str | None:
        for index, name, low, high in self.ranges:
            if not low <= values[index] <= high:  # NaN too
                return name
        return None

    def too_fast(self, previous: Sequence[float], values: Sequence[float],
                 dt: float) -> str | None:
        for index, name, rate, quantum in self.rates:
            if not abs(values[index] - previous[index]) <= rate * dt + quantum:
                return name
        return None


class Plausibility:
    """Range and rate checks of one frame's values in a run (keeps the last accepted values).

    Parameters
    ----------
    frame : FrameCodec
        A frame with a ``seq`` signal (command or feedback).
    period_s : float
        Exchange period T [s]; ``dt = ((seq - seq_prev) mod 256) * T``.
    limits : RateLimits
        Rate limits.

    Attributes
    ----------
    refused : dict of str to int
        Values refused, per signal name.
    """

    def __init__(self, frame: FrameCodec, period_s: float,
                 limits: RateLimits | None = None) -> None:
        if not (math.isfinite(period_s) and period_s > 0):
            raise ValueError(f"period_s: expected a positive period, got {period_s}")
        self.frame = frame
        self.period_s = period_s
        self.limits = limits or RateLimits()
        self._seq_index = frame.signals.index("seq")
        self._seq_mod = 1 << frame.layouts["seq"].length
        self._bounds = _Bounds(frame, self.limits)
        self._previous: Sequence[float] | None = None
        #: the accepted values before ``_previous``: the reference if ``_previous`` was a stray
        self._before: Sequence[float] | None = None
        self.refused: dict[str, int] = {}

    def reset(self) -> None:
        """New run: forget the previous values (the first frame is range-checked only)."""
        self._previous = self._before = None

    def _rate(self, previous: Sequence[float], values: Sequence[float]) -> str | None:
        """The rate check against one earlier accepted frame (see :func:`check_rate`)."""
        steps = (int(values[self._seq_index]) - int(previous[self._seq_index])) % self._seq_mod
        # a longer gap is genuine after a stall of the sender (a host catching up sends a
        # burst, the bench answers the newest): allowed, but its allowance stays capped
        steps = min(max(steps, 1), MAX_SEQ_GAP)
        return self._bounds.too_fast(previous, values, steps * self.period_s)

    def check(self, values: Sequence[float]) -> tuple[Check, str | None]:
        """``(OK, None)`` or ``(IMPLAUSIBLE, signal)``; accepted values become the reference.

        A frame refused against the last accepted one but plausible against the one before it
        is accepted: the last one was a stray (random bytes that passed E2E with values near
        enough to pass, as a third of feedback frames do against a 16-period allowance), and
        the genuine stream must not be refused from then on because a stray moved the
        reference (in lockstep, every refused answer stalls the host)."""
        bad = self._bounds.outside_range(values)
        previous, before = self._previous, self._before
        if bad is None and previous is not None:
            bad = self._rate(previous, values)
            if bad is not None and before is not None and self._rate(before, values) is None:
                bad, previous = None, before
        if bad is not None:
            self.refused[bad] = self.refused.get(bad, 0) + 1
            return Check.IMPLAUSIBLE, bad
        self._before, self._previous = previous, tuple(values)
        return Check.OK, None
