"""`granflow bench --quick -o DIR` through click's CliRunner: the record's structure, the
monotone curves and the plots.

The whole quick run (all knobs, including one 250-tau DEM run) takes about a minute on the
2-core development machine, so the fast tier runs the knobs that need no DEM run and the full
``--quick`` is marked slow. Neither checks how fast this machine is.
"""

from __future__ import annotations

import json
import math

import pytest
from click.testing import CliRunner

from granflow import bench
from granflow.cli import main as cli

ALL_KNOBS = {
    "nc_restitution", "nc_profiles", "skin", "window", "layer_width", "series_order",
    "stable_rtol", "profile_frame", "contact_stress_interval",
}  # fmt: skip
FAST_KNOBS = ["series_order", "stable_rtol", "profile_frame"]
ROW_KEYS = {"setting", "error", "seconds", "extra", "relative_cost"}
KNOB_KEYS = {
    "knob", "description", "setting_label", "error_label", "time_label", "default", "rows",
    "monotone", "notes",
}  # fmt: skip


def run_quick(tmp_path, knobs=()):
    out = tmp_path / "bench"
    result = CliRunner().invoke(cli, ["bench", *knobs, "--quick", "-o", str(out)])
    assert result.exit_code == 0, result.output + repr(result.exception)
    return out, json.loads((out / "bench.json").read_text()), result.output


def check_record(out, record, names):
    assert record["meta"]["quick"] is True
    assert [k["knob"] for k in record["knobs"]] == list(names)
    for k in record["knobs"]:
        assert set(k) >= KNOB_KEYS
        knob = bench.load_knobs()[k["knob"]]
        assert k["default"] == knob.default
        assert [r["setting"] for r in k["rows"]] == list(knob.quick_settings)
        for r in k["rows"]:
            assert set(r) == ROW_KEYS
            assert math.isfinite(r["error"]) and r["error"] >= 0
            assert math.isfinite(r["seconds"]) and r["seconds"] > 0
        default = [r for r in k["rows"] if r["setting"] == k["default"]]
        assert len(default) == 1 and default[0]["relative_cost"] == pytest.approx(1.0)
        result = bench.KnobResult(
            **{**{f: k[f] for f in KNOB_KEYS - {"rows"}},
               "rows": [bench.Measurement(r["setting"], r["error"], r["seconds"], r["extra"])
                        for r in k["rows"]]}
        )  # fmt: skip
        assert bench.monotonicity_violations(result, knob.slack) == []
        for ext in ("png", "pdf"):
            assert (out / f"{k['knob']}.{ext}").stat().st_size > 1000


def test_every_knob_is_installed():
    assert set(bench.load_knobs()) == ALL_KNOBS


def test_the_dem_knobs_defaults_are_the_scenes_defaults():
    # the bench marks its defaults in every table and plot; they must be what a scene gets
    from granflow.bench.flow import DEFAULT_N_C, DEFAULT_SKIN
    from granflow.scene import NumericsConfig

    assert (DEFAULT_N_C, DEFAULT_SKIN) == (
        NumericsConfig().steps_per_contact,
        NumericsConfig().skin,
    )


def test_list_names_every_knob():
    result = CliRunner().invoke(cli, ["bench", "--list"])
    assert result.exit_code == 0
    for name in ALL_KNOBS:
        assert name in result.output


def test_unknown_knob_is_a_clear_error(tmp_path):
    result = CliRunner().invoke(cli, ["bench", "no_such_knob", "--quick"])
    assert result.exit_code != 0
    assert "no_such_knob" in result.output and "series_order" in result.output


def test_quick_micropolar_and_profile_knobs(tmp_path):
    out, record, output = run_quick(tmp_path, FAST_KNOBS)
    check_record(out, record, FAST_KNOBS)
    by_name = {k["knob"]: k for k in record["knobs"]}
    # converged series and the default tolerance reach the reference to ~1e-12 or better
    series = {r["setting"]: r["error"] for r in by_name["series_order"]["rows"]}
    assert series[bench.load_knobs()["series_order"].default] < 1e-12
    assert series[2.0] > 0.1  # two terms are far off at the paper's point
    rtol = {r["setting"]: r["error"] for r in by_name["stable_rtol"]["rows"]}
    assert rtol[1e-12] < 1e-10 and rtol[1e-4] > 1e-6
    # profile extraction agrees with plain numpy binning at round-off for every N
    assert all(r["error"] < 1e-12 for r in by_name["profile_frame"]["rows"])
    assert "cost vs default" in output


@pytest.mark.slow
def test_whole_quick_run(tmp_path):
    out, record, _output = run_quick(tmp_path)
    check_record(out, record, list(bench.load_knobs()))
    by_name = {k["knob"]: k for k in record["knobs"]}
    # the Verlet skin changes nothing but time: trajectories agree to round-off
    assert all(r["error"] < 1e-10 for r in by_name["skin"]["rows"])
