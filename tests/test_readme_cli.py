"""The README's CLI examples run as written, and every picture they write is checked
before it is saved: a title naming the scene, axes with units, colour bars labelled
and spanning the data shown (the figures are read through the one function that
turns them into PNG bytes, raypath.simulator.io.figures.png_bytes)."""

from __future__ import annotations

import csv
import re
import shlex
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from raypath.cli.app import app
from raypath.simulator.io import figures

README = Path(__file__).resolve().parents[1] / "README.md"
UNIT = re.compile(r"\[[^\]]+\]")


def examples() -> list[tuple[list[str], str]]:
    """(argv after ``raypath``, stated time) of each example of README, CLI, Examples."""
    text = README.read_text()
    section = text[text.index("### Examples"):text.index("### CLI vocabulary")]
    block = re.search(r"```sh\n(.*?)```", section, re.S).group(1)
    commands, pending = [], ""
    for line in block.splitlines():
        code, _, comment = line.partition("#")
        if not code.strip() and not pending:
            continue
        if code.rstrip().endswith("\\"):
            pending += code.rstrip()[:-1] + " "
            continue
        full, pending = pending + code, ""
        stated = re.search(r"~(\d+) s", comment)
        argv = shlex.split(full)
        assert argv[0] == "raypath", full
        commands.append((argv[1:], stated.group(0) if stated else ""))
    return commands


EXAMPLES = examples()


def test_every_example_states_its_run_time():
    assert len(EXAMPLES) >= 10
    for argv, stated in EXAMPLES:
        assert stated or argv == ["--help"], argv


def _titles(fig) -> str:
    parts = [fig._suptitle.get_text()] if fig._suptitle is not None else []
    parts += [ax.get_title() for ax in fig.axes]
    return " | ".join(p for p in parts if p)


def _colourbars(fig) -> list:
    return [ax._colorbar for ax in fig.axes if getattr(ax, "_colorbar", None) is not None]


def check_figure(fig, subject: str) -> None:
    """Title, axis units, colour bars and their range."""
    assert subject in _titles(fig), (subject, _titles(fig))
    bars = _colourbars(fig)
    bar_axes = {id(b.ax) for b in bars}
    for ax in fig.axes:
        if id(ax) in bar_axes or not ax.get_visible():
            continue
        assert UNIT.search(ax.get_xlabel()) and UNIT.search(ax.get_ylabel()), \
            (subject, ax.get_xlabel(), ax.get_ylabel())
        top = ax.get_ylim()[1] if not ax.yaxis_inverted() else ax.get_ylim()[0]
        for line in ax.get_lines():
            y = np.asarray(line.get_ydata(), dtype=float)
            x = np.asarray(line.get_xdata(), dtype=float)
            inside = np.isfinite(y) & (x >= min(ax.get_xlim())) & (x <= max(ax.get_xlim()))
            if inside.any() and len(y) > 2:
                assert y[inside].max() <= top + 1e-9, (subject, line.get_label())
        mapped = [m for m in ax.images + ax.collections if m.get_array() is not None
                  and m.get_cmap().N > 2]
        if mapped:
            mine = [b for b in bars if b.mappable in mapped]
            assert mine, (subject, "an image without a colour bar")
    for bar in bars:
        label = bar.ax.get_ylabel()
        assert "[dB" in label or label == "transmitter", (subject, label)
        data = np.ma.masked_invalid(bar.mappable.get_array()).compressed()
        vmin, vmax = bar.mappable.get_clim()
        if label == "transmitter":
            assert vmin < data.min() and data.max() < vmax
            continue
        assert data.size and data.max() == pytest.approx(vmax, abs=1e-9), (subject, label)
        stated = re.search(r"\((\d+) dB range\)", label)
        if data.min() < vmin - 1e-9:        # a floor below the peak, said on the bar
            assert stated and vmax - vmin == pytest.approx(float(stated.group(1))), \
                (subject, label, vmin, data.min())


def _subject(argv: list[str]) -> str:
    if argv[0] == "wall":
        return "itu_brick"
    return argv[1].removeprefix("sionna:")


def _results_agree(argv: list[str], folder: Path, figs: list) -> None:
    """The colour bar tops and the plotted curves are the numbers in the result files."""
    command = argv[0]
    if command == "coverage":
        z = np.load(folder / "coverage.npz")
        gain = np.where(z["mask"], np.nan, z["path_gain_db"])
        vmax = figs[0].axes[0].images[-1].get_clim()[1]
        assert vmax == pytest.approx(np.nanmax(gain), abs=1e-9)
    elif command == "radar":
        scan = np.load(folder / "bscan.npz")
        vmax = figs[0].axes[0].images[-1].get_clim()[1]
        assert vmax == pytest.approx(np.nanmax(scan["amplitude_db"]), abs=1e-9)
    elif command == "cir":
        r = np.load(folder / "cir.npz")["r"]
        ax = figs[0].axes[1]
        assert ax.get_ylim()[1] >= 20 * np.log10(np.abs(r).max())
    elif command == "tunnel":
        rows = list(csv.DictReader((folder / "axis_power.csv").open()))
        drawn = figs[0].axes[0].get_lines()[0].get_ydata()
        np.testing.assert_allclose(drawn, [float(x["path_gain_db"]) for x in rows])


@pytest.mark.parametrize("argv,stated", EXAMPLES, ids=[" ".join(a[:2]) for a, _ in EXAMPLES])
def test_readme_example_runs_and_its_pictures_are_readable(argv, stated, tmp_path,
                                                           monkeypatch, captured_figures):
    if any(a.startswith("sionna:") for a in argv):
        pytest.importorskip("sionna")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("RAYPATH_CACHE_DIR", str(tmp_path / "cache"))
    seen = captured_figures
    result = CliRunner().invoke(app, argv, terminal_width=200)
    assert result.exit_code == 0, result.output
    assert "Traceback" not in result.output
    out = Path(argv[argv.index("--out") + 1]) if "--out" in argv else None
    pngs = sorted(out.glob("*.png")) if out is not None else []
    assert len(seen) == len(pngs), (argv, len(seen), [p.name for p in pngs])
    for fig in seen:
        check_figure(fig, _subject(argv))
    if out is not None:
        assert (out / "summary.json").is_file()
        _results_agree(argv, out, seen)


def test_the_picture_check_rejects_what_the_issue_described():
    """A map without units, a colour bar without dB and a bar that does not reach the
    data's peak are each refused (the check can fail)."""
    def figure(xlabel="x [m]", bar_label="path gain [dB]", vmax=None):
        fig = figures.new_figure()
        ax = fig.subplots()
        data = np.array([[-90.0, -60.0], [-70.0, -80.0]])
        im = ax.imshow(data, vmin=-90.0, vmax=vmax if vmax is not None else -60.0)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("y [m]")
        ax.set_title("street_canyon: path gain")
        figures.colorbar(fig, ax, im, bar_label)
        return fig

    check_figure(figure(), "street_canyon")
    for bad in (figure(xlabel="x"), figure(bar_label="gain"), figure(vmax=-40.0)):
        with pytest.raises(AssertionError):
            check_figure(bad, "street_canyon")
    with pytest.raises(AssertionError):
        check_figure(figure(), "munich")
