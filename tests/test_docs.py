"""The reference documentation builds (`make docs`: mkdocs build --strict) and covers the API.

The strict build fails on any warning: a docstring mkdocstrings cannot parse, a broken
link (README sections included), an object that cannot be collected. Skipped when the
`docs` extra is not installed, unless RAYPATH_REQUIRE_DOCS=1.
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
MKDOCS = Path(sys.executable).parent / "mkdocs"
NEEDED = ("mkdocs", "mkdocstrings_handlers.python", "mkdocs_jupyter", "material")


def _missing() -> list[str]:
    missing = [] if MKDOCS.exists() else [str(MKDOCS)]
    for name in NEEDED:
        try:
            found = importlib.util.find_spec(name) is not None
        except ModuleNotFoundError:
            found = False
        if not found:
            missing.append(name)
    return missing


@pytest.fixture(scope="module")
def mkdocs():
    missing = _missing()
    if missing:
        reason = (f"docs tools not installed ({', '.join(missing)}): "
                  "pip install -e '.[docs]'")
        if os.environ.get("RAYPATH_REQUIRE_DOCS") == "1":
            pytest.fail(reason + " (RAYPATH_REQUIRE_DOCS=1)")
        pytest.skip(reason)
    return MKDOCS


def _build(mkdocs: Path, site: Path, notebooks: Path | None = None) -> subprocess.CompletedProcess:
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    env.pop("RAYPATH_DOCS_NOTEBOOKS", None)
    if notebooks is not None:
        env["RAYPATH_DOCS_NOTEBOOKS"] = str(notebooks)
    return subprocess.run([str(mkdocs), "build", "--strict", "--site-dir", str(site)],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)


def _notebook(path: Path, title: str) -> None:
    """A notebook stored without outputs, as validation/notebooks/ keeps them."""
    cells = [{"cell_type": "markdown", "metadata": {}, "source": [f"# {title}\n", "\n", "Text."]},
             {"cell_type": "code", "metadata": {}, "execution_count": None, "outputs": [],
              "source": ["raise SystemExit('executed: the docs must not run notebooks')"]}]
    path.write_text(json.dumps({"cells": cells, "nbformat": 4, "nbformat_minor": 5, "metadata": {
        "kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"}}}))


@pytest.fixture(scope="module")
def site(mkdocs, tmp_path_factory):
    """The strict build of the docs as they are (the notebooks of validation/notebooks/)."""
    out = tmp_path_factory.mktemp("docs") / "site"
    proc = _build(mkdocs, out)
    assert proc.returncode == 0, f"mkdocs build --strict failed:\n{proc.stdout}\n{proc.stderr}"
    assert "WARNING" not in proc.stderr, proc.stderr
    return out


def test_api_pages_name_every_public_object(site):
    from raypath import _EXPORTS

    pages = {p.name: p.read_text(encoding="utf-8") for p in (site / "api").glob("*.html")}
    for page, names in {"paths.html": ["PathSolver", "PathSet", "PathGeometry", "evaluate"],
                        "coverage.html": ["CoverageSolver", "CoverageMap", "plane_grid"],
                        "optics.html": ["OpticalSolver", "ImpulseResponse"],
                        "planner.html": ["Plan", "plan_paths", "graph_pays", "Stages",
                                         "truncation_ratio"],
                        "tunnels.html": ["TunnelSolver", "HybridTunnelSolver", "solve_modes"],
                        "errors.html": ["RaypathError", "SceneError"]}.items():
        for name in names:
            assert re.search(rf'id="raypath\.[\w.]*\b{name}"', pages[page]), (page, name)
    # every name of raypath's public API has its own entry, under its defining module
    anchors = set().union(*(re.findall(r'id="(raypath\.[\w.]+)"', html)
                            for html in pages.values()))
    missing = [name for name, (module, attr) in _EXPORTS.items()
               if f"{module}.{attr}" not in anchors]
    assert not missing, f"public names without an API entry: {missing}"
    # parameters are rendered from the numpy sections, not left as text
    assert "max_num_reflections" in pages["paths.html"]
    assert ":func:" not in "".join(pages.values())          # Sphinx roles converted


def test_cli_readme_and_notebook_pages(site):
    cli = (site / "cli.html").read_text(encoding="utf-8")
    for command in ("paths", "coverage", "tunnel", "ir", "batch", "serve"):
        assert f"Usage: raypath {command} [OPTIONS]" in cli, command
    assert (site / "readme.html").exists()
    assert (site / "notebooks.html").exists()


@pytest.mark.slow
def test_notebooks_render_without_running(mkdocs, tmp_path):
    folder = tmp_path / "notebooks"
    folder.mkdir()
    _notebook(folder / "01_throwaway.ipynb", "Throwaway check")
    proc = _build(mkdocs, tmp_path / "site", notebooks=folder)
    assert proc.returncode == 0, f"{proc.stdout}\n{proc.stderr}"
    page = (tmp_path / "site" / "notebooks" / "01_throwaway.html").read_text(encoding="utf-8")
    assert "Throwaway check" in page and "SystemExit" in page
    assert "executed: the docs" in page and "Traceback" not in page
    index = (tmp_path / "site" / "notebooks.html").read_text(encoding="utf-8")
    assert 'href="notebooks/01_throwaway.html"' in index


def test_no_notebook_folder_keeps_the_nav(mkdocs, monkeypatch, tmp_path):
    """An empty or missing notebooks folder leaves the plain page (the hook, no build)."""
    spec = importlib.util.spec_from_file_location("docs_hooks", ROOT / "docs" / "hooks.py")
    hooks = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hooks)

    class Config:
        nav = [{"Home": "index.md"}, {"Notebooks": "notebooks.md"}]

    for folder in (tmp_path / "absent", tmp_path):
        monkeypatch.setattr(hooks, "NOTEBOOKS", folder)
        assert hooks._notebooks() == []
        hooks.on_config(Config)
        assert Config.nav[1] == {"Notebooks": "notebooks.md"}
        text = hooks.on_page_markdown("<!-- raypath-notebooks -->", None, None, None)
        assert "No notebook" in text
