"""What a user sees off a terminal and what others can read: progress lines in logs,
lines never cut at 80 columns, result files that follow the umask."""

from __future__ import annotations

import io
import json
import os
import re
import stat
import subprocess
import sys
from pathlib import Path

import pytest

RAYPATH = str(Path(sys.executable).parent / "raypath")
PROGRESS = re.compile(r"^progress: (?P<what>.+): (?P<stage>.*) (?P<pct>\d+)% "
                      r"\(elapsed (?P<elapsed>[\d.:]+ ?s?)(, about (?P<left>[\d.:]+ ?s?) left)?\)$")


def _run(args, tmp_path, env=None, umask=None):
    return subprocess.run([RAYPATH, *args], capture_output=True, text=True, timeout=300,
                          env={**os.environ, "RAYPATH_CACHE_DIR": str(tmp_path / "cache"),
                               **(env or {})},
                          preexec_fn=(lambda: os.umask(umask)) if umask is not None else None)


@pytest.mark.parametrize("args", [
    ["coverage", "office", "--cell", "0.5", "--max-reflections", "2"],
    ["ir", "barry1993_a", "--paths", "20000", "--bounces", "2", "--seed", "1", "--no-png"],
    ["tunnel", "tunnel_straight_rect", "--rx-line", "20,0,1.5:60,0,1.5:3", "--rays", "5000",
     "--max-reflections", "4"],
])
def test_runs_off_a_terminal_log_progress_lines(tmp_path, args):
    proc = _run(args + ["--out", str(tmp_path / "o")], tmp_path, {"RAYPATH_PROGRESS_S": "0"})
    assert proc.returncode == 0, proc.stderr
    lines = [x for x in proc.stderr.splitlines() if x.startswith("progress:")]
    assert len(lines) >= 2, proc.stderr
    parsed = [PROGRESS.match(x) for x in lines]
    assert all(parsed), lines
    percents = [int(m["pct"]) for m in parsed]
    assert percents[-1] == 100 and percents == sorted(percents)
    assert any(m["left"] for m in parsed)           # an ETA while running
    assert "\x1b[" not in proc.stderr                # no terminal escapes in a log


def test_quick_runs_say_nothing_at_the_default_rate(tmp_path):
    proc = _run(["paths", "office", "--max-reflections", "1"], tmp_path)
    assert proc.returncode == 0 and "progress:" not in proc.stderr


def test_a_bad_progress_rate_is_one_error_line(tmp_path):
    proc = _run(["coverage", "office", "--out", str(tmp_path / "o")], tmp_path,
                {"RAYPATH_PROGRESS_S": "often"})
    assert proc.returncode == 2
    assert proc.stderr.strip() == ("error: RAYPATH_PROGRESS_S='often': must be a number of "
                                   "seconds >= 0")


def test_the_terminal_bar_shows_elapsed_and_left(monkeypatch):
    from rich.console import Console

    from raypath.cli import common

    buf = io.StringIO()
    monkeypatch.setattr(common, "err_console",
                        Console(file=buf, force_terminal=True, width=120, highlight=False))
    with common.progress_bar("coverage of office") as bar:
        bar("solving", 0.5)
        common.err_console.print("")
    text = buf.getvalue()
    assert "coverage of office: solving" in text and "left" in text


def test_piped_output_is_not_wrapped_at_80_columns(tmp_path):
    out = tmp_path / ("a-folder-with-a-name-long-enough-to-pass-eighty-columns-" + "x" * 30)
    proc = _run(["paths", "office", "--max-reflections", "1", "--out", str(out)], tmp_path)
    assert proc.returncode == 0, proc.stderr
    wrote = [x for x in proc.stdout.splitlines() if x.startswith("wrote ")]
    assert len(wrote) == 1 and str(out / "paths.json") in wrote[0] and wrote[0].endswith("MB)")
    assert len(wrote[0]) > 200


@pytest.mark.parametrize("umask,mode", [(0o022, 0o644), (0o027, 0o640), (0o077, 0o600),
                                        (0o002, 0o664)])
def test_result_files_follow_the_umask(tmp_path, umask, mode):
    folders = {"paths": tmp_path / "p", "coverage": tmp_path / "c"}
    for command, args in (("paths", ["office", "--max-reflections", "1"]),
                          ("coverage", ["office", "--cell", "2", "--max-reflections", "1"])):
        proc = _run([command, *args, "--out", str(folders[command])], tmp_path, umask=umask)
        assert proc.returncode == 0, proc.stderr
    for folder in folders.values():
        files = list(folder.iterdir())
        assert files and all(f.is_file() for f in files)
        for f in files:
            assert stat.S_IMODE(f.stat().st_mode) == mode, (f.name, oct(f.stat().st_mode))
        assert stat.S_IMODE(folder.stat().st_mode) == 0o777 & ~umask
        summary = json.loads((folder / "summary.json").read_text())
        assert {Path(p).name for p in summary["files"]} == {f.name for f in files}
