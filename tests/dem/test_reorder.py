"""Large scenes renumber their particles in space order (granflow_dem.reorder); nothing a user
sees may depend on it beyond round-off, and a run must still resume bit for bit.

The thresholds are lowered here so an 80-disk scene renumbers every 64 steps."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from granflow_dem import RunSettings, simulate
from granflow_dem import reorder as R
from granflow_dem.config import SceneConfig
from granflow_dem.simulation import Simulation

SMALL = {"domain": {"length": 40.0}, "particles": {"count": 80}, "contact": {"k_n": 2e4}}


@pytest.fixture
def renumbering(monkeypatch):
    monkeypatch.setattr(R, "REORDER_MIN_FLOW", 1)
    monkeypatch.setattr(R, "REORDER_EVERY", 64)


def test_renumbered_pairs_are_the_same_pairs_with_the_same_springs():
    rng = np.random.default_rng(4)
    n = 50
    pairs = {(i, j) for i in range(n) for j in rng.choice(n + 5, 3) if i < j}
    pi, pj = (np.array(v, np.int64) for v in zip(*sorted(pairs), strict=True))
    xi = rng.normal(size=pi.size)
    perm = rng.permutation(n)  # slot k now holds old particle perm[k]; 5 fixed stay put
    full = np.concatenate([perm, np.arange(n, n + 5)])
    new_index = np.empty(n + 5, np.int64)
    new_index[full] = np.arange(n + 5)
    a, b, xi2 = R.renumber_pairs(pi, pj, xi, new_index)
    assert np.all(a < b) and np.all(a < n)
    assert np.all(np.diff(a * (n + 5) + b) > 0)  # sorted by (i, j), no duplicates
    back = {
        (min(full[p], full[q]), max(full[p], full[q])): s for p, q, s in zip(a, b, xi2, strict=True)
    }
    assert back == dict(zip(zip(pi.tolist(), pj.tolist(), strict=True), xi, strict=True))


def test_spatial_permutation_orders_columns_then_heights():
    x = np.array([[2.5, 0.0], [0.2, 3.0], [0.4, 1.0], [2.1, -1.0], [9.0, 9.0]])
    perm = R.spatial_permutation(x, 4, cell=1.3)  # the fifth is fixed: not renumbered
    assert perm.tolist() == [2, 1, 3, 0]
    assert R.spatial_permutation(x[[2, 1, 3, 0, 4]], 4, cell=1.3) is None


def test_renumbered_run_matches_an_unrenumbered_one(renumbering, monkeypatch):
    # polydisperse, so that every per-particle constant must follow its particle; long enough
    # for many renumberings with contacts, springs and torques alive
    cfg = SceneConfig.model_validate({**SMALL, "particles": {"count": 80, "polydispersity": 0.2}})
    renumbered = Simulation(cfg, seed=3)
    alive = 0  # 64-step stretches that end with springs and torques alive
    for _ in range(4000 // 64):
        renumbered.advance(64)  # ends where the next renumbering happens
        st = renumbered.state
        alive += bool(np.any(st.pair_xi != 0) or np.any(st.base_xi != 0)) and np.any(st.tq != 0)
    renumbered.advance(4000 % 64)
    assert alive >= 10, alive
    order = renumbered.state.order
    assert order is not None and not np.array_equal(order, np.arange(order.size))
    monkeypatch.setattr(R, "REORDER_MIN_FLOW", 10**9)
    plain = Simulation(cfg, seed=3)
    plain.advance(4000)
    assert plain.state.order is None
    assert plain.state.totals.contacts == renumbered.state.totals.contacts
    a, b = plain.frame(), renumbered.frame()
    np.testing.assert_array_equal(a.ids, b.ids)
    np.testing.assert_array_equal(a.diameter, b.diameter)
    # only the order of summing forces differs: round-off
    np.testing.assert_allclose(b.position, a.position, rtol=0, atol=1e-9)
    np.testing.assert_allclose(b.velocity, a.velocity, rtol=0, atol=1e-7)
    np.testing.assert_allclose(b.omega, a.omega, rtol=0, atol=1e-6)
    for key, value in plain.observables().items():
        assert renumbered.observables()[key] == pytest.approx(value, rel=1e-7, abs=1e-9)


ALL = ["gravity", "normal_contact", "tangential_friction", "rotation"]
SCENES = {
    "regular base": {"effects": [*ALL, "bumpy_base", "periodic_x"]},
    # fixed disks in the neighbour list: pairs (flowing, fixed) keep their fixed end
    "disordered base": {
        "effects": [*ALL, "bumpy_base", "periodic_x"],
        "base": {"layout": "disordered"},
    },
    "frictionless": {"effects": ["gravity", "normal_contact", "bumpy_base", "periodic_x"]},
    # a flat wall: per-particle wall springs (a lid's are permuted by the same State.permute;
    # with a lid at y = 16 no disk of this pile ever reached it, so it added only a compile).
    # The kernel test_physics.py and test_bookkeeping_mirror.py compile.
    "flat wall": {"effects": [*ALL, "flat_wall", "periodic_x"]},
}


@pytest.mark.parametrize("scene", sorted(SCENES))
def test_any_renumbering_with_live_contacts_keeps_every_particle_whole(scene, monkeypatch):
    """A random renumbering of every particle, in the middle of a dense pile with its contacts
    (springs, base or wall springs, torques) alive, changes nothing but round-off afterwards."""
    dense = {"particles": {"count": 160, "polydispersity": 0.2}, "gravity": {"sin_theta": 0.1}}
    cfg = SceneConfig.model_validate({**SMALL, **dense, **SCENES[scene]})
    plain, renumbered = Simulation(cfg, seed=8), Simulation(cfg, seed=8)
    for sim in (plain, renumbered):
        sim.advance(16000)  # landed: a pile with lasting contacts
    st = renumbered.state
    assert renumbered.contact_count > 10
    if cfg.has("tangential_friction"):
        springs = [a for a in (st.pair_xi, st.base_xi, st.wall_xi) if a is not None]
        assert np.count_nonzero(st.tq) > 10 and all(np.any(a != 0) for a in springs)
    n = renumbered.n_flow
    perm = np.random.default_rng(0).permutation(n)
    monkeypatch.setattr(R, "spatial_permutation", lambda x, n_flow, cell: perm)
    renumbered.state.order = np.arange(renumbered.n_total)
    renumbered._reorder()
    np.testing.assert_array_equal(renumbered.state.order[:n], perm)
    np.testing.assert_array_equal(renumbered.frame().position, plain.frame().position)
    for sim in (plain, renumbered):
        sim._advance_kernel(800)  # the compiled loop alone: no further renumbering
    a, b = plain.frame(), renumbered.frame()
    np.testing.assert_allclose(b.position, a.position, rtol=0, atol=1e-9)
    np.testing.assert_allclose(b.velocity, a.velocity, rtol=0, atol=1e-7)
    if a.omega is not None:
        np.testing.assert_allclose(b.omega, a.omega, rtol=0, atol=1e-6)
    assert plain.contact_count == renumbered.contact_count
    assert renumbered.observables()["dissipated_energy"] == pytest.approx(
        plain.observables()["dissipated_energy"], rel=1e-9
    )


@pytest.mark.filterwarnings("ignore::granflow.profiling.ProfileWarning")
def test_renumbered_run_resumes_bit_for_bit(renumbering, tmp_path):
    cfg = SceneConfig.model_validate(SMALL)
    whole, part = tmp_path / "whole.h5", tmp_path / "part.h5"
    simulate(cfg, whole, run=RunSettings(t_end=0.3, frame_interval=0.05, seed=5))
    simulate(cfg, part, run=RunSettings(t_end=0.13, frame_interval=0.05, seed=5))
    simulate(cfg, part, run=RunSettings(t_end=0.3, frame_interval=0.05, seed=5), resume=part)
    with h5py.File(whole, "r") as a, h5py.File(part, "r") as b:
        assert "order" in a["checkpoint/state"]
        for key in (
            "particles/all/position/value",
            "particles/all/velocity/value",
            "particles/all/omega/value",
            "particles/all/id/value" if "value" in a["particles/all/id"] else "particles/all/id",
            "observables/dissipated_energy/value",
        ):
            np.testing.assert_array_equal(a[key][()], b[key][()])
        for key in ("x", "v", "w", "order", "base_xi"):
            np.testing.assert_array_equal(
                a[f"checkpoint/state/{key}"][()], b[f"checkpoint/state/{key}"][()]
            )
