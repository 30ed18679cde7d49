"""One CLI vocabulary (README, "CLI vocabulary"): the same option names, defaults, help
and errors in every command, help that keeps its units, and one-line errors."""

from __future__ import annotations

import math
import re

import click
import pytest
import typer
from typer.testing import CliRunner

from raypath.cli import options as opt
from raypath.cli.app import app
from raypath.cli.common import check_number, parse_frequency
from raypath.simulator.errors import RaypathError

runner = CliRunner()
GROUP = typer.main.get_command(app)
COMMANDS = sorted(GROUP.commands)

SIMULATING = ("paths", "cir", "coverage", "radar")
"""Commands that take the shared orders and models."""

UNITS = {
    "paths": ["[m]", "[Hz]", "[s]"],
    "cir": ["[m]", "[Hz]", "[s]"],
    "coverage": ["[m]", "[Hz]", "[dBm]", "[s]"],
    "radar": ["[m]", "[Hz]", "[s]"],
    "tunnel": ["[m]", "[Hz]", "[deg]", "[dB]", "[s]"],
    "ir": ["[m]", "[W]", "[s]", "[deg]", "[m^2]"],
    "wall": ["[m]", "[Hz]", "[deg]"],
}
"""Units each command's help must show (Rich markup once ate ``[m]``)."""


def _help(command: str) -> str:
    result = runner.invoke(app, [command, "--help"], terminal_width=200)
    assert result.exit_code == 0, result.output
    return result.output


@pytest.mark.parametrize("command", sorted(UNITS))
def test_help_shows_the_units(command):
    text = _help(command)
    for unit in UNITS[command]:
        assert unit in text, (command, unit)


@pytest.mark.parametrize("command", COMMANDS)
def test_every_option_has_a_description(command):
    for param in GROUP.commands[command].params:
        if isinstance(param, click.Option) and param.name != "help":
            assert param.help and len(param.help) > 10, (command, param.opts)


@pytest.mark.parametrize("name", sorted(opt.DEFAULTS))
def test_orders_and_models_are_the_same_in_every_simulating_command(name):
    """Same option strings, help and default in paths, cir, coverage; radar takes the
    scene's radar block first, so its default is None and resolves to the same value."""
    seen = {}
    for command in SIMULATING:
        params = {p.name: p for p in GROUP.commands[command].params}
        assert name in params, (command, name)
        p = params[name]
        seen[command] = (tuple(p.opts), tuple(p.secondary_opts), p.help)
        expected = opt.DEFAULTS[name]
        if command == "radar" and name != "lit_region":
            assert p.default is None, name
        else:
            assert p.default == expected, (command, name, p.default)
    assert len(set(seen.values())) == 1, seen


@pytest.mark.parametrize("command", [c for c in COMMANDS if c != "serve"])
def test_out_json_and_budget_are_one_vocabulary(command):
    params = {p.name: p for p in GROUP.commands[command].params}
    assert "as_json" in params and params["as_json"].opts == ["--json"]
    if command != "info":
        assert params["out"].opts == ["--out"] and params["out"].metavar == "DIR"
    if command not in ("info", "visibility", "wall"):
        assert params["budget"].opts == ["--budget"]
        assert params["budget"].help == GROUP.commands["paths"].params[
            [q.name for q in GROUP.commands["paths"].params].index("budget")].help


@pytest.mark.parametrize("command", ["paths", "cir", "coverage", "tunnel"])
def test_device_options_share_names_and_metavars(command):
    params = {p.name: p for p in GROUP.commands[command].params}
    assert params["tx"].metavar == "X,Y,Z|NAME"
    if command != "coverage":
        assert params["rx"].metavar == "X,Y,Z|NAME" and params["rx"].multiple
        assert params["rx_line"].metavar == "X0,Y0,Z0:X1,Y1,Z1:N"
    # several transmitters make sense only for a map
    assert params["tx"].multiple == (command == "coverage")


SHARED_ERRORS = [
    (["--frequency", "fast"], "--frequency 'fast'"),
    (["--frequency", "3.5 GHzz"], "SI suffix"),
    (["--frequency", "-1GHz"], "positive"),
    (["--max-reflections", "500"], "--max-reflections"),
    (["--pruning", "fast"], "auto, none, beam, graph"),
    (["--surface-model", "brick"], "sionna_slab, multilayer"),
    (["--diffraction-model", "maliuzhinets"], "luebbers, holm, pec, sionna"),
    (["--budget", "-1"], "--budget -1.0: must be a finite number > 0 [s]"),
    (["--tx", "1,2"], "X,Y,Z [m]"),
    (["--max-depth", "2", "--max-depth", "3"], "--max-depth given 2 times"),
    (["--pruning", "beam", "--pruning", "graph"], "--pruning given 2 times"),
]
"""(arguments, expected text of the one error line), for every simulating command."""

BASE = {"paths": ["paths", "office"], "cir": ["cir", "office"],
        "coverage": ["coverage", "office"], "radar": ["radar", "radar_wall"]}


def _one_error_line(result, tmp_out) -> str:
    assert result.exit_code == 2, result.output
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), result.output
    assert "Traceback" not in result.output
    assert not re.search(r"\b[A-Z][a-z]+(Error|Exception)\b", lines[0]), lines[0]
    assert not tmp_out.exists()
    return lines[0]


@pytest.mark.parametrize("command", SIMULATING)
@pytest.mark.parametrize("args,message", SHARED_ERRORS)
def test_the_same_errors_in_every_simulating_command(command, args, message, tmp_path):
    if command == "radar" and args[0] == "--tx":
        args, message = ["--track", "1,2:3,4,5"], "X,Y,Z [m]"
    if command == "radar" and args[0] == "--frequency":
        args, message = ["--band", args[1] + ":6e9"], "--band"
    if command == "cir" and args[0] == "--frequency":
        args, message = ["--band", args[1] + ":6e9"], "--band"
    out = tmp_path / "o"
    line = _one_error_line(runner.invoke(app, BASE[command] + args + ["--out", str(out)]), out)
    assert message in line, line


COMMAND_ERRORS = [
    (["coverage", "office", "--cell", "0"], "--cell 0.0: must be a finite number in (0"),
    (["coverage", "office", "--height", "nan"], "--height nan: must be a finite number"),
    (["coverage", "office", "--tx-power-dbm", "inf"], "[dBm]"),
    (["coverage", "office", "--bounds", "1,2,3"], "XMIN,YMIN,XMAX,YMAX [m]"),
    (["coverage", "office", "--cell-average", "mean"], "points, adaptive, area"),
    (["paths", "office", "--rx-grid", "0,0,1,1:0,3:1.5"], "--rx-grid '0,0,1,1:0,3:1.5'"),
    (["paths", "office", "--rx", "nowhere"], "nowhere"),
    (["paths", "office", "--tx", "ap9"], "ap9"),
    (["ir", "barry1993_a", "--bin-width", "0"], "--bin-width 0.0"),
    (["ir", "barry1993_a", "--default-reflectance", "2"], "[0, 1]"),
    (["ir", "barry1993_a", "--paths", "0"], "--paths"),
    (["ir", "barry1993_a", "--method", "forward"], "emitter or receiver"),
    (["radar", "radar_wall", "--step", "0"], "--step 0.0"),
    (["radar", "radar_wall", "--baseline", "-1"], "--baseline -1.0"),
    (["tunnel", "tunnel_straight_rect", "--cone", "200"], "(0, 180] [deg]"),
    (["tunnel", "tunnel_straight_rect", "--min-power-db", "10"], "<= 0 [dB]"),
    (["tunnel", "tunnel_straight_rect", "--antenna", "tr38901"], "iso:V or iso:H"),
    (["tunnel", "tunnel_straight_rect", "--tx", "1,1,1", "--tx", "2,2,2"], "given 2 times"),
    (["wall", "--layer", "itu_brick:0.1", "--frequency", "1e9", "--angle", "91"], "[0, 90]"),
    (["cir", "office", "--band", "6e9:1e9"], "FMIN < FMAX"),
    (["paths", "no_such_scene"], "no_such_scene"),
]


@pytest.mark.parametrize("args,message", COMMAND_ERRORS)
def test_command_errors_name_the_option_its_unit_and_range(args, message, tmp_path):
    out = tmp_path / "o"
    line = _one_error_line(runner.invoke(app, args + ["--out", str(out)]), out)
    assert message in line, line


@pytest.mark.parametrize("text,hz", [
    ("3.5e9", 3.5e9), ("3.5GHz", 3.5e9), ("3.5 GHz", 3.5e9), ("3.5ghz", 3.5e9),
    ("900MHz", 9e8), ("900M", 9e8), ("2.4g", 2.4e9), ("60 kHz", 6e4), ("1THz", 1e12),
    ("1e3", 1e3), (".5GHz", 5e8), (28e9, 28e9),
])
def test_frequencies_accept_si_suffixes(text, hz):
    assert parse_frequency(text) == pytest.approx(hz, rel=1e-15)


@pytest.mark.parametrize("text", ["fast", "3.5 GHzz", "3.5 dBm", "-1GHz", "0", "inf", "nan",
                                  "GHz", "3,5GHz", ""])
def test_bad_frequencies_say_what_is_accepted(text):
    with pytest.raises(RaypathError, match="--frequency.*(SI suffix|positive)"):
        parse_frequency(text)


def test_number_checks_give_unit_and_range():
    assert check_number(None, "--x", "m") is None
    assert check_number(0.0, "--x", "m", 0.0, 1.0) == 0.0
    with pytest.raises(RaypathError, match=r"--x 0.0: must be a finite number in \(0, 1\] \[m\]"):
        check_number(0.0, "--x", "m", 0.0, 1.0, low_open=True)
    with pytest.raises(RaypathError, match=r"must be a finite number \[dB\]"):
        check_number(math.nan, "--y", "dB")


def test_the_api_offers_the_cli_s_diffraction_models():
    import typing

    from raypath.api import jobs

    for model in (jobs.CoverageRequest, jobs.PathsRequest):
        choices = typing.get_args(model.model_fields["diffraction_model"].annotation)
        assert choices == opt.DIFFRACTION_CHOICES, model


def test_a_dc_gain_is_dimensionless(tmp_path):
    result = runner.invoke(app, ["ir", "barry1993_a", "--paths", "3000", "--bounces", "1",
                                 "--seed", "1", "--no-png", "--out", str(tmp_path / "o")])
    assert result.exit_code == 0, result.output
    line = [x for x in result.output.splitlines() if "DC gain" in x][0]
    assert re.search(r"DC gain \S+ \+- \S+ \(received \S+ W\)", line), line
