"""The step loop's bookkeeping: when the neighbour list is rebuilt, where base springs are kept,
and the particle-count limit of its 32-bit neighbour indices. None of it may change a number."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from granflow_dem import reorder as R
from granflow_dem import simulation as S
from granflow_dem.config import SceneConfig
from granflow_dem.simulation import Simulation

from granflow.errors import ConfigError

from .conftest import particles, scene


def test_the_list_is_rebuilt_when_a_particle_has_truly_moved_half_the_skin():
    # one disk in free flight along x, far from the other: the speed bound of the loop,
    # sqrt(2) max |v_k|, overestimates its speed by sqrt(2); the true displacement decides
    skin = 0.3
    # (at y = 5, far from the wall at 0 and the lid at 20: tests/dem/test_physics.py's kernel)
    cfg = scene(["normal_contact", "flat_wall", "lid", "periodic_x"], numerics={"skin": skin})
    sim = Simulation(cfg, particles=particles([[10.0, 5.0], [60.0, 5.0]], v=[[1.0, 0.0], [0, 0]]))
    start = sim.state.totals.rebuilds
    steps = round(30.0 / sim.dt)  # 30 sigma of flight
    sim.advance(steps)
    rebuilds = sim.state.totals.rebuilds - start
    # a rebuild each time it has moved skin / 2 since the last: 30 / 0.15 = 200 (the bound
    # alone would give sqrt(2) times more, 283)
    assert rebuilds == pytest.approx(30.0 / (skin / 2), abs=2)
    assert sim.state.x[0, 0] == pytest.approx(10.0 + steps * sim.dt, abs=1e-9)


def _head_on(drift: float, skin: float):
    """Two disks a skin and a thousandth beyond reach (so not in the list), closing head-on at
    1 sigma/tau, both drifting at ``drift`` along x; their velocities after the collision."""
    cfg = scene(["normal_contact", "flat_wall", "lid", "periodic_x"], numerics={"skin": skin})
    gap = 1.0 + skin + 1e-3
    x = [[10.0, 5.0], [10.0 + gap, 5.0]]
    sim = Simulation(cfg, particles=particles(x, v=[[drift + 0.5, 0.0], [drift - 0.5, 0.0]]))
    sim.advance(round(0.3 / sim.dt))  # they touch at t = 0.1 and part within 0.01
    return sim.velocities()


def test_a_drifting_pair_is_listed_before_it_touches():
    """Two disks closing head-on at 1 sigma/tau from a skin beyond reach while both drift at
    50 sigma/tau (the largest move passes half the skin ~100 times before they touch) must be
    listed before they touch, whichever moves the loop's rebuild criterion measures. They then
    collide as without the drift (Galilean invariance; a list built late would let them
    overlap without force first, and part faster than they came), and part at e_n times
    their approach speed."""
    skin = 0.1
    still = _head_on(0.0, skin)
    drifting = _head_on(50.0, skin)
    np.testing.assert_allclose(drifting - [50.0, 0.0], still, rtol=0, atol=1e-9)
    parting = drifting[1, 0] - drifting[0, 0]
    assert parting == pytest.approx(0.7, rel=0.02)  # the scene's e_n, at this dt


def _pile_on_the_base(sin_theta=0.45, onset=True):
    """60 disks settled on a level base (most resting in its pockets, on two disks each), then
    put on a slope of ``sin_theta``: contacts with the base end and start all the time.
    Without the onset quadrature in LAMMPS' damping convention: the MN01 kernel variant that
    tests/engine_lammps/test_compare.py compiles (one compile fewer; the bookkeeping is the
    same in both conventions)."""
    contact = {"k_n": 2e4, "onset_quadrature": onset}
    if not onset:
        contact["damping_convention"] = "lammps"
    level = {"domain": {"length": 30.0}, "particles": {"count": 60}, "contact": contact}
    settled = Simulation(SceneConfig.model_validate({**level, "gravity": {"sin_theta": 0.0}}), 2)
    settled.advance(20000)
    sloped = SceneConfig.model_validate({**level, "gravity": {"sin_theta": sin_theta}})
    return Simulation(sloped, seed=2, state=settled.state)


# the large-scene loop without the onset band is a threaded kernel of its own, compiled for this
# test alone (parallel=True: the costliest kind to compile): `make test-slow`
@pytest.fixture(
    params=["small-scene loop", pytest.param("large-scene loop", marks=pytest.mark.slow)]
)
def kernel(request, monkeypatch):
    """Both time loops: the large scenes' one (THREADS: renumbered, split between threads,
    its base pass screens without branches) is forced on the small pile."""
    if request.param == "large-scene loop":
        monkeypatch.setattr(R, "REORDER_MIN_FLOW", 1)
    return request.param


def test_a_held_base_spring_sits_in_slot_0_and_belongs_to_a_live_contact(kernel):
    # without the onset band a spring lives exactly while its disks overlap, so a screen that
    # skipped a particle the step its last base contact ended would leave the spring behind
    sim = _pile_on_the_base(onset=False)
    assert sim.flags.threads == (kernel == "large-scene loop")
    base = sim.regular_base.positions()
    reach = sim.radius[: sim.n_flow] + sim.regular_base.diameter / 2
    # a spring is kept while its disks overlap at the last force evaluation (the positions
    # of the state)
    live_within = reach
    two_slots = 0
    for _ in range(100):
        sim.advance(20)
        held = sim.state.base_j >= 0
        two_slots += int((held.sum(axis=1) >= 2).sum())
        assert np.all(held[:, 0] | ~held.any(axis=1))
        assert np.all(sim.state.base_xi[~held] == 0.0)
        rows, slots = np.nonzero(held)
        x = sim.state.x[rows]
        disk = base[sim.state.base_j[rows, slots]]
        dx = (x[:, 0] - disk[:, 0] + sim.config.domain.length / 2) % sim.config.domain.length
        gap = np.hypot(dx - sim.config.domain.length / 2, x[:, 1] - disk[:, 1])
        assert np.all(gap < live_within[rows])
    assert two_slots > 100  # many particles on two base disks at once were checked


def test_a_loaded_state_with_springs_out_of_slot_0_is_put_in_order():
    # a state written by an earlier version may hold a spring in a later slot only; the loop
    # reads slot 0 alone, so loading must move it there, or the spring of a particle that has
    # left the base would never be dropped
    sim = _pile_on_the_base()
    sim.advance(200)
    st = sim.state
    last = st.base_j.shape[1] - 1
    one_spring = np.flatnonzero((st.base_j >= 0).sum(axis=1) == 1)
    assert one_spring.size >= 4
    kept, lifted = int(one_spring[0]), int(one_spring[1])
    moved = copy.deepcopy(st)
    for row in (kept, lifted):
        s = int(np.flatnonzero(moved.base_j[row] >= 0)[0])
        moved.base_j[row, last], moved.base_xi[row, last] = st.base_j[row, s], st.base_xi[row, s]
        if s != last:
            moved.base_j[row, s], moved.base_xi[row, s] = -1, 0.0
    spring = moved.base_j[kept, last], moved.base_xi[kept, last]
    # the same states, springs in other slots: the same run, bit for bit
    a = Simulation(sim.config, seed=2, state=copy.deepcopy(st))
    b = Simulation(sim.config, seed=2, state=copy.deepcopy(moved))
    assert (b.state.base_j[kept, 0], b.state.base_xi[kept, 0]) == spring
    a.advance(50)
    b.advance(50)
    np.testing.assert_array_equal(a.state.x, b.state.x)
    np.testing.assert_array_equal(a.state.w, b.state.w)
    # lifted clear of the base (still within the skin of it): its spring must go at once
    for state in (st, moved):
        state.x[lifted, 1] += 0.1
        state.v[lifted] = 0.0
    c = Simulation(sim.config, seed=2, state=moved)
    c.advance(1)
    assert np.all(c.state.base_j[lifted] < 0) and np.all(c.state.base_xi[lifted] == 0.0)


def test_more_particles_than_32_bit_neighbour_indices_is_a_config_error(monkeypatch):
    monkeypatch.setattr(S, "MAX_PARTICLES", 50)
    cfg = SceneConfig.model_validate({"domain": {"length": 30.0}, "particles": {"count": 60}})
    with pytest.raises(ConfigError, match="at most 50") as err:
        Simulation(cfg, seed=1)
    assert err.value.key == "engine.particles"


@pytest.mark.parametrize("height", [0.0, 1e6], ids=["at 0", "at 1e6"])
def test_the_boundary_pass_lists_every_disk_that_can_enter_a_band_before_the_next_build(height):
    """The one-thread loop's boundary pass visits only the disks listed near the base, wall or
    lid at the last list build (kernel/boundaries.py, near_boundaries). The loop rebuilds
    before any disk has moved more than half the skin since the build, so the list must hold
    every disk that half a skin of travel can bring into a band (the base's or wall's: its
    bottom below the base top or wall + skin/2; the lid's: its top above the lid − skin/2):
    disks a float below that edge, well inside, and out of it by 1e-3, at the boundaries'
    height and a million diameters up (where rounding is a million times larger)."""
    skin, r, gap = 0.3, 0.5, 40.0
    mn01 = scene(["gravity", "normal_contact", "tangential_friction", "rotation", "bumpy_base",
                  "periodic_x"], base={"y": height}, numerics={"skin": skin})  # fmt: skip
    planes = scene(["normal_contact", "flat_wall", "lid", "periodic_x"], numerics={"skin": skin},
                   wall={"y": height}, lid={"y": height + gap})  # fmt: skip
    for cfg, floor in ((mn01, height + 0.5), (planes, height)):
        edge = floor + 0.5 * skin + 0.5 * skin  # the band's edge, then half a skin of travel
        cases = [  # (the disk's y at the build, whether it can enter a band)
            (np.nextafter(edge, -np.inf) + r, True),
            (edge - 0.1 + r, True),
            (floor + r, True),
            (edge + 1e-3 + r, False),
            (edge + 1.0 + r, False),
        ]
        if cfg is planes:
            lid_edge = height + gap - skin
            cases += [(np.nextafter(lid_edge, np.inf) - r, True), (lid_edge - 1e-3 - r, False)]
        y = np.array([c[0] for c in cases])
        x = np.column_stack([np.arange(y.size) * 3.0 + 1.5, y])
        sim = Simulation(cfg, particles=particles(x))
        visit = np.zeros(sim.n_flow, np.int32)
        listed = sim.kernels.near_boundaries(x, sim.radius, sim.params, visit)
        expected = [i for i, (_, enters) in enumerate(cases) if enters]
        assert visit[:listed].tolist() == expected, y


def test_the_fixed_particles_rows_of_the_forces_stay_zero_at_any_step_count():
    # the force passes write (and zero) the flowing particles' rows only; after an odd number
    # of steps the state's forces are the loop's scratch buffer, whose fixed rows must be zero
    # too, not whatever memory it was given (a checkpoint writes them)
    cfg = scene(
        ["gravity", "normal_contact", "tangential_friction", "rotation", "bumpy_base",
         "periodic_x"],
        domain={"length": 30.0},
        base={"layout": "disordered", "roughness": 0.5},
        particles={"count": 40},
        contact={"k_n": 1e4},
    )  # fmt: skip
    sim = Simulation(cfg, seed=11)
    fixed = slice(sim.n_flow, sim.n_total)
    assert sim.n_total > sim.n_flow
    for steps in (1, 2, 3, 20001, 1):  # (landed on the fixed disks in the fourth)
        sim.advance(steps)
        assert not sim.state.f[fixed].any() and not sim.state.tq[fixed].any(), steps
    assert sim.contact_count > 0 and sim.state.f[: sim.n_flow].any()
