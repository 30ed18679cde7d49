"""`make validate` (validation/report.py): a quick subset of the comparisons runs in CI and
writes a report whose every section has its reference, tolerance and verdict; the whole
quick report (Sionna sections included) runs in the slow suite."""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "validation" / "report.py"
QUICK = ["utd_exact", "multilayer_tmm", "tunnel_orders", "optics_barry"]


def _report(tmp_path: Path, only: list[str] | None) -> tuple[subprocess.CompletedProcess, str]:
    args = [sys.executable, str(SCRIPT), "--quick", "--refresh", "--out", str(tmp_path)]
    if only:
        args += ["--only", *only]
    env = {**os.environ, "RAYPATH_CACHE_DIR": str(tmp_path / "cache"), "MPLBACKEND": "Agg"}
    proc = subprocess.run(args, capture_output=True, text=True, env=env, timeout=3000)
    report = (tmp_path / "REPORT.md").read_text() if (tmp_path / "REPORT.md").exists() else ""
    return proc, report


def _check(report: str, names: list[str]) -> None:
    assert re.search(r"^Versions: raypath \S+, sionna-rt", report, re.M)
    assert re.search(r"^Machine: .+ cores", report, re.M)
    for name in names:
        part = report.split(f'<a id="{name}"></a>', 1)[1].split("<a id=", 1)[0]
        for label in ("**Compared**", "**Reference**", "**Tolerance**", "**Verdict**: PASS"):
            assert label in part, (name, label, part[:400])
        assert "|---|" in part                      # a table of real numbers


def test_quick_subset_passes_and_reports_every_section(tmp_path):
    proc, report = _report(tmp_path, QUICK)
    assert proc.returncode == 0, proc.stderr[-3000:]
    _check(report, QUICK)
    assert (tmp_path / "report" / "optics_error.png").stat().st_size > 1000
    assert f"{len(QUICK)} of {len(QUICK)} sections pass" in report


def test_a_failing_section_fails_the_run(tmp_path, monkeypatch):
    """A section that raises is reported with its traceback and fails the run."""
    proc = subprocess.run(
        [sys.executable, "-c",
         "import sys; sys.path.insert(0, %r); import sections, report\n"
         "def boom(p, f):\n    raise RuntimeError('broken engine')\n"
         "s = sections.SECTIONS[1]\n"
         "sections.SECTIONS[:] = [type(s)('boom', 'Boom', 'x', 'y', 'z', boom)]\n"
         "sys.exit(report.main(['--out', %r, '--refresh']))"
         % (str(ROOT / "validation"), str(tmp_path))],
        capture_output=True, text=True, timeout=600)
    assert proc.returncode == 1
    text = (tmp_path / "REPORT.md").read_text()
    assert "**FAIL**" in text and "RuntimeError: broken engine" in text


@pytest.mark.slow
def test_whole_quick_report(tmp_path):
    if importlib.util.find_spec("sionna") is None and os.environ.get("RAYPATH_REQUIRE_SIONNA") != "1":
        pytest.skip("sionna-rt not installed (validation extra)")
    sys.path.insert(0, str(ROOT / "validation"))
    import sections

    names = [s.name for s in sections.SECTIONS]
    proc, report = _report(tmp_path, None)
    assert proc.returncode == 0, proc.stderr[-3000:]
    _check(report, names)
