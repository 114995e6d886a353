"""Engine-independent run settings: the ``[run]`` and ``[profile]`` sections of a scene file.

Every engine plugin takes them (``Engine.run(..., run=RunSettings, profile=OnTheFlyProfile)``),
so a scene file keeps its shape whichever engine runs it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import Field

from granflow.plugin import PluginConfig


def steps_every(interval: float, dt: float) -> int:
    """Whole steps between two outputs ``interval`` apart (at least one)."""
    return max(1, int(round(interval / dt)))


class RunSettings(PluginConfig):
    """The ``[run]`` section: how long, what to write, which seed."""

    t_end: float = Field(100.0, gt=0, description="simulated time at the end of the run, tau")
    frame_interval: float = Field(
        1.0,
        ge=0,
        description="time between stored frames, tau (0: no frames, e.g. long runs "
        "that only accumulate profiles)",
    )
    observable_interval: float | None = Field(
        None,
        gt=0,
        description="time between energy / contact-count samples; default the "
        "frame interval, or t_end / 1000 without frames",
    )
    seed: int | None = Field(
        None,
        ge=0,
        description="seed of the initial placement and disordered base; unset: "
        "drawn from entropy and recorded in the output",
    )
    checkpoint_interval: float = Field(
        0.0,
        ge=0,
        description="simulated time between checkpoints while running, tau: each one puts a "
        "complete, resumable copy of the run so far at the output path (status "
        "'checkpoint'), so a killed run continues with --resume; 0: a checkpoint only at the "
        "end and on Ctrl-C / SIGTERM",
    )


class OnTheFlyProfile(PluginConfig):
    """The optional ``[profile]`` section: layer profiles accumulated while running.

    In a scene file it is one flat table: ``sample_interval`` plus the fields of
    ``granflow.profiling.ProfileSettings`` (layer_width, t_start, t_end, ...)."""

    sample_interval: float = Field(0.5, gt=0, description="time between profiled states, tau")
    settings: Any = Field(None, description="a granflow.profiling.ProfileSettings")

    @classmethod
    def from_section(cls, section: dict[str, Any], *, source: str) -> OnTheFlyProfile:
        from granflow.config import validate
        from granflow.profiling import ProfileSettings

        body = dict(section)
        interval = body.pop("sample_interval", 0.5)
        settings = validate(ProfileSettings, body, source=source, prefix="profile")
        head = validate(cls, {"sample_interval": interval}, source=source, prefix="profile")
        return cls(sample_interval=head.sample_interval, settings=settings)

    def to_section(self) -> dict[str, Any]:
        return {
            "sample_interval": self.sample_interval,
            **self.settings.model_dump(mode="json", exclude_none=True),
        }


def _top_level_model():
    from pydantic import Field

    class SimulateFile(PluginConfig):
        engine: dict[str, Any] = Field(description="engine plugin section (kind = ...)")
        run: RunSettings = Field(default_factory=RunSettings)
        profile: dict[str, Any] | None = Field(None, description="on-the-fly profiles")

    return SimulateFile


def resolve_scene(scene: Path, overrides: tuple[str, ...] = ()):
    """Both validation stages of a scene file (``[engine]`` with its ``kind``, ``[run]``,
    optional ``[profile]``), as ``granflow simulate`` does them; returns (engine class, engine
    config, run settings, on-the-fly profile or None, resolved config as plain data)."""
    from granflow.config import load_config, resolve_plugin_section, resolve_seed

    source = str(scene)
    top, data = load_config(scene, _top_level_model(), overrides)
    engine_cls, engine_cfg = resolve_plugin_section(
        "engine", data["engine"], source=source, prefix="engine"
    )
    run = top.run.model_copy(update={"seed": resolve_seed(top.run.seed)})
    profile = None
    if top.profile is not None:
        profile = OnTheFlyProfile.from_section(top.profile, source=source)
    resolved: dict[str, Any] = {
        "engine": {"kind": data["engine"]["kind"], **engine_cfg.model_dump(mode="json")},
        "run": run.model_dump(mode="json", exclude_none=True),
    }
    if profile is not None:
        resolved["profile"] = profile.to_section()
    return engine_cls, engine_cfg, run, profile, resolved
