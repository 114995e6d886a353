"""The one-thread loop reads a list pair, or a particle listed near a boundary, only once the
displacement clock says its gap may have closed (kernel/pairs.py ``gap_bound``,
kernel/boundaries.py ``_boundary_gap``): each step adds its bound on how far any particle
moved, sqrt(2) max_k |v_k| dt, and a gap found at a screen is due again when the clock has
added half of it (a pair: both disks move) or all of it (a fixed boundary).

Every call of the loop starts with every reading due, so a run cut into one-step calls screens
every pair and every listed particle at every step: a run in one call must end on the same
bits. The cases close their gaps as fast as the clock allows: disks moving along a diagonal
(|v| = sqrt(2) max_k |v_k|, the bound exactly), a pair head-on (closing at twice the clock's
rate), a disk onto a base disk, a disk between the wall and the lid; and they collide (a
reading that came late would let a contact start unscreened, later than the one-step run
starts it).
"""

from __future__ import annotations

import numpy as np
import pytest
from granflow_dem.simulation import Simulation

from .conftest import particles, scene

# the kernels the oblique-collision tests compile: no variant of their own
WITH_BASE = ["normal_contact", "tangential_friction", "rotation", "bumpy_base", "periodic_x"]
WITH_PLANES = [
    "normal_contact",
    "tangential_friction",
    "rotation",
    "flat_wall",
    "lid",
    "periodic_x",
]
CONVENTIONS = {  # (the onset band is in the readings' due with per_pair's quadrature)
    "per_pair": {"damping_convention": "per_pair"},
    "lammps": {"damping_convention": "lammps", "onset_quadrature": False},
}
STATE = ("x", "v", "w", "f", "tq", "pair_xi", "base_j", "base_xi", "wall_xi", "lid_xi")


def _runs(effects, convention, x, v, t_end, **sections):
    """The same scene run to ``t_end`` in one call and in one-step calls."""
    cfg = scene(effects, contact=CONVENTIONS[convention], **sections)
    whole = Simulation(cfg, particles=particles(x, v))
    steps = round(t_end / whole.dt)
    whole.advance(steps)
    stepped = Simulation(cfg, particles=particles(x, v))
    for _ in range(steps):
        stepped.advance(1)
    return whole, stepped


def _assert_same_bits(whole, stepped):
    for name in STATE:
        a, b = getattr(whole.state, name), getattr(stepped.state, name)
        if a is not None:
            np.testing.assert_array_equal(a, b, err_msg=name)
    assert whole.state.totals == stepped.state.totals


# a skin of 0.1: listed from the start; gaps at many phases of a step, so that some pair enters
# the dashpot's onset band (per_pair) at a step its reading would not be due without the band
GAPS = [0.0021 + 0.0087 * k for k in range(12)]


@pytest.mark.parametrize("convention", CONVENTIONS)
@pytest.mark.parametrize("gap", GAPS)
def test_a_pair_closing_along_a_diagonal_is_read_in_time(convention, gap):
    # both disks at speed sqrt(2) along the diagonal, towards each other: the pair closes at
    # twice the clock's rate; they touch at t = gap / (2 sqrt 2), within 0.035
    d = (1.0 + gap) / np.sqrt(2.0)
    x = [[30.0, 8.0], [30.0 + d, 8.0 + d]]
    v = [[1.0, 1.0], [-1.0, -1.0]]
    whole, stepped = _runs(WITH_PLANES, convention, x, v, 0.06)
    _assert_same_bits(whole, stepped)
    after = whole.velocities()
    approach = 2.0 * np.sqrt(2.0)
    parting = np.dot(after[1] - after[0], [1.0, 1.0]) / np.sqrt(2.0)  # they bounced apart
    assert 0.6 * approach < parting < 0.8 * approach  # e_n 0.7


@pytest.mark.parametrize("convention", CONVENTIONS)
def test_pairs_that_touch_and_part_again_and_again_are_read_in_time(convention):
    # a row of disks along a diagonal, every other one moving each way: pairs meet, part,
    # and meet their other neighbours, their readings renewed at every screen
    k = np.arange(8)
    along = np.array([1.0, 1.0]) / np.sqrt(2.0)
    x = [30.0, 5.0] + np.outer(1.04 * k, along)
    v = np.outer(np.where(k % 2 == 0, 1.0, -1.0), [1.0, 1.0])
    whole, stepped = _runs(WITH_PLANES, convention, x, v, 0.3)
    _assert_same_bits(whole, stepped)
    assert whole.state.totals.dissipated > 0.0 and whole.state.totals.rebuilds >= 3


@pytest.mark.parametrize("convention", CONVENTIONS)
@pytest.mark.parametrize("height", [1.0 + g for g in GAPS] + [1.6])  # listed near the base, and not
def test_a_disk_falling_diagonally_onto_a_base_disk_is_read_in_time(convention, height):
    # |v| = sqrt(2): the clock's rate, at which a gap to the fixed base closes; the disk
    # comes down the diagonal onto the centre of the base disk at x = 51.25 (centres at
    # (k + 1/2) spacing, 2.5 apart: no other disk in its way) and bounces back up it
    x = [[51.25 - height / np.sqrt(2.0), height / np.sqrt(2.0)]]
    v = [[1.0, -1.0]]
    whole, stepped = _runs(WITH_BASE, convention, x, v, 0.5, base={"spacing": 2.5, "y": 0.0})
    _assert_same_bits(whole, stepped)
    assert whole.state.totals.dissipated > 0.0
    assert np.all(whole.velocities()[0] * [-1.0, 1.0] > 0.5)


@pytest.mark.parametrize("convention", CONVENTIONS)
def test_a_disk_between_the_wall_and_the_lid_is_read_in_time(convention):
    # down onto the wall, up to the lid, down again: the planes' gaps
    x = [[50.0, 1.2]]
    v = [[0.3, -4.0]]
    whole, stepped = _runs(WITH_PLANES, convention, x, v, 0.8, wall={"y": 0.0}, lid={"y": 2.4})
    _assert_same_bits(whole, stepped)
    assert whole.state.totals.dissipated > 0.0 and whole.velocities()[0, 1] < 0.0  # the lid


@pytest.mark.parametrize("n", [0, 1, 63, 64, 65, 130, 200])
def test_the_due_readings_are_picked_in_order_as_numpy_picks_them(n):
    """The pick of due readings (a word of 64 tests at a time, its set bits walked) against
    numpy's: in increasing order, a NaN due, across the words' edges and from an offset."""
    from granflow_dem.kernel.boundaries import _picked_listed
    from granflow_dem.kernel.pairs import picked_due

    rng = np.random.default_rng(n)
    due_at = rng.uniform(0.0, 2.0, n + 7)
    due_at[rng.random(n + 7) < 0.1] = np.nan
    due_at[rng.random(n + 7) < 0.1] = -np.inf
    due = 1.0
    is_due = ~(due_at >= due)
    picked = np.full(n + 7, -1, np.int64)
    count = picked_due(due_at, picked, 7, n + 7, due)
    expected = 7 + np.flatnonzero(is_due[7:])
    assert count == expected.size
    np.testing.assert_array_equal(picked[:count], expected)

    visit = rng.permutation(n + 7)[:n].astype(np.int32)  # listed particles, any order
    picked = np.full(n + 7, -1, np.int64)
    count = _picked_listed(visit, n, due_at, picked, due)
    expected = visit[is_due[visit]]
    assert count == expected.size
    np.testing.assert_array_equal(picked[:count], expected)
