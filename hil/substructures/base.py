"""The step interface every substructure adapter implements (template method: checks here)."""

from __future__ import annotations

import math
import warnings
from abc import ABC, abstractmethod
from collections.abc import Sequence
from types import TracebackType

import numpy as np

from hil.link.errors import HilError
from models._typing import FloatArray


class SubstructureError(HilError, RuntimeError):
    """A substructure could not be opened, refused a step, or returned a non-finite output.

    Attributes
    ----------
    source : str
        The FMU path or ``module:callable`` at fault.
    """

    def __init__(self, message: str, *, source: str = "") -> None:
        super().__init__(message)
        #: the model source the error is about
        self.source = source


class Substructure(ABC):
    """A numerical substructure seen from outside: named inputs in, named outputs out.

    Subclasses implement :meth:`_reset_internal`, :meth:`_step_internal` and
    :meth:`_close_internal`, and set ``_closed = False`` once their model is open;
    :meth:`step` checks the shapes, the step and finiteness once.

    Attributes
    ----------
    source : str
        Where the model came from (FMU path, ``module:callable``).
    input_names, output_names : tuple of str
    """

    def __init__(self, source: str, inputs: Sequence[str], outputs: Sequence[str]) -> None:
        if not inputs or not outputs:
            raise SubstructureError(f"{source}: expected at least one input and one output, got "
                                    f"inputs {list(inputs)} and outputs {list(outputs)}",
                                    source=source)
        #: where the model came from
        self.source = str(source)
        #: input names, in the order of ``u``
        self.input_names = tuple(inputs)
        #: output names, in the order of the returned ``y``
        self.output_names = tuple(outputs)
        self._closed = True  # a subclass sets False once its model is open

    def reset(self) -> None:
        """Back to the model's initial state (a fresh co-simulation from t = 0)."""
        self._check_open()
        self._reset_internal()

    def step(self, t: float, h: float, u: Sequence[float] | FloatArray) -> FloatArray:
        """Advance from ``t`` to ``t + h`` [s] with ``u`` held; the outputs at ``t + h``.

        Parameters
        ----------
        t, h : float, [s]
        u : array_like, shape (n_inputs,), [input units]

        Returns
        -------
        ndarray, shape (n_outputs,), [output units]

        Raises
        ------
        ValueError
            Wrong number of inputs, non-finite input or ``h <= 0``.
        SubstructureError
            The model refused the step or returned a non-finite output.
        """
        self._check_open()
        x = np.asarray(u, dtype=np.float64)
        if x.shape != (len(self.input_names),):
            raise ValueError(f"{self.source}: len(u) must be equal to number of inputs "
                             f"{len(self.input_names)} {list(self.input_names)}, got {x.shape}")
        if not (np.isfinite(x).all() and math.isfinite(h) and h > 0.0):
            raise ValueError(f"{self.source}: expected finite inputs and a step h > 0, got "
                             f"u={x.tolist()}, h={h!r}")
        y = self._step_internal(float(t), float(h), x)
        if not np.isfinite(y).all():
            bad = [n for n, v in zip(self.output_names, y, strict=True) if not math.isfinite(v)]
            at = dict(zip(self.input_names, x.tolist(), strict=True))
            raise SubstructureError(f"{self.source}: non-finite output {bad} at t={t + h:.9g} s "
                                    f"with inputs {at}", source=self.source)
        return y

    def close(self) -> None:
        """Release the model (idempotent)."""
        if not self._closed:
            self._closed = True
            self._close_internal()

    def _check_open(self) -> None:
        if self._closed:
            raise SubstructureError(f"{self.source}: used after close()", source=self.source)

    @abstractmethod
    def _reset_internal(self) -> None: ...

    @abstractmethod
    def _step_internal(self, t: float, h: float, u: FloatArray) -> FloatArray: ...

    def _close_internal(self) -> None:
        return None

    def __enter__(self) -> Substructure:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    def __del__(self) -> None:
        if not getattr(self, "_closed", True):
            warnings.warn(f"{type(self).__name__} {self.source} was not properly shut down",
                          ResourceWarning, stacklevel=1)
