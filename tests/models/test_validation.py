"""The one-home helpers: the whole-multiple-of-the-step check and the optional progress bar."""

from __future__ import annotations

import pytest

from models._validation import whole_steps
from models.progress import progress_bar


@pytest.mark.parametrize(("span", "step", "n"), [
    (1e-3, 1e-4, 10), (45.0, 1e-3, 45000), (0.0003, 0.0001, 3), (5e-5, 5e-5, 1),
    (1.5e-4, 1e-4, 0), (1e-3 + 1e-9, 1e-4, 0), (0.0, 1e-4, 0), (-1e-3, 1e-4, 0),
    (float("nan"), 1e-4, 0), (float("inf"), 1e-4, 0),
])
def test_whole_steps(span: float, step: float, n: int) -> None:
    assert whole_steps(span, step) == n


def test_progress_bar_is_none_when_disabled() -> None:
    assert progress_bar(10, False, "x") is None
    bar = progress_bar(3, True, "x", leave=False)
    try:
        bar.update(3)
        assert bar.n == 3
    finally:
        bar.close()
