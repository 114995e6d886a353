"""Large scenes run their time loop on numerics.threads threads (the THREADS kernel): two halves
of the particles, each written by one thread, the pairs between them first. The numbers must
not depend on the thread count, must match the one-thread kernel to round-off, keep Newton's
third law, and resume bit for bit.

The threshold is lowered so that a 160-disk pile takes the threaded loop."""

from __future__ import annotations

import h5py
import numba
import numpy as np
import pytest
from granflow_dem import RunSettings, simulate
from granflow_dem import reorder as R
from granflow_dem.config import SceneConfig
from granflow_dem.simulation import Simulation

from granflow.errors import ConfigError

from .conftest import assert_same_to_round_off

PILE = {
    "domain": {"length": 40.0},
    "particles": {"count": 160, "polydispersity": 0.2},
    "contact": {"k_n": 2e4},
    "gravity": {"sin_theta": 0.1},
}
TWO = min(2, numba.config.NUMBA_NUM_THREADS)


def pile(threads: int = 1, **changes) -> SceneConfig:
    return SceneConfig.model_validate({**PILE, "numerics": {"threads": threads}, **changes})


@pytest.fixture
def threaded(monkeypatch):
    monkeypatch.setattr(R, "REORDER_MIN_FLOW", 1)


def test_small_scenes_keep_the_one_thread_loop():
    sim = Simulation(pile(threads=TWO), seed=8)
    assert not sim.flags.threads and sim.threads == 1


def test_thread_count_never_changes_a_number(threaded):
    one, two = Simulation(pile(1), seed=8), Simulation(pile(TWO), seed=8)
    assert one.flags.threads and two.threads == TWO and one.kernels is two.kernels
    for sim in (one, two):
        sim.advance(16000)  # landed: a pile with lasting contacts
    assert one.contact_count > 10
    for name in ("x", "v", "w", "tq", "pair_xi", "base_xi", "order"):
        np.testing.assert_array_equal(getattr(two.state, name), getattr(one.state, name))
    assert two.state.totals == one.state.totals


def test_threaded_loop_matches_the_one_thread_loop(threaded, monkeypatch):
    two = Simulation(pile(TWO), seed=8)
    monkeypatch.setattr(R, "REORDER_MIN_FLOW", 10**9)
    serial = Simulation(pile(1), seed=8)
    assert two.flags.threads and not serial.flags.threads
    # the same renumbering on both sides, so that only the loop differs
    serial.state.order = np.arange(serial.n_total)
    for sim in (two, serial):
        sim.advance(16000)
    assert_same_to_round_off(serial, two)


def test_threaded_forces_sum_to_zero(threaded):
    """Every pair force lands on both ends, including the pairs between the two halves: in
    every state where no disk touches the base (found here from the frame's geometry), the
    forces are the pair forces alone. (The pile's own effects, so that the suite compiles
    one threaded kernel: a scene without the base would be a compile of its own, ~45 s.)"""
    sim = Simulation(pile(TWO, particles={"count": 160, "velocity_std": 2.0}), seed=2)
    assert sim.flags.threads
    checked = 0
    for _ in range(40):
        sim.advance(37)
        f = sim.state.f[: sim.n_flow]
        if sim.contact_count and not _touches_the_base(sim.frame(), sim.config.domain.length):
            assert np.all(np.abs(f.sum(0)) <= 1e-12 * np.abs(f).sum())
            checked += 1
    assert checked >= 20


def _touches_the_base(frame, length: float) -> bool:
    """Whether any flowing disk overlaps a fixed (base) disk, periodic in x."""
    fixed = np.asarray(frame.fixed, bool)
    pos, radius = frame.position, 0.5 * np.asarray(frame.diameter)
    dx = pos[~fixed, 0][:, None] - pos[fixed, 0][None, :]
    dx -= length * np.round(dx / length)
    dy = pos[~fixed, 1][:, None] - pos[fixed, 1][None, :]
    reach = radius[~fixed][:, None] + radius[fixed][None, :]
    return bool((np.hypot(dx, dy) < reach).any())


@pytest.mark.filterwarnings("ignore::granflow.profiling.ProfileWarning")
def test_threaded_run_resumes_bit_for_bit(threaded, tmp_path):
    whole, part = tmp_path / "whole.h5", tmp_path / "part.h5"
    settings = {"frame_interval": 0.5, "seed": 8}
    simulate(pile(TWO), whole, run=RunSettings(t_end=4.0, **settings))
    simulate(pile(TWO), part, run=RunSettings(t_end=2.3, **settings))
    simulate(pile(TWO), part, run=RunSettings(t_end=4.0, **settings), resume=part)
    with h5py.File(whole, "r") as a, h5py.File(part, "r") as b:
        for key in ("particles/all/position/value", "observables/dissipated_energy/value"):
            np.testing.assert_array_equal(a[key][()], b[key][()])


def test_more_threads_than_numba_allows_is_a_config_error(threaded):
    too_many = numba.config.NUMBA_NUM_THREADS + 1
    with pytest.raises(ConfigError, match="NUMBA_NUM_THREADS") as err:
        Simulation(pile(too_many), seed=1)
    assert err.value.key == "engine.numerics.threads"
