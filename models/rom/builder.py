"""The static ROM builder: a PCE or an FFNN fitted on a black box's inputs and outputs only.

The training recipe of the static brake ROMs lives here, and nothing here reads a model's
parameters: :func:`fit_static_rom` takes the design's ``X`` and ``y`` (from any source: the brake
FOM, an FMU, a Python callable; :func:`sample_black_box` evaluates a callable on a seeded Latin
hypercube) and learns the dead zone, the floor and the output limits from them
(:mod:`models.rom.floor`). One seeded split holds out the same test points for both methods: the
PCE fits on training + validation points (its validation is the analytic leave-one-out error),
the FFNN trains on the training points and picks its size on the validation points.

Examples
--------
>>> import numpy as np
>>> from models.rom.builder import fit_static_rom, sample_black_box
>>> box = [[0.0, 10.0], [0.0, 5.0]]
>>> X, y = sample_black_box(lambda x: np.maximum(0.0, x[:, 0] - 2.0) * (1 + 0.1 * x[:, 1]),
...                         box, n=80, seed=0)
>>> fit = fit_static_rom(X, y, method="pce", bounds=box, seed=0)
>>> 1.9 < fit.summary["input_cutoff"] < 2.3
True
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from models._typing import FloatArray
from models.rom.floor import learn_input_cutoff, learn_output_floor
from models.rom.metrics import nrmse_pct

#: the static ROM methods this builder fits
STATIC_METHODS = ("pce", "ffnn")
#: shares of the design held out for validation (FFNN size selection) and test (report only)
VAL_FRACTION = 0.15
TEST_FRACTION = 0.15

Learned = Literal["learned"]


@dataclass(frozen=True)
class StaticFit:
    """A fitted static ROM and the figures `hil rom build --json` reports.

    Attributes
    ----------
    estimator : PolynomialChaos or BayesianFFNN
    summary : dict
        ``method``, ``n_train``, ``n_val``, ``n_test``, ``test_nrmse_pct`` (nan without a test
        share), ``fit_s``, ``input_cutoff`` and ``output_floor`` (None when absent) with
        ``dead_zone`` (``"learned"``, ``"given"`` or ``"none"``), and the method's own figures
        (PCE ``degree``, ``loo_error``, ``n_terms``; FFNN ``hidden``, ``gamma``,
        ``log_evidence``, ``val_error_pct``).
    """

    estimator: Any
    summary: dict[str, Any]


def sample_black_box(fn: Callable[[FloatArray], npt.ArrayLike], bounds: npt.ArrayLike, *,
                     n: int = 200, seed: int = 0) -> tuple[FloatArray, FloatArray]:
    """A seeded Latin-hypercube design of ``n`` points on ``bounds`` and the outputs of ``fn``.

    Parameters
    ----------
    fn : callable
        ``fn(X) -> y`` on an (n, d) array of inputs, returning n outputs.
    bounds : array_like, shape (d, 2)
    n, seed : int

    Returns
    -------
    X : ndarray, shape (n, d); y : ndarray, shape (n,)
    """
    from models.rom.design import design_points  # noqa: PLC0415  (scipy.stats.qmc: only here)

    X = design_points(bounds, n=n, seed=seed)
    y = np.asarray(fn(X), dtype=np.float64).reshape(-1)
    if y.shape != (X.shape[0],) or not np.all(np.isfinite(y)):
        raise ValueError(f"sample_black_box: expected {X.shape[0]} finite outputs, got shape "
                         f"{y.shape} ({int(np.count_nonzero(~np.isfinite(y)))} non-finite)")
    return X, y


def _resolve(value: float | Learned | None, learned: float | None) -> tuple[float | None, str]:
    if isinstance(value, str):
        if value != "learned":
            raise ValueError(f"expected a float, None or 'learned', got {value!r}")
        return learned, "learned" if learned is not None else "none"
    return (None, "none") if value is None else (float(value), "given")


def fit_static_rom(
    X: npt.ArrayLike,
    y: npt.ArrayLike,
    *,
    method: str,
    bounds: npt.ArrayLike | None = None,
    seed: int = 0,
    input_cutoff: float | Learned | None = "learned",
    output_floor: float | Learned | None = "learned",
    test_fraction: float = TEST_FRACTION,
    estimator_params: Mapping[str, Any] | None = None,
) -> StaticFit:
    """Fit one static ROM on a design ``(X, y)`` of a black box.

    Parameters
    ----------
    X : array_like, shape (n, d), [input units]
        Design inputs (for the brakes force [N] and wheel speed [rad/s]).
    y : array_like, shape (n,), [output unit]
        The black box's outputs at ``X``.
    method : {"pce", "ffnn"}
    bounds : array_like, shape (d, 2), or None
        Design box (the evaluator's clamp box); None: the range of ``X``.
    seed : int
        Seeds the split and the FFNN's initial weights.
    input_cutoff : float, None or "learned", default "learned"
        Dead zone on the first input: learned from the data
        (:func:`models.rom.floor.learn_input_cutoff`), given (a grey-box value: label it so),
        or none.
    output_floor : float, None or "learned", default "learned"
        Output floor: learned (:func:`models.rom.floor.learn_output_floor`), given, or none.
    test_fraction : float
        Share held out for the test NRMSE (0: fit on everything, ``test_nrmse_pct`` nan).
    estimator_params : mapping or None
        Further keyword arguments of the estimator (``degree``, ``max_degree`` of
        :class:`~models.rom.pce.PolynomialChaos`; ``hidden_range``, ``n_init``, ``max_epochs``
        of :class:`~models.rom.ffnn.BayesianFFNN`); the recipe's defaults otherwise.

    Returns
    -------
    StaticFit

    Raises
    ------
    ValueError
        Unknown method or option, bad data (from the estimator, naming the parameter).
    """
    from models.rom.design import split_design  # noqa: PLC0415  (scipy.stats.qmc: only here)
    from models.rom.ffnn import BayesianFFNN  # noqa: PLC0415  (torch: only FFNN work needs it)
    from models.rom.pce import PolynomialChaos  # noqa: PLC0415

    if method not in STATIC_METHODS:
        raise ValueError(f"unknown static ROM method '{method}'; expected one of "
                         f"{list(STATIC_METHODS)}") from None
    x = np.asarray(X, dtype=np.float64)
    t = np.asarray(y, dtype=np.float64).reshape(-1)
    if x.ndim != 2 or t.shape != (x.shape[0],):
        raise ValueError(f"fit_static_rom: expected X (n, d) and y (n,), got {x.shape} and "
                         f"{t.shape}")
    train, val, test = split_design(t.size, seed, VAL_FRACTION, test_fraction)
    fit_idx = np.concatenate([train, val])  # the test points teach nothing, not even the edge
    cutoff, cutoff_how = _resolve(input_cutoff, learn_input_cutoff(x[fit_idx], t[fit_idx]))
    floor, _ = _resolve(output_floor, learn_output_floor(t[fit_idx]))
    extra_kw = dict(estimator_params or {})
    fixed = {"bounds", "seed", "output_floor", "input_cutoff", "val_fraction", "test_fraction"}
    if fixed & set(extra_kw):
        raise TypeError(f"unrecognized keyword: estimator_params sets "
                        f"{sorted(fixed & set(extra_kw))}, which fit_static_rom sets itself")
    t0 = time.perf_counter()
    if method == "pce":  # fitted on training + validation; its validation is the LOO error
        pce = PolynomialChaos(bounds=bounds, output_floor=floor, input_cutoff=cutoff, **extra_kw)
        estimator: Any = pce.fit(x[fit_idx], t[fit_idx])
        extra: dict[str, Any] = {"degree": int(pce.degree_), "loo_error": float(pce.loo_error_),
                                 "n_terms": len(pce.coef_)}
        n_train, n_val = len(fit_idx), 0
    else:  # splits the whole design itself, with the same seeded split
        ffnn = BayesianFFNN(seed=seed, bounds=bounds, output_floor=floor, input_cutoff=cutoff,
                            val_fraction=VAL_FRACTION, test_fraction=test_fraction, **extra_kw)
        estimator = ffnn.fit(x, t)
        extra = {"hidden": int(ffnn.hidden_), "gamma": float(ffnn.gamma_),
                 "log_evidence": float(ffnn.log_evidence_),
                 "val_error_pct": float(ffnn.val_error_)}
        n_train, n_val = len(train), len(val)
    fit_s = time.perf_counter() - t0
    test_nrmse = nrmse_pct(t[test], estimator.predict(x[test])) if test.size else float("nan")
    summary = {"method": method, "n_train": int(n_train), "n_val": int(n_val),
               "n_test": len(test), "test_nrmse_pct": float(test_nrmse), "fit_s": float(fit_s),
               "input_cutoff": cutoff, "output_floor": floor, "dead_zone": cutoff_how, **extra}
    return StaticFit(estimator=estimator, summary=summary)
