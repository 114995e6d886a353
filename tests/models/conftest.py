"""Synthetic profiles made from known model parameters (in memory, no files), by
``truth.py``: solve_bvp for the micropolar solution, quad for the layer means, DEM-like noise."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))

from truth import Truth, at, synthetic_profiles  # noqa: E402


@pytest.fixture
def paper() -> Truth:
    return Truth()


@pytest.fixture
def make_profiles():
    return synthetic_profiles


@pytest.fixture
def truth_at():
    return at
