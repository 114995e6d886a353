"""The bench's flow (granflow.bench.flow) on a tiny box: the long run is cached, and the steady
flow started through the engine contract (a particle file, ``Engine.start``) is the engine's own
simulation of those particles, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from granflow.bench import flow

TINY = flow.BenchScene(count=20, t_settle=1.0, t_end=2.0)


@pytest.fixture
def tiny(monkeypatch):
    monkeypatch.setattr(flow, "QUICK_SCENE", TINY)


def test_the_long_run_is_made_once(tiny, monkeypatch):
    import granflow.driver

    path = flow.long_run(True)
    assert path.exists() and path.parent == flow.cache_dir()

    def no_second_run(*args, **kwargs):
        raise AssertionError("the cached run was simulated again")

    monkeypatch.setattr(granflow.driver, "simulate", no_second_run)
    assert flow.long_run(True) == path


def test_the_steady_flow_through_the_engine_contract_is_the_engines_own(tiny):
    from granflow_dem.scene import Particles
    from granflow_dem.simulation import Simulation

    frame = flow.steady_frame(True)
    assert frame.time == pytest.approx(TINY.t_settle, abs=1e-3)  # the step nearest to it
    flowing = ~np.asarray(frame.fixed, bool)
    n = int(flowing.sum())
    assert n == TINY.count
    parts = Particles(
        frame.position[flowing], frame.velocity[flowing], frame.omega[flowing],
        frame.diameter[flowing], n, np.arange(n),
    )  # fmt: skip
    config = flow.scene_config(TINY.count, particles={"initial_overlap": "allow"})
    direct = Simulation(config, seed=flow.SEED, particles=parts)
    with flow.flow_stepper(True) as stepper:
        assert stepper.dt == direct.dt
        start = stepper.frame()
        np.testing.assert_array_equal(start.position[~start.fixed], frame.position[flowing])
        for _ in range(2):
            stepper.advance(400)
            direct.advance(400)
            got, want = stepper.frame(), direct.frame()
            assert got.step == want.step == stepper.step
            for name in ("position", "velocity", "omega", "diameter", "fixed"):
                np.testing.assert_array_equal(getattr(got, name), getattr(want, name), name)


def test_seconds_per_tau_times_the_steady_flow(tiny):
    seconds = flow.seconds_per_tau(True, n_c=10.0)
    assert np.isfinite(seconds) and seconds > 0
