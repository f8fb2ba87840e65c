"""Range checks shared by the substructure parameter dataclasses (validate all, raise once)."""

from __future__ import annotations

import math
from collections.abc import Iterable


def range_problems(owner: str, obj: object, ranges: Iterable[tuple[str, float, float, str]]
                   ) -> tuple[list[str], str | None]:
    """Check ``getattr(obj, name)`` in ``[low, high]`` for each ``(name, low, high, unit)``.

    Returns every problem (``'<owner> parameter "name": expected within [lo, hi] unit, got v'``)
    and the first offending name, so the caller raises one error listing all of them.
    """
    problems: list[str] = []
    first: str | None = None
    for name, low, high, unit in ranges:
        value = getattr(obj, name)
        if not (isinstance(value, (int, float)) and not isinstance(value, bool)
                and math.isfinite(value) and low <= value <= high):
            problems.append(f'{owner} parameter "{name}": expected within [{low}, {high}] '
                            f"{unit}, got {value!r}")
            first = first or name
    return problems, first


def whole_steps(span: float, step: float) -> int:
    """Number of ``step`` in ``span`` if ``span`` is a positive whole multiple of it, else 0.

    The one home of the "whole multiple of the step" check (exchange period vs host step, run
    duration vs exchange period, eCVT interval vs its step): ``n = round(span / step) >= 1`` and
    ``|span / step - n| <= 1e-9 max(1, span / step)`` (relative: float rounding of decimal steps
    such as 1e-4 s passes, a real remainder does not). Both in the same unit (s).
    """
    ratio = float(span) / float(step)
    if not math.isfinite(ratio):
        return 0
    n = round(ratio)
    return n if n >= 1 and abs(ratio - n) <= 1e-9 * max(1.0, ratio) else 0
