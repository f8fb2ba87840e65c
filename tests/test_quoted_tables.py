"""The numeric tables the documents quote are what the project's scripts wrote: each is rendered
again from its committed JSON (bench/tables.py, the one renderer) and must be what the document
holds between its markers; every result names the clean revision it was made at; no committed
file names a path of the machine it was made on; every link of a document resolves."""

from __future__ import annotations

import importlib.util
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCUMENTS = ["README.md", "bench/README.md", *sorted(str(p.relative_to(ROOT))
                                                     for p in (ROOT / "docs").glob("*.md"))]


def _tables():
    spec = importlib.util.spec_from_file_location("bench_tables", ROOT / "bench" / "tables.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["bench_tables"] = module
    spec.loader.exec_module(module)
    return module


tables = _tables()
QUOTED = [(t, d) for t in tables.TABLES for d in t.documents]


@pytest.mark.parametrize(("table", "document"), QUOTED,
                         ids=[f"{d}:{t.name}" for t, d in QUOTED])
def test_a_quoted_table_is_its_json(table, document) -> None:
    held = tables.quoted((ROOT / document).read_text(), table.name)
    assert held is not None, f"{document} has no markers for {table.name}"
    assert held == tables.render(table), \
        f"{document} quotes another {table.name} than {', '.join(table.sources)} give " \
        f"(python bench/tables.py writes it)"


def test_every_marker_in_a_document_has_its_table() -> None:
    names = {t.name for t in tables.TABLES}
    for document in DOCUMENTS:
        found = re.findall(r"<!-- bench:([\w-]+):start -->", (ROOT / document).read_text())
        assert set(found) <= names, f"{document}: markers without a table: {set(found) - names}"


RESULT_FILES = sorted(str(p.relative_to(ROOT))
                      for p in (ROOT / "bench" / "results").rglob("*.json"))


@pytest.mark.parametrize("source", RESULT_FILES)
def test_every_result_names_the_clean_revision_it_was_made_at(source) -> None:
    commit, dirty = tables.revision(json.loads((ROOT / source).read_text()))
    assert re.fullmatch(r"[0-9a-f]{40}", commit), f"{source} names no git revision"
    assert not dirty, f"{source} was made from a dirty tree"


def test_the_renderer_sees_a_dirty_or_missing_revision() -> None:
    assert tables.revision({"meta": {"git_commit": "a" * 40, "git_dirty": True}})[1]
    assert tables.revision({"git_revision": "b" * 40 + "-dirty"}) == ("b" * 40, True)
    assert tables.revision({"rows": []}) == ("", False)


def _committed_text_files() -> list[Path]:
    listed = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True,
                            check=False).stdout.split()
    if not listed:
        pytest.skip("not a git checkout")
    out = []
    for name in listed:
        path = ROOT / name
        if path.is_file() and path.suffix not in {".png", ".npz", ".fmu", ".lock"}:
            out.append(path)
    return out


def test_no_committed_file_names_a_path_of_the_machine_it_was_made_on() -> None:
    machine = re.compile(r"(?<![\w.])/(tmp|home|root|work|var/folders)/")
    offenders = []
    for path in _committed_text_files():
        try:
            text = path.read_text()
        except UnicodeDecodeError:
            continue
        offenders += [f"{path.relative_to(ROOT)}:{i}" for i, line in
                      enumerate(text.splitlines(), 1) if machine.search(line)]
    assert not offenders, f"machine-specific paths in {offenders[:10]}"


@pytest.mark.parametrize("document", [*DOCUMENTS, "bench/results/study-30/report.md"])
def test_every_link_of_a_document_resolves(document) -> None:
    path = ROOT / document
    if not path.exists():
        pytest.skip(f"{document} not written yet")
    missing = []
    for target in re.findall(r"\]\(([^)\s]+)\)", path.read_text()):
        if re.match(r"[a-z]+:", target) or target.startswith("#"):
            continue
        if not (path.parent / target.split("#")[0]).exists():
            missing.append(target)
    assert not missing, f"{document} links to missing files: {missing}"
