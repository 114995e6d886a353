"""The bench framework: monotonicity checks, records and plots (with a synthetic knob)."""

import json

from granflow.bench import KnobResult, Measurement, monotonicity_violations
from granflow.bench.report import plot, table, write_record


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
