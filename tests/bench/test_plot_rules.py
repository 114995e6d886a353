"""The rules of the bench plots: times within the machine's noise, curves that turn back,
settings clipped to what the run holds."""

from __future__ import annotations

from granflow.bench import KnobResult, Measurement
from granflow.bench.report import _setting_text, plot, times_within_noise, turns_back


def _rows(times, settings=(1.0, 2.0, 5.0)):
    return [Measurement(s, 10.0**-s, t) for s, t in zip(settings, times, strict=True)]


def test_equal_times_within_noise_and_turning_back():
    assert times_within_noise(_rows([1.0e-4, 1.2e-4, 1.1e-4]))  # ±20 % each: up to 1.5x apart
    assert not times_within_noise(_rows([1e-4, 3e-4, 9e-4]))
    assert turns_back(_rows([1e-4, 3e-4, 2.5e-4]))  # back by less than the noise
    assert not turns_back(_rows([1e-4, 1e-3, 5e-4]))  # back by 2x: real, drawn as it is
    assert not turns_back(_rows([1e-4, 3e-4, 9e-4]))


def test_a_clipped_setting_is_labelled_as_it_ran():
    assert _setting_text(Measurement(500.0, 0.1, 1.0, {"setting_used": 150.0})) == "500 → 150"
    assert _setting_text(Measurement(500.0, 0.1, 1.0, {})) == "500"


def test_plots_are_written_for_every_case(tmp_path):
    for name, times in (("flat", [1e-4, 1.1e-4, 1.05e-4]), ("back", [1e-4, 1e-3, 8e-4]),
                        ("curve", [1e-4, 1e-3, 1e-2])):  # fmt: skip
        result = KnobResult(
            knob=name, description="a knob: error against time", setting_label="K",
            error_label="error", time_label="s", default=2.0, rows=_rows(times),
            monotone="error",
        )  # fmt: skip
        paths = plot(tmp_path / name, result)
        assert all(p.stat().st_size > 1000 for p in paths)
