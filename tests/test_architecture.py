"""The repository's shape: no import cycles, layers that import downwards, files of a readable size.

These read the source as text (``ast``), so they check every module, imported by a test or not.
"""

from __future__ import annotations

import ast
import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("mapfbench", "baselines", "g2rl")

MAX_FILE_LINES = 600
"""Longest module; a longer one must hold a single algorithm and be named in LONG_FILES."""

MAX_FUNCTION_LINES = 120
"""Longest function; a longer one must be a measured hot loop named in LONG_FUNCTIONS."""

LONG_FILES: dict[str, str] = {}
"""Module path -> the one algorithm that needs its length."""

LONG_FUNCTIONS: dict[str, str] = {
    "baselines/spacetime.py:plan_path": "the space-time A* expansion loop, ~58% of CBS/ECBS time"
    " in the profile (docs/baselines.md): its locals stay in one frame",
}
"""``path:function`` -> why it stays in one piece (a measured hot loop)."""


def _modules() -> dict[str, Path]:
    out = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


MODULES = _modules()


def _imports(name: str, path: Path) -> set[str]:
    """The project modules that module ``name`` imports (anywhere in its body)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    is_package = path.name == "__init__.py"
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".")
                base = base[: len(base) - node.level + (1 if is_package else 0)]
                stem = ".".join([*base, node.module] if node.module else base)
            else:
                stem = node.module or ""
            # `from package import module` names the module, not the package
            targets = [
                f"{stem}.{alias.name}" if f"{stem}.{alias.name}" in MODULES else stem
                for alias in node.names
            ]
        else:
            continue
        for target in targets:
            while target and target not in MODULES:
                target = target.rpartition(".")[0]
            if target and target != name:
                found.add(target)
    return found


def _graph() -> dict[str, set[str]]:
    return {name: _imports(name, path) for name, path in MODULES.items()}


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_cycle_finder_finds_a_cycle() -> None:
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert _cycles(graph) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_cycles() -> None:
    assert _cycles(_graph()) == []


def test_mapfbench_imports_neither_baselines_nor_g2rl() -> None:
    bad = sorted(
        f"{name} imports {dep}"
        for name, deps in _graph().items()
        if name.split(".")[0] == "mapfbench"
        for dep in deps
        if dep.split(".")[0] != "mapfbench"
    )
    assert bad == []


def test_modules_are_of_a_readable_size() -> None:
    long = {}
    for path in MODULES.values():
        rel = str(path.relative_to(ROOT))
        lines = len(path.read_text(encoding="utf-8").splitlines())
        if lines > MAX_FILE_LINES and rel not in LONG_FILES:
            long[rel] = lines
    assert long == {}


def test_functions_are_of_a_readable_size() -> None:
    long = {}
    for path in MODULES.values():
        rel = str(path.relative_to(ROOT))
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                assert node.end_lineno is not None
                lines = node.end_lineno - node.lineno + 1
                key = f"{rel}:{node.name}"
                if lines > MAX_FUNCTION_LINES and key not in LONG_FUNCTIONS:
                    long[key] = lines
    assert long == {}


# The repository stands alone: nothing may point at files a user who clones it does not have.
_FOREIGN = re.compile(r"\bDESIGN\b|\.\./shared|/work/shared")


def test_no_reference_outside_the_repository() -> None:
    try:
        listed = subprocess.run(
            ["git", "ls-files", "--cached", "--others", "--exclude-standard"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            check=True,
        ).stdout.split()
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    this = Path(__file__).resolve().relative_to(ROOT).as_posix()
    found = []
    for rel in listed:
        path = ROOT / rel
        if rel == this or path.suffix not in {".py", ".md", ".toml", ".txt", ".cfg", ""}:
            continue
        if not path.is_file():
            continue
        for n, line in enumerate(path.read_text(encoding="utf-8", errors="replace").splitlines()):
            if _FOREIGN.search(line):
                found.append(f"{rel}:{n + 1}: {line.strip()[:80]}")
    assert found == []
