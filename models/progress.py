"""The optional progress display: one home for "progress on stderr when asked, else nothing".

On a terminal it is a ``tqdm`` bar; when stderr is not a terminal (a log file, CI, a pipe) a
bar's carriage returns would pile up into one unreadable line, so it is plain lines instead,
at most one every :data:`LINE_INTERVAL_S` seconds plus one at the end. A disabled ``tqdm`` still
starts its monitor thread, so a caller that does not want progress gets None (and guards its
``update`` calls) instead of ``tqdm(disable=True)``.
"""

from __future__ import annotations

import sys
import time
from typing import Any

#: least time between two progress lines when stderr is not a terminal [s]
LINE_INTERVAL_S = 5.0


def progress_bar(total: int, enabled: bool, desc: str, **options: Any) -> Any:
    """A ``tqdm`` bar (or :class:`ProgressLines` off a terminal) on stderr of ``total`` items
    (``options`` go to tqdm; ``initial`` and ``unit`` also to the lines), or None.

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
    if not sys.stderr.isatty():
        return ProgressLines(total, desc, initial=int(options.get("initial", 0)),
                             unit=str(options.get("unit", "it")))
    from tqdm import tqdm  # noqa: PLC0415  (only when a bar is wanted)

    return tqdm(total=total, desc=desc, file=sys.stderr, **options)


class ProgressLines:
    """The bar's interface (``n``, ``update``, ``set_postfix``, ``close``) as log lines:
    ``desc: n/total unit (pct %), elapsed s[, postfix]``, rate-limited."""

    def __init__(self, total: int, desc: str, *, initial: int = 0, unit: str = "it",
                 interval_s: float = LINE_INTERVAL_S) -> None:
        self.total, self.desc, self.unit = int(total), desc, unit
        #: items done so far (as tqdm's ``n``)
        self.n = int(initial)
        self.interval_s = interval_s
        self._postfix = ""
        self._t0 = self._last = time.monotonic()
        self._closed = False

    def update(self, n: int = 1) -> None:
        self.n += int(n)
        now = time.monotonic()
        if now - self._last >= self.interval_s:
            self._last = now
            self._write(now)

    def set_postfix(self, refresh: bool = False, **values: Any) -> None:
        self._postfix = ", ".join(f"{k}={v}" for k, v in values.items())

    def close(self) -> None:
        """One last line (idempotent)."""
        if not self._closed:
            self._closed = True
            self._write(time.monotonic())

    def _write(self, now: float) -> None:
        pct = f" ({100.0 * self.n / self.total:.0f} %)" if self.total > 0 else ""
        extra = f", {self._postfix}" if self._postfix else ""
        sys.stderr.write(f"{self.desc}: {self.n}/{self.total} {self.unit}{pct}, "
                         f"{now - self._t0:.0f} s{extra}\n")
        sys.stderr.flush()
