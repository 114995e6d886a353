"""The verdict on the measured α/β against the fitted one (granflow/reproduce/analysis.py).

A fit that determines α/β is compared by the difference in combined standard errors; one that
does not (the dilute MN01 flow: β at its bound) by its profile-likelihood 95 % range: how many
of the measurement's standard errors the measured ratio lies outside it. The numbers below are
worked by hand.
"""

from __future__ import annotations

import math

import pytest

from granflow.comparison import finite
from granflow.reproduce.analysis import AGREE_SIGMA, ratio_verdict
from granflow.reproduce.report import constitutive_blocks


def test_a_determined_ratio_is_compared_in_combined_standard_errors():
    v = ratio_verdict((0.9, 0.3), (1.3, 0.4))
    assert v["difference_sigma"] == pytest.approx(-0.4 / 0.5)
    assert v["agree"] is True
    v = ratio_verdict((0.9, 0.1), (1.5, 0.1))
    assert v["difference_sigma"] == pytest.approx(-0.6 / math.hypot(0.1, 0.1))
    assert v["agree"] is False
    assert "fitted_limits_95" not in v


@pytest.mark.parametrize(
    ("measured", "limits", "side", "gap"),
    [
        ((0.934, 0.13), (1.22, 1.74), "below", (1.22 - 0.934) / 0.13),  # this run's numbers
        ((1.5, 0.13), (1.22, 1.74), "inside", 0.0),
        ((2.0, 0.2), (1.22, 1.74), "above", (2.0 - 1.74) / 0.2),
        ((0.9, 0.1), (-math.inf, 0.8), "above", 1.0),  # a one-sided upper limit
        ((0.5, 0.1), (0.8, math.inf), "below", 3.0),  # a one-sided lower limit
    ],
)
def test_an_undetermined_ratio_is_judged_by_its_profile_range(measured, limits, side, gap):
    v = ratio_verdict(measured, (1.46, math.inf), limits)
    assert v["side"] == side
    assert v["outside_sigma"] == pytest.approx(gap)
    assert v["agree"] is (gap < AGREE_SIGMA)


def test_without_an_error_or_a_range_there_is_no_verdict():
    assert ratio_verdict((0.9, 0.1), (1.46, math.nan))["agree"] is None
    assert ratio_verdict((math.nan, math.nan), (1.46, math.inf), (1.2, 1.7))["agree"] is None


def test_the_report_states_the_range_and_where_the_measurement_lies():
    record = finite(
        {
            "available": True,
            "verdict": ratio_verdict((0.934, 0.13), (1.46, math.inf), (1.22, 1.74)),
        }
    )
    text = " ".join(str(b.content) for b in constitutive_blocks(record) if b.kind == "p")
    assert "does **not** agree with the fit, which does not determine α/β" in text
    assert "profile-likelihood 95 % range is > 1.22 and < 1.74" in text
    assert "2.2 of its standard errors below it" in text
