"""Table 2 parameters: bounds, nominal, seeded LHS, clear validation errors."""

from __future__ import annotations

import math

import pytest

from models.errors import ParameterError
from models.parameters import (
    PARAMETER_TABLE,
    SPECS,
    PrototypeParameters,
    resolve_prototype,
    sample_prototypes,
)


def test_bounds_are_mean_plus_minus_sqrt3_std() -> None:
    spec = SPECS["K_rt"]
    assert spec.low == pytest.approx(58570 - math.sqrt(3) * 11714)
    assert spec.high == pytest.approx(58570 + math.sqrt(3) * 11714)


def test_mu_is_converted_to_si() -> None:
    assert PrototypeParameters.nominal().mu == pytest.approx(0.001 * 60 / (2 * math.pi))


def test_lhs_is_seeded_stratified_and_in_bounds() -> None:
    a = sample_prototypes(30, seed=7)
    b = sample_prototypes(30, seed=7)
    c = sample_prototypes(30, seed=8)
    assert a == b
    assert a != c
    for spec in PARAMETER_TABLE:
        values = sorted(getattr(p, spec.name) for p in a)
        assert spec.low <= values[0] and values[-1] <= spec.high
        # Latin hypercube: exactly one sample in each of the 30 equal strata.
        strata = {int((v - spec.low) / (spec.high - spec.low) * 30) for v in values}
        assert len(strata) == 30


def test_out_of_bounds_names_the_parameter_and_range() -> None:
    values = PrototypeParameters.nominal().to_dict()
    values["M"] = 400.0
    expected = r'"M".*expected within \[289\.6.*310\.3.*kg, got 400'
    with pytest.raises(ParameterError, match=expected) as err:
        PrototypeParameters.from_dict(values)
    assert err.value.field == "M"
    # The explicit override lets it through, but never a non-positive or non-finite value.
    assert PrototypeParameters.from_dict(values, allow_out_of_bounds=True).M == 400.0
    values["M"] = float("nan")
    with pytest.raises(ParameterError, match="finite"):
        PrototypeParameters.from_dict(values, allow_out_of_bounds=True)


def test_unknown_and_missing_names() -> None:
    values = PrototypeParameters.nominal().to_dict()
    values.pop("J")
    values["JJ"] = 1.0
    with pytest.raises(ParameterError, match=r"unknown \['JJ'\], missing \['J'\]"):
        PrototypeParameters.from_dict(values)


def test_resolve_prototype() -> None:
    assert resolve_prototype("nominal") == PrototypeParameters.nominal()
    assert resolve_prototype("3", seed=1) == sample_prototypes(30, 1)[3]
    with pytest.raises(ParameterError, match=r"index in \[0, 29\], got 30"):
        resolve_prototype(30)
    with pytest.raises(ParameterError, match="nominal"):
        resolve_prototype("fast")


def test_json_round_trip() -> None:
    p = sample_prototypes(2, seed=3)[1]
    import json

    assert PrototypeParameters.from_dict(json.loads(p.to_json())) == p
