"""Fixed-step explicit RK4 kernels: the generic form, the test oracle of the substructures' copies.

The substructures do not call these: each carries its own RK4 copy specialised for numba's
cache (:mod:`models.hybrid`, :mod:`models.brake`, :mod:`models.ecvt`); the tests check every copy
against :func:`rk4_step`.

Every substructure writes its dynamics as a numba kernel with one signature,

    f(t, x, u, p, dx) -> None     # writes dx/dt into dx, allocates nothing

where ``t`` is time [s], ``x`` the state, ``u`` the inputs held constant over the
step (zero-order hold, the co-simulation contract) and ``p`` the parameter array.
``rk4_step`` takes ``f`` as a first-class function; numba specialises it per ``f``,
so the call costs the same as a hand-inlined RK4.

Work arrays are passed in (``Rk4Workspace``) so that the real-time tick does not
allocate.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from models._typing import FloatArray


@njit(cache=True, fastmath=False)
def rk4_step(f, t, x, u, p, h, k1, k2, k3, k4, xtmp):
    """Advance ``x`` in place by one classical RK4 step of size ``h`` [s]."""
    n = x.shape[0]
    f(t, x, u, p, k1)
    for i in range(n):
        xtmp[i] = x[i] + 0.5 * h * k1[i]
    f(t + 0.5 * h, xtmp, u, p, k2)
    for i in range(n):
        xtmp[i] = x[i] + 0.5 * h * k2[i]
    f(t + 0.5 * h, xtmp, u, p, k3)
    for i in range(n):
        xtmp[i] = x[i] + h * k3[i]
    f(t + h, xtmp, u, p, k4)
    for i in range(n):
        x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@njit(cache=True)
def rk4_advance(f, t0, x, u, p, h, n_steps, work):
    """Advance ``x`` in place by ``n_steps`` RK4 steps of ``h`` from ``t0``; ``work`` is (5, n)."""
    t = t0
    for k in range(n_steps):
        rk4_step(f, t, x, u, p, h, work[0], work[1], work[2], work[3], work[4])
        t = t0 + (k + 1) * h  # from the step counter, never a running float sum
    return t


def rk4_workspace(n_states: int) -> FloatArray:
    """Preallocated stage buffers for :func:`rk4_advance`, shape (5, n_states)."""
    return np.zeros((5, n_states))
