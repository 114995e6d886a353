"""The run driver: one loop around every engine (docs/architecture.md, "Runs").

An engine builds a scene and steps it (:class:`granflow.plugin.Stepper`); :class:`RunDriver`
does everything around the stepping, the same way for every engine:

- the seed (drawn from entropy when unset, and recorded), and the output schedule
  (:class:`granflow.run.Schedule`: frames, observables, profile samples, checkpoints);
- the run file (H5MD layout, :mod:`granflow.trajectory`), written atomically: it appears
  complete, or interrupted holding everything up to there, never half-written;
- on-the-fly layer profiles (:class:`granflow.profiling.LayerAccumulator`);
- checkpoints in the core layout (:mod:`granflow.checkpoint`), and ``--resume`` from them;
- SIGINT and SIGTERM, taken as a flag that the loop checks between two calls of
  :meth:`Stepper.advance` (never as an exception raised inside a compiled kernel): the run
  stops at the end of the chunk, writes its file with a checkpoint, and raises
  :class:`RunInterrupted`, whose exit status is 130 or 143;
- progress callbacks and the provenance record.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import signal
import time
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from granflow.atomic import make_temporary_dir
from granflow.checkpoint import (
    CHECKPOINT_VERSION,
    Checkpoint,
    read_checkpoint,
    resumable,
    write_group,
)
from granflow.compile_notice import compile_notice
from granflow.errors import ConfigError, GranflowError
from granflow.progress import ProgressCallback, report
from granflow.run import (
    DEFAULT_CONTACT_STRESS_INTERVAL,
    DEFAULT_STRESS_MIN_STEPS,
    OnTheFlyProfile,
    RunSettings,
    Schedule,
    check_profile_window,
    end_step,
    steps_every,
)
from granflow.signals import EXIT_STATUS, StopFlag, deferred_signals

if TYPE_CHECKING:
    from granflow.config import StrictModel
    from granflow.data import Frame
    from granflow.plugin import Engine, Stepper
    from granflow.profiling import LayerAccumulator
    from granflow.trajectory import TrajectoryWriter

__all__ = [
    "CHECKPOINT_VERSION",
    "Checkpoint",
    "RunDriver",
    "RunInterrupted",
    "plan",
    "read_checkpoint",
    "resumable",
    "simulate",
]

#: aim for a progress report (and a look at the signal flag) about this often, in wall seconds
REPORT_SECONDS = 0.5
FIRST_CHUNK, MIN_CHUNK, MAX_CHUNK = 1000, 100, 10_000_000


class RunInterrupted(GranflowError):
    """A run stopped by SIGINT or SIGTERM at the end of a chunk. The output holds the run up to
    there (status ``interrupted``, with a checkpoint where the engine can resume; ``complete``
    when the signal came during the last chunk, so the run had reached t_end); ``summary`` is
    the run's summary, ``exit_code`` 130 or 143."""

    def __init__(
        self,
        summary: dict[str, Any],
        signum: int,
        message: str,
        *,
        resumable: bool = False,
        complete: bool = False,
    ):
        self.summary = summary
        self.signum = signum
        self.resumable = resumable  # the output holds a checkpoint to continue with --resume
        self.complete = complete  # the output is the finished run
        self.exit_code = EXIT_STATUS.get(signum, 128 + int(signum))
        super().__init__(message)


# ---------------------------------------------------------------------------- plans
def plan(
    engine: Engine,
    config: StrictModel,
    run: RunSettings | None = None,
    profile: OnTheFlyProfile | None = None,
    source: str = "scene",
) -> list[str]:
    """What a run would do, for ``--dry-run``: the engine's description of the scene and the
    schedule. Nothing is compiled or started. ``source``: the scene file, for errors."""
    seed = run.seed if run is not None and run.seed is not None else 0
    lines = list(engine.plan(config, seed))
    if run is None:
        return lines
    try:
        dt = engine.time_step(config, seed)
    except NotImplementedError:
        lines.append(f"run to t = {run.t_end:g}")
        return lines
    schedule = Schedule.of(run, profile, dt, source)
    lines += schedule.plan_lines(run)
    if engine.whole_run(config):
        lines.append("the engine runs this scene in one piece: no checkpoints, no --resume")
    elif "resume" not in engine.capabilities:
        lines.append(f"the {engine.name} engine cannot resume: no checkpoints")
    elif schedule.wall_checkpoints(run):
        lines.append(
            f"a resumable checkpoint at the output path every {run.checkpoint_wall_interval:g} s "
            "of wall time (run.checkpoint_wall_interval)"
        )
    return lines


def simulate(
    engine: Engine,
    config: StrictModel,
    output: str | Path,
    *,
    run: RunSettings | None = None,
    profile: OnTheFlyProfile | None = None,
    resume: str | Path | None = None,
    progress: ProgressCallback | None = None,
    provenance: dict[str, Any] | None = None,
    source: str = "engine",
) -> dict[str, Any]:
    """Run ``config`` with ``engine`` to ``run.t_end`` and write ``output``; see
    :class:`RunDriver`. ``resume``: a file written by an earlier run of the same scene, which
    the run continues from its checkpoint, bit for bit as if never stopped."""
    driver = RunDriver(
        engine,
        config,
        run=run,
        profile=profile,
        progress=progress,
        provenance=provenance,
        source=source,
    )
    return driver.execute(output, resume=resume)


def _require(engine: Engine, capability: str, key: str, source: str) -> None:
    if capability not in engine.capabilities:
        raise ConfigError(
            f"the {engine.name} engine cannot measure what {key} asks for (it lacks the "
            f"{capability!r} capability); unset {key} or run the scene with an engine that has "
            "it (granflow plugins lists capabilities)",
            source=source,
            key=key,
        )


# ---------------------------------------------------------------------------- the driver
class _StressMeasure(NamedTuple):
    """How a run measures its contact stress: on ``grid``, integrated over every ``every``-th
    step (None: the sampled states alone), from step ``from_step`` on; ``measuring`` once the
    engine was asked to."""

    grid: Any
    every: int | None
    from_step: int
    measuring: bool = False


class RunDriver:
    """Runs one scene with one engine and writes its run file (see the module docstring)."""

    def __init__(
        self,
        engine: Engine,
        config: StrictModel,
        *,
        run: RunSettings | None = None,
        profile: OnTheFlyProfile | None = None,
        progress: ProgressCallback | None = None,
        provenance: dict[str, Any] | None = None,
        source: str = "engine",
    ):
        self.engine = engine
        self.config = config
        self.settings = run or RunSettings()
        self.profile = profile
        self.progress = progress
        self.provenance = provenance
        self.source = source
        check_profile_window(self.settings, profile, source=source)
        if profile is not None and profile.contact_stress:
            _require(engine, "contact_stress", "profile.contact_stress", source)
            if profile.contact_stress_interval is not None:
                _require(
                    engine,
                    "integrated_contact_stress",
                    "profile.contact_stress_interval",
                    source,
                )
            if engine.whole_run(config):  # replayed from dumps: no contact sums to ask for
                raise ConfigError(
                    f"the {engine.name} engine runs this scene in one piece (replayed from its "
                    "dumps), which cannot measure what profile.contact_stress asks for; unset it "
                    "or run the scene in this process (e.g. LAMMPS with mpi_ranks = 1)",
                    source=source,
                    key="profile.contact_stress",
                )
        self.resumes = "resume" in engine.capabilities and not engine.whole_run(config)
        # set while running
        self.stepper: Stepper | None = None
        self.schedule: Schedule | None = None
        self.writer: TrajectoryWriter | None = None
        self.accumulator: LayerAccumulator | None = None
        self.stop = StopFlag()
        self.seed = 0
        self.advance_s = 0.0
        self.n_flow = 0
        self.last_checkpoint = 0.0  # wall clock (perf_counter) of the last periodic checkpoint
        self._stress: _StressMeasure | None = None  # with profile.contact_stress

    # ------------------------------------------------------------------ checks
    def _refuse_unresumable(self, resume: Path | None) -> None:
        if self.resumes:
            return
        why = (
            "runs this scene in one piece"
            if "resume" in self.engine.capabilities
            else "keeps no restartable state (it does not declare the 'resume' capability)"
        )
        if resume is not None:
            raise ConfigError(
                f"the {self.engine.name} engine cannot resume a run: it {why}; start it "
                "again with a larger run.t_end",
                source=self.source,
                key="--resume",
            )
        if self.settings.checkpoint_interval > 0:
            raise ConfigError(
                f"the {self.engine.name} engine writes no checkpoints while running (it {why}, "
                "so it cannot resume a run); set run.checkpoint_interval = 0",
                source=self.source,
                key="run.checkpoint_interval",
            )

    def _check_resume(self, path: Path) -> Checkpoint:
        ck = read_checkpoint(path)
        if ck.engine != self.engine.name:
            raise ConfigError(
                f"{path} was run by the {ck.engine} engine; resume it with kind = {ck.engine!r}",
                source=self.source,
                key="engine.kind",
            )
        now = self.config.model_dump(mode="json")
        if ck.engine_config != now:
            changes = _config_changes(ck.engine_config, now)
            shown = "; ".join(
                f"engine.{key}: {was!r} there, {is_now!r} here" for key, was, is_now in changes[:3]
            ) + (f"; and {len(changes) - 3} more" if len(changes) > 3 else "")
            raise ConfigError(
                f"the engine config differs from the one {path} was run with ({shown}); a "
                "resumed run must simulate the same scene: give the values it was run with "
                "(--set engine.KEY=VALUE)",
                source=self.source,
                key=f"engine.{changes[0][0]}" if changes else "engine",
            )
        self._check_contact_stress_resume(ck)
        # t_end at the checkpoint: a complete file has nothing left to do (execute says so),
        # another one only its end to write
        if ck.step > end_step(self.settings.t_end, ck.dt):
            raise ConfigError(
                f"t_end = {self.settings.t_end:g} is before the checkpoint's t = {ck.time:g}; "
                "raise run.t_end to continue",
                source=self.source,
                key="run.t_end",
            )
        return ck

    def _reaches(self, ck: Checkpoint) -> bool:
        """Whether the checkpoint is at the last step of this run."""
        return ck.step == end_step(self.settings.t_end, ck.dt)

    # ------------------------------------------------------------------ the run
    def execute(self, output: str | Path, *, resume: str | Path | None = None) -> dict[str, Any]:
        """Run to ``t_end`` and write ``output``; return the run's summary (steps, time,
        wall_s, steps_per_s, seed, dt, ...). Raises :class:`RunInterrupted` after a signal."""
        from granflow.config import resolve_seed

        output = Path(output)
        resume = Path(resume) if resume is not None else None
        self._refuse_unresumable(resume)
        checkpoint = self._check_resume(resume) if resume is not None else None
        if checkpoint is not None and checkpoint.status == "complete" and self._reaches(checkpoint):
            return self._already_complete(checkpoint)  # nothing to do; no file is touched
        seed = checkpoint.seed if checkpoint is not None else resolve_seed(self.settings.seed)
        self.seed = seed
        t0 = time.perf_counter()
        with (
            deferred_signals(self.stop),
            self._workdir(output) as workdir,
            compile_notice(self.progress, self.engine, self.config),
        ):
            if self.stop:  # a signal before the run began (the command line holds them)
                summary = self._summary(output, seed, t0, start_step=0)
                raise RunInterrupted(summary, self.stop.signum, self._not_started(resume))
            self.stepper = self._start(seed, workdir, checkpoint)
            try:
                if self.stepper is None:  # a whole run stopped by a signal: nothing to write
                    summary = self._summary(output, seed, t0, start_step=0)
                    raise RunInterrupted(summary, self.stop.signum, self._stopped_early())
                start_step = self.stepper.step
                self._write(output, seed, checkpoint)
            finally:
                if self.stepper is not None:
                    self.stepper.close()
        summary = self._summary(output, seed, t0, start_step)
        if self.stop:
            complete = self.stepper.step >= self.schedule.end_step
            message = self._interrupted_message(output, complete)
            raise RunInterrupted(
                summary,
                self.stop.signum,
                message,
                resumable=self.resumes and not complete,
                complete=complete,
            )
        return summary

    def _already_complete(self, ck: Checkpoint) -> dict[str, Any]:
        return {
            "already_complete": True,
            "steps": 0,
            "time": ck.time,
            "wall_s": 0.0,
            "steps_per_s": math.nan,
            "interrupted": False,
            "seed": ck.seed,
            "dt": ck.dt,
            "output": str(ck.path),
        }

    def _start(self, seed: int, workdir: Path | None, checkpoint: Checkpoint | None):
        engine, config = self.engine, self.config
        if engine.whole_run(config):
            dt = engine.time_step(config, seed)
            self.schedule = Schedule.of(self.settings, self.profile, dt, self.source)
            t0 = time.perf_counter()
            stepper = engine.run_whole(
                config,
                seed,
                self.schedule,
                workdir=workdir,
                progress=self.progress,
                should_stop=lambda: bool(self.stop),
            )
            self.advance_s += time.perf_counter() - t0
            return stepper
        measured = self.profile is not None and self.profile.contact_stress
        measures = frozenset({"contact_stress"}) if measured else frozenset()
        stepper = engine.start_measuring(config, seed, measures, workdir=workdir)
        try:
            if checkpoint is not None:
                stepper.restore(checkpoint.state)
                if stepper.step != checkpoint.step:
                    raise GranflowError(
                        f"the {engine.name} engine restored step {stepper.step}, the checkpoint "
                        f"holds step {checkpoint.step} (an engine bug)"
                    )
            self.schedule = Schedule.of(self.settings, self.profile, stepper.dt, self.source)
        except BaseException:
            stepper.close()
            raise
        return stepper

    @contextlib.contextmanager
    def _workdir(self, output: Path) -> Iterator[Path | None]:
        """A fresh folder for an engine that writes files of its own; on success (complete or
        interrupted) it becomes ``<output>.<engine>`` when the engine left files in it."""
        if not self.engine.writes_files:
            yield None
            return
        output.parent.mkdir(parents=True, exist_ok=True)
        name = self.engine.name
        folder = make_temporary_dir(output.parent, f".{output.name}.{name}-")
        try:
            yield folder
            final = output.with_name(f"{output.name}.{name}")
            if any(folder.iterdir()):
                if final.exists():
                    shutil.rmtree(final)
                folder.rename(final)
        finally:
            if folder.exists():
                shutil.rmtree(folder)

    def _write(self, output: Path, seed: int, checkpoint: Checkpoint | None) -> None:
        import h5py

        from granflow.atomic import atomic_output

        with atomic_output(output) as tmp:
            if checkpoint is not None:
                shutil.copyfile(checkpoint.path, tmp)
            with h5py.File(tmp, "r+" if checkpoint is not None else "w") as f:
                frame = self.stepper.frame()
                self.n_flow = int(np.count_nonzero(~np.asarray(frame.fixed, bool)))
                self._open_accumulator(checkpoint, frame)
                if checkpoint is not None:
                    self._reopen_writer(f)
                else:
                    self._create_writer(f, frame)
                    self._outputs(frame)
                self._write_provenance(f, seed)
                self._loop(f, tmp, output)
                self._finish(f, output)

    # ------------------------------------------------------------------ file set-up
    def _scene_toml(self) -> str:
        from granflow.config import to_toml

        engine = {"kind": self.engine.name, **self.config.model_dump(mode="json")}
        return to_toml({"engine": engine})

    def _create_writer(self, f, frame: Frame) -> None:
        from granflow import __version__
        from granflow.trajectory import OBSERVABLES, TrajectoryWriter

        meta = self.stepper.scene_meta()
        params = {
            "sin_theta": meta.sin_theta,
            "g": meta.g,
            "diameter": meta.diameter,
            "mass": meta.mass,
            "dt": self.stepper.dt,
            "engine": self.engine.name,
            "scene_toml": self._scene_toml(),
            **self.stepper.describe(),
        }
        measured = self.stepper.observables()
        unknown = sorted(set(measured) - set(OBSERVABLES))
        if unknown:
            raise GranflowError(
                f"the {self.engine.name} engine reports observables granflow does not know "
                f"({', '.join(unknown)}); known: {', '.join(OBSERVABLES)}"
            )
        self.writer = TrajectoryWriter.create(
            f,
            diameter=frame.diameter,
            mass=frame.mass,
            fixed=frame.fixed,
            ids=frame.ids if frame.ids is not None else np.arange(frame.diameter.size),
            box=frame.box,
            has_omega=frame.omega is not None,
            creator_version=__version__,
            parameters=params,
            write_frames=self.schedule.frame_every > 0,
            observables=[name for name in OBSERVABLES if name in measured],
        )

    def _reopen_writer(self, f) -> None:
        from granflow.trajectory import TrajectoryWriter

        self.writer = TrajectoryWriter.reopen(f)
        if "profiles" in f:  # written again from the accumulator at the end
            del f["profiles"]

    def _open_accumulator(self, checkpoint: Checkpoint | None, frame: Frame) -> None:
        if self.profile is None:
            return
        from granflow.profiling import LayerAccumulator

        meta = self.stepper.scene_meta()
        saved = checkpoint.profile_state if checkpoint is not None else None
        if saved is not None:
            self.accumulator = LayerAccumulator.from_state(saved, self.profile.settings, meta)
        else:
            self.accumulator = LayerAccumulator(self.profile.settings, meta)
        if self.profile.contact_stress:  # the engine splits contacts on the profile's grid
            grid = self.accumulator.layer_grid(frame)
            every = self._contact_stress_every(self.stepper.dt, self.schedule.sample_every)
            self._stress = _StressMeasure(grid, every, self._measure_from(checkpoint, every))
            if self.stepper.step >= self._stress.from_step:
                self._start_measuring()

    def _measure_from(self, checkpoint: Checkpoint | None, every: int | None) -> int:
        """The step from which the engine integrates the contact sums: a fresh run's sample
        two before the profile window's first (its sums until the sample before the window
        are dropped there; two, so that no rounding of a sample's time can make the first
        sample in the window come before the measurement); else, a resumed run, or the sampled
        states alone, from the start. A measurement nobody reads costs nothing: the paper's
        preset measured 2 % of its steps' time before t = 1000 for nothing."""
        if checkpoint is not None or every is None:
            return 0
        se, dt = self.schedule.sample_every, self.schedule.dt
        k = 0
        while k * se < self.schedule.end_step and not self.accumulator.in_window(k * se * dt):
            k += 1
        return max(0, (k - 2) * se)

    def _start_measuring(self) -> None:
        m = self._stress
        if m.every is None:
            self.stepper.measure_contacts(m.grid)
        else:
            self.stepper.measure_contacts(m.grid, m.every)
        self._stress = m._replace(measuring=True)

    def _skipped_sample(self, step: int) -> None:
        """A sample outside the profile window, with the contact stress measured: the sums
        integrated since the last sample are dropped, as they would be with it; before the
        window, the measurement starts at its step (_measure_from). A snapshot engine's
        sums need no dropping."""
        m = self._stress
        if not m.measuring:
            if step >= m.from_step:
                self._start_measuring()
        elif m.every is not None:
            self.stepper.contact_sums()

    def _contact_stress_every(self, dt: float, sample_every: int) -> int | None:
        """Steps between the states whose contact sums the engine integrates, or None for the
        sampled states alone (an engine that cannot integrate, profile.contact_stress_interval
        unset)."""
        interval = self.profile.contact_stress_interval
        if interval is not None:  # (<= sample_interval: checked with the section)
            return steps_every(interval, dt)
        if "integrated_contact_stress" not in self.engine.capabilities:
            return None
        every = max(DEFAULT_STRESS_MIN_STEPS, steps_every(DEFAULT_CONTACT_STRESS_INTERVAL, dt))
        return min(every, sample_every)

    def _measured_every(self, dt: float, sample_every: int) -> int:
        """What the checkpoint records of how this run measures its contact stress
        (``contact_stress_every``): the steps between integrated states, 0 for the sampled
        states alone."""
        every = self._contact_stress_every(dt, sample_every)
        return 0 if every is None else every

    def _check_contact_stress_resume(self, ck: Checkpoint) -> None:
        """A resumed profile must go on measuring its contact stress as the run did: integrated
        sums and sampled states estimate the same mean, but a profile of both kinds, or of two
        integration intervals, would be one no setting describes (docs/profiles.md,
        "Integrated contact stress")."""
        if self.profile is None or not self.profile.contact_stress or ck.profile_state is None:
            return
        sample_every = Schedule.of(self.settings, self.profile, ck.dt).sample_every
        every = self._measured_every(ck.dt, sample_every)
        key = "profile.contact_stress_interval"
        if ck.contact_stress_every is None:
            if self.profile.contact_stress_interval is not None:
                return  # an older file: the user says how it was measured
            raise ConfigError(
                f"{ck.path} does not record how its contact stress was measured (a checkpoint "
                "of granflow before 17 Dec 2026), so this resume could mix contact sums of two "
                "kinds in one profile; set profile.contact_stress_interval to what that run "
                f"used (its sample_interval = {self.profile.sample_interval:g} for the "
                "sampled states alone, as granflow measured before 16 Dec 2026), or run it "
                "again from the start",
                source=self.source,
                key=key,
            )
        recorded = ck.contact_stress_every
        if recorded != every:
            # (a run of the sampled states alone had an engine that cannot integrate, whose
            # resume measures them again unless the engine changed)
            fix = (
                f"resume with {key} = {recorded * ck.dt:g}"
                if recorded
                else "run it again from the start"
            )
            raise ConfigError(
                f"{ck.path} measured its contact stress {_measured(recorded, ck.dt)}; this "
                f"resume would measure it {_measured(every, ck.dt)}, and its profile would mix "
                f"the two; {fix}",
                source=self.source,
                key=key,
            )

    def _write_provenance(self, f, seed: int) -> None:
        from granflow.schema import write_provenance

        provenance = self.provenance
        if provenance is None:  # called from Python: record what this call knows
            from granflow.provenance import collect

            provenance = collect(
                config_toml=self._scene_toml(), seed=seed, plugins=[type(self.engine)]
            )
        record = {**provenance, "seed": seed, **self.stepper.describe()}
        if "provenance" in f:  # a resumed run: keep the first record, add this one
            k = sum(1 for name in f["provenance"] if name.startswith("resume_"))
            write_provenance(f["provenance"].create_group(f"resume_{k + 1}"), record)
        else:
            write_provenance(f.create_group("provenance"), record)

    # ------------------------------------------------------------------ the loop
    def _outputs(self, frame: Frame | None = None) -> None:
        """Everything due at the stepper's current step (one frame serves frames and samples)."""
        s, step = self.schedule, self.stepper.step
        if s.due(s.observable_every, step):
            self.writer.append_observables(step, self.stepper.time, self.stepper.observables())
        wants_frame = s.frame_due(step)
        wants_sample = self.accumulator is not None and s.due(s.sample_every, step)
        if wants_sample and self.accumulator.skip(self.stepper.time):
            # a sample outside the profile window: counted without a frame (and the contact
            # sums integrated since the last sample are dropped, as they would be with it)
            wants_sample = False
            if self.profile.contact_stress:
                self._skipped_sample(step)
        if wants_frame or wants_sample:
            frame = frame if frame is not None else self.stepper.frame()
            if wants_frame:
                self.writer.append_frame(frame)
            if wants_sample:
                if self.profile.contact_stress:
                    frame.layer_contacts = self.stepper.contact_sums()
                self.accumulator.add(frame)

    def _checkpoint_due(self, step: int) -> bool:
        """A periodic checkpoint: every ``run.checkpoint_interval`` of simulated time when it
        is set, else every ``run.checkpoint_wall_interval`` seconds of wall time (engines
        that resume), never at the end (the final file follows)."""
        s = self.schedule
        if step >= s.end_step:
            return False
        if s.checkpoint_every:
            return s.due(s.checkpoint_every, step)
        if not (self.resumes and s.wall_checkpoints(self.settings)):
            return False
        return time.perf_counter() - self.last_checkpoint >= self.settings.checkpoint_wall_interval

    def _loop(self, f, tmp: Path, output: Path) -> None:
        """Advance chunk by chunk to the end, or until a signal sets the stop flag."""
        stepper, schedule = self.stepper, self.schedule
        chunk = FIRST_CHUNK
        start_step, t_start = stepper.step, time.perf_counter()
        self.last_checkpoint = t_start
        try:
            while stepper.step < schedule.end_step and not self.stop:
                step = stepper.step
                target = schedule.next_stop(step, chunk)
                t0 = time.perf_counter()
                stepper.advance(target - step)
                elapsed = time.perf_counter() - t0
                self.advance_s += elapsed
                # size the next chunk for about REPORT_SECONDS of work
                rate = (target - step) / max(elapsed, 1e-6)
                chunk = int(min(max(rate * REPORT_SECONDS, MIN_CHUNK), MAX_CHUNK))
                self._outputs()
                if self._checkpoint_due(stepper.step):
                    self.writer.flush()
                    self._publish_checkpoint(f, tmp, output)
                    self.last_checkpoint = time.perf_counter()
                self._report(start_step, t_start)
        except KeyboardInterrupt:  # raised in Python between chunks (a progress callback, say)
            self.stop.signum = signal.SIGINT

    def _report(self, start_step: int, t_start: float) -> None:
        stepper = self.stepper
        steps_per_s = (stepper.step - start_step) / max(time.perf_counter() - t_start, 1e-9)
        info = {
            "steps/s": float(steps_per_s),
            "particle-steps/s": float(steps_per_s * self.n_flow),
            **stepper.progress_info(),
        }
        report(self.progress, "simulate", stepper.time, self.settings.t_end, unit="tau", info=info)

    def _write_checkpoint(self, f) -> None:
        g = f.require_group("checkpoint")
        stepper = self.stepper
        g.attrs["version"] = CHECKPOINT_VERSION
        g.attrs["engine"] = self.engine.name
        g.attrs["step"] = stepper.step
        g.attrs["time"] = stepper.time
        g.attrs["dt"] = stepper.dt
        g.attrs["seed"] = self.seed
        g.attrs["engine_config"] = json.dumps(self.config.model_dump(mode="json"), sort_keys=True)
        g.attrs["run_settings"] = json.dumps(self.settings.model_dump(mode="json"), sort_keys=True)
        if self.profile is not None and self.profile.contact_stress:
            every = self._measured_every(stepper.dt, self.schedule.sample_every)
            g.attrs["contact_stress_every"] = every
        write_group(g.require_group("state"), stepper.state())
        if self.accumulator is not None:
            write_group(g.require_group("profile"), self.accumulator.state())

    def _publish_checkpoint(self, f, tmp: Path, output: Path) -> None:
        """Put a complete, resumable copy of the run so far at ``output`` (atomically: a copy
        beside it, then a rename), while the run goes on writing ``tmp``."""
        self._write_checkpoint(f)
        f.attrs["status"] = "checkpoint"
        f.flush()  # everything written so far is on disk: a copy of the file is a valid file
        part = output.with_name(f".{output.name}.checkpoint.tmp")
        try:
            shutil.copyfile(tmp, part)
            os.replace(part, output)
        except BaseException:
            with contextlib.suppress(FileNotFoundError):
                part.unlink()
            raise

    def _finish(self, f, output: Path) -> None:
        # (no extra sample at t_end: a resumed file must equal an uninterrupted one; the
        # checkpoint holds the end state)
        self.writer.flush()
        if self.resumes:
            self._write_checkpoint(f)
        # a signal during the last chunk still leaves the finished run
        done = self.stepper.step >= self.schedule.end_step
        f.attrs["status"] = "complete" if done else "interrupted"
        if self.accumulator is not None and self.accumulator.n_frames:
            from granflow.schema import write_profiles

            source = {"kind": "engine", "name": self.engine.name, "inputs": [str(output)]}
            with warnings.catch_warnings():
                if not done:  # the profiles of a run so far: judged when the run completes
                    warnings.simplefilter("ignore")
                write_profiles(f.require_group("profiles"), self.accumulator.result(source))

    # ------------------------------------------------------------------ reporting
    def _summary(self, output: Path, seed: int, t0: float, start_step: int) -> dict[str, Any]:
        stepper = self.stepper
        steps = stepper.step - start_step if stepper is not None else 0
        summary: dict[str, Any] = {
            "steps": steps,
            "time": stepper.time if stepper is not None else 0.0,
            "wall_s": time.perf_counter() - t0,
            "steps_per_s": steps / self.advance_s if self.advance_s > 0 else math.nan,
            "interrupted": bool(self.stop),
            "seed": seed,
            "dt": stepper.dt if stepper is not None else math.nan,
            "particles": self.n_flow,
            "output": str(output) if stepper is not None else None,
        }
        if stepper is not None:
            for key, value in stepper.describe().items():
                summary.setdefault(key, value)
        return summary

    def _interrupted_message(self, output: Path, complete: bool = False) -> str:
        name = signal.Signals(self.stop.signum).name
        if complete:
            return (
                f"interrupted by {name} as the run reached t = {self.stepper.time:.6g}: "
                f"{output} holds the complete run"
            )
        where = f"interrupted by {name} at t = {self.stepper.time:.6g}: {output} holds the run"
        if self.resumes:
            return f"{where} up to there and a checkpoint; continue it with --resume {output}"
        return f"{where} up to there; the {self.engine.name} engine cannot resume it"

    def _not_started(self, resume: Path | None) -> str:
        name = signal.Signals(self.stop.signum).name
        kept = f"; {resume} is unchanged" if resume is not None else ""
        return f"interrupted by {name} before the run started: nothing was written{kept}"

    def _stopped_early(self) -> str:
        name = signal.Signals(self.stop.signum).name
        return (
            f"interrupted by {name}: the {self.engine.name} engine runs this scene in one piece "
            "and keeps no checkpoint, so nothing was written"
        )


def _measured(every: int, dt: float) -> str:
    """How a run measures its contact stress, for a message."""
    if every == 0:
        return "in the sampled states alone"
    return f"integrated over every {every}th step ({every * dt:g} tau)"


def _config_changes(saved: Any, now: Any, prefix: str = "") -> list[tuple[str, Any, Any]]:
    """The leaves where two config dumps differ: (dotted key, saved value, current value),
    sorted; a key only one side has shows as None on the other."""
    if isinstance(saved, dict) and isinstance(now, dict):
        out = []
        for key in sorted(set(saved) | set(now)):
            out += _config_changes(saved.get(key), now.get(key), f"{prefix}{key}.")
        return out
    return [] if saved == now else [(prefix.rstrip("."), saved, now)]
