"""The pieces the knobs are made of, checked against what they must give."""

from __future__ import annotations

import numpy as np
import pytest

from granflow.bench.knobs_timing import best_time, relative_rms


def test_best_time_measures_a_sleep():
    import time

    t = best_time(lambda: time.sleep(0.002), min_seconds=0.01, repeats=2)
    assert 0.0019 < t < 0.05


def test_relative_rms_ignores_non_finite_and_scales():
    assert relative_rms([1.0, 3.0, np.nan], [0.0, 0.0, 1.0], 2.0) == pytest.approx(
        np.sqrt(5.0) / 2.0
    )
    with pytest.raises(ValueError):
        relative_rms([np.nan], [0.0], 1.0)


def test_profile_extraction_matches_plain_numpy_binning():
    from granflow.bench.knobs_profile import measure_profile_frames

    (row,) = measure_profile_frames([500.0], quick=True)
    assert row.extra["n_error"] < 1e-14 and row.extra["u_error"] < 1e-12
    assert row.seconds > 0


def test_numpy_binning_counts_every_particle_once():
    from granflow.bench.knobs_profile import numpy_binning, synthetic_frames

    frames = synthetic_frames(300, 2)
    n, _ = numpy_binning(frames, 1.0, 0.5, 60)
    area_per_layer = 300.0 * 1.0  # box length 300, width 1
    assert n.sum() * area_per_layer * 2 == pytest.approx(2 * 300)  # heights all below 60.5


def test_series_reference_errors_fall_with_the_order():
    from granflow_model_micropolar.bench_measures import basis_error, paper_case

    case = paper_case()
    errors = [basis_error(case, solver="series", order=k) for k in (5, 8, 11)]
    assert errors[0] > errors[1] > errors[2]
    # the paper's K = 5 series is a few per cent off at the base
    assert 1e-3 < errors[0] < 0.1


def test_stable_solver_error_tracks_its_tolerance():
    from granflow_model_micropolar.bench_measures import basis_error, reference_cases

    for case in reference_cases():
        assert basis_error(case, solver="stable", rtol=1e-12) < 1e-10, case["label"]
        assert basis_error(case, solver="stable", rtol=1e-6) < 1e-4, case["label"]


def test_fit_of_exact_profiles_recovers_the_paper_point():
    from granflow_model_micropolar.bench_measures import fit_cost

    cost = fit_cost(solver="auto", starts=1)
    assert cost["fit_alpha_rel_error"] < 1e-6 and cost["fit_beta_rel_error"] < 1e-6
    assert cost["fit_s"] > 0


@pytest.mark.parametrize("n_c", [25.0, 50.0])
def test_head_on_restitution_is_the_configured_one(n_c):
    from granflow_dem.bench_measures import head_on_restitution

    e = [head_on_restitution(n_c, phase) for phase in (0.125, 0.625)]
    # second order in 1/n_c: 0.07% at 50 steps, 0.3% at 25 (docs/dem.md "Measured accuracy")
    assert np.all(np.abs(np.array(e) / 0.7 - 1) < 0.7 * (50 / n_c) ** 2 * 1e-3 * 1.5)


def test_oblique_rebound_error_of_the_nc_knob_falls_at_second_order():
    from granflow_dem.bench_measures import tangential_errors

    # flow-flow and flow-base, worst over 8 phases: 4.7e-4 and 2.6e-4 at n_c = 50 (the spring
    # counting slip from the instant of touching; a whole first step gave 7e-3 and 1.5e-2)
    at_50, at_100 = tangential_errors(50.0), tangential_errors(100.0)
    assert np.all(at_50 < 1e-3)
    assert np.all(np.log2(at_50 / at_100) > 1.8)


def test_band_errors_of_a_synthetic_profile():
    from granflow.bench.knobs_averaging import FIELDS, field_scales, statistical_error
    from granflow.data import Field, ProfileSet, SceneMeta

    y = np.arange(-0.5, 10.0, 1.0)
    fields = {"n": Field.known("n", np.exp(-y), 0.01 * np.ones_like(y), np.full(y.size, 50.0))}
    for name in FIELDS:
        fields[name] = Field.known(name, 2.0 + y, np.full(y.size, 0.1), np.full(y.size, 50.0))
    prof = ProfileSet(y=y, fields=fields, scene=SceneMeta(sin_theta=0.45))
    scales = field_scales(prof)
    # the band is 0 <= y < 4: layers 0.5 ... 3.5, largest |mean| 5.5
    assert scales == {name: 5.5 for name in FIELDS}
    assert statistical_error(prof, scales) == pytest.approx({n: 0.1 / 5.5 for n in FIELDS})
