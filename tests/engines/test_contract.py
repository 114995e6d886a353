"""One contract every engine plugin honours (as tests/readers/test_contract.py for readers).

The class runs over every installed engine: the built-in ones with a small scene each, any
other with its defaults (an engine's config must have them; examples/granflow-ballistic runs
this file in its own installation, tests/core/test_ballistic_example.py). The stepper is driven
directly, then through the core's run driver, which must give every engine frames, observables,
on-the-fly profiles and, with the ``resume`` capability, a resumed run equal to an
uninterrupted one bit for bit.
"""

from __future__ import annotations

import math

import h5py
import numpy as np
import pytest

from granflow import plugin as registry
from granflow.config import validate
from granflow.driver import simulate
from granflow.run import OnTheFlyProfile, RunSettings
from granflow.trajectory import OBSERVABLES, iter_frames

ENGINES = sorted(registry.available("engine"))
#: small scenes for the built-in engines (their defaults are the paper's 1000-disk slope)
SMALL = {
    # (clipped, as the reproduction runs: the kernels `make install` compiles, with and without
    # the contact stress; another contact option would be a compile of the suite's own)
    "dem": {
        "domain": {"length": 30.0},
        "particles": {"count": 40},
        "contact": {"k_n": 2e4, "clip_normal_force": True},
    },
    "lammps": {"domain": {"length": 30.0}, "particles": {"count": 40}, "contact": {"k_n": 2e4}},
}
STATE_TYPES = (np.ndarray, int, float, str, np.integer, np.floating)


def _needs(name: str) -> None:
    if name == "lammps":
        from granflow_engine_lammps import lammps_available

        if not lammps_available():
            pytest.skip('LAMMPS is not importable (pip install "lammps[mpi]")')


@pytest.mark.parametrize("name", ENGINES)
class TestEngineContract:
    @pytest.fixture
    def engine(self, name):
        _needs(name)
        return registry.get("engine", name)()

    @pytest.fixture
    def config(self, name):
        cls = registry.get("engine", name)
        return validate(cls.Config, SMALL.get(name, {}), source="test", prefix="engine")

    @pytest.fixture
    def started(self, engine, config, tmp_path):
        steppers = []

        def start(seed: int = 3, **options):
            folder = None
            if engine.writes_files:
                folder = tmp_path / f"work-{len(steppers)}"
                folder.mkdir()
            stepper = engine.start(config, seed, workdir=folder, **options)
            steppers.append(stepper)
            return stepper

        yield start
        for stepper in steppers:
            stepper.close()

    def test_is_an_engine_with_metadata(self, name):
        cls = registry.get("engine", name)
        assert issubclass(cls, registry.Engine) and cls.name == name
        assert cls.description or cls.__doc__
        cls.Config()  # every key has a default: [engine] kind = NAME alone is a scene

    def test_plan_and_time_step_come_without_starting(self, engine, config, started):
        lines = engine.plan(config, 3)
        assert lines and all(isinstance(line, str) for line in lines)
        assert engine.time_step(config, 3) == started(3).dt > 0

    def test_a_started_scene_is_at_step_zero_with_a_consistent_frame(self, started):
        stepper = started()
        assert stepper.step == 0 and stepper.time == 0.0
        frame = stepper.frame()
        n = frame.position.shape[0]
        assert frame.step == 0 and frame.position.shape == frame.velocity.shape == (n, 2)
        for array in (frame.diameter, frame.mass, frame.fixed):
            assert array.shape == (n,)
        assert frame.ids is None or np.unique(frame.ids).size == n
        assert (~np.asarray(frame.fixed, bool)).any(), "a scene without flowing particles"
        meta = stepper.scene_meta()
        assert meta.g > 0 and meta.diameter > 0 and meta.mass > 0
        assert -1 <= meta.sin_theta <= 1

    def test_advance_takes_exactly_n_steps_and_frames_are_snapshots(self, started):
        stepper = started()
        first = stepper.frame()
        before = first.position.copy(), first.velocity.copy()
        stepper.advance(7)
        assert stepper.step == 7 and stepper.time == pytest.approx(7 * stepper.dt, rel=1e-15)
        np.testing.assert_array_equal(first.position, before[0])  # untouched by the step
        np.testing.assert_array_equal(first.velocity, before[1])
        later = stepper.frame()
        assert later.step == 7 and later.position.shape == first.position.shape
        np.testing.assert_array_equal(later.fixed, first.fixed)
        flowing = ~np.asarray(first.fixed, bool)
        assert not np.array_equal(later.position[flowing], first.position[flowing])

    def test_observables_are_known_finite_and_always_the_same(self, started):
        stepper = started()
        names = set(stepper.observables())
        assert names <= set(OBSERVABLES)
        stepper.advance(5)
        values = stepper.observables()
        assert set(values) == names
        assert all(math.isfinite(v) for v in values.values())

    def test_the_same_seed_gives_the_same_run(self, started):
        a, b = started(5), started(5)
        a.advance(30)
        b.advance(10)
        b.advance(20)  # where the run is cut into calls does not matter
        np.testing.assert_array_equal(a.frame().position, b.frame().position)
        np.testing.assert_array_equal(a.frame().velocity, b.frame().velocity)

    def test_restore_continues_bit_for_bit(self, engine, started):
        if "resume" not in engine.capabilities:
            pytest.skip(f"{engine.name} does not declare the resume capability")
        a = started()
        a.advance(20)
        state = a.state()
        assert all(isinstance(v, STATE_TYPES) for v in state.values()), state
        a.advance(25)
        b = started()
        b.restore({k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in state.items()})
        assert b.step == 20
        b.advance(25)
        np.testing.assert_array_equal(a.frame().position, b.frame().position)
        np.testing.assert_array_equal(a.frame().velocity, b.frame().velocity)

    def test_contact_sums_are_on_the_grid_asked_for_and_finite(self, engine, started):
        if "contact_stress" not in engine.capabilities:
            pytest.skip(f"{engine.name} does not declare the contact_stress capability")
        from granflow.stress import N_CONTACT, LayerContactSums, LayerGrid

        grid = LayerGrid(-0.5, 1.0, 12)
        # told at the start that the run measures it (as the run driver tells it), or not
        announced = frozenset({"contact_stress"})
        measured = []
        for stepper in (started(), started(measures=announced)):
            stepper.measure_contacts(grid)
            stepper.advance(400)
            sums = stepper.contact_sums()
            assert isinstance(sums, LayerContactSums) and sums.grid.same_as(grid)
            assert sums.sums.shape[1] == N_CONTACT and sums.duration >= 0
            assert np.all(np.isfinite(sums.sums))
            if sums.duration > 0:  # integrated since the last call: stepping again restarts
                assert sums.duration == pytest.approx(400 * stepper.dt, rel=1e-12)
            measured.append((sums.sums, stepper.frame().position))
        for plain, told in zip(*measured, strict=True):
            np.testing.assert_array_equal(told, plain)

    @pytest.mark.filterwarnings("ignore::granflow.profiling.ProfileWarning")  # a short window
    def test_the_run_driver_writes_a_run_file_and_resumes_it(self, engine, config, tmp_path):
        dt = engine.time_step(config, 3)

        def run(t_end: float) -> RunSettings:
            return RunSettings(t_end=t_end, frame_interval=20 * dt, seed=3)

        profile = None
        if "on_the_fly_profiles" in engine.capabilities:
            section = {"sample_interval": 10 * dt, "origin": 0.0}
            profile = OnTheFlyProfile.from_section(section, source="test")
        whole = tmp_path / "whole.h5"
        summary = simulate(engine, config, whole, run=run(200 * dt), profile=profile)
        assert summary["steps"] == 200 and summary["seed"] == 3
        frames = list(iter_frames(whole))
        assert [f.step for f in frames] == list(range(0, 201, 20))
        with h5py.File(whole, "r") as f:
            assert f.attrs["status"] == "complete"
            assert f["parameters"].attrs["engine"] == engine.name
            assert (profile is not None) == ("profiles" in f)
            assert ("checkpoint" in f) == ("resume" in engine.capabilities)
        if "resume" not in engine.capabilities:
            return
        part = tmp_path / "part.h5"
        simulate(engine, config, part, run=run(90 * dt), profile=profile)
        simulate(engine, config, part, run=run(200 * dt), profile=profile, resume=part)
        with h5py.File(whole, "r") as a, h5py.File(part, "r") as b:
            for key in ("particles/all/position/value", "particles/all/velocity/value"):
                np.testing.assert_array_equal(a[key][()], b[key][()])
            for name in a["observables"]:
                key = f"observables/{name}/value"
                np.testing.assert_array_equal(a[key][()], b[key][()])
            if profile is not None:
                key = "profiles/layers/u/mean"
                np.testing.assert_array_equal(a[key][()], b[key][()])


def test_an_engine_whose_start_predates_measures_is_started_as_before():
    """The run driver announces what a run will measure through ``Engine.start_measuring``:
    an engine whose ``start`` takes ``measures`` gets it, one written without the parameter
    (a plugin from before it) is started exactly as before, with no error."""

    class Announced(registry.Engine):
        name = "announced"

        def start(self, config, seed, *, workdir=None, measures=frozenset()):
            return ("announced", config, seed, workdir, measures)

    class Plain(registry.Engine):
        name = "plain"

        def start(self, config, seed, *, workdir=None):
            return ("plain", config, seed, workdir)

    told = frozenset({"contact_stress"})
    announced = Announced().start_measuring("c", 1, told, workdir="w")
    assert announced == ("announced", "c", 1, "w", told)
    assert Plain().start_measuring("c", 1, told, workdir="w") == ("plain", "c", 1, "w")
    assert Announced().start_measuring("c", 1, frozenset()) == (
        "announced", "c", 1, None, frozenset()
    )  # fmt: skip
