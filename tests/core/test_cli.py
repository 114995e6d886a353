"""The CLI group through click's CliRunner."""

import json

import pytest
from click.testing import CliRunner

from granflow import __version__
from granflow.cli import main

COMMANDS = ["simulate", "profile", "fit", "compare-models", "reproduce", "bench", "plugins"]


@pytest.fixture
def runner():
    return CliRunner()


def test_version(runner):
    result = runner.invoke(main, ["--version"])
    assert result.exit_code == 0
    assert __version__ in result.output


@pytest.mark.parametrize("name", COMMANDS)
def test_every_command_has_help(runner, name):
    result = runner.invoke(main, [name, "--help"])
    assert result.exit_code == 0, result.output
    assert "Usage: main" in result.output or "Usage:" in result.output


def test_plugins_lists_builtins_as_json(runner):
    result = runner.invoke(main, ["plugins", "--json"])
    assert result.exit_code == 0, result.output
    listed = {(p["kind"], p["name"]): p for p in json.loads(result.output)}
    for key in [("engine", "dem"), ("reader", "lammps-dump"), ("model", "micropolar")]:
        assert key in listed
        assert listed[key]["package"] == "granflow"
        assert listed[key]["error"] is None, listed[key]["error"]


def test_plugins_table(runner):
    result = runner.invoke(main, ["plugins", "--kind", "model"])
    assert result.exit_code == 0
    assert "navier-stokes" in result.output and "dem" not in result.output


def test_unknown_command_fails(runner):
    result = runner.invoke(main, ["simulat"])
    assert result.exit_code == 2
    assert "No such command" in result.output
