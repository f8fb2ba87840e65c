"""Delay compensation of the bench's feedback: polynomial extrapolation over its measured age.

Feedback answering command ``j`` carries the bench's outputs at ``t_{j+1}``; the host uses it at
exchange ``k``, so it is ``h = k - (j + 1)`` periods old (0 at the ideal feedback age 1). Held as
is (``none``) it is a zero-order hold; ``linear`` and ``quadratic`` extrapolate the last two or
three received samples to ``t_k`` with the Lagrange polynomial through them (Horiuchi et al.'s
polynomial predictor for real-time hybrid testing, written for unequally spaced samples so a
lost frame does not bias it). Pure functions and a small history; no clock, no I/O.

:class:`DelayLine` emulates a fixed transport delay on the host side (a feedback answering ``j``
becomes usable only at exchange ``j + 1 + d``): the same delay in lockstep (deterministic) and
in real time, for the compensation table of ``bench/bench_compensation.py``.
"""

from __future__ import annotations

import collections
from dataclasses import dataclass, field

__all__ = ["COMPENSATION_ORDERS", "DelayLine", "FeedbackPredictor", "lagrange_extrapolate"]

#: --compensate choice -> polynomial order
COMPENSATION_ORDERS: dict[str, int] = {"none": 0, "linear": 1, "quadratic": 2}


def lagrange_extrapolate(xs: tuple[float, ...], ys: tuple[float, ...], x: float) -> float:
    """Value at ``x`` of the polynomial through the points ``(xs[i], ys[i])`` (distinct xs).

    Examples
    --------
    >>> lagrange_extrapolate((0.0, 1.0, 2.0), (0.0, 1.0, 4.0), 3.0)  # y = x^2
    9.0
    """
    total = 0.0
    for i, (xi, yi) in enumerate(zip(xs, ys, strict=True)):
        weight = 1.0
        for m, xm in enumerate(xs):
            if m != i:
                weight *= (x - xm) / (xi - xm)
        total += weight * yi
    return total


@dataclass
class FeedbackPredictor:
    """The last ``order + 1`` feedback samples and their extrapolation to the using exchange.

    Parameters
    ----------
    order : int
        0 (hold), 1 (linear) or 2 (quadratic).
    """

    order: int = 0
    _samples: collections.deque[tuple[float, float, float]] = field(init=False)

    def __post_init__(self) -> None:
        if self.order not in COMPENSATION_ORDERS.values():
            raise ValueError(f"order: expected 0, 1 or 2, got {self.order!r}")
        self._samples = collections.deque(maxlen=self.order + 1)

    def push(self, j: int, w_en: float, tau_vd: float) -> None:
        """Feedback answering command ``j`` (the bench's outputs at exchange ``j + 1``)."""
        self._samples.append((float(j + 1), w_en, tau_vd))

    def predict(self, k: int) -> tuple[float, float]:
        """``(w_en, tau_vd)`` [rad/s, N m] extrapolated to exchange ``k``.

        With fewer samples than ``order + 1`` (start of a run) the order drops accordingly.
        """
        samples = self._samples
        if not samples:
            raise ValueError("predict: no feedback sample yet")
        t_last, w_last, tau_last = samples[-1]
        if len(samples) == 1 or k <= t_last:
            return w_last, tau_last
        xs = tuple(s[0] for s in samples)
        return (lagrange_extrapolate(xs, tuple(s[1] for s in samples), float(k)),
                lagrange_extrapolate(xs, tuple(s[2] for s in samples), float(k)))


@dataclass
class DelayLine:
    """Hold accepted feedback back ``delay_periods`` exchanges (an emulated transport delay)."""

    delay_periods: int = 0
    _queue: collections.deque[tuple[int, float, float]] = field(
        init=False, default_factory=collections.deque)

    def put(self, j: int, w_en: float, tau_vd: float) -> None:
        """A feedback answering command ``j`` arrived."""
        self._queue.append((j, w_en, tau_vd))

    def release(self, k: int) -> tuple[int, float, float] | None:
        """The newest feedback usable at exchange ``k`` (answering ``j <= k - 1 - delay``)."""
        out = None
        queue = self._queue
        while queue and queue[0][0] + 1 + self.delay_periods <= k:
            out = queue.popleft()
        return out
