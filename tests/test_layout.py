"""The package's layout: the import graph of ``cosim`` has no cycle, between modules or
between its subpackages, and the exceptions module depends on nothing of the package.

Every import counts: at module level, inside functions, and under ``TYPE_CHECKING``.
"""
from __future__ import annotations

import ast
from pathlib import Path

import cosim

ROOT = Path(cosim.__file__).parent
LAYERS = {
    # subpackage -> the parts of cosim it may import (besides exceptions and tomlfile)
    "cosim.stats": set(),
    "cosim.fmus": set(),
    "cosim.scenarios": set(),
    "cosim.hil": set(),
    "cosim.master": {"cosim.fmus", "cosim.scenarios", "cosim.hil"},
    "cosim.report": {"cosim.master", "cosim.hil", "cosim.scenarios", "cosim.fmus"},
    "cosim.studies": {"cosim.master", "cosim.fmus", "cosim.scenarios", "cosim.hil",
                      "cosim.report"},
    "cosim.compare": {"cosim.studies", "cosim.master", "cosim.scenarios", "cosim.stats"},
    "cosim.ssp": {"cosim.studies", "cosim.master", "cosim.fmus", "cosim.scenarios"},
    "cosim.analysis": {"cosim.scenarios"},
    "cosim.claims": {"cosim.studies", "cosim.master", "cosim.scenarios", "cosim.stats",
                     "cosim.report", "cosim.analysis"},
    "cosim.gap": {"cosim.studies", "cosim.master", "cosim.scenarios", "cosim.report"},
    "cosim.logs": {"cosim.master", "cosim.scenarios", "cosim.report", "cosim.studies",
                   "cosim.hil", "cosim.fmus"},
}
BASE = {"cosim.exceptions", "cosim.tomlfile"}


def module_name(path: Path) -> str:
    parts = ["cosim", *path.relative_to(ROOT).with_suffix("").parts]
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(path: Path, modules: set[str]) -> set[str]:
    """The modules of the package that the module at ``path`` imports."""
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[:len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([node.module] if node.module else []))
            found.add(base)
            found |= {f"{base}.{a.name}" for a in node.names}
    return {m for m in found if m in modules and m != name}


def graph() -> dict[str, set[str]]:
    paths = {module_name(p): p for p in ROOT.rglob("*.py")}
    return {name: imports_of(path, set(paths)) for name, path in paths.items()}


def find_cycle(edges: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(edges.get(node, ())):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state and (cycle := visit(nxt)):
                return cycle
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(edges):
        if node not in state and (cycle := visit(node)):
            return cycle
    return None


def subpackage(module: str) -> str:
    parts = module.split(".")
    return ".".join(parts[:2])


def test_no_import_cycle_between_modules():
    assert find_cycle(graph()) is None


def test_subpackages_import_only_the_layers_below_them():
    edges: dict[str, set[str]] = {}
    for module, targets in graph().items():
        for target in targets:
            a, b = subpackage(module), subpackage(target)
            if a != b and not (a == "cosim" or b == "cosim"):
                edges.setdefault(a, set()).add(b)
    assert find_cycle(edges) is None
    for package, allowed in LAYERS.items():
        extra = edges.get(package, set()) - allowed - BASE
        assert not extra, f"{package} imports {sorted(extra)}"


def test_exceptions_and_tomlfile_import_nothing_of_the_package_but_exceptions():
    g = graph()
    assert g["cosim.exceptions"] == set()
    assert g["cosim.tomlfile"] <= {"cosim.exceptions"}


def test_only_a_handful_of_modules_at_the_top():
    top = sorted(p.name for p in ROOT.glob("*.py"))
    assert top == ["__init__.py", "__main__.py", "defaults.py", "exceptions.py", "tomlfile.py"]
    assert set(LAYERS) | {"cosim.cli"} == {f"cosim.{p.name}" for p in ROOT.iterdir()
                                           if (p / "__init__.py").is_file()}


def test_the_layout_test_sees_a_cycle_and_a_relative_import():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": set()}) is None
    assert "cosim.master.slave" in graph()["cosim.master.system"]  # `from .slave import`
