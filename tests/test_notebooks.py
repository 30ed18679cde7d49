"""The validation notebooks (validation/notebooks/*.ipynb): stored clean, public API, they run.

- Fast (default run): every notebook is stored with its outputs cleared (no outputs, no
  execution counts, no execution metadata), starts with a markdown title, has a check
  cell (``assert``), and its code imports raypath only as ``import raypath`` (public
  names of ``raypath.__all__``) plus the internal modules listed in :data:`INTERNAL`,
  where the public API has nothing for the job; it imports no validation/ script.
- Slow (``-m slow``): each notebook is executed with nbclient (kernel ``python3`` of this
  interpreter, working directory validation/notebooks, 600 s per cell), so that a broken
  engine fails its check cells. Notebooks that import Sionna RT (``sionna``/``mitsuba``)
  are skipped when it is not installed, unless RAYPATH_REQUIRE_SIONNA=1 (as in CI).
"""

from __future__ import annotations

import ast
import importlib.util
import json
import os
import time
from pathlib import Path

import pytest

import raypath

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = ROOT / "validation" / "notebooks"
EXPECTED = ("01_paths_and_coverage_vs_sionna.ipynb", "02_wideband_and_radar.ipynb",
            "03_optical_barry.ipynb", "04_tunnels_vs_modal_theory.ipynb")

INTERNAL: dict[str, set[tuple[str, str]]] = {
    # raypath/__init__ exports no radar acquisition (Radar, acquire, moved_scene, subtract)
    "02_wideband_and_radar.ipynb": {("raypath.simulator.wideband", "radar")},
    # the deterministic first-bounce quadrature works on the solver's prepared scene
    "03_optical_barry.ipynb": {("raypath.simulator.optical.setup", "prepare"),
                               ("raypath.simulator.optical.setup", "make_grid"),
                               ("raypath.simulator.optical.setup", "scene_devices"),
                               ("raypath.simulator.optical.quadrature",
                                "first_bounce_quadrature")},
}
"""Per notebook, the ``from raypath.<module> import <name>`` imports allowed beyond the
public ``import raypath`` (none elsewhere)."""

SIONNA_MODULES = {"sionna", "mitsuba", "drjit"}


def notebooks() -> list[Path]:
    return sorted(NOTEBOOKS.glob("*.ipynb"))


def load(path: Path) -> dict:
    return json.loads(path.read_text(encoding="utf-8"))


def code_cells(nb: dict) -> list[str]:
    return ["".join(c["source"]) if isinstance(c["source"], list) else c["source"]
            for c in nb["cells"] if c["cell_type"] == "code"]


def imported_modules(nb: dict) -> set[str]:
    """Top-level names of every module the notebook's code imports."""
    out = set()
    for src in code_cells(nb):
        for node in ast.walk(ast.parse(src)):
            if isinstance(node, ast.Import):
                out |= {a.name.split(".")[0] for a in node.names}
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                out.add(node.module.split(".")[0])
    return out


def test_every_expected_notebook_is_there():
    missing = set(EXPECTED) - {p.name for p in notebooks()}
    assert not missing, f"validation notebooks missing: {sorted(missing)}"


@pytest.mark.parametrize("path", notebooks(), ids=lambda p: p.stem)
def test_notebook_is_stored_clean_and_uses_the_public_api(path):
    nb = load(path)
    cells = nb["cells"]
    assert cells and cells[0]["cell_type"] == "markdown", "a markdown introduction first"
    assert "".join(cells[0]["source"]).lstrip().startswith("# "), "the intro starts with a title"
    for k, cell in enumerate(cells):
        if cell["cell_type"] == "code":
            assert cell.get("outputs") == [], f"cell {k} is stored with outputs"
            assert cell.get("execution_count") is None, f"cell {k} has an execution count"
        assert "execution" not in cell.get("metadata", {}), f"cell {k} has execution metadata"
    sources = code_cells(nb)
    assert any("assert " in s for s in sources), "no check cell (assert) in the notebook"
    public = set(raypath.__all__)
    allowed = INTERNAL.get(path.name, set())
    used_internal = set()
    scripts = {p.stem for p in (ROOT / "validation").glob("*.py")}
    for k, src in enumerate(sources):
        tree = ast.parse(src)         # no IPython magics: every cell is plain Python
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    assert not alias.name.startswith("raypath."), \
                        f"code cell {k}: import {alias.name} (use `import raypath`)"
                    assert alias.name.split(".")[0] not in scripts | {"validation"}, \
                        f"code cell {k}: imports a validation script {alias.name}"
            elif isinstance(node, ast.ImportFrom):
                module = node.module or ""
                assert module.split(".")[0] not in scripts | {"validation"}, \
                    f"code cell {k}: imports from a validation script {module}"
                if module == "raypath":
                    for alias in node.names:
                        assert alias.name in public, f"code cell {k}: raypath.{alias.name} is not public"
                elif module.startswith("raypath."):
                    for alias in node.names:
                        assert (module, alias.name) in allowed, \
                            f"code cell {k}: from {module} import {alias.name} is not in INTERNAL"
                        used_internal.add((module, alias.name))
            elif (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                  and node.value.id == "raypath"):
                assert node.attr in public, f"code cell {k}: raypath.{node.attr} is not public"
    assert used_internal == allowed, f"INTERNAL lists unused imports: {allowed - used_internal}"


def _sionna_available() -> bool:
    return (importlib.util.find_spec("sionna") is not None
            and importlib.util.find_spec("mitsuba") is not None)


def _runs() -> list:
    """The notebooks as parameters, those that import Sionna RT marked ``sionna``."""
    return [pytest.param(p, id=p.stem, marks=[pytest.mark.sionna]
                         if imported_modules(load(p)) & SIONNA_MODULES else [])
            for p in notebooks()]


@pytest.mark.slow
@pytest.mark.parametrize("path", _runs())
def test_notebook_runs(path, tmp_path):
    for tool in ("nbclient", "nbformat", "ipykernel"):
        if importlib.util.find_spec(tool) is None:
            pytest.skip(f"{tool} not installed (validation extra)")
    import nbclient
    import nbformat

    nb = nbformat.read(path, as_version=4)
    if imported_modules(nb) & SIONNA_MODULES and not _sionna_available():
        if os.environ.get("RAYPATH_REQUIRE_SIONNA") == "1":
            pytest.fail("sionna-rt is required (RAYPATH_REQUIRE_SIONNA=1) but not installed")
        pytest.skip("sionna-rt not installed (validation extra)")
    client = nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                                     resources={"metadata": {"path": str(NOTEBOOKS)}})
    t0 = time.perf_counter()
    try:
        client.execute()
    finally:
        # the executed copy, for reading what failed (the stored notebook stays clean)
        nbformat.write(nb, tmp_path / path.name)
    print(f"{path.name}: executed in {time.perf_counter() - t0:.0f} s "
          f"(executed copy: {tmp_path / path.name})")
