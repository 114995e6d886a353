"""The built-in DEM engine measures the contact part of the stress and couple stress in its
kernel (the CONTACT_STRESS flag, plugins/granflow_dem/kernel/stress.py), at the step the run
samples:

- its per-layer sums are the split of the contacts that the independent reference of
  tests/stress/reference.py finds by brute force in the same state (positions, and the springs
  of the state; an elastic scene, so the force is the documented law of the positions);
- measuring never moves a particle: positions, spins and springs bit for bit as without it;
- through the run driver (``[profile] contact_stress = true``) a pile at rest on a slope
  carries its weight exactly, S_yx = sin θ W and S_yy = −cos θ W in every layer, and a run
  resumed from a checkpoint ends with the profiles of an uninterrupted one, bit for bit.

Two kernels are compiled here beyond the suite's and `make install`'s (the elastic scene with
and without the flag); the steady flows are in test_dem_flow.py (slow)."""

from __future__ import annotations

import collections
import warnings

import h5py
import numpy as np
import pytest
from granflow_dem import RunSettings, simulate
from granflow_dem.config import SceneConfig
from granflow_dem.engine import DEMEngine, OnTheFlyProfile
from granflow_dem.simulation import Simulation

from granflow.profiling import ProfileSettings
from granflow.schema import read_profiles
from granflow.stress import CONTACT_COLUMNS, LayerGrid, contact_layer_sums

from . import reference as ref
from .balance import assert_pile_carries_its_weight

#: frictional, rotating disks on a regular bumpy base under a lid, elastic (e_n = 1: no
#: dashpots, so a state's forces are the law of its positions and springs alone) and without
#: the onset quadrature (the reference writes the plain law)
ELASTIC = {
    "effects": ["gravity", "normal_contact", "tangential_friction", "rotation", "bumpy_base",
                "periodic_x", "lid"],
    "domain": {"length": 12.0},
    "gravity": {"sin_theta": 0.3},
    "particles": {"count": 60, "packing": 0.5, "polydispersity": 0.2, "velocity_std": 3.0},
    "contact": {"e_n": 1.0, "k_n": 1e4, "mu": 0.3, "onset_quadrature": False},
    "base": {"layout": "regular", "diameter": 1.0, "spacing": 1.0},
    "lid": {"y": 11.5},
}  # fmt: skip
#: an odd grid: not aligned with the base, narrower than a disk, lower than the pile (the
#: kernel measures as many more layers as reach the top particle)
GRID = LayerGrid(y_lo=0.25, width=0.7, n_layers=4)


def elastic(**contact) -> SceneConfig:
    return SceneConfig.model_validate({**ELASTIC, "contact": {**ELASTIC["contact"], **contact}})


def springs(sim: Simulation) -> dict:
    """The springs of the state in the reference's keys (frame indices; the regular base's
    disks follow every other particle in a frame)."""
    s, n_total = sim.state, sim.n_total
    out = {(int(i), int(j)): float(xi) for i, j, xi in zip(s.pair_i, s.pair_j, s.pair_xi,
                                                         strict=True) if xi != 0.0}  # fmt: skip
    for i, q in zip(*np.nonzero(s.base_j >= 0), strict=True):
        out[(int(i), n_total + int(s.base_j[i, q]))] = float(s.base_xi[i, q])
    out.update({(int(i), "lid"): float(xi) for i, xi in enumerate(s.lid_xi) if xi != 0.0})
    return out


def reference_sums(sim: Simulation, n_layers: int):
    """(contacts found, their sums by granflow.stress, their sums by the reference's own
    method of planes) for the simulation's current state."""
    n = sim.numbers
    law = ref.Law(k_n=n.k_n, e_n=1.0, k_t=n.k_t, mu=n.mu, springs=springs(sim))
    frame = sim.frame()
    found = ref.contacts(frame, law, lid_y=sim.config.lid.y)
    grid = LayerGrid(GRID.y_lo, GRID.width, n_layers)
    split = contact_layer_sums(ref.as_contacts(found), frame.position[:, 1], grid)
    planes = ref.layer_stress(frame, found, grid.y_lo, grid.width, n_layers)
    area = float(frame.box.length[0]) * grid.width
    by_planes = np.column_stack([planes[c] * area for c in CONTACT_COLUMNS])
    return found, split, by_planes


def test_the_kernels_sums_are_the_split_of_the_contacts_found_independently():
    sim = Simulation(elastic(), seed=3)
    sim.measure_contacts(GRID)
    kinds = collections.Counter()
    for steps in (0, 1, 7, *[499] * 100):
        sim.advance(steps)
        got = sim.contact_sums()
        assert got.duration == 0.0 and got.grid == GRID
        sums = got.sums
        assert sums.shape[0] > GRID.n_layers  # grown to the top of the pile
        found, split, by_planes = reference_sums(sim, sums.shape[0])
        kinds.update("pair" if 0 <= c.j < sim.n_total else "base" if c.j >= 0 else "lid"
                     for c in found)  # fmt: skip
        scale = np.abs(split).max() + 1e-300  # (the first state has no contact yet)
        np.testing.assert_allclose(sums, split, rtol=0, atol=1e-12 * scale, err_msg=str(steps))
        np.testing.assert_allclose(sums, by_planes, rtol=0, atol=1e-9 * scale)
    assert kinds["pair"] > 100 and kinds["base"] > 20 and kinds["lid"] >= 1, kinds


def test_integrated_sums_are_the_contacts_of_every_measured_state_added_up():
    """Integrated over every third step (profile.contact_stress_interval), in calls of any
    length: the time average is the mean of the independent reference's split over exactly
    those states, and the call boundaries change no bit."""
    every, start, span = 3, 2000, 60
    calls, whole, plain = (Simulation(elastic(), seed=3) for _ in range(3))
    for sim in (calls, whole):
        sim.measure_contacts(GRID, every)
    for sim in (calls, whole, plain):
        sim.advance(start)
    calls.contact_sums(), whole.contact_sums()  # (the integration starts again here)
    found = []
    for step in range(start + 1, start + span + 1):
        plain.advance(1)  # the same states (measuring never moves a particle)
        if step % every == 0:
            found.append(reference_sums(plain, 24)[1])
    for steps in (5, 7, 11, 1, 36):
        calls.advance(steps)
    whole.advance(span)
    got, once = calls.contact_sums(), whole.contact_sums()
    assert len(found) == span // every
    np.testing.assert_array_equal(got.sums, once.sums)  # the call boundaries: no bit
    assert got.duration == pytest.approx(span * calls.dt, rel=1e-12)
    mean, expected = got.mean(), np.mean(found, axis=0)
    layers = mean.shape[0]
    assert GRID.n_layers < layers < expected.shape[0] and not expected[layers:].any()
    scale = np.abs(expected).max()
    np.testing.assert_allclose(mean, expected[:layers], rtol=0, atol=1e-12 * scale)
    # the next call starts again from zero: an average over the next 60 steps alone
    calls.advance(span)
    later = calls.contact_sums()
    assert later.duration == pytest.approx(span * calls.dt, rel=1e-12)
    assert not np.allclose(later.mean()[:layers], mean)


def test_measuring_never_moves_a_particle():
    """A dissipative scene with and without the measurement, cut into calls alike; and built
    for it from the start (``contact_stress``, as a run that measures it is: its prime runs
    the measuring kernel), with the same sums as the one switched to it after its prime. One
    more is built for it but steps without a grid first, as a run does until the sample
    before its profile window: from the call it is given one, its integrated sums are those
    of the simulation that integrated from the start (whose sums are taken after each call)."""
    cfg = elastic(e_n=0.7)
    off, on, integrated = (Simulation(cfg, seed=5) for _ in range(3))
    built, late = (Simulation(cfg, seed=5, contact_stress=True) for _ in range(2))
    with pytest.raises(RuntimeError, match="measure_contacts"):  # (it has no grid yet)
        late.contact_sums()
    for sim in (on, built):
        sim.measure_contacts(GRID)
    integrated.measure_contacts(GRID, 7)
    assert on.flags.contact_stress and built.flags.contact_stress and not off.flags.contact_stress
    np.testing.assert_array_equal(built.contact_sums().sums, on.contact_sums().sums)  # step 0
    measured = late_compared = 0
    for call, steps in enumerate((1, 13, 400, 3000, 3000, 9000, 9000)):
        if call == 3:
            late.measure_contacts(GRID, 7)
        for sim in (off, on, integrated, built, late):
            sim.advance(steps)
        sums = on.contact_sums().sums
        measured += np.abs(sums).max() > 0
        np.testing.assert_array_equal(built.contact_sums().sums, sums)
        if steps >= 7:
            expected = integrated.contact_sums()
            measured += np.abs(expected.sums).max() > 0
            if call >= 3:
                given = late.contact_sums()
                np.testing.assert_array_equal(given.sums, expected.sums)
                assert given.duration == expected.duration > 0
                late_compared += 1
    assert measured >= 6 and late_compared == 4
    for sim in (on, integrated, built, late):
        for name, arr in off.state.arrays().items():
            np.testing.assert_array_equal(sim.state.arrays()[name], arr, err_msg=name)
        assert sim.state.totals == off.state.totals and sim.contact_count > 0


#: the contact options of the reproduction (clipped, granflow/presets/mn01_paper.toml) in the
#: MN01-effect scenes below: `make install` compiles that kernel, with the contact stress
#: measured; the engine's default (unclipped) would be a compile of this file's own
CLIPPED = {"clip_normal_force": True}


def _profile(interval: float, every: float | None = None, **window) -> OnTheFlyProfile:
    return OnTheFlyProfile(
        sample_interval=interval,
        contact_stress=True,
        contact_stress_interval=every,
        settings=ProfileSettings(layer_width=1.0, **window),
    )


def test_a_dem_pile_at_rest_on_a_slope_carries_its_weight_exactly(tmp_path):
    """80 polydisperse frictional disks (the MN01 effects) settled on a bumpy slope,
    sin θ = 0.2, profiled with the contact stress over ten states at rest."""
    cfg = SceneConfig.model_validate({
        "domain": {"length": 12.0}, "gravity": {"sin_theta": 0.2},
        "particles": {"count": 80, "packing": 0.5, "polydispersity": 0.2},
        "contact": {"e_n": 0.2, "k_n": 1e4, **CLIPPED},
        "base": {"layout": "regular", "diameter": 1.0, "spacing": 1.0},
    })  # fmt: skip
    out = tmp_path / "pile.h5"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a pile at rest: no fluctuations to block-average
        simulate(cfg, out, run=RunSettings(t_end=160.0, frame_interval=0, seed=3),
                 profile=_profile(1.0, t_start=150.0, t_end=160.0))  # fmt: skip
    ps = read_profiles(out)
    b, loaded = assert_pile_carries_its_weight(ps, rel=1e-6, layers=6)
    # spin: exact but for the lever arm of the torques (docs/profiles.md, δ/r ~ 1e-3)
    couple = np.max(np.abs(ps.fields["couple_stress_yz"].mean))
    assert np.max(np.abs(b["spin"].residual[loaded])) < 3e-3 * couple


@pytest.mark.parametrize(
    ("every", "cut"), [(0.02, 0.2), (None, 0.21)], ids=["sampled states", "integrated"]
)
def test_resumed_contact_stress_profiles_equal_uninterrupted_ones(tmp_path, every, cut):
    """A run cut at a checkpoint and resumed: the same profiles, contact parts included, bit
    for bit; and the same positions as a run that does not measure. Measured at the sampled
    states alone (an interval of one sample), or integrated (the engine's default), with the
    cut inside a sample interval, so that the checkpoint carries half an interval's sums."""
    cfg = SceneConfig.model_validate({"domain": {"length": 40.0}, "particles": {"count": 80},
                                      "contact": {"k_n": 2e4, **CLIPPED}})  # fmt: skip
    run = RunSettings(t_end=0.4, frame_interval=0.1, seed=4)
    whole, part, plain = tmp_path / "whole.h5", tmp_path / "part.h5", tmp_path / "plain.h5"
    profile = _profile(0.02, every)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a 0.4 τ run: too short for its error bars
        simulate(cfg, whole, run=run, profile=profile)
        simulate(cfg, part, run=run.model_copy(update={"t_end": cut}), profile=profile)
        with h5py.File(part) as f:
            assert (f["checkpoint/state"].attrs["contact_sums_steps"] > 0) == (every is None)
        simulate(cfg, part, run=run, profile=profile, resume=part)
        simulate(cfg, plain, run=run, profile=profile.model_copy(update={"contact_stress": False}))
    a, b = read_profiles(whole), read_profiles(part)
    assert a.n_frames == b.n_frames == 21
    contact = [name for name in a.fields if name.endswith("_contact")]
    assert len(contact) == 5 and np.nanmax(np.abs(a.fields["stress_yy_contact"].mean)) > 0
    for name, field in a.fields.items():
        np.testing.assert_array_equal(b.fields[name].mean, field.mean, err_msg=name)
    with h5py.File(whole) as f, h5py.File(plain) as g:
        key = "particles/all/position/value"
        np.testing.assert_array_equal(f[key][()], g[key][()])


def test_a_run_that_measures_the_contact_stress_uses_that_kernel_alone(tmp_path, monkeypatch):
    """The run driver (and `granflow compile`'s warm-up) tell the engine at the start that
    the contact stress will be measured, so the simulation is built on the measuring kernel:
    the kernel without it is never asked for, compiled or loaded."""
    from granflow_dem import simulation as S

    from granflow.compile_notice import warm_kernels

    original, asked = S.kernels_for, []

    def recording(flags):
        asked.append(flags)
        return original(flags)

    monkeypatch.setattr(S, "kernels_for", recording)
    cfg = SceneConfig.model_validate({"domain": {"length": 40.0}, "particles": {"count": 80},
                                      "contact": {"k_n": 2e4, **CLIPPED}})  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a 0.1 τ run: too short for its error bars
        simulate(cfg, tmp_path / "run.h5", run=RunSettings(t_end=0.1, frame_interval=0.1, seed=4),
                 profile=_profile(0.02))  # fmt: skip
    warm_kernels(DEMEngine(), cfg, 4, None, contact_stress=True)
    assert len(asked) >= 2 and all(flags.contact_stress for flags in asked), asked
    assert read_profiles(tmp_path / "run.h5").fields["stress_yy_contact"].mean.any()


def test_a_resume_that_would_measure_the_contact_stress_otherwise_is_refused(tmp_path):
    """A profile of one kind of contact sample: a run integrated by default, resumed asking for
    the sampled states alone, is refused before anything is written (the message says the value
    that continues it); a checkpoint without the record (as granflow wrote before 17 Dec 2026)
    is refused unless the interval is said, and then continues."""
    from granflow.errors import ConfigError

    cfg = SceneConfig.model_validate({"domain": {"length": 40.0}, "particles": {"count": 80},
                                      "contact": {"k_n": 2e4, **CLIPPED}})  # fmt: skip
    run = RunSettings(t_end=0.4, frame_interval=0.1, seed=4)
    part = tmp_path / "part.h5"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a 0.4 τ run: too short for its error bars
        simulate(cfg, part, run=run.model_copy(update={"t_end": 0.21}), profile=_profile(0.02))
        with h5py.File(part) as f:
            recorded = int(f["checkpoint"].attrs["contact_stress_every"])
        dt = DEMEngine().time_step(cfg, 4)
        assert recorded == max(4, round(0.005 / dt)) > 1  # the default, 0.005 τ
        before = part.read_bytes()
        with pytest.raises(ConfigError, match="contact_stress_interval") as refused:
            simulate(cfg, part, run=run, profile=_profile(0.02, 0.02), resume=part)
        message = str(refused.value)
        assert f"integrated over every {recorded}th step" in message
        assert f"contact_stress_interval = {recorded * dt:g}" in message
        assert part.read_bytes() == before
        with h5py.File(part, "r+") as f:  # the record as a file from before it lacks it
            del f["checkpoint"].attrs["contact_stress_every"]
        with pytest.raises(ConfigError, match="does not record how its contact stress"):
            simulate(cfg, part, run=run, profile=_profile(0.02), resume=part)
        simulate(cfg, part, run=run, profile=_profile(0.02, recorded * dt), resume=part)
    assert read_profiles(part).n_frames == 21


def test_a_state_without_measured_sums_or_too_high_for_them_is_refused():
    from granflow.errors import NumericalError

    sim = Simulation(elastic(), seed=3)
    with pytest.raises(RuntimeError, match="before measure_contacts"):
        sim.contact_sums()
    sim.advance(10)
    sim.measure_contacts(GRID)
    with pytest.raises(RuntimeError, match="no contact sums measured at step 10"):
        sim.contact_sums()  # (measured at the end of each advance: none since)
    sim.measure_contacts(GRID, 7)
    sim.advance(3)
    with pytest.raises(RuntimeError, match="integrated over every 7th step"):
        sim.contact_sums()  # (steps 11-13: none of them is measured)
    # a grid so fine that the pile's top lies more than 2^16 layers up: a clear error, not an
    # allocation of that size
    sim = Simulation(elastic(), seed=3)
    with pytest.raises(NumericalError, match="layers above the profile's lowest layer"):
        sim.measure_contacts(LayerGrid(0.0, 1e-4, 4))


@pytest.mark.parametrize(
    ("section", "message"),
    [
        ({"contact_stress_interval": 0.1}, "set profile.contact_stress = true or unset it"),
        ({"contact_stress": True, "contact_stress_interval": 0.6}, "give a value <= sample_i"),
        ({"contact_stress": True, "contact_stress_interval": 0}, "greater than 0"),
    ],
)
def test_a_contact_stress_interval_that_cannot_be_measured_is_refused(section, message):
    from granflow.errors import ConfigError
    from granflow.run import OnTheFlyProfile as Profile

    with pytest.raises(ConfigError, match=message) as err:
        Profile.from_section({"sample_interval": 0.5, **section}, source="scene.toml")
    assert "profile.contact_stress_interval" in str(err.value)


def test_an_engine_that_cannot_integrate_the_contact_stress_says_so():
    """The LAMMPS engine measures the sampled state only: asked to integrate, a clear error
    before anything runs, naming the field and the capability."""
    from granflow_engine_lammps import LammpsConfig, LammpsEngine

    from granflow.driver import RunDriver
    from granflow.errors import ConfigError

    engine = LammpsEngine()
    assert "integrated_contact_stress" not in engine.capabilities
    with pytest.raises(ConfigError, match="'integrated_contact_stress' capability") as err:
        RunDriver(engine, LammpsConfig(), profile=_profile(0.5, 0.1))
    assert "profile.contact_stress_interval" in str(err.value)


def test_reproduce_measures_the_contact_stress_wherever_the_engine_can():
    """`granflow reproduce` runs its preset with `profile.contact_stress = true` when the engine
    can measure it in this process (the report's "constitutive law, measured"), keeps an
    explicit setting, and leaves it off for an engine that runs the scene in one piece."""
    from granflow.reproduce.pipeline import resolve_preset

    assert resolve_preset("quick").profile.contact_stress  # the built-in engine
    assert resolve_preset("paper").profile.contact_stress
    assert not resolve_preset("quick", ("profile.contact_stress=false",)).profile.contact_stress
    lammps = ('engine.kind="lammps"',)
    assert resolve_preset("quick", lammps).profile.contact_stress  # one rank, in this process
    ranks = resolve_preset("quick", (*lammps, "engine.mpi_ranks=2"))  # replayed from dumps
    assert not ranks.profile.contact_stress
