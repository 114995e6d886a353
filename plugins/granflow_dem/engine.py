"""The ``dem`` engine plugin and ``simulate``: a whole run written to an H5MD file.

Output file (docs/architecture.md): frames every ``run.frame_interval`` (none when 0),
observables every ``run.observable_interval``, optional on-the-fly layer profiles, provenance,
and ``/checkpoint``: the complete engine state at the last step, written at the end of every
run and when the run is interrupted (Ctrl-C / SIGTERM), so ``--resume`` continues it exactly.
With ``run.checkpoint_interval`` the run also puts a complete copy of itself, checkpoint
included, at the output path every that much simulated time (``status = "checkpoint"``): a
run killed outright (``kill -9``, a lost node) resumes from the last one.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import signal
import time
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from granflow.errors import ConfigError, InputFileError
from granflow.plugin import Engine, PluginConfig
from granflow.progress import ProgressCallback, report
from granflow.run import OnTheFlyProfile, RunSettings, steps_every
from granflow_dem import reorder
from granflow_dem.config import SceneConfig

__all__ = ["DEMEngine", "OnTheFlyProfile", "RunSettings", "simulate"]

CHECKPOINT_VERSION = 1
#: aim for a progress report (and a chance to see Ctrl-C) about this often, in wall seconds
REPORT_SECONDS = 0.5


class DEMEngine(Engine):
    """Built-in numba DEM: 2D frictional inelastic disks, bumpy base, periodic slope."""

    name: ClassVar[str] = "dem"
    Config: ClassVar[type[PluginConfig]] = SceneConfig
    capabilities: ClassVar[frozenset[str]] = frozenset(
        {
            "gravity",
            "normal_contact",
            "tangential_friction",
            "rotation",
            "bumpy_base",
            "flat_wall",
            "lid",
            "periodic_x",
            "spin",
            "on_the_fly_profiles",
            "resume",
        }
    )
    description: ClassVar[str] = "built-in numba DEM (2D disks, spring-dashpot, Cundall-Strack)"

    def plan(self, config: SceneConfig, run: RunSettings | None = None) -> list[str]:
        from granflow_dem.simulation import Simulation

        sim = Simulation(config, seed=(run.seed if run and run.seed is not None else 0))
        d = sim.describe()
        lines = [
            f"engine dem: {d['n_flow']} flowing + {d['n_fixed']} fixed disks, effects "
            + ", ".join(config.effects),
            f"k_n = {d['k_n']:.6g}, k_t = {d['k_t']:.6g}, mu = {config.contact.mu:g}, "
            f"damping {config.contact.damping_convention}, "
            f"{'clipped' if config.contact.clip_normal_force else 'unclipped'} normal force",
            f"dt = {d['dt']:.6g} = t_c / {d['steps_per_contact']:.4g} "
            f"(shortest contact t_c = {d['t_c_min']:.6g})",
        ]
        if sim.flags.threads:
            lines.append(
                f"large scene: particles renumbered in space order every "
                f"{reorder.REORDER_EVERY} steps; time loop in two halves on {sim.threads} "
                "thread(s) (numerics.threads; the numbers do not depend on it)"
            )
        for name, p in d["pair_types"].items():
            lines.append(
                f"  {name}: m_eff = {p['m_eff']:.4g}, gamma_n = {p['gamma_n']:.5g}, "
                f"t_c = {p['t_c']:.5g}, e_n = {p['e_n']:.4f}"
            )
        if run is not None:
            steps = math.ceil(run.t_end / d["dt"] - 1e-9)
            lines.append(f"run to t = {run.t_end:g}: {steps} steps")
            if run.checkpoint_interval > 0:
                every = steps_every(run.checkpoint_interval, d["dt"])
                lines.append(
                    f"a resumable checkpoint at the output path every "
                    f"{run.checkpoint_interval:g} tau ({every} steps)"
                )
        return lines

    def run(
        self,
        config: SceneConfig,
        output: Path,
        *,
        resume: bool | Path = False,
        progress: ProgressCallback | None = None,
        provenance: dict[str, Any] | None = None,
        run: RunSettings | None = None,
        profile: OnTheFlyProfile | None = None,
    ) -> dict[str, Any]:
        resume_from = None
        if resume:
            resume_from = Path(output) if resume is True else Path(resume)
        return simulate(
            config,
            output,
            run=run or RunSettings(),
            profile=profile,
            resume=resume_from,
            progress=progress,
            provenance=provenance,
        )


# ---------------------------------------------------------------------------- checkpoints
def _put(group, name: str, arr: np.ndarray) -> None:
    """Write ``arr`` as ``group[name]``, in place when it exists: periodic checkpoints reuse
    their datasets (resizable along the first axis, as the neighbour list's length changes)
    instead of deleting and recreating them, which HDF5 would not give the space back for."""
    arr = np.asarray(arr)
    ds = group.get(name)
    if (
        ds is not None
        and ds.dtype == arr.dtype
        and ds.ndim == arr.ndim
        and ds.shape[1:] == arr.shape[1:]
        and (ds.shape == arr.shape or ds.maxshape[:1] == (None,))  # (a scalar: maxshape ())
    ):
        if ds.shape != arr.shape:
            ds.resize(arr.shape)
        ds[...] = arr
        return
    if ds is not None:
        del group[name]
    if arr.ndim == 0:
        group.create_dataset(name, data=arr)
    else:
        group.create_dataset(name, data=arr, maxshape=(None, *arr.shape[1:]), chunks=True)


def _write_checkpoint(f, sim, accumulator, settings_json: str) -> None:
    g = f.require_group("checkpoint")
    g.attrs["version"] = CHECKPOINT_VERSION
    g.attrs["step"] = sim.state.step
    g.attrs["time"] = sim.time
    g.attrs["seed"] = sim.seed
    g.attrs["engine_config"] = json.dumps(sim.config.model_dump(mode="json"), sort_keys=True)
    g.attrs["run_settings"] = settings_json
    g.attrs["rng_state"] = json.dumps(sim.state.rng_state, default=int)
    arrays = g.require_group("state")
    state = sim.state.arrays()
    for name in set(arrays) - set(state):
        del arrays[name]
    for name, arr in state.items():
        _put(arrays, name, arr)
    if accumulator is not None:
        pg = g.require_group("profile")
        for key, value in accumulator.state().items():
            if isinstance(value, np.ndarray):
                _put(pg, key, value)
            else:
                pg.attrs[key] = value


def _read_checkpoint(path: Path):
    import h5py

    from granflow_dem.simulation import State

    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise InputFileError(path, f"cannot open the run to resume ({exc})") from None
    with f:
        if "checkpoint" not in f:
            raise InputFileError(path, "no /checkpoint: this file cannot be resumed")
        g = f["checkpoint"]
        if int(g.attrs["version"]) != CHECKPOINT_VERSION:
            raise InputFileError(path, f"checkpoint version {g.attrs['version']} not supported")
        arrays = {k: np.asarray(v[()]) for k, v in g["state"].items()}
        state = State(
            step=int(g.attrs["step"]), rng_state=json.loads(g.attrs["rng_state"]), **arrays
        )
        meta = {
            "seed": int(g.attrs["seed"]),
            "engine_config": json.loads(g.attrs["engine_config"]),
            "time": float(g.attrs["time"]),
        }
        profile_state = None
        if "profile" in g:
            pg = g["profile"]
            profile_state = {k: np.asarray(v[()]) for k, v in pg.items()}
            profile_state.update({k: v for k, v in pg.attrs.items()})
    return state, meta, profile_state


def _publish_checkpoint(f, tmp: Path, output: Path, sim, accumulator, settings_json) -> None:
    """Put a complete, resumable copy of the run so far at ``output`` (atomically: a copy
    beside it, then a rename), while the run goes on writing ``tmp``."""
    _write_checkpoint(f, sim, accumulator, settings_json)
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


# ---------------------------------------------------------------------------- the run
class _Interrupt:
    """Turns SIGTERM into KeyboardInterrupt for the run, so both leave a valid file."""

    def __enter__(self):
        self._old = None
        with contextlib.suppress(ValueError):  # not the main thread: leave signals alone
            self._old = signal.signal(signal.SIGTERM, self._raise)
        return self

    @staticmethod
    def _raise(signum, frame):
        raise KeyboardInterrupt

    def __exit__(self, *exc):
        if self._old is not None:
            signal.signal(signal.SIGTERM, self._old)
        return False


def simulate(
    config: SceneConfig,
    output: str | Path,
    *,
    run: RunSettings | None = None,
    profile: OnTheFlyProfile | None = None,
    resume: str | Path | None = None,
    progress: ProgressCallback | None = None,
    provenance: dict[str, Any] | None = None,
    source: str = "engine",
) -> dict[str, Any]:
    """Run ``config`` to ``run.t_end`` and write ``output`` (H5MD) atomically.

    ``resume``: a file written by an earlier run (possibly interrupted) of the same engine
    config; the run continues from its checkpoint, bit for bit as if never stopped, and the
    output holds the old frames followed by the new ones. Returns a summary dict.
    """
    import h5py

    from granflow import __version__
    from granflow.atomic import atomic_output
    from granflow.config import resolve_seed
    from granflow.trajectory import TrajectoryWriter
    from granflow_dem.simulation import Simulation

    run = run or RunSettings()
    output = Path(output)
    profile_state = None
    if resume is not None:
        resume = Path(resume)
        state, meta, profile_state = _read_checkpoint(resume)
        saved = meta["engine_config"]
        now = config.model_dump(mode="json")
        if saved != now:
            diff = sorted(k for k in set(saved) | set(now) if saved.get(k) != now.get(k))
            raise ConfigError(
                f"the engine config differs from the one {resume} was run with (sections "
                f"{', '.join(diff)}); a resumed run must simulate the same scene",
                source=source,
                key="engine",
            )
        seed = meta["seed"]
        sim = Simulation(config, seed, state=state, source=source)
        if run.t_end <= sim.time + 0.5 * sim.dt:
            raise ConfigError(
                f"t_end = {run.t_end:g} is not after the checkpoint's t = {sim.time:g}; raise "
                "run.t_end to continue",
                source=source,
                key="run.t_end",
            )
    else:
        seed = resolve_seed(run.seed)
        sim = Simulation(config, seed, source=source)
    dt = sim.dt
    end_step = int(math.ceil(run.t_end / dt - 1e-9))
    frame_every = steps_every(run.frame_interval, dt) if run.frame_interval > 0 else 0
    obs_interval = run.observable_interval or (
        run.frame_interval if run.frame_interval > 0 else run.t_end / 1000
    )
    obs_every = steps_every(obs_interval, dt)
    checkpoint_every = (
        steps_every(run.checkpoint_interval, dt) if run.checkpoint_interval > 0 else 0
    )

    accumulator = None
    sample_every = 0
    if profile is not None:
        from granflow.profiling import LayerAccumulator, ProfileSettings

        settings = profile.settings
        if not isinstance(settings, ProfileSettings):
            settings = ProfileSettings.model_validate(settings or {})
        if profile_state is not None:
            accumulator = LayerAccumulator.from_state(profile_state, settings, sim.scene_meta())
        else:
            accumulator = LayerAccumulator(settings, sim.scene_meta())
        sample_every = steps_every(profile.sample_interval, dt)

    settings_json = json.dumps(run.model_dump(mode="json"), sort_keys=True)
    from granflow.config import to_toml

    scene_toml = to_toml({"engine": {"kind": "dem", **config.model_dump(mode="json")}})
    interrupted = False
    t_wall0 = time.perf_counter()
    start_step = sim.state.step
    with atomic_output(output) as tmp:
        if resume is not None:
            shutil.copyfile(resume, tmp)
            f = h5py.File(tmp, "r+")
        else:
            f = h5py.File(tmp, "w")
        with f, _Interrupt():
            if resume is not None:
                writer = TrajectoryWriter.reopen(f)
                if "profiles" in f:
                    del f["profiles"]
            else:
                d, m, fixed, ids = sim.all_static()
                b = sim.regular_base
                params = {
                    "sin_theta": sim.scene_meta().sin_theta,
                    "g": config.gravity.g,
                    "diameter": config.particles.diameter,
                    "mass": sim.numbers.m_ref,
                    "dt": dt,
                    "base_top": b.top if b is not None else float("nan"),
                    "scene_toml": scene_toml,
                }
                writer = TrajectoryWriter.create(
                    f,
                    diameter=d,
                    mass=m,
                    fixed=fixed,
                    ids=ids,
                    box=sim.box(),
                    has_omega=sim.state.w is not None,
                    creator_version=__version__,
                    parameters=params,
                    write_frames=frame_every > 0,
                )
                writer.append_observables(0, 0.0, sim.observables())
                if frame_every:
                    writer.append_frame(sim.frame())
                if accumulator is not None:
                    accumulator.add(sim.frame())
            from granflow.schema import write_provenance

            if provenance is None:  # called from Python: record what this call knows
                from granflow.provenance import collect

                provenance = collect(config_toml=scene_toml, seed=seed, plugins=[DEMEngine])
            record = {**provenance, "seed": seed}
            if "provenance" in f:  # a resumed run: keep the first record, add this one
                k = sum(1 for name in f["provenance"] if name.startswith("resume_"))
                write_provenance(f["provenance"].create_group(f"resume_{k + 1}"), record)
            else:
                write_provenance(f.create_group("provenance"), record)
            chunk = 1000
            try:
                while sim.state.step < end_step:
                    step = sim.state.step
                    targets = [end_step, step + chunk]
                    for every in (frame_every, obs_every, sample_every, checkpoint_every):
                        if every:
                            targets.append((step // every + 1) * every)
                    target = min(targets)
                    t0 = time.perf_counter()
                    sim.advance(target - step)
                    elapsed = time.perf_counter() - t0
                    # size the next chunk for about REPORT_SECONDS of work
                    rate = (target - step) / max(elapsed, 1e-6)
                    chunk = int(min(max(rate * REPORT_SECONDS, 100), 10_000_000))
                    step = sim.state.step
                    if obs_every and step % obs_every == 0:
                        writer.append_observables(step, sim.time, sim.observables())
                    if frame_every and step % frame_every == 0:
                        writer.append_frame(sim.frame())
                    if sample_every and step % sample_every == 0:
                        accumulator.add(sim.frame())
                    if checkpoint_every and step % checkpoint_every == 0 and step < end_step:
                        writer.flush()
                        _publish_checkpoint(f, tmp, output, sim, accumulator, settings_json)
                    wall = time.perf_counter() - t_wall0
                    steps_per_s = (step - start_step) / max(wall, 1e-9)
                    report(
                        progress,
                        "simulate",
                        sim.time,
                        run.t_end,
                        unit="tau",
                        info={
                            "steps/s": float(steps_per_s),
                            "particle-steps/s": float(steps_per_s * sim.n_flow),
                            "contacts": sim.contact_count,
                        },
                    )
            except KeyboardInterrupt:
                interrupted = True
            # (no extra sample at t_end: a resumed file must equal an uninterrupted one; the
            # checkpoint holds the end state)
            writer.flush()
            _write_checkpoint(f, sim, accumulator, settings_json)
            f.attrs["status"] = "interrupted" if interrupted else "complete"
            if accumulator is not None and accumulator.n_frames:
                from granflow.schema import write_profiles

                source_info = {"kind": "engine", "name": "dem", "inputs": [str(output)]}
                profiles = accumulator.result(source_info)
                write_profiles(f.require_group("profiles"), profiles)
    wall = time.perf_counter() - t_wall0
    steps = sim.state.step - start_step
    summary = {
        "steps": steps,
        "time": sim.time,
        "wall_s": wall,
        "steps_per_s": steps / wall if wall > 0 else float("nan"),
        "interrupted": interrupted,
        "seed": seed,
        "dt": dt,
        "output": str(output),
    }
    if interrupted:
        raise KeyboardInterrupt(summary)
    return summary
