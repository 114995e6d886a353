"""Many-body checks: conservation in an elastic gas, a disk rolling down an incline, force
balance, dissipation, and hard cases that must run or stop with a clear error."""

from __future__ import annotations

import math

import numpy as np
import pytest
from granflow_dem.physics import ResolutionWarning
from granflow_dem.simulation import Simulation

from granflow.errors import ConfigError, NumericalError

from .conftest import particles, scene

#: frictionless disks without gravity between a flat wall and a lid, at the defaults (y = 0
#: and 20) or far away: the gas, the frictionless hard cases and the elastic gas between the
#: planes (below) run one compiled kernel variant (docs/performance.md, "The test suite's
#: compiles"); where the disks stay far from the planes the numbers are bit for bit those
#: without them
FRICTIONLESS = ["normal_contact", "flat_wall", "lid", "periodic_x"]


def gas(n_c, n=150, seed=3):
    """Elastic frictionless disks in a periodic strip, no gravity, the wall and the lid 30
    sigma from them (never reached)."""
    rng = np.random.default_rng(seed)
    side = 16.0
    grid = np.stack(np.meshgrid(np.arange(12), np.arange(13)), -1).reshape(-1, 2)[:n]
    x = (grid + 0.5) * (side / 12) + rng.uniform(-0.1, 0.1, (n, 2))
    v = rng.normal(0, 1, (n, 2))
    cfg = scene(
        FRICTIONLESS,
        domain={"length": side},
        wall={"y": -30.0},
        lid={"y": 50.0},
        contact={"e_n": 1.0, "k_n": 1e4},
        numerics={"steps_per_contact": n_c},
    )
    return Simulation(cfg, particles=particles(x, v))


def energy(sim):
    o = sim.observables()
    return o["kinetic_energy_translational"] + o["elastic_energy"]


def test_elastic_gas_energy_drift_shrinks_as_dt_squared_and_momentum_is_exact():
    drifts = []
    n_cs = (50, 100, 200)
    for n_c in n_cs:
        sim = gas(n_c)
        e0 = energy(sim)
        p0 = (sim.mass[:, None] * sim.velocities()).sum(0)
        worst = 0.0
        steps = int(round(2.0 / sim.dt))
        chunk = steps // 40
        for _ in range(40):
            sim.advance(chunk)
            worst = max(worst, abs(energy(sim) - e0) / e0)
            p = (sim.mass[:, None] * sim.velocities()).sum(0)
            assert np.all(np.abs(p - p0) < 1e-12 * sim.n_flow), (p, p0)
        assert sim.state.totals.dissipated >= 0
        drifts.append(worst)
    assert drifts[0] < 1e-3
    order = -np.polyfit(np.log(n_cs), np.log(drifts), 1)[0]
    assert 1.7 < order < 2.3, drifts


def incline(mu, sin_theta=0.3, k_n=2e5):
    cfg = scene(
        ["gravity", "normal_contact", "tangential_friction", "rotation", "flat_wall", "periodic_x"],
        gravity={"sin_theta": sin_theta},
        contact={"k_n": k_n, "mu": mu, "e_n": 0.7},
    )
    cos = math.sqrt(1 - sin_theta**2)
    y = 0.5 - cos / k_n  # resting at its equilibrium overlap
    return Simulation(cfg, particles=particles([[10, y]]))


def acceleration(sim):
    sim.advance(int(round(1.0 / sim.dt)))
    t1, v1 = sim.time, sim.velocities()[0, 0]
    sim.advance(int(round(1.0 / sim.dt)))
    t2, v2 = sim.time, sim.velocities()[0, 0]
    return (v2 - v1) / (t2 - t1)


def test_disk_rolls_with_two_thirds_g_sin_theta_when_mu_exceeds_tan_theta_over_3():
    sin = 0.3
    tan = sin / math.sqrt(1 - sin**2)
    sim = incline(mu=tan / 3 * 1.2, sin_theta=sin)
    a = acceleration(sim)
    assert a == pytest.approx(2 / 3 * sin, rel=2e-3)
    v = sim.velocities()[0, 0]
    assert sim.spins()[0] == pytest.approx(-v / 0.5, rel=2e-3)  # rolling: omega = -v / r


def test_disk_slides_with_g_sin_minus_mu_g_cos_below_threshold():
    sin = 0.3
    cos = math.sqrt(1 - sin**2)
    tan = sin / cos
    mu = tan / 3 * 0.5
    a = acceleration(incline(mu=mu, sin_theta=sin))
    assert a == pytest.approx(sin - mu * cos, rel=2e-3)


def random_pile(seed=0, friction=True, rotation=True):
    """60 disks on jittered lattice sites (not overlapping) falling onto a bumpy base."""
    rng = np.random.default_rng(seed)
    n = 60
    sites = np.stack(np.meshgrid(np.arange(20), np.arange(3)), -1).reshape(-1, 2)
    x = sites * 1.5 + [0.75, 1.6] + rng.uniform(-0.2, 0.2, (n, 2))
    v = rng.normal(0, 2, (n, 2))
    effects = ["gravity", "normal_contact", "bumpy_base", "periodic_x"]
    if rotation:
        effects.insert(2, "rotation")
    if friction:
        effects.insert(2, "tangential_friction")
    cfg = scene(
        effects,
        domain={"length": 30.0},
        contact={"k_n": 1e4},
        particles={"initial_overlap": "allow"},
    )
    return Simulation(cfg, particles=particles(x, v, rng.normal(0, 1, n)))


def test_pair_forces_sum_to_zero():
    rng = np.random.default_rng(5)
    n = 80
    # (the regular base out of reach, every disk over 2 sigma above its disks' tops over the
    # run: the collisions' kernel variant, docs/performance.md)
    x = np.column_stack([rng.uniform(0, 20, n), rng.uniform(6, 14, n)])
    cfg = scene(
        ["normal_contact", "tangential_friction", "rotation", "bumpy_base", "periodic_x"],
        domain={"length": 20.0},
        particles={"initial_overlap": "allow"},
        contact={"k_n": 1e4},
    )
    sim = Simulation(cfg, particles=particles(x, rng.normal(0, 2, (n, 2)), rng.normal(0, 2, n)))
    for _ in range(5):
        sim.advance(37)
        assert sim.contact_count > 0
        total = sim.state.f.sum(0)
        scale = np.abs(sim.state.f).sum()
        assert np.all(np.abs(total) <= 1e-12 * scale)


def test_no_force_without_overlap():
    """Disks apart by more than half a step's travel feel nothing (the onset band of the
    dashpot is |v_n| dt / 2 wide, see docs/dem.md), in the list or not."""
    cfg = scene(  # (the base far below the disks: the collisions' kernel variant)
        ["normal_contact", "tangential_friction", "rotation", "bumpy_base", "periodic_x"],
        contact={"k_n": 1e4},
    )
    sim = Simulation(
        cfg, particles=particles([[10, 5], [11.05, 5], [12.2, 5.3]], v=[[1, 0], [-1, 0], [0, 0]])
    )
    assert sim.state.pair_i.size > 0  # they are neighbours
    assert np.all(sim.state.f == 0)
    sim.advance(5)  # still 0.05 - 10 dt apart
    assert np.all(sim.state.f == 0) and sim.contact_count == 0


def test_dissipation_never_creates_energy():
    sim = random_pile()
    o = sim.observables()
    e0 = (
        o["kinetic_energy_translational"]
        + o["kinetic_energy_rotational"]
        + o["potential_energy"]
        + o["elastic_energy"]
    )
    last = 0.0
    for _ in range(30):
        sim.advance(200)
        o = sim.observables()
        assert o["dissipated_energy"] >= last
        last = o["dissipated_energy"]
        total = (
            o["kinetic_energy_translational"]
            + o["kinetic_energy_rotational"]
            + o["potential_energy"]
            + o["elastic_energy"]
        )
        # energy balance: what is gone from the mechanical energy was dissipated (to the
        # accuracy of the integrator: within 1 % here; frictionless within 0.2 %)
        assert abs(total + last - e0) < 2e-2 * last + 1e-9
    assert last > 0


# ----------------------------------------------------------------------------- hard cases
def _collide(e_n, k_n=1e5, n_c=50):
    cfg = scene(
        FRICTIONLESS,  # (at y = 5, far from the wall and the lid)
        contact={"e_n": e_n, "k_n": k_n},
        numerics={"steps_per_contact": n_c},
    )
    dt = Simulation(cfg, particles=particles([[10, 5], [12, 5]])).dt
    sim = Simulation(cfg, particles=particles([[10, 5], [11 + 5.3 * dt, 5]], v=[[1, 0], [-1, 0]]))
    sim.advance(300)
    v = sim.velocities()
    assert np.all(np.isfinite(v))
    return (v[1, 0] - v[0, 0]) / 2


def test_nearly_elastic_and_nearly_plastic_contacts():
    assert _collide(1 - 1e-9) == pytest.approx(1.0, abs=1e-4)
    assert _collide(0.01) == pytest.approx(0.01, abs=1e-3)


def test_very_stiff_springs_stay_exact():
    assert _collide(0.7, k_n=1e12) == pytest.approx(0.7, rel=5e-3)


def test_unresolvable_time_step_is_an_error_and_a_coarse_one_warns():
    with pytest.raises(ConfigError, match="cannot resolve a contact"):
        Simulation(
            scene(FRICTIONLESS, numerics={"dt": 0.01}),
            particles=particles([[10, 5]]),
        )
    with pytest.warns(ResolutionWarning, match="only"):
        Simulation(
            scene(FRICTIONLESS, numerics={"steps_per_contact": 10}),
            particles=particles([[10, 5]]),
        )


def test_overlapping_start_is_an_error_naming_the_pair_or_runs_when_allowed():
    x = [[10, 5], [10.5, 5], [20, 5]]
    with pytest.raises(ConfigError, match="0 and 1 by 0.5"):
        Simulation(scene(FRICTIONLESS), particles=particles(x))
    sim = Simulation(
        scene(FRICTIONLESS, particles={"initial_overlap": "allow"}),
        particles=particles(x),
    )
    sim.advance(2000)
    assert np.all(np.isfinite(sim.state.x)) and np.all(np.isfinite(sim.state.v))
    d = np.hypot(*(sim.state.x[0] - sim.state.x[1]))
    assert d > 1.0  # pushed apart


def test_particles_thrown_far_above_the_flow():
    sim = random_pile()
    sim.state.x[0] = [5.0, 1e9]
    sim.state.x_build[0] = sim.state.x[0]
    sim.state.v[45] = [0.0, 100.0]  # top row: flies up fast
    sim.advance(3000)
    assert np.all(np.isfinite(sim.state.x))
    assert sim.state.x[0, 1] > 1e9 - 1
    assert sim.state.x[45, 1] > 50


def test_a_particle_too_fast_for_the_neighbour_list_stops_with_a_clear_error():
    sim = random_pile()
    sim.state.v[1] = [0.0, 1000.0]
    with pytest.raises(NumericalError, match="half the Verlet skin"):
        sim.advance(10)


def test_particle_beyond_the_cell_hash_range_stops_with_a_clear_error():
    sim = random_pile()
    sim.state.x[0] = [5.0, 1e17]
    sim.state.x_build[0] = [5.0, 0.0]  # forces a rebuild on the next step
    with pytest.raises(NumericalError, match="too far"):
        sim.advance(10)


def test_runaway_speed_stops_with_a_clear_error():
    sim = random_pile()
    sim.state.v[3] = [np.nan, 0.0]
    with pytest.raises(NumericalError, match="particle 3"):
        sim.advance(10)


def test_frictional_kernel_with_mu_zero_equals_the_frictionless_kernel():
    a = random_pile(seed=4, friction=True)
    a.params = a.params._replace(mu=0.0)
    # without friction nothing turns a disk, so the frictionless kernel's rotation is idle:
    # the one without it (the frictionless variant other tests compile) moves the same
    b = random_pile(seed=4, friction=False, rotation=False)
    for sim in (a, b):
        sim.advance(500)
    np.testing.assert_array_equal(a.state.x, b.state.x)
    np.testing.assert_array_equal(a.state.v, b.state.v)


def test_disordered_base_holds_the_flow_and_comes_from_the_seed():
    cfg = scene(
        [
            "gravity",
            "normal_contact",
            "tangential_friction",
            "rotation",
            "bumpy_base",
            "periodic_x",
        ],
        domain={"length": 30.0},
        base={"layout": "disordered", "roughness": 0.5},
        particles={"count": 40},
        contact={"k_n": 1e4},
    )
    a = Simulation(cfg, seed=11)
    b = Simulation(cfg, seed=11)
    c = Simulation(cfg, seed=12)
    fixed = slice(a.n_flow, a.n_total)
    assert a.n_total - a.n_flow == 30 and a.regular_base is None
    np.testing.assert_array_equal(a.state.x[fixed], b.state.x[fixed])
    assert not np.array_equal(a.state.x[fixed], c.state.x[fixed])
    a.advance(int(3.0 / a.dt))
    assert np.all(a.state.x[: a.n_flow, 1] > -0.5)  # nobody fell through the base
    assert a.contact_count > 0


def test_elastic_gas_between_a_flat_wall_and_a_lid_keeps_its_energy():
    rng = np.random.default_rng(2)
    n = 40
    sites = np.stack(np.meshgrid(np.arange(10), np.arange(4)), -1).reshape(-1, 2)
    x = sites * 1.8 + [0.9, 1.5]
    cfg = scene(
        FRICTIONLESS,
        domain={"length": 18.0},
        wall={"y": 0.0},
        lid={"y": 8.5},
        contact={"e_n": 1.0, "k_n": 1e4},
    )
    sim = Simulation(cfg, particles=particles(x, rng.normal(0, 2, (n, 2))))
    e0 = energy(sim)
    top = 0.0
    for _ in range(20):
        sim.advance(int(0.1 / sim.dt))
        top = max(top, float(sim.state.x[:n, 1].max()))
        assert energy(sim) == pytest.approx(e0, rel=2e-3)
    assert sim.state.x[:n, 1].min() > 0.4 and top < 8.1
