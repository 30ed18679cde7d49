"""Pictures beyond the README's examples: every optical pair drawn with its LOS, a CIR
with no path still drawn over its band, the tunnel PDP floor, per-transmitter maps,
and ``info --json`` kept small (same checks as tests/test_readme_cli.py)."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from raypath.cli.app import app
from tests.test_readme_cli import check_figure


@pytest.fixture()
def captured(captured_figures):
    return captured_figures


def _run(args):
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    return result


def test_ir_draws_every_pair_with_its_los(tmp_path, captured):
    _run(["ir", "barry1993_a", "--paths", "5000", "--bounces", "2", "--seed", "2",
          "--receiver", "{name: centre, position: [2.5, 2.5, 0], normal: [0, 0, 1], "
                        "area_m2: 1.0e-4, fov_deg: 85}",
          "--receiver", "{name: corner, position: [0.5, 1.0, 0], normal: [0, 0, 1], "
                        "area_m2: 1.0e-4, fov_deg: 85}",
          "--out", str(tmp_path / "o")])
    (fig,) = captured
    check_figure(fig, "barry1993_a")
    panels = [ax for ax in fig.axes if ax.get_visible()]
    assert [ax.get_title() for ax in panels] == ["led -> centre", "led -> corner"]
    for ax in panels:
        assert any(t.get_text().startswith("LOS at") for t in ax.get_legend().get_texts())


def test_a_cir_without_paths_keeps_its_band(tmp_path, captured):
    _run(["cir", "street_canyon", "--rx", "-50,20,1.5", "--band", "2GHz:3GHz", "--points",
          "64", "--max-reflections", "1", "--out", str(tmp_path / "o")])
    (fig,) = captured
    band_axis = fig.axes[0]
    assert band_axis.get_xlim() == pytest.approx((2.0, 3.0))
    assert any("no path" in t.get_text() for t in band_axis.texts)
    assert "street_canyon" in fig._suptitle.get_text()


def test_the_tunnel_pdp_has_a_floor_and_a_distance(tmp_path, captured):
    _run(["tunnel", "tunnel_straight_rect", "--tx", "5,0,1.5", "--rx-line",
          "20,0,1.5:200,0,1.5:3", "--rays", "20000", "--max-reflections", "10", "--cone", "30",
          "--out", str(tmp_path / "o")])
    (fig,) = captured
    check_figure(fig, "tunnel_straight_rect")
    pdp = fig.axes[1]
    assert pdp.get_title().startswith("power-delay profile at 195 m")
    top, floor = pdp.get_ylim()[1], pdp.get_ylim()[0]
    assert top - floor == pytest.approx(43.0)       # 40 dB below the strongest, 3 dB above


def test_several_transmitters_give_a_map_each_best_server_and_sinr(tmp_path, captured):
    out = tmp_path / "o"
    _run(["coverage", "street_canyon", "--tx=-60,0,8", "--tx", "small_cell", "--tx",
          "50,0,8", "--cell", "10", "--max-reflections", "1", "--out", str(out)])
    names = sorted(p.name for p in out.glob("*.png"))
    assert names == ["best_server.png", "coverage.png", "coverage_tx0.png", "coverage_tx1.png",
                     "coverage_tx2.png", "sinr.png"]
    titles = [ax.get_title() for fig in captured for ax in fig.axes[:1]]
    assert any("best server" in t for t in titles) and any("SINR" in t for t in titles)
    for fig in captured:
        check_figure(fig, "street_canyon")
        legend = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
        assert "no path" in legend and "inside buildings (not computed)" in legend


def test_info_json_stays_small():
    pytest.importorskip("sionna")
    result = _run(["info", "sionna:munich", "--json"])
    assert len(result.stdout) < 5_000
    summary = json.loads(result.stdout)
    assert summary["wedges"] > 10_000 and len(summary["wedge_n_histogram"]) <= 12
    assert sum(summary["wedge_n_histogram"].values()) == summary["wedges"]
