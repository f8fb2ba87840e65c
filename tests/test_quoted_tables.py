"""The numeric tables the docs quote are what the project's commands wrote: each is rendered
again from its committed JSON and must appear in the document as it is."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hil.offline.sensitivity import sensitivity_markdown

ROOT = Path(__file__).resolve().parent.parent

QUOTED = [
    ("docs/study.md", "bench/results/exchange_periods.json", sensitivity_markdown),
]


@pytest.mark.parametrize(("document", "source", "render"), QUOTED,
                         ids=[f"{d}<-{s}" for d, s, _ in QUOTED])
def test_a_quoted_table_is_its_json(document, source, render) -> None:
    result = json.loads((ROOT / source).read_text())
    assert not result["git_revision"].endswith("-dirty"), f"{source} was made from a dirty tree"
    assert render(result) in (ROOT / document).read_text(), \
        f"{document} quotes another table than {source} gives"
