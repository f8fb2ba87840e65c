"""The optional progress bar: one home for "a tqdm on stderr when asked, else nothing".

A disabled ``tqdm`` still starts its monitor thread, so a caller that does not want a bar gets
None (and guards its ``update`` calls) instead of ``tqdm(disable=True)``.
"""

from __future__ import annotations

import sys
from typing import Any


def progress_bar(total: int, enabled: bool, desc: str, **options: Any) -> Any:
    """A ``tqdm`` bar on stderr of ``total`` items (``options`` go to tqdm), or None.

    Parameters
    ----------
    total : int
        Number of items (steps, runs, design points).
    enabled : bool
        False returns None and imports nothing.
    desc : str
        Label in front of the bar.
    """
    if not enabled:
        return None
    from tqdm import tqdm  # noqa: PLC0415  (only when a bar is wanted)

    return tqdm(total=total, desc=desc, file=sys.stderr, **options)
