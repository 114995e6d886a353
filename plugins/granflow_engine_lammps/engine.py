"""The ``lammps`` engine plugin: a granflow scene run in LAMMPS, written as a granflow run file.

A run writes, in a folder ``<output>.lammps`` beside the output: the data file, the input
(stand-alone: ``cd run.h5.lammps && lmp -in in.granflow``), LAMMPS's log, the dumps and the
observables table. The output itself is a granflow trajectory (H5MD layout of
docs/architecture.md): frames converted from the frames dump by the ``lammps-dump`` reader,
observables, scene parameters, provenance and, with a ``[profile]`` section, layer profiles
accumulated over the samples dump, so ``granflow profile``, ``fit`` and ``compare-models`` read
it as they read a ``dem`` run. Nothing is left half-written: the output appears (atomically)
only when LAMMPS finished and every dump was read back.
"""

from __future__ import annotations

import math
import re
import shutil
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from granflow.errors import ConfigError, GranflowError, InputFileError, NumericalError
from granflow.plugin import Engine, PluginConfig
from granflow.progress import ProgressCallback, report
from granflow.run import steps_every
from granflow_engine_lammps.config import LammpsConfig
from granflow_engine_lammps.script import (
    DATA_FILE,
    FIXED_TYPE,
    FRAMES_DUMP,
    INPUT_FILE,
    LOG_FILE,
    OBSERVABLES_FILE,
    SAMPLES_DUMP,
    LammpsScene,
)

#: aim for a progress report (and a chance to see Ctrl-C) about this often, in wall seconds
REPORT_SECONDS = 0.5
#: what LAMMPS can measure of granflow's observables (no elastic or dissipated energy: the
#: granular pair styles tally neither)
OBSERVABLES = (
    "kinetic_energy_translational",
    "kinetic_energy_rotational",
    "potential_energy",
    "contact_count",
)


class LammpsRunError(GranflowError):
    """LAMMPS stopped with an error; the message quotes it and names the log."""


class LammpsEngine(Engine):
    """LAMMPS (gran/hooke/history or granular pair style) running a granflow scene."""

    name: ClassVar[str] = "lammps"
    Config: ClassVar[type[PluginConfig]] = LammpsConfig
    capabilities: ClassVar[frozenset[str]] = frozenset(
        {
            "gravity",
            "normal_contact",
            "tangential_friction",
            "rotation",
            "bumpy_base",
            "periodic_x",
            "spin",
            "on_the_fly_profiles",
            "mpi",
        }
    )
    description: ClassVar[str] = (
        "LAMMPS through its Python module or mpiexec (optional extra: granflow[lammps])"
    )

    def plan(self, config: LammpsConfig, run=None) -> list[str]:
        scene = LammpsScene.build(config, seed=(run.seed if run and run.seed is not None else 0))
        n = scene.numbers
        lines = [
            f"engine lammps: {scene.n_flow} flowing + {scene.n_total - scene.n_flow} frozen "
            f"disks, effects {', '.join(config.effects)}",
            f"pair {scene.describe_contacts()}",
            f"k_n = {n.k_n:.6g}, k_t = {n.k_t:.6g}, mu = {n.mu:g}, dt = {n.dt:.6g} = t_c / "
            f"{n.steps_per_contact:.4g} (shortest contact t_c = {n.t_c_min:.6g})",
            (
                f"{config.mpi_ranks} MPI ranks: mpiexec -n {config.mpi_ranks} lmp -in {INPUT_FILE}"
                if config.mpi_ranks > 1
                else "1 MPI rank: the lammps Python module in this process"
            ),
        ]
        if run is not None:
            lines.append(f"run to t = {run.t_end:g}: {math.ceil(run.t_end / n.dt - 1e-9)} steps")
        lines.append(
            "LAMMPS files (input, data, log, dumps) in <output>.lammps"
            + ("" if config.keep_files else ", deleted after conversion")
        )
        return lines

    def run(
        self,
        config: LammpsConfig,
        output: Path,
        *,
        resume: bool | Path = False,
        progress: ProgressCallback | None = None,
        provenance: dict[str, Any] | None = None,
        run=None,
        profile=None,
    ) -> dict[str, Any]:
        if resume:
            raise ConfigError(
                "the lammps engine cannot resume a run (granflow keeps no LAMMPS restart "
                "file); start it again with a larger run.t_end, or use kind = 'dem'",
                source="simulate",
                key="--resume",
            )
        if run is not None and run.checkpoint_interval > 0:
            raise ConfigError(
                "the lammps engine writes no checkpoints while running (it cannot resume a "
                "run); set run.checkpoint_interval = 0, or use kind = 'dem'",
                source="simulate",
                key="run.checkpoint_interval",
            )
        return simulate(
            config, output, run=run, profile=profile, progress=progress, provenance=provenance
        )


# ---------------------------------------------------------------------------- running LAMMPS
def _log_error(log: Path) -> str:
    """The ERROR line(s) of a LAMMPS log, or its last lines."""
    try:
        lines = log.read_text(errors="replace").splitlines()
    except OSError:
        return "(no log)"
    errors = [ln.strip() for ln in lines if ln.startswith("ERROR")]
    return "; ".join(errors[-2:]) if errors else " | ".join(ln.strip() for ln in lines[-3:])


def _raise_for(message: str, log: Path, scene: LammpsScene) -> None:
    if "Fix halt" in message or "fix halt" in message:
        raise NumericalError(
            f"a flowing particle reached a speed above numerics.max_speed = "
            f"{scene.config.numerics.max_speed:g} (LAMMPS: {message}); the contact springs are "
            f"too stiff for dt or particles were placed deeply overlapping; log: {log}"
        )
    if "Lost atoms" in message or "Out of range atoms" in message:
        raise NumericalError(
            f"LAMMPS lost particles ({message}): a particle left the box through its fixed "
            f"lower face or moved too far in one step (dt = {scene.dt:.4g}); log: {log}"
        )
    raise LammpsRunError(f"LAMMPS stopped: {message}; log: {log}")


def _run_in_process(scene, setup, end_step, folder, run_t_end, progress) -> float:
    """One MPI rank through the lammps module, in chunks of about REPORT_SECONDS."""
    from granflow_engine_lammps.library import load_lammps

    log = folder / LOG_FILE
    lmp = load_lammps()(cmdargs=["-log", str(log), "-screen", "none", "-nocite"])
    loop = 0.0
    try:
        try:
            lmp.commands_list(setup)
            done, chunk, first = 0, min(end_step, 1000), True
            while done < end_step or first:
                n = min(chunk, end_step - done)
                last = done + n >= end_step
                options = ("" if first else " pre no") + ("" if last else " post no")
                t0 = time.perf_counter()
                lmp.command(f"run {n}{options}")
                elapsed = time.perf_counter() - t0
                loop += elapsed
                first = False
                done += n
                chunk = int(min(max(n / max(elapsed, 1e-6) * REPORT_SECONDS, 100), 10_000_000))
                report(
                    progress,
                    "simulate",
                    done * scene.dt,
                    run_t_end,
                    unit="tau",
                    info={"steps/s": done / max(loop, 1e-9), "engine": "lammps"},
                )
        except KeyboardInterrupt:
            raise GranflowError(
                "interrupted: the lammps engine keeps no checkpoint, so nothing was written; "
                "run it again"
            ) from None
        except Exception as exc:  # LAMMPS raises plain Exceptions carrying its ERROR text
            if isinstance(exc, GranflowError):
                raise
            _raise_for(str(exc).strip() or _log_error(log), log, scene)
    finally:
        lmp.close()
    return loop


def _last_step(path: Path) -> int | None:
    try:
        with open(path, "rb") as fh:
            fh.seek(0, 2)
            fh.seek(max(0, fh.tell() - 512))
            tail = fh.read().decode(errors="replace").splitlines()
    except OSError:
        return None
    for line in reversed(tail):
        parts = line.split()
        if parts and not line.startswith("#"):
            try:
                return int(parts[0])
            except ValueError:
                return None
    return None


def _run_mpi(scene, folder: Path, end_step, run_t_end, progress) -> float:
    """Several ranks: ``mpiexec -n R lmp -in in.granflow`` in the run folder, progress read
    from the observables table as it grows."""
    import os

    from granflow_engine_lammps.library import mpi_commands

    command = [*mpi_commands(scene.config.mpi_ranks), "-in", INPUT_FILE]
    command += ["-log", LOG_FILE, "-screen", "none", "-nocite"]
    env = {**os.environ, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1")}
    t0 = time.perf_counter()
    with open(folder / "mpiexec.out", "wb") as out:
        proc = subprocess.Popen(command, cwd=folder, env=env, stdout=out, stderr=subprocess.STDOUT)
        try:
            while proc.poll() is None:
                time.sleep(REPORT_SECONDS)
                step = _last_step(folder / OBSERVABLES_FILE)
                if step is not None:
                    report(progress, "simulate", step * scene.dt, run_t_end, unit="tau")
        except KeyboardInterrupt:
            proc.terminate()
            proc.wait()
            raise GranflowError(
                "interrupted: the lammps engine keeps no checkpoint, so nothing was written"
            ) from None
    if proc.returncode != 0:
        message = _log_error(folder / LOG_FILE)
        if message == "(no log)":
            message = (folder / "mpiexec.out").read_text(errors="replace").strip()[-500:]
        _raise_for(f"exit status {proc.returncode}: {message}", folder / LOG_FILE, scene)
    loop = _loop_seconds(folder / LOG_FILE)
    return loop if loop > 0 else time.perf_counter() - t0


_LOOP = re.compile(r"^Loop time of ([0-9.eE+-]+) on (\d+) procs")


def _loop_seconds(log: Path) -> float:
    """Sum of the log's ``Loop time`` lines (the time LAMMPS spent stepping)."""
    return sum(
        float(m.group(1))
        for line in log.read_text(errors="replace").splitlines()
        if (m := _LOOP.match(line))
    )


# ---------------------------------------------------------------------------- reading it back
def _read_observables(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(steps, values (k, 4)) of the ``fix ave/time`` table."""
    rows = []
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        if not line.strip() or line.startswith("#"):
            continue
        parts = line.split()
        if len(parts) != 1 + len(OBSERVABLES):
            raise InputFileError(path, f"expected {1 + len(OBSERVABLES)} columns", line=number)
        rows.append([float(p) for p in parts])
    table = np.array(rows, float).reshape(-1, 1 + len(OBSERVABLES))
    if not np.isfinite(table).all():
        raise NumericalError(f"{path}: LAMMPS reported non-finite energies (the run blew up)")
    return table[:, 0].astype(np.int64), table[:, 1:]


def _write_observables(f, steps: np.ndarray, values: np.ndarray, dt: float) -> None:
    obs = f["observables"]
    for name in list(obs):
        if name not in OBSERVABLES:
            del obs[name]  # LAMMPS cannot measure it: absent, never a made-up number
    for k, name in enumerate(OBSERVABLES):
        g = obs[name]
        for key, data in (("step", steps), ("time", steps * dt), ("value", values[:, k])):
            g[key].resize(data.size, axis=0)
            g[key][:] = data


def _granflow_frames(path: Path, scene: LammpsScene):
    """Frames of one of our dumps, as granflow frames of the scene (ids, box, statics)."""
    from granflow_reader_lammps import LammpsDumpReader
    from granflow_reader_lammps.reader import LammpsDumpConfig

    from granflow.data import Frame

    reader = LammpsDumpReader()
    cfg = LammpsDumpConfig(dt=scene.dt, base_types=[FIXED_TYPE])
    box = scene.box()
    rotation = scene.config.has("rotation")
    expected_ids = np.arange(1, scene.n_total + 1)
    checked = False
    for frame in reader.frames([path], cfg):
        if frame.ids is None or not np.array_equal(frame.ids, expected_ids):
            raise InputFileError(
                path,
                f"frame at step {frame.step} does not hold atoms 1..{scene.n_total} in order "
                "(atoms were lost or the dump is not sorted)",
            )
        if not checked:  # the masses LAMMPS used are the scene's (density/disc, not volume)
            if not np.allclose(frame.mass, scene.mass, rtol=1e-9, atol=0):
                raise LammpsRunError(
                    f"{path}: LAMMPS's masses differ from the scene's "
                    f"(first {frame.mass[:3]} vs {scene.mass[:3]})"
                )
            checked = True
        yield Frame(
            step=frame.step,
            time=frame.step * scene.dt,
            position=np.array(frame.position),
            velocity=np.array(frame.velocity),
            diameter=scene.diameter,
            mass=scene.mass,
            fixed=scene.fixed,
            box=box,
            omega=np.array(frame.omega) if rotation and frame.omega is not None else None,
            ids=scene.ids,
        )


# ---------------------------------------------------------------------------- the run
def simulate(
    config: LammpsConfig,
    output: str | Path,
    *,
    run=None,
    profile=None,
    progress: ProgressCallback | None = None,
    provenance: dict[str, Any] | None = None,
    source: str = "engine",
) -> dict[str, Any]:
    """Run ``config`` in LAMMPS to ``run.t_end`` and write ``output`` (a granflow run file)
    atomically, with the LAMMPS files in ``<output>.lammps``. Returns a summary dict."""
    import h5py
    from granflow_dem.engine import RunSettings

    from granflow import __version__
    from granflow.atomic import atomic_output
    from granflow.config import resolve_seed, to_toml
    from granflow.schema import write_provenance
    from granflow.trajectory import TrajectoryWriter
    from granflow_engine_lammps.library import load_lammps

    run = run or RunSettings()
    output = Path(output)
    if config.mpi_ranks == 1:
        load_lammps()  # fail early, before any file is made, when LAMMPS is missing
    seed = resolve_seed(run.seed)
    scene = LammpsScene.build(config, seed, source=source)
    dt = scene.dt
    end_step = int(math.ceil(run.t_end / dt - 1e-9))
    frame_every = steps_every(run.frame_interval, dt) if run.frame_interval > 0 else 0
    obs_interval = run.observable_interval or (
        run.frame_interval if run.frame_interval > 0 else run.t_end / 1000
    )
    obs_every = steps_every(obs_interval, dt)
    sample_every = steps_every(profile.sample_interval, dt) if profile is not None else 0
    samples_dump = SAMPLES_DUMP
    if sample_every and sample_every == frame_every:
        samples_dump, sample_every = FRAMES_DUMP, 0  # one dump serves both

    output.parent.mkdir(parents=True, exist_ok=True)
    final_dir = output.with_name(output.name + ".lammps")
    folder = Path(tempfile.mkdtemp(prefix=f".{output.name}.lammps-", dir=output.parent))
    if any(c.isspace() for c in str(folder.resolve())):
        shutil.rmtree(folder)
        raise ConfigError(
            f"LAMMPS input commands cannot name files under {folder.parent.resolve()} "
            "(the path holds white space); write the output elsewhere",
            source=source,
            key="--output",
        )
    scene_toml = to_toml({"engine": {"kind": "lammps", **config.model_dump(mode="json")}})
    t_wall0 = time.perf_counter()
    try:
        scene.write_data(folder / DATA_FILE)
        every = {
            "frame_every": frame_every,
            "sample_every": sample_every,
            "observable_every": obs_every,
        }
        scene.write_input(folder / INPUT_FILE, scene.setup_commands(**every), end_step)
        if config.mpi_ranks > 1:
            loop = _run_mpi(scene, folder, end_step, run.t_end, progress)
        else:
            absolute = scene.setup_commands(**every, folder=f"{folder.resolve()}/")
            loop = _run_in_process(scene, absolute, end_step, folder, run.t_end, progress)
        version = _log_version(folder / LOG_FILE)
        steps, values = _read_observables(folder / OBSERVABLES_FILE)
        with atomic_output(output) as tmp, h5py.File(tmp, "w") as f:
            params = {
                "sin_theta": scene.scene_meta().sin_theta,
                "g": config.gravity.g,
                "diameter": config.particles.diameter,
                "mass": scene.numbers.m_ref,
                "dt": dt,
                "base_top": scene.base_y + config.base.diameter / 2
                if scene.base_y is not None
                else float("nan"),
                "scene_toml": scene_toml,
                "engine": "lammps",
                "lammps_version": version,
                "pair_style": config.pair_style,
            }
            box = scene.box()
            writer = TrajectoryWriter.create(
                f,
                diameter=scene.diameter,
                mass=scene.mass,
                fixed=scene.fixed,
                ids=scene.ids,
                box=box,
                has_omega=config.has("rotation"),
                creator_version=__version__,
                parameters=params,
                write_frames=frame_every > 0,
            )
            _write_observables(f, steps, values, dt)
            if frame_every:
                for frame in _granflow_frames(folder / FRAMES_DUMP, scene):
                    writer.append_frame(frame)
            if provenance is None:
                from granflow.provenance import collect

                provenance = collect(config_toml=scene_toml, seed=seed, plugins=[LammpsEngine])
            record = {**provenance, "seed": seed, "lammps_version": version}
            write_provenance(f.create_group("provenance"), record)
            f.attrs["status"] = "complete"
            if profile is not None:
                _profiles(f, folder / samples_dump, scene, profile, output)
        if final_dir.exists():
            shutil.rmtree(final_dir)
        if config.keep_files:
            folder.rename(final_dir)
    finally:
        if folder.exists():
            shutil.rmtree(folder)
    wall = time.perf_counter() - t_wall0
    return {
        "steps": end_step,
        "time": end_step * dt,
        "wall_s": wall,
        "loop_s": loop,
        "steps_per_s": end_step / loop if loop > 0 else float("nan"),
        "interrupted": False,
        "seed": seed,
        "dt": dt,
        "output": str(output),
        "lammps_files": str(final_dir) if config.keep_files else None,
        "lammps_version": version,
    }


def _profiles(f, dump: Path, scene: LammpsScene, profile, output: Path) -> None:
    from granflow.profiling import LayerAccumulator, ProfileSettings
    from granflow.schema import write_profiles

    settings = profile.settings
    if not isinstance(settings, ProfileSettings):
        settings = ProfileSettings.model_validate(settings or {})
    accumulator = LayerAccumulator(settings, scene.scene_meta())
    for frame in _granflow_frames(dump, scene):
        accumulator.add(frame)
    if accumulator.n_frames:
        source_info = {"kind": "engine", "name": "lammps", "inputs": [str(output)]}
        write_profiles(f.require_group("profiles"), accumulator.result(source_info))


def _log_version(log: Path) -> str:
    try:
        first = log.read_text(errors="replace").splitlines()[0]
    except (OSError, IndexError):
        return "unknown"
    return first.removeprefix("LAMMPS (").rstrip(")") if first.startswith("LAMMPS (") else first
