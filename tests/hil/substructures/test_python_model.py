"""Python callables as substructures."""

from __future__ import annotations

import math

import pytest

from hil.substructures.base import SubstructureError
from hil.substructures.python_model import PythonSubstructure


def square_map(x: float) -> float:
    return x * x


def two_outputs(a: float, b: float) -> dict[str, float]:
    return {"s": a + b, "d": a - b}


class Integrator:
    def __init__(self) -> None:
        self.y = 0.0

    def reset(self) -> None:
        self.y = 0.0

    def step(self, t: float, h: float, inputs: dict[str, float]) -> dict[str, float]:
        self.y += h * inputs["u"]
        return {"y": self.y}


def test_function_models_are_memoryless():
    with PythonSubstructure(f"{__name__}:square_map", ["x"], ["y"]) as sub:
        assert not sub.stateful
        assert sub.step(0.0, 1.0, [3.0]).tolist() == [9.0]
    with PythonSubstructure(f"{__name__}:two_outputs", ["a", "b"], ["d", "s"]) as sub:
        assert sub.step(0.0, 1.0, [3.0, 1.0]).tolist() == [2.0, 4.0]


def test_class_models_step_and_reset():
    with PythonSubstructure(f"{__name__}:Integrator", ["u"], ["y"]) as sub:
        assert sub.stateful
        for k in range(10):
            y = sub.step(0.1 * k, 0.1, [2.0])
        assert math.isclose(y[0], 2.0)
        sub.reset()
        assert math.isclose(sub.step(0.0, 0.1, [2.0])[0], 0.2)


@pytest.mark.parametrize(("spec", "match"), [
    ("no_colon", "expected module:callable"),
    ("not_a_module_xyz:f", "cannot import"),
    (f"{__name__}:missing", "has no 'missing'"),
])
def test_bad_specs_are_named(spec, match):
    with pytest.raises(SubstructureError, match=match):
        PythonSubstructure(spec, ["x"], ["y"])


def test_wrong_outputs_are_named():
    with PythonSubstructure(f"{__name__}:two_outputs", ["a", "b"], ["p"]) as sub, \
            pytest.raises(SubstructureError, match=r"expected the outputs \['p'\]"):
        sub.step(0.0, 1.0, [1.0, 2.0])
