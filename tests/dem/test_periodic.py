"""Periodic x: every particle that leaves [0, L) comes back in the same step, and its images
are counted, though the loop tests only the particles it listed near an edge
(granflow_dem/kernel/periodic.py).

The truth is free flight: disks in lanes that never touch, with no gravity, move at constant
velocity, so x + image L must be x0 + v t at every moment, whatever the list held. An image
missed or counted twice would be off by L = 100."""

from __future__ import annotations

import numpy as np
import pytest
from granflow_dem import reorder as R
from granflow_dem.simulation import Simulation

from .conftest import particles, scene

LENGTH = 100.0
SKIN = 0.3

# x0, vx of each disk, one disk a lane (lanes 1.5 apart: no two ever touch). Each is a case
# the listing must not miss:
FLIGHTS = [
    (50.0, 40.0),  # from the middle, fast: off the list, then on it, over and over
    (50.0, -40.0),  # the same leftwards
    (0.0, 0.0),  # at rest on the lower edge itself
    (np.nextafter(LENGTH, 0.0), 0.0),  # at rest a rounding below L
    (np.nextafter(LENGTH, 0.0), 1e-9),  # out after one step
    (0.0, -1e-9),  # out below 0 after one step
    (99.9, 7.3),  # near the edge, moving out
    (0.1, -7.3),
    (30.0, 0.013),  # slow: listed afresh long before it comes near an edge
    (2 * SKIN + 1e-6, -0.5),  # just off the list at the start, moving out
    (LENGTH - 2 * SKIN - 1e-6, 0.5),
]


@pytest.fixture(
    params=["small-scene loop", pytest.param("large-scene loop", marks=pytest.mark.slow)]
)
def loop(request, monkeypatch):
    """Both time loops (the large scenes' one is renumbered and threaded)."""
    if request.param == "large-scene loop":
        monkeypatch.setattr(R, "REORDER_MIN_FLOW", 1)
    return request.param


def _free_flight() -> Simulation:
    x = [[x0, 1.5 + 1.5 * lane] for lane, (x0, _) in enumerate(FLIGHTS)]
    v = [[vx, 0.0] for _, vx in FLIGHTS]
    # between a wall at y = 0 and a lid at 20 (the kernel of tests/dem/test_bookkeeping.py)
    cfg = scene(["normal_contact", "flat_wall", "lid", "periodic_x"], numerics={"skin": SKIN})
    return Simulation(cfg, particles=particles(x, v=v))


def _unwrapped_by_id(sim: Simulation) -> np.ndarray:
    s = sim.state
    n = sim.n_flow
    unwrapped = s.x[:n, 0] + s.image[:n] * LENGTH
    ids = np.arange(n) if s.order is None else np.asarray(s.order[:n])
    out = np.empty(n)
    out[ids] = unwrapped
    return out


def test_every_particle_leaving_the_period_is_wrapped_in_the_step_it_leaves(loop):
    sim = _free_flight()
    assert sim.flags.threads == (loop == "large-scene loop")
    x0 = np.array([f[0] for f in FLIGHTS])
    vx = np.array([f[1] for f in FLIGHTS])
    steps = 0
    # calls of many lengths: each call lists the particles afresh at its start
    for n in [1, 1, 2, 7, 64, 500, 1, 3001, 13, 40000, 50000]:
        sim.advance(n)
        steps += n
        s = sim.state
        x = s.x[: sim.n_flow, 0]
        assert np.all((x >= 0.0) & (x < LENGTH)), x
        t = steps * sim.dt
        # the recurrence x += dt v rounds at each step, ~1e-14 L: 1e-7 is ~1e5 steps of it
        np.testing.assert_allclose(_unwrapped_by_id(sim), x0 + vx * t, rtol=0, atol=1e-7)
    # the fast disks went round several times (each image counted), the slow one never
    images = np.abs(sim.state.image[: sim.n_flow])
    assert images.max() >= 3 and images.min() == 0
    assert sim.state.totals.contacts == 0  # free flight indeed
