"""Figures render to PNG and PDF; Fig. 1(b)'s data are derived correctly when absent."""

from __future__ import annotations

import numpy as np
import pytest

from granflow.figures import Curve, comparison_figures, spin_deviation_data


def test_spin_deviation_from_differences(paper, make_profiles):
    ps = make_profiles(paper, y=np.arange(0.5, 30.0, 1.0))
    y, v, e, label = spin_deviation_data(ps)
    u, w = ps.fields["u"].mean, ps.fields["omega"].mean
    i = 5
    assert y[i - 1] == ps.y[i]
    assert v[i - 1] == pytest.approx(-0.5 * (u[i + 1] - u[i - 1]) / 2.0 - w[i])
    assert np.all(e > 0) and "differences" in label


def test_comparison_figures_written(tmp_path, paper, make_profiles):
    ps = make_profiles(paper)
    grid = np.linspace(0, 10, 50)
    c = Curve("x", grid, {"u": grid, "omega": -np.exp(-grid), "spin_deviation": 0 * grid})
    n = Curve("n", grid, {"n": 0.3 * np.exp(-grid / 2.24)})
    paths = comparison_figures(ps, [c], [c], n, tmp_path / "figs")
    assert len(paths) == 8
    for p in paths:
        head = p.read_bytes()[:8]
        assert head.startswith(b"\x89PNG") if p.suffix == ".png" else head.startswith(b"%PDF")
    assert not list((tmp_path / "figs").glob("*.tmp"))
