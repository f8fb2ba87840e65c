"""The driving scenario reads the source's Eqs. 10-12 as continuous trapezoids."""

from __future__ import annotations

import numpy as np
import pytest

from models import scenario


@pytest.mark.parametrize(
    ("t", "expected"),
    [(0.0, 0.0), (4.999, 0.0), (5.0, 0.0), (7.0, 0.25), (9.0, 0.5), (11.0, 0.5), (13.0, 0.5),
     (15.0, 0.25), (17.0, 0.0), (30.0, 0.0), (45.0, 0.0)],
)
def test_throttle_trapezoid(t: float, expected: float) -> None:
    assert scenario.throttle(t) == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize(
    ("t", "expected"),
    [(0.0, 0.0), (19.99, 0.0), (20.0, 0.0), (22.5, 25.0), (25.0, 50.0), (30.0, 50.0),
     (32.0, 50.0), (34.5, 25.0), (37.0, 0.0), (40.0, 0.0)],
)
def test_brake_force_trapezoid(t: float, expected: float) -> None:
    assert scenario.brake_force(t) == pytest.approx(expected, abs=1e-12)


def test_inputs_are_continuous() -> None:
    t = np.arange(0.0, 45.0, 1e-4)
    ramps = ((scenario.throttle_series(t), 0.125), (scenario.brake_force_series(t), 10.0))
    for series, slope in ramps:
        assert np.max(np.abs(np.diff(series))) <= slope * 1e-4 * (1 + 1e-9)


def test_road_profile() -> None:
    assert scenario.road_height(0.0) == 0.0
    assert scenario.road_height(2.0) == 0.0
    x = np.linspace(2.01, 60.0, 5000)
    h = scenario.road_height_series(x)
    assert h.max() <= 0.0 + 1e-15
    assert h.min() == pytest.approx(-0.04, abs=1e-5)
    # The slope kernel is the derivative of the height kernel.
    dx = 1e-6
    for xi in (2.5, 7.3, 11.0):
        numeric = (scenario.road_height(xi + dx) - scenario.road_height(xi - dx)) / (2 * dx)
        assert scenario.road_slope(xi) == pytest.approx(numeric, rel=1e-6, abs=1e-9)
