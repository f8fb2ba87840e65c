"""The project's single definition of the normalised root-mean-square error (NRMSE, in %)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt


def nrmse_pct(reference: npt.ArrayLike, other: npt.ArrayLike) -> float:
    """NRMSE of ``other`` against ``reference`` in percent.

    ``NRMSE = RMSE(reference, other) / (max(reference) - min(reference)) * 100``, the definition
    used for every table of the project (source study, Tables 3-4).

    Parameters
    ----------
    reference : array_like, shape (n,)
        Reference signal (the FOM, or the held-out targets), any unit.
    other : array_like, shape (n,)
        Signal compared with it, same unit.

    Returns
    -------
    float
        NRMSE [%]. ``nan`` when ``reference`` is empty; ``inf`` when the reference is constant
        and ``other`` differs from it (0.0 when both are identical).

    Raises
    ------
    ValueError
        If the two signals do not have the same shape.

    Examples
    --------
    >>> round(nrmse_pct([0.0, 1.0, 2.0], [0.0, 1.0, 2.3]), 6)
    8.660254
    """
    ref = np.asarray(reference, dtype=np.float64).ravel()
    oth = np.asarray(other, dtype=np.float64).ravel()
    if ref.shape != oth.shape:
        raise ValueError(
            f"nrmse_pct: reference and other must have the same shape, got {ref.shape} and "
            f"{oth.shape}"
        )
    if ref.size == 0:
        return float("nan")
    rmse = float(np.sqrt(np.mean((ref - oth) ** 2)))
    span = float(np.max(ref) - np.min(ref))
    if span == 0.0:
        return 0.0 if rmse == 0.0 else float("inf")
    return rmse / span * 100.0
