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
