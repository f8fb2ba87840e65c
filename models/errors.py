"""Errors raised by the models package."""

from __future__ import annotations


class ModelError(Exception):
    """Root of every error raised by :mod:`models`."""


class ParameterError(ModelError, ValueError):
    """A parameter is missing, unknown or outside its allowed range."""

    def __init__(self, message: str, *, field: str | None = None) -> None:
        super().__init__(message)
        #: name of the offending parameter (machine-readable)
        self.field = field


class NotFittedError(ModelError, ValueError):
    """A surrogate was used before ``fit``."""


class ArtifactError(ModelError, ValueError):
    """A saved ROM file is missing, corrupt, truncated or does not match what was asked for."""


class NumericalFault(ModelError, FloatingPointError):  # noqa: N818  (public name, kept)
    """A NaN or Inf appeared in a model state: a fault, never a silent continue."""
