"""Shared fixtures of the lammps engine tests."""

from __future__ import annotations

from importlib.metadata import EntryPoint

import pytest

from granflow import plugin as registry


@pytest.fixture
def lammps_registered(monkeypatch):
    """The installed entry points plus ``lammps`` (until pyproject.toml registers it)."""
    real = registry._entry_points

    def with_lammps(group: str):
        eps = tuple(real(group))
        if group == "granflow.engines" and not any(ep.name == "lammps" for ep in eps):
            eps += (EntryPoint("lammps", "granflow_engine_lammps:LammpsEngine", group),)
        return eps

    monkeypatch.setattr(registry, "_entry_points", with_lammps)
    registry.clear_cache()
    yield
    registry.clear_cache()
