"""Python models as substructures: ``module:callable`` named on the command line.

Two shapes are accepted, found by what ``callable`` is:

* a function ``f(**inputs) -> outputs``: a memoryless model (its output is settled at once);
  ``outputs`` is a mapping of output names to floats, or a float when there is one output;
* a class: instantiated without arguments; its ``step(t, h, inputs) -> outputs`` advances the
  model from ``t`` to ``t + h`` [s] with ``inputs`` (a dict of floats) held, and its optional
  ``reset()`` returns it to its initial state (else a fresh instance is made).
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from hil.substructures.base import Substructure, SubstructureError
from models._typing import FloatArray


def load_callable(spec: str) -> Any:
    """The object ``module:attr`` names (``attr`` may be dotted).

    Raises
    ------
    SubstructureError
        Not of the form ``module:callable``, module or attribute missing, not callable.
    """
    module_name, sep, attr = spec.partition(":")
    if not (sep and module_name and attr):
        raise SubstructureError(f"--python: expected module:callable, got {spec!r}",
                                source=spec)
    try:
        obj: Any = importlib.import_module(module_name)
    except ImportError as err:
        raise SubstructureError(f"--python {spec}: cannot import {module_name!r} ({err})",
                                source=spec) from err
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise SubstructureError(f"--python {spec}: module {module_name!r} has no "
                                    f"{attr!r}", source=spec) from None
        obj = getattr(obj, part)
    if not callable(obj):
        raise SubstructureError(f"--python {spec}: {attr!r} is not callable", source=spec)
    return obj


class PythonSubstructure(Substructure):
    """A Python function or stepping class behind the substructure interface (module doc)."""

    def __init__(self, source: str, inputs: Sequence[str], outputs: Sequence[str]) -> None:
        super().__init__(source, inputs, outputs)
        self._target = load_callable(source)
        self._stateful = inspect.isclass(self._target)
        self._model: Any = self._target() if self._stateful else None
        if self._stateful and not callable(getattr(self._model, "step", None)):
            raise SubstructureError(f"--python {source}: class {self._target.__name__} has no "
                                    "step(t, h, inputs) method", source=source)
        self._closed = False

    @property
    def stateful(self) -> bool:
        """True for a stepping class, False for a memoryless function."""
        return self._stateful

    def _reset_internal(self) -> None:
        if self._stateful:
            reset = getattr(self._model, "reset", None)
            if callable(reset):
                reset()
            else:
                self._model = self._target()

    def _step_internal(self, t: float, h: float, u: FloatArray) -> FloatArray:
        values = dict(zip(self.input_names, u.tolist(), strict=True))
        result = self._model.step(t, h, values) if self._stateful else self._target(**values)
        return self._as_outputs(result)

    def _as_outputs(self, result: Any) -> FloatArray:
        if isinstance(result, Mapping):
            missing = [n for n in self.output_names if n not in result]
            if missing:
                raise SubstructureError(f"--python {self.source}: returned {sorted(result)}, "
                                        f"expected the outputs {missing}", source=self.source)
            return np.array([float(result[n]) for n in self.output_names])
        if len(self.output_names) == 1 and isinstance(result, int | float | np.floating) \
                and not isinstance(result, bool):
            return np.array([float(result)])
        raise SubstructureError(f"--python {self.source}: expected a mapping of "
                                f"{list(self.output_names)} to floats, got "
                                f"{type(result).__name__}", source=self.source)
