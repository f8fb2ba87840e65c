"""Delay compensation on closed-form signals: exact for polynomials up to its order."""

from __future__ import annotations

import math

import pytest

from hil.host.compensation import DelayLine, FeedbackPredictor, lagrange_extrapolate


@pytest.mark.parametrize(("order", "f"), [(1, lambda t: 3.0 - 2.0 * t),
                                          (2, lambda t: 1.0 + t - 0.5 * t * t)])
def test_exact_on_polynomials_of_its_order(order, f) -> None:
    predictor = FeedbackPredictor(order)
    for j in range(10, 10 + order + 1):  # feedback answering j = outputs at exchange j + 1
        predictor.push(j, f(j + 1), 2.0 * f(j + 1))
    k = 10 + order + 1 + 3  # three periods beyond the newest sample
    w, tau = predictor.predict(k)
    assert w == pytest.approx(f(k), abs=1e-12) and tau == pytest.approx(2.0 * f(k), abs=1e-12)


def test_error_on_a_sine_shrinks_with_the_order() -> None:
    """sin(w t) extrapolated 2 periods: the error of order n scales with (w h)^(n+1)."""
    w = 0.05  # rad per period
    errors = []
    for order in (0, 1, 2):
        predictor = FeedbackPredictor(order)
        for j in range(97, 100):
            predictor.push(j, math.sin(w * (j + 1)), 0.0)
        errors.append(abs(predictor.predict(102)[0] - math.sin(w * 102)))
    # w h = 0.15 rad: each order gains at least a factor 3 here (measured 4.6 and 53)
    assert errors[0] > 3 * errors[1] > 9 * errors[2] > 0.0


def test_unequal_spacing_after_a_lost_frame() -> None:
    predictor = FeedbackPredictor(1)
    predictor.push(3, 4.0, 0.0)   # t = 4
    predictor.push(5, 6.0, 0.0)   # t = 6 (feedback for 4 lost): slope 1 still
    assert predictor.predict(8)[0] == pytest.approx(8.0)


def test_no_extrapolation_at_the_ideal_age_or_with_one_sample() -> None:
    predictor = FeedbackPredictor(2)
    predictor.push(-1, 5.0, 1.0)
    assert predictor.predict(3) == (5.0, 1.0)  # one sample: hold
    predictor.push(0, 6.0, 2.0)
    assert predictor.predict(1) == (6.0, 2.0)  # age 1: the sample is at t_k already


def test_lagrange_through_three_points() -> None:
    assert lagrange_extrapolate((0.0, 1.0, 3.0), (1.0, 2.0, 10.0), 2.0) == pytest.approx(5.0)


def test_delay_line_releases_after_d_exchanges() -> None:
    line = DelayLine(2)
    line.put(0, 1.0, 1.0)
    line.put(1, 2.0, 2.0)
    assert line.release(2) is None  # answering 0 is usable from exchange 0 + 1 + 2 = 3
    assert line.release(3) == (0, 1.0, 1.0)
    assert line.release(4) == (1, 2.0, 2.0)
    assert line.release(5) is None


def test_bad_order() -> None:
    with pytest.raises(ValueError, match="order"):
        FeedbackPredictor(3)
