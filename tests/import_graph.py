"""The import graph of the ``raypath`` package, read from its source (AST, nothing imported).

Used by tests/test_package_layout.py to check the layering rules of the design notes:
no import cycles (imports inside functions count, those under ``if TYPE_CHECKING:``
do not, and importing ``a.b.c`` imports the packages ``a.b`` and ``a``), no private name imported from another module, and
arrows that point one way (``raypath.cli -> (api, simulator) -> (visibility, physics)``).
"""

from __future__ import annotations

import ast
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE_DIRS = {"raypath": "raypath", "raypath.physics": "physics",
                "raypath.visibility": "visibility", "raypath.simulator": "simulator",
                "raypath.api": "api", "raypath.scenes": "scenes"}
"""Import package -> source folder (the ``package-dir`` mapping of pyproject.toml)."""


@dataclass
class Module:
    name: str
    path: Path
    is_package: bool
    imports: list[tuple[str, int]] = field(default_factory=list)
    """(imported module, line) for every import statement, at any depth."""
    private: list[tuple[str, str, int]] = field(default_factory=list)
    """(module, private name, line) imported or accessed from another raypath module."""


def _module_name(package: str, folder: Path, path: Path) -> str:
    rel = path.relative_to(folder).with_suffix("")
    parts = [p for p in rel.parts if p != "__init__"]
    return ".".join([package, *parts])


def discover(root: Path = ROOT) -> dict[str, Module]:
    """Every module of the package, by dotted name."""
    modules: dict[str, Module] = {}
    for package, folder in PACKAGE_DIRS.items():
        base = root / folder
        for path in sorted(base.rglob("*.py")):
            sub = path.relative_to(base).parts
            if len(sub) > 1 and any(f"{package}.{sub[0]}" == p for p in PACKAGE_DIRS):
                continue
            if package == "raypath" and sub[0] in {f for f in PACKAGE_DIRS.values()}:
                continue
            name = _module_name(package, base, path)
            modules[name] = Module(name, path, path.name == "__init__.py")
    return modules


def _resolve(module: Module, node: ast.ImportFrom) -> str:
    if not node.level:
        return node.module or ""
    parts = module.name.split(".")
    if not module.is_package:
        parts = parts[:-1]
    parts = parts[:len(parts) - (node.level - 1)]
    return ".".join(parts + ([node.module] if node.module else []))


def _type_checking_only(tree: ast.AST) -> set[int]:
    """ids of the nodes under ``if TYPE_CHECKING:`` (never executed: not an import edge)."""
    skip: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and (
                (isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING")
                or (isinstance(node.test, ast.Attribute) and node.test.attr == "TYPE_CHECKING")):
            for child in node.body:
                skip.update(id(n) for n in ast.walk(child))
    return skip


def analyse(modules: dict[str, Module]) -> dict[str, Module]:
    """Fill in ``imports`` and ``private`` of every module."""
    for module in modules.values():
        tree = ast.parse(module.path.read_text(), str(module.path))
        aliases: dict[str, str] = {}
        skip = _type_checking_only(tree)
        for node in ast.walk(tree):
            if id(node) in skip:
                continue
            if isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.split(".")[0] == "raypath":
                        module.imports.append((a.name, node.lineno))
                        if a.asname:
                            aliases[a.asname] = a.name
            elif isinstance(node, ast.ImportFrom):
                source = _resolve(module, node)
                if source.split(".")[0] != "raypath":
                    continue
                for a in node.names:
                    target = f"{source}.{a.name}"
                    if target in modules:
                        module.imports.append((target, node.lineno))
                        aliases[a.asname or a.name] = target
                    else:
                        module.imports.append((source, node.lineno))
                        if a.name.startswith("_") and source != module.name:
                            module.private.append((source, a.name, node.lineno))
        for node in ast.walk(tree):
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id in aliases and node.attr.startswith("_")
                    and not node.attr.startswith("__")):
                module.private.append((aliases[node.value.id], node.attr, node.lineno))
    return modules


def edges(modules: dict[str, Module]) -> dict[str, set[str]]:
    """Module -> the modules its execution imports: its import statements (any depth)
    and, for each, the packages above the imported module (``a.b.c`` runs ``a.b``).

    The facade ``raypath`` itself is left out as a target: every submodule's import
    runs it, and it imports nothing at import time (its re-exports are resolved by
    name on first attribute access)."""
    graph: dict[str, set[str]] = {name: set() for name in modules}
    for name, module in modules.items():
        targets = set()
        for target, _ in module.imports:
            while target and target != "raypath":
                if target in modules:
                    targets.add(target)
                target = target.rpartition(".")[0]
        parent = name.rpartition(".")[0]
        while parent and parent != "raypath":
            targets.add(parent)
            parent = parent.rpartition(".")[0]
        graph[name] = {t for t in targets if t != name}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


LAYERS = {
    "raypath.physics": {"raypath.physics"},
    "raypath.visibility": {"raypath.visibility", "raypath.physics"},
    "raypath.simulator": {"raypath.simulator", "raypath.visibility", "raypath.physics",
                          "raypath.scenes"},
    "raypath.api": {"raypath.api", "raypath.simulator", "raypath.visibility",
                    "raypath.physics", "raypath.scenes"},
}
"""What each layer may import (raypath.cli and the facade may import everything)."""


def layer_of(name: str) -> str | None:
    for layer in LAYERS:
        if name == layer or name.startswith(layer + "."):
            return layer
    return None


def layering_violations(modules: dict[str, Module]) -> list[str]:
    out = []
    for name, module in modules.items():
        layer = layer_of(name)
        if layer is None:
            continue
        for target, line in module.imports:
            if target == "raypath" or not any(target == a or target.startswith(a + ".")
                                              for a in LAYERS[layer]):
                out.append(f"{name}:{line} imports {target}")
    return out
