"""What the grey-box brake NARX ROMs and the black-box NARX ROMs have in common: the filter bank,
the nonlinear map on its regressors (fit, packed body, compiled sum) and the free run.

The brake ROMs (:mod:`models.rom.narx`, stepped by :mod:`models.rom.narx_evaluator`) filter one
input, the lever force over its maximum, and feed the map into the pad's clamp force and the
friction curve; the black-box ROMs (:mod:`models.rom.blackbox_narx`) filter every input scaled
to its box and take the map as the output. Between the scaling and the output both do the same
thing, written here once so that the two families cannot drift apart::

    e_j,k = a_j e_j,k-1 + (1 - a_j) x_k      a_j = exp(-h / T_j), every scaled input x
    z     = 2 (x, e_1 .. e_m) - 1             the regressors, on [-1, 1]
    f(z)  = total-degree Legendre expansion  or  one tanh hidden layer

Packed body of the map (after each family's header, box, poles and curves), read by
:func:`pce_sum` and :func:`ffnn_sum`:

    PCE:  P rows (alpha_0 .. alpha_{n-1}, c), c scaled for plain Legendre products
    FFNN: W1 (H x n, row-major), b1 (H), W2 (H), b2

Scratch of the compiled step: regressor ``j`` at ``buf[at + j * TABLE]``, with room behind it
for its Legendre table P_0 .. P_top (``TABLE`` slots, top degree :data:`MAX_NARX_DEGREE`).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numba import njit

from models._typing import FloatArray, IntArray

#: largest degree of a NARX PCE: the Legendre tables of the compiled step are this deep
MAX_NARX_DEGREE = 6
#: largest tanh hidden layer of a NARX FFNN
MAX_NARX_HIDDEN = 256
#: slots per regressor in the scratch of a compiled step (its Legendre table)
TABLE = MAX_NARX_DEGREE + 1


# ---------------------------------------------------------------------------------------------
# the filter bank
# ---------------------------------------------------------------------------------------------
def filter_poles(step: float, time_constants: tuple[float, ...]) -> FloatArray:
    """Poles ``a_j = exp(-h / T_j)`` of the filter bank for the sample time ``step`` [s]."""
    poles: FloatArray = np.exp(-step / np.asarray(time_constants, dtype=np.float64))
    return poles


@njit(cache=True)
def filter_regressors(poles, r):
    """Regressors (n, d(m+1)) on [-1, 1] of the scaled inputs r (n, d), zero initial filters:
    input i at column i(m+1), its filters behind it (the order of the packed PCE rows)."""
    n, d = r.shape
    m = poles.shape[0]
    out = np.empty((n, d * (m + 1)))
    e = np.zeros((d, m))
    for k in range(n):
        for i in range(d):
            base = i * (m + 1)
            out[k, base] = 2.0 * r[k, i] - 1.0
            for j in range(m):
                e[i, j] = poles[j] * e[i, j] + (1.0 - poles[j]) * r[k, i]
                out[k, base + 1 + j] = 2.0 * e[i, j] - 1.0
    return out


@njit(cache=True)
def filter_step(packed, poles, m, r, state, at, buf, out):
    """One step of the filters of one scaled input ``r``: the m states ``state[at:at + m]``
    (poles ``packed[poles:poles + m]``) advance, and its m + 1 regressors go to the scratch
    ``buf[out + j * TABLE]``, as :func:`filter_regressors` computes them offline."""
    buf[out] = 2.0 * r - 1.0
    for j in range(m):
        a = packed[poles + j]
        state[at + j] = a * state[at + j] + (1.0 - a) * r
        buf[out + (1 + j) * TABLE] = 2.0 * state[at + j] - 1.0


# ---------------------------------------------------------------------------------------------
# the map: compiled sums on the scratch
# ---------------------------------------------------------------------------------------------
@njit(cache=True)
def legendre_tables(buf, at, n_reg, top):
    """In place: each regressor ``z`` at ``buf[at + j * TABLE]`` becomes its table of plain
    Legendre values P_0(z) .. P_top(z) (three-term recurrence) for :func:`pce_sum`."""
    for j in range(n_reg):
        k = at + j * TABLE
        z = buf[k]
        buf[k] = 1.0
        if top >= 1:
            buf[k + 1] = z
        for n in range(1, top):
            buf[k + n + 1] = ((2 * n + 1) * z * buf[k + n] - n * buf[k + n - 1]) / (n + 1)


@njit(cache=True)
def pce_sum(packed, base, size, n_reg, buf, at):
    """The packed PCE rows from ``packed[base]`` summed on the tables of
    :func:`legendre_tables`."""
    total = 0.0
    for t in range(size):
        row = base + t * (n_reg + 1)
        prod = packed[row + n_reg]
        for j in range(n_reg):
            prod *= buf[at + j * TABLE + int(packed[row + j])]
        total += prod
    return total


@njit(cache=True)
def ffnn_sum(packed, base, size, n_reg, buf, at):
    """The packed tanh layer from ``packed[base]`` on the regressors of :func:`filter_step`."""
    w1 = base
    b1 = w1 + size * n_reg
    w2 = b1 + size
    out = packed[w2 + size]
    for h in range(size):
        a = packed[b1 + h]
        for j in range(n_reg):
            a += packed[w1 + h * n_reg + j] * buf[at + j * TABLE]
        out += packed[w2 + h] * math.tanh(a)
    return out


# ---------------------------------------------------------------------------------------------
# the map: packed body
# ---------------------------------------------------------------------------------------------
def pce_body(alphas: IntArray, coef: FloatArray) -> FloatArray:
    """Packed PCE rows: the orthonormal coefficients scaled so that :func:`pce_sum` multiplies
    plain Legendre values (cheaper in the step: no square roots)."""
    norm = np.prod(np.sqrt(2.0 * alphas + 1.0), axis=1)
    rows: FloatArray = np.column_stack([alphas.astype(np.float64), coef * norm]).ravel()
    return rows


def ffnn_body(W1: FloatArray, b1: FloatArray, W2: FloatArray, b2: FloatArray) -> FloatArray:
    """Packed tanh layer in the order :func:`ffnn_sum` reads it."""
    return np.concatenate([W1.ravel(), b1, W2, b2])


# ---------------------------------------------------------------------------------------------
# the map: fits
# ---------------------------------------------------------------------------------------------
def censored_fit(psi: FloatArray, target: FloatArray, floor: float | None, iterations: int,
                 solve: Callable[[FloatArray, FloatArray], FloatArray]) -> FloatArray:
    """Coefficients of ``psi @ c ~ target`` where the model output is ``max(floor, .)``.

    A sample on the floor says only that the map is at or below it, so it enters the least
    squares only where the map predicts above the floor (active set, at most ``iterations``
    solves of ``solve(rows, targets)``). Without a floor: one solve on every sample.
    """
    active = np.ones(target.size, dtype=bool) if floor is None else target > floor
    use = active.copy()
    for _ in range(iterations):
        coef = solve(psi[use], target[use])
        if floor is None:
            break
        new = active | (psi @ coef > floor)
        if np.array_equal(new, use):
            break
        use = new
    return coef


def legendre_sensitivity(coef: FloatArray, alphas: IntArray
                         ) -> tuple[float, float, FloatArray, FloatArray]:
    """Mean, variance, first-order and total Sobol' indices per regressor of an orthonormal
    expansion whose first row is the constant (as :func:`models.rom.pce.multi_indices` orders).

    Not :func:`models.rom.pce.sobol_indices`: its sums run in another order, and the indices
    stored in the NARX artifacts would move in the last bits.
    """
    c2 = coef[1:] ** 2
    nz = alphas[1:] > 0
    variance = float(c2.sum())
    var = max(variance, 1e-300)
    only = nz & (nz.sum(axis=1, keepdims=True) == 1)
    return (float(coef[0]), variance, (c2[:, None] * only).sum(axis=0) / var,
            (c2[:, None] * nz).sum(axis=0) / var)


def fit_tanh_layer(Z: FloatArray, target: FloatArray, hidden: int, max_iter: int, seed: int,
                   floor: float | None) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """``(W1, b1, W2, b2)`` of ``tanh(Z W1^T + b1) W2 + b2 ~ target`` by L-BFGS from seeded
    weights; with a floor the output is ``max(floor, .)`` in the loss (censored, as
    :func:`censored_fit`)."""
    import torch  # noqa: PLC0415  (training only: torch costs seconds to import)

    if not (isinstance(hidden, int) and 1 <= hidden <= MAX_NARX_HIDDEN):
        raise ValueError(f"hidden: expected an int in [1, {MAX_NARX_HIDDEN}], got {hidden!r}")
    torch.manual_seed(int(seed))
    z = torch.as_tensor(Z, dtype=torch.float64)
    t = torch.as_tensor(target, dtype=torch.float64)
    n_reg = Z.shape[1]
    w1 = torch.nn.Parameter(torch.randn(hidden, n_reg, dtype=torch.float64) / math.sqrt(n_reg))
    b1 = torch.nn.Parameter(0.1 * torch.randn(hidden, dtype=torch.float64))
    w2 = torch.nn.Parameter(torch.randn(hidden, dtype=torch.float64) / math.sqrt(hidden))
    b2 = torch.nn.Parameter(torch.zeros(1, dtype=torch.float64))
    opt = torch.optim.LBFGS([w1, b1, w2, b2], max_iter=int(max_iter), tolerance_grad=1e-10,
                            tolerance_change=1e-14, history_size=50,
                            line_search_fn="strong_wolfe")

    def closure() -> torch.Tensor:
        opt.zero_grad()
        out = torch.tanh(z @ w1.T + b1) @ w2 + b2
        if floor is not None:
            out = torch.clamp(out, min=floor)
        loss = torch.mean((out - t) ** 2)
        loss.backward()
        return loss

    # One intra-op thread: a reduction split over threads rounds differently from run to run,
    # and L-BFGS carries a last-bit difference into another network (held-out selections of
    # the same seed disagreed); one thread gives the same weights for the same seed.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        opt.step(closure)
    finally:
        torch.set_num_threads(threads)
    return (w1.detach().numpy().copy(), b1.detach().numpy().copy(),
            w2.detach().numpy().copy(), b2.detach().numpy().copy())


# ---------------------------------------------------------------------------------------------
# free run
# ---------------------------------------------------------------------------------------------
def free_run(loop: Callable[..., None], packed: FloatArray, X: FloatArray, state: FloatArray,
             return_clamped: bool) -> FloatArray | tuple[FloatArray, IntArray]:
    """Outputs (and step flags) of the compiled ``loop(packed, X, state, out, flags)`` over the
    rows of ``X``: the buffers are made here, so that the loop allocates nothing."""
    out = np.empty(X.shape[0])
    flags = np.empty(X.shape[0], dtype=np.int64)
    loop(packed, X, state, out, flags)
    return (out, flags) if return_clamped else out
