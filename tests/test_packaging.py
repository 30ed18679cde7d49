"""The wheel as users get it: built from this tree, installed into a fresh virtual
environment outside it, and used from there (CLI, shipped scenes, the server's viewer
page, ``import raypath``), with no bare ``api``/``simulator``/``visibility`` modules.

The default test borrows the dependencies of the development environment (a ``.pth``
file in the fresh environment lists its site-packages; ``.pth`` files found there are
not run, so its editable raypath stays invisible). The slow test installs the wheel
with its dependencies from the package index, as ``pip install raypath[api]`` does.
"""

from __future__ import annotations

import os
import site
import subprocess
import sys
import sysconfig
import time
import venv
import zipfile
from pathlib import Path

import httpx
import pytest

from references.api_server import free_port
from tests.import_graph import PACKAGE_DIRS, ROOT


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps",
                    "--no-build-isolation", "-w", str(out), str(ROOT)],
                   check=True, cwd=out, capture_output=True)
    (whl,) = out.glob("raypath-*.whl")
    return whl


def _fresh_env(where: Path, wheel: Path, borrow: bool) -> Path:
    """A new virtual environment at ``where`` with the wheel installed; its python."""
    venv.EnvBuilder(with_pip=True, clear=True).create(where)
    python = where / "bin" / "python"
    if borrow:
        purelib = subprocess.run([str(python), "-c", "import sysconfig; "
                                  "print(sysconfig.get_paths()['purelib'])"],
                                 check=True, capture_output=True, text=True).stdout.strip()
        dev = {sysconfig.get_paths()["purelib"], *site.getsitepackages()}
        Path(purelib, "dev_dependencies.pth").write_text("\n".join(sorted(dev)) + "\n")
        cmd = [str(python), "-m", "pip", "install", "--quiet", "--no-deps", "--no-index",
               str(wheel)]
    else:
        cmd = [str(python), "-m", "pip", "install", "--quiet", f"{wheel}[api]"]
    subprocess.run(cmd, check=True, capture_output=True, cwd=where)
    return python


def _run(args, cwd: Path, **kw) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYTHONPATH", "RAYPATH_SCENES_DIR", "VIRTUAL_ENV")}
    return subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=600, **kw)


def test_the_wheel_holds_every_module_and_the_data(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    expected = {"/".join([*package.split("."), *path.relative_to(ROOT / folder).parts])
                for package, folder in PACKAGE_DIRS.items()
                for path in (ROOT / folder).rglob("*.py")}
    assert expected <= names, sorted(expected - names)[:10]
    for data in ("raypath/scenes/street_canyon.yaml", "raypath/scenes/meshes/tunnel_curved.ply",
                 "raypath/scenes/radar_horn_pattern.csv", "raypath/api/static/index.html"):
        assert data in names
    assert not any(n.split("/")[0] in {"api", "simulator", "visibility", "physics", "scenes"}
                   for n in names)


def _check_installed(python: Path, cwd: Path) -> None:
    bin_dir = python.parent
    info = _run([str(bin_dir / "raypath"), "info", "street_canyon"], cwd)
    assert info.returncode == 0, info.stderr
    assert "triangles" in info.stdout and "hash" in info.stdout
    cov = _run([str(bin_dir / "raypath"), "coverage", "street_canyon", "--tx=-60,0,8",
                "--frequency", "3.5e9", "--height", "1.5", "--cell", "8",
                "--max-reflections", "1", "--out", "cov"], cwd)
    assert cov.returncode == 0, cov.stderr
    assert (cwd / "cov" / "coverage.png").stat().st_size > 1000
    lib = _run([str(python), "-c", "import raypath, pathlib; s = raypath.load_scene('office'); "
                "print(s.name, len(s.faces), pathlib.Path(raypath.__file__).parent)"], cwd)
    assert lib.returncode == 0, lib.stderr
    assert lib.stdout.startswith("office") and str(ROOT) not in lib.stdout
    for bare in ("api", "simulator", "visibility", "physics"):
        probe = _run([str(python), "-c", f"import {bare}"], cwd)
        assert probe.returncode != 0 and "ModuleNotFoundError" in probe.stderr, bare
    port = free_port()
    server = subprocess.Popen([str(bin_dir / "raypath"), "serve", "--port", str(port),
                               "--data-dir", str(cwd / "data")], cwd=cwd,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        page = None
        while time.monotonic() < deadline and server.poll() is None:
            try:
                page = httpx.get(f"http://127.0.0.1:{port}/", timeout=2.0)
                break
            except httpx.HTTPError:
                time.sleep(0.2)
        assert page is not None, server.stderr.read().decode()[-2000:] if server.stderr else ""
        assert page.status_code == 200 and "<html" in page.text.lower()
    finally:
        server.terminate()
        server.wait(timeout=20)


def test_the_installed_wheel_works_outside_the_source_tree(wheel, tmp_path):
    python = _fresh_env(tmp_path / "env", wheel, borrow=True)
    work = tmp_path / "work"
    work.mkdir()
    _check_installed(python, work)


@pytest.mark.slow
def test_the_wheel_installs_with_its_dependencies_from_the_index(wheel, tmp_path):
    python = _fresh_env(tmp_path / "env", wheel, borrow=False)
    work = tmp_path / "work"
    work.mkdir()
    _check_installed(python, work)
