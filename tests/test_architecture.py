"""The layers the README promises, checked: import contracts, no cycles, argparse only in the CLI,
functions a reader can hold in mind."""

from __future__ import annotations

import ast
import shutil
import subprocess
import sys
from pathlib import Path

import grimp
import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("hil", "models", "vps_emulator")
LINT_IMPORTS = Path(sys.executable).with_name("lint-imports")
#: where argparse may be imported: the command-line front ends
CLI_MODULES = ("hil.cli", "hil.commands", "vps_emulator.__main__")
MAX_FUNCTION_LINES = 60


@pytest.fixture(scope="module")
def graph() -> grimp.ImportGraph:
    return grimp.build_graph(*PACKAGES, include_external_packages=True, cache_dir=None)


def _lint_imports(cwd: Path) -> subprocess.CompletedProcess[str]:
    env = {"PATH": "/usr/bin:/bin", "PYTHONPATH": str(cwd)}
    return subprocess.run([str(LINT_IMPORTS), "--no-cache"], cwd=cwd, capture_output=True,
                          check=False, text=True, timeout=120, env=env)


def test_import_contracts_hold() -> None:
    proc = _lint_imports(ROOT)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "0 broken" in proc.stdout


@pytest.mark.parametrize(("module", "statement", "contract"), [
    ("vps_emulator/node.py", "import hil.host.loop",
     "the bench shares only the link and substructure layers"),
    ("hil/link/bus.py", "import hil.host.loop", "hil is layered"),
    ("models/engine.py", "import h5py", "models is pure numerics"),
])
def test_import_contracts_catch_a_violation(tmp_path: Path, module: str, statement: str,
                                            contract: str) -> None:
    for name in PACKAGES:
        shutil.copytree(ROOT / name, tmp_path / name,
                        ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    target = tmp_path / module
    target.write_text(target.read_text() + f"\n{statement}  # deliberate violation\n")
    proc = _lint_imports(tmp_path)
    assert proc.returncode != 0
    assert contract in proc.stdout and "BROKEN" in proc.stdout


def _cycles(graph: grimp.ImportGraph) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan, iterative)."""
    ours = sorted(m for m in graph.modules if m.split(".")[0] in PACKAGES)
    edges = {m: sorted(n for n in graph.find_modules_directly_imported_by(m)
                       if n.split(".")[0] in PACKAGES) for m in ours}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    found: list[list[str]] = []
    for start in ours:
        if start in index:
            continue
        work = [(start, iter(edges[start]))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(edges.get(child, []))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    found.append(sorted(component))
    return found


def test_no_import_cycles(graph: grimp.ImportGraph) -> None:
    # a package importing its own submodules (re-exports) is not a cycle between modules
    cycles = [c for c in _cycles(graph)
              if not all(m.startswith(c[0] + ".") or m == c[0] for m in c)]
    assert cycles == []


def test_cycle_finder_finds_a_cycle() -> None:
    g = grimp.ImportGraph()
    for m in ("hil", "hil.a", "hil.b", "hil.c"):
        g.add_module(m)
    g.add_import(importer="hil.a", imported="hil.b")
    g.add_import(importer="hil.b", imported="hil.c")
    g.add_import(importer="hil.c", imported="hil.a")
    assert _cycles(g) == [["hil.a", "hil.b", "hil.c"]]


def test_argparse_only_in_the_command_line(graph: grimp.ImportGraph) -> None:
    importers = graph.find_modules_that_directly_import("argparse")
    outside = sorted(m for m in importers
                     if m.split(".")[0] in PACKAGES and not m.startswith(CLI_MODULES))
    assert outside == []


def _long_functions(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    rel = path.relative_to(ROOT)
    return [f"{rel}:{node.lineno} {node.name} ({node.end_lineno - node.lineno + 1})"
            for node in ast.walk(tree)
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef)
            and node.end_lineno is not None
            and node.end_lineno - node.lineno + 1 > MAX_FUNCTION_LINES]


def test_functions_fit_in_a_reader_s_head() -> None:
    files = sorted([*(ROOT / "hil").rglob("*.py"), *(ROOT / "vps_emulator").rglob("*.py")])
    long = [entry for path in files for entry in _long_functions(path)]
    assert long == [], f"functions over {MAX_FUNCTION_LINES} lines: {long}"
