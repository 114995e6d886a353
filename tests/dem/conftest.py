"""Shared helpers for the DEM tests: small scenes with explicit particles.

Compiled kernels are cached per effect set (granflow_dem.specialise), so only the first run of
the suite pays the JIT compile."""

from __future__ import annotations

import numpy as np
import pytest
from granflow_dem.config import SceneConfig
from granflow_dem.scene import Particles


def scene(effects, **sections) -> SceneConfig:
    """A scene config with the given effects; ``sections`` are nested dicts (contact=...)."""
    data = {"effects": list(effects), "domain": {"length": 100.0}}
    for key, value in sections.items():
        data[key] = {**data.get(key, {}), **value}
    return SceneConfig.model_validate(data)


def particles(x, v=None, omega=None, diameter=None, n_flow=None) -> Particles:
    x = np.asarray(x, float).reshape(-1, 2)
    n = x.shape[0]
    v = np.zeros((n, 2)) if v is None else np.asarray(v, float).reshape(-1, 2)
    omega = np.zeros(n) if omega is None else np.asarray(omega, float)
    diameter = np.ones(n) if diameter is None else np.asarray(diameter, float)
    return Particles(x, v, omega, diameter, n if n_flow is None else n_flow, np.arange(n))


def assert_same_to_round_off(reference, other) -> None:
    """Two simulations of one scene whose loops sum forces in different orders: positions,
    velocities, spins, contact count and observables agree to round-off."""
    a, b = reference.frame(), other.frame()
    np.testing.assert_allclose(b.position, a.position, rtol=0, atol=1e-9)
    np.testing.assert_allclose(b.velocity, a.velocity, rtol=0, atol=1e-7)
    np.testing.assert_allclose(b.omega, a.omega, rtol=0, atol=1e-6)
    assert other.contact_count == reference.contact_count > 10
    for key, value in reference.observables().items():
        assert other.observables()[key] == pytest.approx(value, rel=1e-7, abs=1e-9)
