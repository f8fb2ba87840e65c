"""Termination signals end every command as Ctrl-C does: SIGINT, SIGTERM and SIGHUP.

The first of them raises :class:`Terminated` (a ``KeyboardInterrupt``) in the main thread, so
every ``except KeyboardInterrupt`` / ``finally`` on the way out runs: recordings are flushed
and marked ``complete=false`` with the reason, children are stopped. Later ones are ignored
while that happens (the clean-up is bounded; SIGKILL always works). The exit code is
``128 + signal number``, as a shell reports a process killed by that signal:

=========  ====  ==========================================
signal     code  typical sender
=========  ====  ==========================================
SIGHUP     129   the terminal closed (ssh session lost)
SIGINT     130   Ctrl-C
SIGTERM    143   ``kill PID``, systemd, a batch scheduler
=========  ====  ==========================================
"""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Callable
from types import FrameType
from typing import Any

__all__ = ["HANDLED", "Terminated", "exit_code", "install"]

#: the signals that end a command cleanly
HANDLED = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
#: delay before a signal swallowed by a finaliser is delivered again [s]
REDELIVER_S = 0.01


class Terminated(KeyboardInterrupt):
    """Raised in the main thread by the first termination signal.

    Attributes
    ----------
    signum : int
        The signal number.
    """

    def __init__(self, signum: int) -> None:
        self.signum = signum
        super().__init__(f"{signal.Signals(signum).name} received")


def exit_code(exc: BaseException) -> int:
    """``128 + signal number`` for a :class:`Terminated`, 130 for a plain KeyboardInterrupt."""
    return 128 + getattr(exc, "signum", signal.SIGINT)


def install() -> Callable[[], None]:
    """Route SIGINT, SIGTERM and SIGHUP to :class:`Terminated`; returns a function restoring
    the previous handlers. Main thread only (as :func:`signal.signal`).

    A signal can land while the main thread runs a finaliser (``__del__``, a weakref
    callback): Python reports an exception raised there as "ignored" and goes on, so the
    command would run to its end and exit 0. Such a swallowed :class:`Terminated` is caught
    in :data:`sys.unraisablehook` and the signal sent to the main thread again a moment
    later, until it lands where it ends the command.
    """
    previous = {signum: signal.getsignal(signum) for signum in HANDLED}
    previous_hook = sys.unraisablehook
    main_thread = threading.get_ident()
    fired: list[int] = []
    rearmed = threading.Event()

    def handler(signum: int, frame: FrameType | None) -> None:
        if fired and not rearmed.is_set():  # already stopping: let the clean-up finish
            return
        rearmed.clear()
        fired.append(signum)
        raise Terminated(fired[0])

    def unraisable(info: Any) -> None:
        if not isinstance(info.exc_value, Terminated):
            previous_hook(info)
            return
        rearmed.set()  # swallowed by a finaliser: deliver it again, outside of it
        again = threading.Timer(REDELIVER_S, signal.pthread_kill,
                                (main_thread, info.exc_value.signum))
        again.name = "signal-redeliver"
        again.daemon = True
        again.start()

    for signum in HANDLED:
        signal.signal(signum, handler)
    sys.unraisablehook = unraisable

    def restore() -> None:
        for signum, old in previous.items():
            signal.signal(signum, old)
        sys.unraisablehook = previous_hook

    return restore
