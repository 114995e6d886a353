"""Stress and couple-stress profiles from frames (granflow.profiling with granflow.stress):
kinetic parts, the weight above, contact parts from a reader's contacts or an engine's layer
sums, against the independent reference of tests/stress/reference.py; a static pile, exactly;
bad input."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from granflow.constitutive import balances
from granflow.data import SceneMeta
from granflow.profiling import LayerAccumulator, ProfileSettings, ProfilingError
from granflow.stress import Contacts, LayerContactSums, LayerGrid, contact_layer_sums

from . import reference as ref
from .scenes import random_frame, settled_pile

SCENE = SceneMeta(sin_theta=0.3, g=1.0)


def profile(frames, settings=None, scene=SCENE):
    acc = LayerAccumulator(settings or ProfileSettings(), scene)
    for fr in frames:
        acc.add(fr)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # one frame: no error bars
        return acc.result(), acc


def _contacts(frame, rng, k=60):
    n_flow = int((~frame.fixed).sum())
    i = rng.integers(0, n_flow, k)
    j = rng.integers(0, frame.n_particles, k)
    branch = frame.position[j] - frame.position[i]
    return Contacts(i, j, branch, rng.normal(0, 3.0, (k, 2)), rng.normal(0, 1, k),
                    rng.normal(0, 1, k))  # fmt: skip


def test_kinetic_parts_and_weight_match_the_reference_on_one_frame():
    fr = random_frame(1)
    ps, acc = profile([fr], ProfileSettings(n_layers=6))  # particles above the top count in W
    grid = acc.layer_grid(fr)
    want = ref.kinetic_stress(fr, grid.y_lo, grid.width, 6)
    for ij in ("xx", "xy", "yy"):
        np.testing.assert_allclose(ps.fields[f"stress_{ij}_kinetic"].mean, want[ij],
                                   rtol=1e-12, atol=1e-14, err_msg=ij)  # fmt: skip
    np.testing.assert_allclose(ps.fields["couple_stress_yz_kinetic"].mean, want["couple_yz"],
                               rtol=1e-12, atol=1e-14)  # fmt: skip
    np.testing.assert_allclose(
        ps.fields["weight_above"].mean, ref.weight_above(fr, grid.y_lo, grid.width, 6), rtol=1e-13
    )
    # the old compressive kinetic stress is the same tensor with the other sign (it is left out
    # of layers with fewer than min_samples particles; sums per area are not, docs/profiles.md)
    old = ps.valid("kinetic_stress_yy")
    assert old.sum() >= 3 and ps.valid("stress_yy_kinetic").all()
    np.testing.assert_allclose(
        ps.fields["kinetic_stress_yy"].mean[old],
        -ps.fields["stress_yy_kinetic"].mean[old],
        rtol=1e-14,
    )
    assert "stress_yy" not in ps.fields  # no contacts: no totals


def test_contact_parts_totals_and_balances_from_a_readers_contacts():
    rng = np.random.default_rng(4)
    fr = random_frame(2)
    fr.contacts = _contacts(fr, rng)
    ps, acc = profile([fr])
    grid = acc.layer_grid(fr)
    L = ps.y.size
    found = [ref.Contact(int(a), int(b), tuple(br), tuple(f), float(t1), float(t2)) for
             a, b, br, f, t1, t2 in zip(fr.contacts.i, fr.contacts.j, fr.contacts.branch,
                                        fr.contacts.force, fr.contacts.torque_i,
                                        fr.contacts.torque_j, strict=True)]  # fmt: skip
    want = ref.layer_stress(fr, found, grid.y_lo, grid.width, L)
    kin = ref.kinetic_stress(fr, grid.y_lo, grid.width, L)
    f = ps.fields
    for ij in ("xx", "xy", "yx", "yy"):
        np.testing.assert_allclose(f[f"stress_{ij}_contact"].mean, want[ij], atol=1e-12)
        k = kin["xy" if ij == "yx" else ij]
        np.testing.assert_allclose(f[f"stress_{ij}"].mean, want[ij] + k, atol=1e-12)
    np.testing.assert_allclose(f["couple_stress_yz"].mean, want["couple_yz"] + kin["couple_yz"],
                               atol=1e-12)  # fmt: skip
    np.testing.assert_allclose(f["stress_antisymmetric"].mean, want["xy"] - want["yx"],
                               atol=1e-12)  # fmt: skip
    W = ref.weight_above(fr, grid.y_lo, grid.width, L)
    b = balances(ps)
    np.testing.assert_allclose(b["yx"].residual, want["yx"] + kin["xy"] - 0.3 * W, atol=1e-12)
    np.testing.assert_allclose(b["yy"].residual, want["yy"] + kin["yy"] + SCENE.cos_theta * W,
                               atol=1e-12)  # fmt: skip
    asym = want["xy"] - want["yx"]
    above = np.concatenate([np.cumsum(asym[::-1])[::-1][1:], [0.0]])
    np.testing.assert_allclose(
        b["spin"].residual,
        want["couple_yz"] + kin["couple_yz"] - (above + want["asym_ramp"]),
        atol=1e-12,
    )


def test_an_engines_layer_sums_give_the_same_profiles_as_its_contacts():
    rng = np.random.default_rng(5)
    frames = [random_frame(s) for s in range(3, 9)]
    acc = LayerAccumulator(ProfileSettings(), SCENE)
    grid = acc.layer_grid(frames[0])
    with_sums = []
    for fr in frames:
        fr.contacts = _contacts(fr, rng)
        engine = random_frame(fr.step)
        # an engine integrates over its interval: sums × duration, averaged back by the profiler
        sums = contact_layer_sums(fr.contacts, fr.position[:, 1], grid)
        engine.layer_contacts = LayerContactSums(grid, 0.25 * sums, 0.25)
        with_sums.append(engine)
    a, _ = profile(frames)
    b, _ = profile(with_sums)
    assert a.y.size == b.y.size
    for name, field in a.fields.items():
        np.testing.assert_allclose(b.fields[name].mean, field.mean, rtol=1e-12, atol=1e-13,
                                   err_msg=name)  # fmt: skip


def test_a_static_pile_carries_its_weight_exactly():
    fr, meta, law = settled_pile(0.0)
    assert np.abs(fr.velocity).max() < 1e-3  # at rest
    found = ref.contacts(fr, law)
    fr.contacts = ref.as_contacts(found)
    ps, _ = profile([fr], scene=meta)
    b = balances(ps)
    loaded = ps.fields["weight_above"].mean > 0.05
    assert loaded.sum() >= 5
    # S_yy = -W in every layer, to the pile's residual motion (dashpots of 1e-4 velocities)
    assert np.max(b["yy"].relative[loaded]) < 1e-4
    np.testing.assert_allclose(ps.fields["stress_yx"].mean[loaded], 0.0, atol=1e-3)
    # central forces: the stress is symmetric
    np.testing.assert_allclose(ps.fields["stress_xy"].mean, ps.fields["stress_yx"].mean,
                               atol=1e-12)  # fmt: skip


def test_bad_contact_input_is_refused_clearly():
    rng = np.random.default_rng(7)
    frames = [random_frame(s) for s in range(2)]
    frames[0].contacts = _contacts(frames[0], rng)
    acc = LayerAccumulator(ProfileSettings(), SCENE)
    acc.add(frames[0])
    with pytest.raises(ProfilingError, match="contact forces appear or disappear"):
        acc.add(frames[1])
    bad = random_frame(3)
    bad.contacts = _contacts(bad, rng)
    bad.contacts.i[0] = bad.n_particles + 4
    with pytest.raises(ProfilingError, match="outside the frame"):
        LayerAccumulator(ProfileSettings(), SCENE).add(bad)
    cg = random_frame(4)
    cg.contacts = _contacts(cg, rng)
    with pytest.raises(ProfilingError, match="cg_width"):
        LayerAccumulator(ProfileSettings(cg_width=1.0), SCENE).add(cg)
    shifted = random_frame(5)
    acc = LayerAccumulator(ProfileSettings(), SCENE)
    grid = acc.layer_grid(shifted)
    off = LayerGrid(grid.y_lo + 0.5, grid.width, grid.n_layers)
    shifted.layer_contacts = LayerContactSums(off, np.zeros((4, 6)), 1.0)
    with pytest.raises(ProfilingError, match="engine bug"):
        acc.add(shifted)


def test_a_checkpointed_accumulator_continues_bit_for_bit():
    rng = np.random.default_rng(8)
    frames = [random_frame(s) for s in range(10, 20)]
    for fr in frames:
        fr.contacts = _contacts(fr, rng)
    whole, _ = profile(frames)
    acc = LayerAccumulator(ProfileSettings(), SCENE)
    for fr in frames[:4]:
        acc.add(fr)
    acc = LayerAccumulator.from_state(acc.state(), ProfileSettings(), SCENE)
    for fr in frames[4:]:
        acc.add(fr)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        resumed = acc.result()
    for name, field in whole.fields.items():
        np.testing.assert_array_equal(resumed.fields[name].mean, field.mean, err_msg=name)


def test_an_elastic_gas_has_the_kinetic_pressure_nT_in_every_direction():
    """A gas of elastic frictionless disks between a flat wall and a lid, without gravity, run
    by the built-in engine: in equilibrium the kinetic stress is isotropic, −S_xx = −S_yy = nT
    (equipartition), and shear-free, in every layer; the trace is nT by construction, to the
    ratio estimator's difference (T and n are averaged separately)."""
    from granflow_dem.config import SceneConfig
    from granflow_dem.simulation import Simulation

    cfg = SceneConfig.model_validate({
        "effects": ["normal_contact", "flat_wall", "lid", "periodic_x"],
        "domain": {"length": 30.0}, "particles": {"count": 120, "velocity_std": 1.0},
        "contact": {"e_n": 1.0, "k_n": 1e4}, "wall": {"y": 0.0}, "lid": {"y": 30.0},
    })  # fmt: skip
    sim = Simulation(cfg, seed=2)
    sim.advance(int(20 / sim.dt))  # the initial velocities relax to equilibrium
    acc = LayerAccumulator(ProfileSettings(layer_width=5.0, origin=0.0), sim.scene_meta())
    for _ in range(300):
        sim.advance(int(0.5 / sim.dt))
        acc.add(sim.frame())
    ps = acc.result()
    f = ps.fields
    gas = ps.valid("n") & (f["n"].mean > 0.05)
    assert gas.sum() == 6
    nT = (f["n"].mean * f["T"].mean)[gas]
    for ij in ("xx", "yy"):
        s = f[f"stress_{ij}_kinetic"]
        pull = (-s.mean[gas] - nT) / s.stderr[gas]
        assert np.all(np.abs(pull) < 4), (ij, pull)
    shear = f["stress_xy_kinetic"]
    assert np.all(np.abs(shear.mean[gas] / shear.stderr[gas]) < 4)
    trace = -(f["stress_xx_kinetic"].mean + f["stress_yy_kinetic"].mean)[gas] / 2
    np.testing.assert_allclose(trace, nT, rtol=3e-3)
