"""The layout rules of the package (shared/DESIGN.md), checked on its source."""

from __future__ import annotations

import pytest

from tests import import_graph as ig


@pytest.fixture(scope="module")
def modules():
    return ig.analyse(ig.discover())


def test_the_package_is_found(modules):
    for name in ("raypath", "raypath.cli.app", "raypath.physics.materials",
                 "raypath.visibility.graph", "raypath.simulator.paths.solver",
                 "raypath.api.app"):
        assert name in modules


def test_no_import_cycles(modules):
    assert ig.cycles(ig.edges(modules)) == []


def test_no_private_name_is_imported_from_another_module(modules):
    found = [f"{m.name}:{line} uses {source}.{name}" for m in modules.values()
             for source, name, line in m.private]
    assert found == []


def test_imports_point_one_way(modules):
    assert ig.layering_violations(modules) == []


BARE = {"api", "simulator", "physics", "visibility", "scenes"}


def _imports_of(path):
    import ast

    tree = ast.parse(path.read_text(), str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from ((a.name, node.lineno) for a in node.names)
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            yield node.module, node.lineno


def _repo_sources():
    for folder in ("raypath", "physics", "visibility", "simulator", "api", "tests",
                   "validation", "references"):
        yield from sorted((ig.ROOT / folder).rglob("*.py"))


def test_no_code_imports_the_old_bare_names():
    found = [f"{p.relative_to(ig.ROOT)}:{line} imports {name}" for p in _repo_sources()
             for name, line in _imports_of(p) if name.split(".")[0] in BARE]
    assert found == []


def test_tests_and_validation_share_references_not_each_other():
    found = []
    for p in _repo_sources():
        top = p.relative_to(ig.ROOT).parts[0]
        for name, line in _imports_of(p):
            if (top == "validation" and name.split(".")[0] == "tests") or (
                    top in ("tests", "references") and name.split(".")[0] == "validation"):
                found.append(f"{p.relative_to(ig.ROOT)}:{line} imports {name}")
            if top in ("validation", "references", "raypath", "physics", "visibility",
                       "simulator", "api") and name.split(".")[0] == "tests":
                found.append(f"{p.relative_to(ig.ROOT)}:{line} imports {name}")
        text = p.read_text()
        if (top == "tests" and p.name != "test_package_layout.py" and '"validation"' in text
                and "spec_from_file_location" in text):
            found.append(f"{p.relative_to(ig.ROOT)} loads a validation script")
    assert found == []
