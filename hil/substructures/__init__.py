"""Substructure adapters: any model behind one step interface (FMU, Python callable, ROM artifact).

The host, the offline tools and the bench drive a numerical substructure the same way whatever it
is: ``reset()``, then ``step(t, h, u) -> y`` with the inputs held over ``[t, t + h]``. Kinds are
chosen by name through :data:`KINDS` (lazy imports: FMPy is loaded only for FMUs).
"""

from __future__ import annotations

import importlib
from typing import Any

from hil.substructures.base import Substructure, SubstructureError

__all__ = ["KINDS", "Substructure", "SubstructureError", "open_substructure"]

#: kind -> (module, class); every class takes (source, inputs, outputs, **options)
KINDS: dict[str, tuple[str, str]] = {
    "fmu": ("hil.substructures.fmu", "FmuSubstructure"),
    "python": ("hil.substructures.python_model", "PythonSubstructure"),
}


def open_substructure(kind: str, source: str, inputs: list[str], outputs: list[str],
                      **options: Any) -> Substructure:
    """Open the substructure ``source`` of ``kind`` with the named inputs and outputs."""
    try:
        module, cls = KINDS[kind]
    except KeyError:
        raise ValueError(f"unknown substructure kind '{kind}'; expected one of "
                         f"{sorted(KINDS)}") from None
    factory = getattr(importlib.import_module(module), cls)
    sub: Substructure = factory(source, inputs, outputs, **options)
    return sub
