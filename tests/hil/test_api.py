"""The Python API: docs/api.md's examples run as written (a doctest in a scratch directory),
and its arguments are checked as the command line checks them."""

from __future__ import annotations

import doctest
from pathlib import Path

import pytest

from hil import api
from hil.link.errors import ConfigError

DOC = Path(__file__).resolve().parents[2] / "docs" / "api.md"


def test_the_examples_of_docs_api_run(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    result = doctest.testfile(str(DOC), module_relative=False, verbose=False,
                              optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.attempted > 10
    assert result.failed == 0


def test_unknown_keyword_and_bad_arguments_are_named() -> None:
    with pytest.raises(TypeError, match="unrecognized keyword: colour"):
        api.run_hybrid("fom", duration=1.0, colour="red")
    with pytest.raises(ConfigError, match="scenario") as err:
        api.simulate("fom", scenario="no-such-scenario")
    assert err.value.field == "scenario"
    with pytest.raises(ConfigError, match=r"expected a value in \(0, 45\]"):
        api.simulate("fom", duration=50.0)


def test_load_refuses_a_missing_file(tmp_path) -> None:
    with pytest.raises(ConfigError, match="no such recording"):
        api.load(tmp_path / "none.h5")
