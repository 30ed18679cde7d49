"""The README's Python quick-start runs as written (in a scratch folder) and writes its files."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def quick_start() -> str:
    text = README.read_text()
    section = text[text.index("## Python quick-start"):]
    match = re.search(r"```python\n(.*?)```", section, re.S)
    assert match, "no python block in the quick-start section"
    return match.group(1)


def test_python_quick_start_runs(tmp_path):
    code = quick_start()
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "paths, strongest" in proc.stdout and "DC gain" in proc.stdout
    for name in ("paths.json", "coverage.png"):
        assert (tmp_path / name).stat().st_size > 100
    assert (tmp_path / "ir-out" / "h.npz").is_file()
