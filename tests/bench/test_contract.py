"""One contract every bench-knob plugin honours (as tests/readers/test_contract.py for readers).

The class runs over every installed set of knobs (plugin kind ``bench_knobs``); a set added
later is checked as soon as it is registered. All of it is cheap: the knobs are looked at, never
measured (tests/bench/test_bench_quick.py measures the quick ones; the whole ``--quick`` run is
a slow test).
"""

from __future__ import annotations

import inspect
import json
import math
import subprocess
import sys

import pytest

from granflow import bench
from granflow import plugin as registry

SETS = sorted(registry.available("bench_knobs"))
#: what a set's knobs may not import while they are listed (each a tenth of a second or more)
HEAVY = ("numba", "h5py", "scipy", "matplotlib", "dask", "lammps")


def test_the_built_in_sets_are_registered_like_any_plugin():
    infos = {i.name: i for i in registry.plugin_infos("bench_knobs")}
    assert {"dem", "granflow", "micropolar"} <= set(infos)
    for name in ("dem", "granflow", "micropolar"):
        assert infos[name].package == "granflow"
        assert infos[name].error is None, infos[name].error


def test_knob_names_are_unique_and_every_one_is_installed():
    names = [k.name for s in SETS for k in registry.get("bench_knobs", s)().knobs()]
    assert len(names) == len(set(names)), f"knob names used twice: {names}"
    # none was skipped by the bench (a skipped knob warns, and warnings fail the tests)
    assert list(bench.load_knobs()) == names


@pytest.mark.parametrize("name", SETS)
class TestBenchKnobsContract:
    @pytest.fixture
    def knobs(self, name):
        return list(registry.get("bench_knobs", name)().knobs())

    def test_is_a_bench_knobs_plugin_with_metadata(self, name):
        cls = registry.get("bench_knobs", name)
        assert issubclass(cls, registry.BenchKnobs)
        assert cls.name == name
        assert cls.description

    def test_has_knobs_with_names_a_command_line_can_give(self, knobs):
        assert knobs
        for knob in knobs:
            assert isinstance(knob, bench.Knob)
            assert knob.name.isidentifier(), knob.name  # `granflow bench NAME`, a plot's file

    def test_every_knob_says_what_it_measures(self, knobs):
        for knob in knobs:
            for label in ("description", "setting_label", "error_label", "time_label"):
                assert getattr(knob, label).strip(), f"{knob.name}: empty {label}"
            assert all(isinstance(n, str) and n for n in knob.notes), knob.name

    def test_the_default_is_on_both_grids(self, knobs):
        for knob in knobs:
            for grid in (knob.quick_settings, knob.full_settings):
                assert knob.default in grid, knob.name
                assert len(set(grid)) == len(grid), f"{knob.name}: a setting twice in {grid}"
                assert all(math.isfinite(s) for s in grid), knob.name
            # the full curve is the finer one: at least as many settings as the quick smoke run
            assert len(knob.full_settings) >= len(knob.quick_settings), knob.name

    def test_the_monotonicity_rule_is_well_formed(self, knobs):
        for knob in knobs:
            assert knob.monotone in ("error", "-error", None), knob.name
            assert math.isfinite(knob.slack) and knob.slack >= 1.0, knob.name

    def test_measure_takes_settings_and_the_quick_flag(self, knobs):
        for knob in knobs:
            assert callable(knob.measure), knob.name
            inspect.signature(knob.measure).bind(knob.quick_settings, True)

    def test_the_knobs_are_the_same_every_time(self, name, knobs):
        again = registry.get("bench_knobs", name)().knobs()
        assert [k.name for k in again] == [k.name for k in knobs]
        assert [k.default for k in again] == [k.default for k in knobs]

    def test_listing_the_knobs_imports_no_heavy_library(self, name):
        # `granflow bench --list` and `granflow plugins` build every set: a knob's measurement
        # imports what it measures when it runs, not when it is listed
        code = (
            "import json, sys\n"
            "from granflow import plugin\n"
            f"plugin.get('bench_knobs', {name!r})().knobs()\n"
            f"print(json.dumps([m for m in {list(HEAVY)!r} if m in sys.modules]))\n"
        )
        done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        assert json.loads(done.stdout.strip().splitlines()[-1]) == []
