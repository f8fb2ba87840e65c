"""The sklearn side of every ROM estimator: the not-fitted error and the data validation."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
from sklearn.base import BaseEstimator
from sklearn.exceptions import NotFittedError as _SkNotFittedError
from sklearn.utils.validation import check_is_fitted, validate_data

from models._typing import FloatArray
from models.errors import NotFittedError


class RomNotFittedError(NotFittedError, _SkNotFittedError):
    """A ROM was used before ``fit``: both :class:`models.errors.NotFittedError` and sklearn's."""


def check_fitted(estimator: BaseEstimator) -> None:
    """``sklearn.utils.validation.check_is_fitted`` raising :class:`RomNotFittedError`."""
    try:
        check_is_fitted(estimator)
    except _SkNotFittedError as err:
        raise RomNotFittedError(str(err)) from err


def validated_xy(estimator: BaseEstimator, X: npt.ArrayLike,
                 y: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    """sklearn's ``validate_data`` for ``fit`` (float64, numeric ``y``), typed as arrays.

    ``validate_data`` is untyped (returns ``Any``); the arrays it returns are float64 already, so
    :func:`numpy.asarray` only gives them a type and copies nothing.
    """
    X_valid, y_valid = validate_data(estimator, X, y, dtype=np.float64, y_numeric=True)
    return np.asarray(X_valid, dtype=np.float64), np.asarray(y_valid, dtype=np.float64)


def validated_x(estimator: BaseEstimator, X: npt.ArrayLike) -> FloatArray:
    """sklearn's ``validate_data`` for ``predict`` (float64, fitted feature count), typed."""
    return np.asarray(validate_data(estimator, X, dtype=np.float64, reset=False),
                      dtype=np.float64)
