"""Figures render to PNG and PDF; Fig. 1(b)'s data are derived as the forward model derives
the model's; the y-limits come from the data."""

from __future__ import annotations

import numpy as np
import pytest

from granflow.figures import Curve, comparison_figures, map_figure, spin_deviation_data, spin_figure
from granflow.profiling import velocity_gradient


def test_spin_deviation_data_use_the_profilers_differences_above_the_origin(paper, make_profiles):
    ps = make_profiles(paper, y=np.arange(-0.5, 30.0, 1.0), with_covariance=False)
    y, v, e, label = spin_deviation_data(ps)
    assert y[0] == 0.5  # the layer below the origin is not used
    u, w = ps.fields["u"].mean, ps.fields["omega"].mean
    i = 5  # inside the run: central differences
    j = int(np.flatnonzero(ps.y == y[i])[0])
    assert v[i] == pytest.approx(-0.5 * (u[j + 1] - u[j - 1]) / 2.0 - w[j])
    # the first layer: the profiler's one-sided second-order stencil over y >= 0 only
    assert v[0] == pytest.approx(-0.5 * (-3 * u[1] + 4 * u[2] - u[3]) / 2.0 - w[1])
    grad, gerr, _ = velocity_gradient(ps.fields["u"], 1.0)
    assert np.all(e > 0) and "y ≥ 0" in label


def test_comparison_figures_written(tmp_path, paper, make_profiles):
    ps = make_profiles(paper)
    grid = np.linspace(0, 10, 50)
    c = Curve("x", grid, {"u": grid, "omega": -np.exp(-grid), "spin_deviation": 0 * grid},
              measured={"u": ps.fields["u"].mean})  # fmt: skip
    n = Curve("n", grid, {"n": 0.3 * np.exp(-grid / 2.24)})
    paths = comparison_figures(ps, [c], [c], n, tmp_path / "figs")
    assert len(paths) == 8
    for p in paths:
        head = p.read_bytes()[:8]
        assert head.startswith(b"\x89PNG") if p.suffix == ".png" else head.startswith(b"%PDF")
    assert not list((tmp_path / "figs").glob("*.tmp"))


def test_y_limits_come_from_the_data_not_from_a_divergent_curve(paper, make_profiles):
    ps = make_profiles(paper)
    grid = np.linspace(0, 10, 50)
    wild = Curve("divergent", grid, {"omega": -5600.0 * np.exp(-grid)})
    fig = spin_figure(ps, [wild])
    lo, hi = fig.axes[0].get_ylim()
    w, e = ps.fields["omega"].mean, ps.fields["omega"].stderr
    assert lo > -5 and lo <= np.min(w - e) and hi >= np.max(w + e)


def test_map_figure_marks_the_points(tmp_path):
    a, b = np.logspace(-3, 0, 12), np.logspace(-3, 0, 10)
    A, B = np.meshgrid(a, b, indexing="ij")
    chi2 = 10 + ((np.log(A) - np.log(B) - np.log(0.83)) / 0.1) ** 2 + np.log(A / 0.1) ** 2
    m = {"alpha": a, "beta": b, "chi2": chi2, "chi2_min": 10.0, "scale": 1.0,
         "best": (0.1, 0.12), "paper": (0.1, 0.12), "kinetic": (0.09, 0.125)}  # fmt: skip
    fig = map_figure(m, title="test")
    labels = fig.axes[0].get_legend_handles_labels()[1]
    assert {"best fit", "paper (0.10, 0.12)", "kinetic estimate"} <= set(labels)


def test_a_divergent_series_is_not_drawn(make_profiles, truth_at):
    """At alpha >= 1 the eta-series diverges at the base: the figures get no series curves,
    and a note says why."""
    from granflow_model_micropolar import MicropolarConfig, MicropolarModel

    ps = make_profiles(truth_at(alpha=1.5, beta=0.06))
    model, cfg = MicropolarModel(), MicropolarConfig(starts=1, limits="never")
    r = model.fit(ps, cfg)
    curves, notes = model.illustrations(r, np.linspace(0, 10, 50), ps, cfg)
    assert curves == [] and any("diverges" in n for n in notes)
