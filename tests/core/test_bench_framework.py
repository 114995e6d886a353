"""The bench framework: monotonicity checks, records and plots (with a synthetic knob), and the
discovery of the installed knobs (with fake entry points: no installs needed)."""

import json
import sys
import types
import warnings
from importlib.metadata import EntryPoint

import pytest

from granflow import plugin as registry
from granflow.bench import (
    Knob,
    KnobResult,
    Measurement,
    clear_cache,
    load_knobs,
    monotonicity_violations,
)
from granflow.bench import run as bench_run
from granflow.bench.report import plot, table, write_record
from granflow.errors import ConfigError
from granflow.plugin import BenchKnobs


def make(errors, monotone="error"):
    rows = [Measurement(s, e, 0.01 * s) for s, e in zip([1, 2, 4, 8], errors, strict=True)]
    return KnobResult("k", "a knob", "n", "error", "seconds", 2, rows, monotone)


def test_monotone_curve_passes():
    assert monotonicity_violations(make([1e-1, 1e-2, 1e-3, 1e-4])) == []


def test_rising_error_is_reported():
    problems = monotonicity_violations(make([1e-1, 1e-2, 1e-1, 1e-4]))
    assert len(problems) == 1 and "rose from 0.01 at n = 2 to 0.1 at 4" in problems[0]


def test_slack_tolerates_noise_and_time_only_knobs_skip():
    assert monotonicity_violations(make([1e-3, 1.1e-3, 1e-4, 1e-5]), slack=1.5) == []
    assert monotonicity_violations(make([1, 5, 2, 9], monotone=None)) == []


def test_relative_cost_and_record(tmp_path):
    result = make([1e-1, 1e-2, 1e-3, 1e-4])
    assert result.relative_cost(result.rows[3]) == 4.0
    write_record(tmp_path / "bench.json", [result], {"quick": True})
    record = json.loads((tmp_path / "bench.json").read_text())
    assert record["knobs"][0]["rows"][0]["relative_cost"] == 0.5
    files = plot(tmp_path / "k", result)
    assert [f.suffix for f in files] == [".png", ".pdf"]
    assert all(f.stat().st_size > 1000 for f in files)
    assert table(result).row_count == 4


# ---------------------------------------------------------------------- discovery
def _knob(name, default=1.0, settings=(1.0, 2.0)):
    return Knob(name, "a knob", "n", "error", "seconds", default, settings, settings,
                measure=lambda settings, quick: [])  # fmt: skip


class GoodKnobs(BenchKnobs):
    name = "good"
    description = "two fine knobs"

    def knobs(self):
        return (_knob("first"), _knob("second"))


class FaultyKnobs(BenchKnobs):
    name = "faulty"

    def knobs(self):
        return (
            _knob("unmeasured_default", default=3.0),
            "not a knob",
            _knob("first", default=2.0),  # the name of one of 'good'
            _knob("third"),
        )


class BrokenKnobs(BenchKnobs):
    def knobs(self):
        raise RuntimeError("cannot build")


@pytest.fixture
def fake_knob_sets(monkeypatch):
    module = types.ModuleType("granflow_fake_knobs")
    module.GoodKnobs, module.FaultyKnobs, module.BrokenKnobs = GoodKnobs, FaultyKnobs, BrokenKnobs
    monkeypatch.setitem(sys.modules, "granflow_fake_knobs", module)
    group = "granflow.bench_knobs"
    eps = {
        group: tuple(
            EntryPoint(name, f"granflow_fake_knobs:{attr}", group)
            for name, attr in (
                ("good", "GoodKnobs"),
                ("zfaulty", "FaultyKnobs"),
                ("broken", "BrokenKnobs"),
            )
        )  # fmt: skip
    }
    monkeypatch.setattr(registry, "_entry_points", lambda group: eps.get(group, ()))
    registry.clear_cache()
    clear_cache()
    yield
    registry.clear_cache()
    clear_cache()


def test_knobs_come_from_every_set_in_name_order_and_faults_are_skipped(fake_knob_sets):
    with pytest.warns(RuntimeWarning) as record:
        knobs = load_knobs()
    # sets by name (broken, good, zfaulty), each set's knobs in its order
    assert list(knobs) == ["first", "second", "third"]
    assert knobs["first"].default == 1.0  # the first set's, by name
    messages = [str(w.message) for w in record]
    assert any("'broken'" in m and "RuntimeError: cannot build" in m for m in messages)
    assert any("'unmeasured_default'" in m and "among the measured settings" in m for m in messages)
    assert any("str is not a granflow.bench.Knob" in m for m in messages)
    assert any("'first' of 'zfaulty'" in m and "taken by a knob of 'good'" in m for m in messages)


def test_discovery_is_cached(fake_knob_sets):
    with pytest.warns(RuntimeWarning):
        load_knobs()
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a second look discovers nothing again
        assert list(load_knobs()) == ["first", "second", "third"]


def test_an_unknown_knob_lists_the_knobs_and_the_sets(fake_knob_sets):
    with pytest.warns(RuntimeWarning), pytest.raises(ConfigError) as err:
        bench_run(["fifth"])
    message = str(err.value)
    assert "unknown knob(s) fifth; knobs: first, second, third" in message
    assert "bench_knobs plugins: broken, good, zfaulty" in message
