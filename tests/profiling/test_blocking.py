"""Autocorrelation times and block-averaged ratio errors against known processes."""

from __future__ import annotations

import numpy as np
import pytest

from granflow.blocking import (
    block_length_for,
    integrated_autocorrelation_time,
    kish_effective_size,
    ratio_estimate,
)


def ar1(rho, n, k, seed):
    rng = np.random.default_rng(seed)
    x = np.empty((n, k))
    x[0] = rng.normal(size=k)
    innov = np.sqrt(1 - rho**2)
    for t in range(1, n):
        x[t] = rho * x[t - 1] + innov * rng.normal(size=k)
    return x


@pytest.mark.parametrize("rho", [0.0, 0.5, 0.8, 0.9])
def test_tau_int_of_ar1(rho):
    tau = integrated_autocorrelation_time(ar1(rho, 4000, 20, seed=int(rho * 10)))
    want = (1 + rho) / (2 * (1 - rho))
    assert np.median(tau) == pytest.approx(want, rel=0.15)


def test_tau_int_degenerate_inputs():
    assert integrated_autocorrelation_time(np.ones((50, 2))).tolist() == [0.5, 0.5]
    assert integrated_autocorrelation_time(np.zeros((1, 3))).tolist() == [0.5] * 3
    alternating = np.tile([1.0, -1.0], 50)[:, None]
    assert integrated_autocorrelation_time(alternating)[0] == 0.5  # clipped, conservative


def test_block_length_rule():
    assert block_length_for(0.5, 5.0) == 1
    assert block_length_for(4.5, 5.0) == 41
    assert block_length_for(0.4, 5.0) == 1


def test_kish_size():
    assert kish_effective_size(np.ones((10, 1)))[0] == pytest.approx(10)
    assert kish_effective_size(np.r_[np.zeros(9), 3.0][:, None])[0] == pytest.approx(1)
    assert kish_effective_size(np.zeros((4, 1)))[0] == 0


def test_ratio_error_covers_truth_for_correlated_series():
    """X = D·(1 + AR(1) noise): R estimates 1; over many columns the error bars cover 1."""
    rho = 0.7
    n, k = 2000, 200
    noise = ar1(rho, n, k, seed=3)
    rng = np.random.default_rng(4)
    den = rng.uniform(0.5, 1.5, (n, k))
    num = den * (1.0 + 0.3 * noise)
    stats = ratio_estimate(num, den, 5.0)
    z = (stats.mean - 1.0) / stats.stderr
    assert 0.6 < np.mean(np.abs(z) < 1) < 0.76
    assert np.all(stats.block_length > 10)
    # the effective number of samples is about n / (2 τ_int)
    want = n / ((1 + rho) / (1 - rho))
    assert np.median(stats.count) == pytest.approx(want, rel=0.25)


def test_ratio_of_an_empty_column_and_of_a_single_block():
    num = np.zeros((10, 3))
    den = np.zeros((10, 3))
    num[:, 1], den[:, 1] = 2.0, 1.0
    num[4, 2], den[4, 2] = 5.0, 2.0  # data in one bin only: no error estimate, not zero
    stats = ratio_estimate(num, den, 5.0)
    assert np.isnan(stats.mean[0]) and stats.count[0] == 0
    assert stats.mean[1] == 2.0 and stats.stderr[1] == 0.0
    assert stats.mean[2] == 2.5 and np.isnan(stats.stderr[2])
