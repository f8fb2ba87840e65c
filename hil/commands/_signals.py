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
from collections.abc import Callable
from types import FrameType

__all__ = ["HANDLED", "Terminated", "exit_code", "install"]

#: the signals that end a command cleanly
HANDLED = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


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
    the previous handlers. Main thread only (as :func:`signal.signal`)."""
    previous = {signum: signal.getsignal(signum) for signum in HANDLED}
    fired: list[int] = []

    def handler(signum: int, frame: FrameType | None) -> None:
        if fired:  # already stopping: let the clean-up finish
            return
        fired.append(signum)
        raise Terminated(signum)

    for signum in HANDLED:
        signal.signal(signum, handler)

    def restore() -> None:
        for signum, old in previous.items():
            signal.signal(signum, old)

    return restore
