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
