"""Events that change a node's state: repeated by their sender, believed only in agreement.

A control request (configure, start, stop, reset) or a reported state change (the bench entering
fault or safe stop) changes what a node does, so no single frame may do it: on a bus other nodes
write to, a random frame passes the 8-bit CRC 2 times in 256 (the register of no session or of the
current one), and at 100 random frames a second per frame ID that is one such frame every few
seconds. The sender puts each event on the bus several times back to back (the event repetition
of CAN signal specs: :data:`REQUEST_REPEATS`, :data:`STATE_CHANGE_REPEATS`); the receiver believes
an accepted frame only when the accepted frame of the same ID before it says the same (the same
control request and parameters; the same state and reason) and their alive counters are 1 to
``REPEATS - 1`` apart (:class:`Agreement`).

Random frames agree with p = (2/256)**2 * (2/16) * 2**-52 per pair for a control request (two
CRC passes, a counter step in range, the same 52 payload bits), and a random frame can never make
a genuine one say something else: a pair needs two frames that say it. One frame of a repetition
lost, or a stray frame accepted between two of them, and the other two still agree.
"""

from __future__ import annotations

from collections.abc import Hashable

from hil.link.contract.codec import ALIVE_MODULUS

__all__ = ["REQUEST_REPEATS", "STATE_CHANGE_REPEATS", "Agreement"]

#: HostControl frames the host sends back to back for each request
REQUEST_REPEATS = 3
#: BenchStatus frames the bench sends back to back on every state change
STATE_CHANGE_REPEATS = 3


class Agreement:
    """Whether an accepted frame agrees with the one before it (see the module).

    Parameters
    ----------
    repeats : int
        How many times the sender repeats an event: counters up to ``repeats - 1`` apart agree
        (one frame of the repetition may be lost).

    Examples
    --------
    >>> agree = Agreement(3)
    >>> [agree.agrees(alive, "stop") for alive in (14, 15, 0)]
    [False, True, True]
    >>> agree.agrees(1, "reset"), agree.agrees(3, "reset"), agree.agrees(7, "reset")
    (False, True, False)
    """

    def __init__(self, repeats: int) -> None:
        self.repeats = repeats
        #: alive counter and what the last accepted frame said (None: no frame yet)
        self._last: tuple[int, Hashable] | None = None

    def agrees(self, alive: int, said: Hashable) -> bool:
        """Note an accepted frame (its alive counter and what it says); True to believe it."""
        last, self._last = self._last, (alive, said)
        if last is None or last[1] != said:
            return False
        return 1 <= (alive - last[0]) % ALIVE_MODULUS < self.repeats

    def reset(self) -> None:
        """Forget the last frame (a new session: its frames never pair with an earlier one's)."""
        self._last = None
