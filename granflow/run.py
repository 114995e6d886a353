"""Engine-independent run settings: the ``[run]`` and ``[profile]`` sections of a scene file, and
the schedule of outputs they give once the time step is known.

Every engine runs under them (through :class:`granflow.driver.RunDriver`), so a scene file keeps
its shape whichever engine runs it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from pydantic import Field

from granflow.config import StrictModel, validate
from granflow.errors import ConfigError
from granflow.profiling import ProfileSettings


def end_step(t_end: float, dt: float) -> int:
    """The step at which a run to ``t_end`` ends: the first at or after t_end."""
    return int(math.ceil(t_end / dt - 1e-9))


#: the most steps a run may take: 2^40 ≈ 1.1e12, 64 days of a core at the 2e5 steps/s of a
#: 1000-disk scene here, a day at the ~1e7 steps/s of a few disks. A run beyond it is almost
#: always a stiffness in the wrong units (k_n = 1e30 gives dt ≈ 4e-17 and 3e19 steps to
#: t = 1500, more than a 64-bit step counter holds, and steps whose times float64 cannot tell
#: apart from 2^53 steps on), and it would never end: it is refused before anything runs
MAX_RUN_STEPS = 2**40


def check_run_length(t_end: float, dt: float, *, source: str = "scene") -> None:
    """Refuse a run to ``t_end`` of more than MAX_RUN_STEPS steps of ``dt`` (a ConfigError
    naming run.t_end, the step count and what sets dt)."""
    steps = t_end / dt
    if steps <= MAX_RUN_STEPS:
        return
    raise ConfigError(
        f"a run to t = {t_end:g} with dt = {dt:.4g} would take {steps:.3g} steps, more than "
        f"the {MAX_RUN_STEPS:.3g} a run may take (2^40: two months of a core at the speed of "
        "a 1000-disk scene); the time step is set by the stiffest contact: lower "
        "engine.contact.k_n (or raise its t_c), or set engine.numerics.dt, or lower run.t_end",
        source=source,
        key="run.t_end",
    )


#: ``[profile] contact_stress_interval`` unset, for an engine that can integrate the contact
#: sums: every this much time (tau), about one contact duration of MN01's disks, the knee of
#: the `granflow bench contact_stress_interval` curve (docs/profiles.md, "Integrated contact
#: sums"), but never more often than every DEFAULT_STRESS_MIN_STEPS steps (each measured
#: step costs a fifth of a step) nor less often than the samples
DEFAULT_CONTACT_STRESS_INTERVAL = 0.005
DEFAULT_STRESS_MIN_STEPS = 4


def steps_every(interval: float, dt: float) -> int:
    """Whole steps between two outputs ``interval`` apart (at least one)."""
    return max(1, int(round(interval / dt)))


class RunSettings(StrictModel):
    """The ``[run]`` section: how long, what to write, which seed."""

    t_end: float = Field(100.0, gt=0, description="simulated time at the end of the run, tau")
    frame_interval: float = Field(
        1.0,
        ge=0,
        description="time between stored frames, tau (0: no frames, e.g. long runs "
        "that only accumulate profiles)",
    )
    frame_start: float = Field(
        0.0,
        ge=0,
        description="store frames only from this time on, tau (a short burst at the end of a "
        "long run that only accumulates profiles: a picture of the flow, cheaply)",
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
        "end and on Ctrl-C / SIGTERM (and every checkpoint_wall_interval of wall time)",
    )
    checkpoint_wall_interval: float = Field(
        600.0,
        ge=0,
        description="wall-clock seconds between periodic checkpoints when checkpoint_interval "
        "is 0 (engines that can resume): a run killed outright (SIGKILL, a lost node) loses "
        "at most this much work; 0: none",
    )

    @property
    def observable_period(self) -> float:
        """``observable_interval``, or its default: the frame interval, else t_end / 1000."""
        if self.observable_interval is not None:
            return self.observable_interval
        return self.frame_interval if self.frame_interval > 0 else self.t_end / 1000


class OnTheFlyProfile(StrictModel):
    """The optional ``[profile]`` section: layer profiles accumulated while running.

    In a scene file it is one flat table: ``sample_interval`` plus the fields of
    :class:`granflow.profiling.ProfileSettings` (layer_width, t_start, t_end, ...)."""

    sample_interval: float = Field(0.5, gt=0, description="time between profiled states, tau")
    contact_stress: bool = Field(
        False,
        description="also profile the contact parts of the stress and couple stress: at each "
        "sampled state the engine splits every contact's force along its branch line between "
        "the layers (engines with the 'contact_stress' capability; docs/profiles.md)",
    )
    contact_stress_interval: float | None = Field(
        None,
        gt=0,
        description="with contact_stress: measure the contact sums every this much time, tau "
        "(at least one step, at most sample_interval), and give each sample their average "
        "over the sample interval before it: more states for the same run, at the cost of a "
        "measured force pass each (engines with the 'integrated_contact_stress' capability). "
        "Unset: every 0.005 tau (at least 4 steps) where the engine can, else the sampled "
        "state alone; = sample_interval: the sampled state alone (docs/profiles.md)",
    )
    settings: ProfileSettings = Field(
        default_factory=ProfileSettings, description="how the sampled states become profiles"
    )

    @classmethod
    def from_section(cls, section: dict[str, Any], *, source: str) -> OnTheFlyProfile:
        body = dict(section)
        head_keys = ("sample_interval", "contact_stress", "contact_stress_interval")
        head = {k: body.pop(k) for k in head_keys if k in body}
        settings = validate(ProfileSettings, body, source=source, prefix="profile")
        head = validate(cls, head, source=source, prefix="profile")
        if head.contact_stress and settings.cg_width is not None:
            raise ConfigError(
                "contact stresses are profiled in bins, not with Gaussian coarse graining; "
                "unset profile.cg_width or profile.contact_stress",
                source=source,
                key="profile.contact_stress",
            )
        if head.contact_stress_interval is not None:
            key = "profile.contact_stress_interval"
            if not head.contact_stress:
                raise ConfigError(
                    "contact_stress_interval is the interval of the contact stress "
                    "measurement; set profile.contact_stress = true or unset it",
                    source=source,
                    key=key,
                )
            if head.contact_stress_interval > head.sample_interval:
                raise ConfigError(
                    f"contact_stress_interval = {head.contact_stress_interval:g} is longer "
                    f"than sample_interval = {head.sample_interval:g}: a sample would find "
                    "no measured state; give a value <= sample_interval",
                    source=source,
                    key=key,
                )
        return cls(
            sample_interval=head.sample_interval,
            contact_stress=head.contact_stress,
            contact_stress_interval=head.contact_stress_interval,
            settings=settings,
        )

    def to_section(self) -> dict[str, Any]:
        out: dict[str, Any] = {"sample_interval": self.sample_interval}
        if self.contact_stress:
            out["contact_stress"] = True
        if self.contact_stress_interval is not None:
            out["contact_stress_interval"] = self.contact_stress_interval
        return {**out, **self.settings.model_dump(mode="json", exclude_none=True)}


def check_profile_window(
    run: RunSettings, profile: OnTheFlyProfile | None, *, source: str = "scene"
) -> None:
    """A ``[profile]`` window must lie inside the run: one that starts at or after
    ``run.t_end``, or ends after it, would profile nothing or less than it says."""
    if profile is None:
        return
    s = profile.settings
    if s.t_start is not None and s.t_start >= run.t_end:
        raise ConfigError(
            f"the profile window starts at t_start = {s.t_start:g}, at or after the end of the "
            f"run (run.t_end = {run.t_end:g}): nothing would be profiled; lower profile.t_start "
            "or raise run.t_end",
            source=source,
            key="profile.t_start",
        )
    if s.t_end is not None and s.t_end > run.t_end:
        raise ConfigError(
            f"the profile window ends at t_end = {s.t_end:g}, after the end of the run "
            f"(run.t_end = {run.t_end:g}); lower profile.t_end or raise run.t_end",
            source=source,
            key="profile.t_end",
        )


@dataclass(frozen=True)
class Schedule:
    """When a run writes what, in steps of ``dt``: every so many steps (0: never), counted from
    step 0, until ``end_step``."""

    dt: float
    end_step: int
    frame_every: int
    observable_every: int
    sample_every: int
    checkpoint_every: int
    frame_start_step: int = 0

    @classmethod
    def of(
        cls, run: RunSettings, profile: OnTheFlyProfile | None, dt: float, source: str = "scene"
    ) -> Schedule:
        """The schedule of a run with time step ``dt``; a ConfigError for a run of more
        than MAX_RUN_STEPS steps (check_run_length)."""
        check_run_length(run.t_end, dt, source=source)
        return cls(
            dt=dt,
            end_step=end_step(run.t_end, dt),
            frame_every=steps_every(run.frame_interval, dt) if run.frame_interval > 0 else 0,
            observable_every=steps_every(run.observable_period, dt),
            sample_every=steps_every(profile.sample_interval, dt) if profile is not None else 0,
            checkpoint_every=(
                steps_every(run.checkpoint_interval, dt) if run.checkpoint_interval > 0 else 0
            ),
            frame_start_step=int(math.ceil(run.frame_start / dt - 1e-9)),
        )

    @property
    def intervals(self) -> tuple[int, int, int, int]:
        return (self.frame_every, self.observable_every, self.sample_every, self.checkpoint_every)

    def next_stop(self, step: int, chunk: int) -> int:
        """The next step after ``step`` at which an output is due, at most ``chunk`` steps on
        and never past the end."""
        target = min(self.end_step, step + chunk)
        starts = (self.frame_start_step, 0, 0, 0)  # frames only from frame_start on
        for every, start in zip(self.intervals, starts, strict=True):
            if every:
                after = max(step, start - 1)
                target = min(target, (after // every + 1) * every)
        return target

    @staticmethod
    def due(every: int, step: int) -> bool:
        return every > 0 and step % every == 0

    def frame_due(self, step: int) -> bool:
        return step >= self.frame_start_step and self.due(self.frame_every, step)

    def plan_lines(self, run: RunSettings) -> list[str]:
        lines = [f"run to t = {run.t_end:g}: {self.end_step} steps of dt = {self.dt:.6g}"]
        if self.checkpoint_every:
            lines.append(
                f"a resumable checkpoint at the output path every "
                f"{run.checkpoint_interval:g} tau ({self.checkpoint_every} steps)"
            )
        return lines

    def wall_checkpoints(self, run: RunSettings) -> bool:
        """Whether a run that can resume checkpoints by wall-clock time (no simulated-time
        interval is set, and the wall interval is not 0)."""
        return not self.checkpoint_every and run.checkpoint_wall_interval > 0
