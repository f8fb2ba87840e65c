"""A named background loop that never swallows its errors: they are kept and re-raised."""

from __future__ import annotations

import threading
from collections.abc import Callable


class BackgroundLoop:
    """Call ``step()`` every ``interval_s`` from a named daemon thread until :meth:`close`.

    ``final()`` (if given) runs once after the last step, in the thread. An exception in either
    stops the loop, is kept in ``.exception`` and is re-raised by :meth:`close`.
    """

    def __init__(self, name: str, step: Callable[[], bool | None], interval_s: float, *,
                 final: Callable[[], None] | None = None) -> None:
        self._step = step
        self._final = final
        self._interval = float(interval_s)
        self._stop = threading.Event()
        #: the exception that ended the loop, if any
        self.exception: BaseException | None = None
        self._closed = False
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        try:
            while not self._stop.wait(self._interval):
                if self._step():
                    break
            if self._final is not None:
                self._final()
        except BaseException as err:  # re-raised by close(): never swallowed
            self.exception = err

    def close(self) -> None:
        """Stop, wait for the thread, re-raise its exception. Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        self._thread.join()
        if self.exception is not None:
            raise self.exception
