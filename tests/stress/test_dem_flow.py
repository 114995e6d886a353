"""The exact balances of steady flow down a slope, measured by the built-in DEM engine in its
kernel (``[profile] contact_stress = true``, plugins/granflow_dem/kernel/stress.py), on the
scenes of test_lammps_flow.py (nothing in granflow was tuned to them): two inclinations, two
base geometries (touching base disks of diameter 1, and of diameter 2), two restitutions:

    S_yx = sin θ W,    S_yy = −cos θ W,    C̄_yz = ∫ (S_xy − S_yx) φ dy    in every dense layer,

within the profiles' own block-averaged errors (3.5 standard errors), those errors at most
3 %, and within 3 % (the contact sums integrated over every few steps, the engine's default);
and the antisymmetric stress S_xy − S_yx in the layer on the base differs from zero by more
than 5 of its standard errors. And the threaded kernel (two parts, each writing its own
sums) measures what the serial one measures, whatever the thread count; a flat wall's
contacts are split like any other.

Slow: 1300 τ of a dense flow for each scene, and two more compiled kernels."""

from __future__ import annotations

import warnings

import numba
import numpy as np
import pytest
from granflow_dem import RunSettings, simulate
from granflow_dem import reorder as R
from granflow_dem.config import SceneConfig
from granflow_dem.engine import OnTheFlyProfile
from granflow_dem.simulation import Simulation

from granflow.profiling import ProfileSettings
from granflow.schema import read_profiles
from granflow.stress import LayerGrid, contact_layer_sums

from . import reference as ref
from .balance import (
    INTEGRATED,
    SCENES,
    assert_antisymmetry_resolved_at_the_base,
    assert_dense_flow_balanced,
)

pytestmark = pytest.mark.slow


def slope(sin_theta, count, base_diameter, e_n, seed, length=20.0) -> tuple[SceneConfig, int]:
    """The LAMMPS flows' scene for the built-in engine: disks of diameter 0.9–1.1 on touching
    base disks, k_n = 2e4, μ = 0.5, restitution e_n for every pair type."""
    cfg = SceneConfig.model_validate({
        "domain": {"length": length}, "gravity": {"sin_theta": sin_theta},
        "particles": {"count": count, "packing": 0.3, "polydispersity": 0.1},
        "contact": {"e_n": e_n, "k_n": 2e4, "k_t": 2e4 * 2 / 7, "mu": 0.5},
        "base": {"layout": "regular", "diameter": base_diameter, "spacing": base_diameter},
    })  # fmt: skip
    return cfg, seed


@pytest.mark.parametrize("name", sorted(SCENES))
def test_a_dense_dem_flow_carries_its_weight_in_every_layer(name, tmp_path):
    cfg, seed = slope(**SCENES[name])
    out = tmp_path / "flow.h5"
    profile = OnTheFlyProfile(
        sample_interval=1.0,
        contact_stress=True,
        settings=ProfileSettings(layer_width=1.0, t_start=300.0, t_end=1300.0),
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a steadiness warning is checked below, not here
        simulate(cfg, out, run=RunSettings(t_end=1300.0, frame_interval=0, seed=seed),
                 profile=profile)  # fmt: skip
    ps = read_profiles(out)
    dense = assert_dense_flow_balanced(ps, **INTEGRATED)
    assert_antisymmetry_resolved_at_the_base(ps, dense, sigmas=5.0)


PILE = {
    "domain": {"length": 40.0},
    "particles": {"count": 160, "polydispersity": 0.2},
    "contact": {"k_n": 2e4},
    "gravity": {"sin_theta": 0.1},
}
GRID = LayerGrid(y_lo=0.5, width=1.0, n_layers=3)


@pytest.mark.parametrize("every", [0, 9], ids=["last step", "integrated"])
def test_the_threaded_kernel_measures_what_the_serial_one_does(monkeypatch, every):
    """A 160-disk pile stepped by the THREADS kernel (renumbered, two parts) on one and on
    two threads, and by the serial kernel: the same sums, bit for bit between thread counts
    (each part writes its own array, summed in a fixed order) and to round-off against the
    serial loop (which sums the forces in another order); measured at the last step of each
    call, or integrated over every 9th step (measured steps inside a call, where the threaded
    step also kicks the next one)."""
    two = min(2, numba.config.NUMBA_NUM_THREADS)
    monkeypatch.setattr(R, "REORDER_MIN_FLOW", 1)
    runs = [Simulation(SceneConfig.model_validate({**PILE, "numerics": {"threads": t}}), seed=8)
            for t in (1, two)]  # fmt: skip
    monkeypatch.setattr(R, "REORDER_MIN_FLOW", 10**9)
    serial = Simulation(SceneConfig.model_validate(PILE), seed=8)
    serial.state.order = np.arange(serial.n_total)  # the same renumbering: only the loop differs
    assert runs[0].flags.threads and not serial.flags.threads
    for sim in (*runs, serial):
        sim.measure_contacts(GRID, every)
    for steps in (4000, 4000, 4000, 4000, 997):
        sums = []
        for sim in (*runs, serial):
            sim.advance(steps)
            sums.append(sim.contact_sums().sums)
        np.testing.assert_array_equal(sums[1], sums[0])
        scale = np.abs(sums[2]).max()
        assert scale > 0
        np.testing.assert_allclose(sums[0], sums[2], rtol=0, atol=1e-7 * scale)
    assert runs[0].contact_count > 10


def test_a_flat_walls_contacts_are_split_like_the_others():
    """Frictional disks on a flat wall under gravity, against the independent reference
    (elastic, no onset quadrature: the force is the law of the positions and springs)."""
    cfg = SceneConfig.model_validate({
        "effects": ["gravity", "normal_contact", "tangential_friction", "rotation", "flat_wall",
                    "periodic_x"],
        "domain": {"length": 12.0}, "gravity": {"sin_theta": 0.3},
        "particles": {"count": 40, "packing": 0.5, "polydispersity": 0.2, "velocity_std": 2.0},
        "contact": {"e_n": 1.0, "k_n": 1e4, "mu": 0.3, "onset_quadrature": False},
        "wall": {"y": 0.0},
    })  # fmt: skip
    sim = Simulation(cfg, seed=3)
    grid = LayerGrid(0.1, 0.8, 2)
    sim.measure_contacts(grid)
    walls = 0
    for _ in range(60):
        sim.advance(499)
        got = sim.contact_sums().sums
        n = sim.numbers
        s = sim.state
        springs = {(int(i), int(j)): float(xi) for i, j, xi in zip(s.pair_i, s.pair_j, s.pair_xi,
                                                                 strict=True)}  # fmt: skip
        springs.update({(int(i), "wall"): float(xi) for i, xi in enumerate(s.wall_xi)})
        law = ref.Law(k_n=n.k_n, e_n=1.0, k_t=n.k_t, mu=n.mu, springs=springs)
        frame = sim.frame()
        found = ref.contacts(frame, law, wall_y=0.0)
        walls += sum(c.j < 0 for c in found)
        want = contact_layer_sums(
            ref.as_contacts(found), frame.position[:, 1], LayerGrid(0.1, 0.8, got.shape[0])
        )
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * (np.abs(want).max() + 1e-300))
    assert walls > 15
