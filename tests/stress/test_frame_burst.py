"""`run.frame_start`: a run that only accumulates profiles stores a short burst of frames at its
end (the reproduction's picture of the flow), through the core's schedule and run driver."""

from __future__ import annotations

import numpy as np
import pytest

from granflow.run import RunSettings, Schedule
from granflow.trajectory import frame_count, iter_frames


def test_the_schedule_stops_for_frames_only_from_frame_start():
    run = RunSettings(t_end=10.0, frame_interval=1.0, frame_start=6.5, observable_interval=4.0)
    s = Schedule.of(run, None, 0.5)
    assert s.frame_start_step == 13
    stops, step = [], 0
    while step < s.end_step:
        step = s.next_stop(step, 10_000)
        stops.append(step)
    assert stops == [8, 14, 16, 18, 20]  # observables at 4 and 8 τ, frames at 7, 8, 9, 10 τ
    assert [k for k in range(21) if s.frame_due(k)] == [14, 16, 18, 20]


def test_a_run_stores_frames_only_from_frame_start(tmp_path):
    from granflow_dem import simulate
    from granflow_dem.config import SceneConfig

    cfg = SceneConfig.model_validate({
        "effects": ["gravity", "normal_contact", "bumpy_base", "periodic_x"],
        "domain": {"length": 10.0}, "particles": {"count": 10},
        "contact": {"k_n": 1e4}, "base": {"layout": "regular"},
    })  # fmt: skip
    path = tmp_path / "run.h5"
    simulate(cfg, path, run=RunSettings(t_end=2.0, frame_interval=0.25, frame_start=1.3, seed=1))
    assert frame_count(path) == 3
    times = [f.time for f in iter_frames(path)]
    np.testing.assert_allclose(times, [1.5, 1.75, 2.0], atol=1e-3)


@pytest.mark.parametrize("start", [-1.0])
def test_a_negative_frame_start_is_refused(start):
    from pydantic import ValidationError

    with pytest.raises(ValidationError):
        RunSettings(frame_start=start)


def test_contact_stress_from_an_engine_without_the_capability_is_refused_before_running(tmp_path):
    """An engine that does not declare the 'contact_stress' capability (here the built-in one
    with that capability taken away, which the driver reads, nothing else) is refused: a clear
    error naming the key (exit 2), before any step and with no output."""
    from granflow_dem import DEMEngine
    from granflow_dem.config import SceneConfig

    from granflow.driver import simulate
    from granflow.errors import ConfigError
    from granflow.run import OnTheFlyProfile

    class WithoutContactStress(DEMEngine):
        capabilities = DEMEngine.capabilities - {"contact_stress"}

    assert "contact_stress" in DEMEngine.capabilities
    cfg = SceneConfig.model_validate({
        "effects": ["gravity", "normal_contact", "bumpy_base", "periodic_x"],
        "domain": {"length": 10.0}, "particles": {"count": 10},
        "contact": {"k_n": 1e4}, "base": {"layout": "regular"},
    })  # fmt: skip
    profile = OnTheFlyProfile.from_section({"contact_stress": True}, source="test")
    path = tmp_path / "run.h5"
    with pytest.raises(ConfigError, match="profile.contact_stress") as err:
        simulate(WithoutContactStress(), cfg, path, run=RunSettings(t_end=1.0, seed=1),
                 profile=profile)  # fmt: skip
    assert err.value.exit_code == 2 and "'contact_stress' capability" in str(err.value)
    assert not path.exists() and not list(tmp_path.iterdir())
