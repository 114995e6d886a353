"""Synthetic profiles made from known model parameters (in memory, no files), by
``truth.py``: solve_bvp for the micropolar solution, quad for the layer means, DEM-like noise."""

from __future__ import annotations

import pytest

from .truth import Truth, at, synthetic_profiles


@pytest.fixture
def paper() -> Truth:
    return Truth()


@pytest.fixture
def make_profiles():
    return synthetic_profiles


@pytest.fixture
def truth_at():
    return at
