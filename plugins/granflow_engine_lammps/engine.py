"""The ``lammps`` engine plugin: a granflow scene run in LAMMPS, under the core's run driver.

One MPI rank (the default): the LAMMPS Python module runs in this process as a stepper of the
run driver (granflow.driver). The driver advances it with ``run N pre no post no`` between
its outputs and the stepper reads the atoms and computes back through the library interface,
so frames, observables, on-the-fly profiles and Ctrl-C are the core's, as for any engine.
Several ranks (``mpi_ranks > 1``, the ``whole_run`` capability): a Python process cannot
become several MPI ranks, so the scene runs in one piece as ``mpiexec -n R lmp -in in.granflow``
in a child process that writes dumps and the observables table; a replaying stepper then hands
them to the driver. Either way the output is a granflow run file (docs/architecture.md).

Files, in a folder ``<output>.lammps`` beside the output (``keep_files``): the data file, the
stand-alone input (``cd run.h5.lammps && lmp -in in.granflow`` runs the same scene), LAMMPS's
log, and for a run on several ranks its dumps and observables table. LAMMPS keeps no state
granflow could restore bit for bit, so the engine has no ``resume`` capability.
"""

from __future__ import annotations

import subprocess
import time
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from granflow.data import Frame, SceneMeta
from granflow.driver import simulate as drive
from granflow.errors import ConfigError, GranflowError, InputFileError, NumericalError
from granflow.plugin import Stepper
from granflow.progress import ProgressCallback, report
from granflow.run import Schedule
from granflow_engine_lammps import LammpsEngine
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

#: how often a run on several ranks looks at its progress and at the stop flag, in seconds
POLL_SECONDS = 0.5
#: what LAMMPS can measure of granflow's observables (no elastic or dissipated energy: the
#: granular pair styles tally neither)
OBSERVABLES = (
    "kinetic_energy_translational",
    "kinetic_energy_rotational",
    "potential_energy",
    "contact_count",
)
_ATOM, _VECTOR, _ARRAY = 1, 1, 2  # LAMMPS library: LMP_STYLE_ATOM, LMP_TYPE_VECTOR, _ARRAY
_LOCAL, _ROWS = 2, 4  # LMP_STYLE_LOCAL, LMP_SIZE_ROWS
#: the per-contact computes of the contact stress (as docs/profiles.md has them for a dump local)
PAIR_COMPUTES = (
    "compute granflow_pid all property/local patom1 patom2",
    "compute granflow_pf all pair/local fx fy p1 p2",
)


class LammpsRunError(GranflowError):
    """LAMMPS stopped with an error; the message quotes it and names the log."""


class LammpsEngineImpl(LammpsEngine):
    """The methods of :class:`granflow_engine_lammps.LammpsEngine` (its ``implementation``:
    ``LammpsEngine()`` is an instance of this class)."""

    Config: ClassVar[type[LammpsConfig]] = LammpsConfig

    def time_step(self, config: LammpsConfig, seed: int = 0) -> float:
        return LammpsScene.build(config, seed).dt

    def plan(self, config: LammpsConfig, seed: int = 0) -> list[str]:
        scene = LammpsScene.build(config, seed=seed)
        n = scene.numbers
        return [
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
            "LAMMPS files (input, data, log) in <output>.lammps"
            + ("" if config.keep_files else ", deleted after the run"),
        ]

    def start(
        self,
        config: LammpsConfig,
        seed: int,
        *,
        workdir: Path | None = None,
        measures: frozenset[str] = frozenset(),
    ):
        # (measures: LAMMPS' input defines its contact computes at measure_contacts, whatever
        # was announced)
        return LammpsStepper(LammpsScene.build(config, seed), _checked(workdir))

    def whole_run(self, config: LammpsConfig) -> bool:
        return config.mpi_ranks > 1

    def run_whole(
        self,
        config: LammpsConfig,
        seed: int,
        schedule: Schedule,
        *,
        workdir: Path | None,
        progress: ProgressCallback | None,
        should_stop: Callable[[], bool],
    ) -> ReplayStepper | None:
        folder = _checked(workdir)
        scene = LammpsScene.build(config, seed)
        frame_every, sample_every = schedule.frame_every, schedule.sample_every
        samples = SAMPLES_DUMP
        if sample_every and sample_every == frame_every:
            samples, sample_every = FRAMES_DUMP, 0  # one dump serves both
        scene.write_data(folder / DATA_FILE)
        setup = scene.setup_commands(
            frame_every=frame_every,
            sample_every=sample_every,
            observable_every=schedule.observable_every,
        )
        scene.write_input(folder / INPUT_FILE, setup, schedule.end_step)
        if not _run_mpi(scene, folder, schedule, progress, should_stop):
            return None
        return ReplayStepper(scene, folder, schedule, samples)


def _checked(workdir: Path | None) -> Path:
    if workdir is None:
        raise GranflowError("the lammps engine needs a folder for its files (workdir)")
    if any(c.isspace() for c in str(workdir.resolve())):
        raise ConfigError(
            f"LAMMPS input commands cannot name files under {workdir.parent.resolve()} "
            "(the path holds white space); write the output elsewhere",
            source="engine",
            key="--output",
        )
    return workdir


# ---------------------------------------------------------------------------- errors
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


def _log_version(log: Path) -> str:
    try:
        first = log.read_text(errors="replace").splitlines()[0]
    except (OSError, IndexError):
        return "unknown"
    return first.removeprefix("LAMMPS (").rstrip(")") if first.startswith("LAMMPS (") else first


# ---------------------------------------------------------------------------- one rank
class _SceneStepper(Stepper):
    """What both steppers share: the scene, its folder, the LAMMPS version of the log."""

    def __init__(self, scene: LammpsScene, folder: Path):
        self.scene = scene
        self.folder = folder
        self.dt = scene.dt
        self.step = 0
        self.version = "unknown"

    def scene_meta(self) -> SceneMeta:
        return self.scene.scene_meta()

    def describe(self) -> dict[str, Any]:
        return {
            "lammps_version": self.version,
            "pair_style": self.scene.config.pair_style,
            "base_top": self.scene.base_top,
        }


class LammpsStepper(_SceneStepper):
    """LAMMPS in this process: ``run N pre no post no`` per :meth:`advance`, the atoms read
    back through the library interface (sorted by id: LAMMPS reorders its atoms)."""

    def __init__(self, scene: LammpsScene, folder: Path):
        from granflow_engine_lammps.library import load_lammps

        super().__init__(scene, folder)
        self._log = folder / LOG_FILE
        lammps = load_lammps()
        scene.write_data(folder / DATA_FILE)
        self.lmp = lammps(cmdargs=["-log", str(self._log), "-screen", "none", "-nocite"])
        commands = scene.scene_commands(folder=f"{folder.resolve()}/")
        self._call(lambda: self.lmp.commands_list([*commands, "run 0 post no"]))
        self.version = _log_version(self._log)
        self._masses_checked = False

    def _call(self, command: Callable[[], Any]) -> None:
        try:
            command()
        except Exception as exc:  # LAMMPS raises plain Exceptions carrying its ERROR text
            if isinstance(exc, GranflowError):
                raise
            _raise_for(str(exc).strip() or _log_error(self._log), self._log, self.scene)

    def advance(self, n_steps: int) -> None:
        self._call(lambda: self.lmp.command(f"run {n_steps} pre no post no"))
        self.step += n_steps

    def _per_atom(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """(id order, the atom arrays LAMMPS holds now, local rows only)."""
        lmp, scene = self.lmp, self.scene
        n = int(lmp.extract_global("nlocal"))
        ids = np.asarray(lmp.numpy.extract_atom("id"))[:n]
        order = np.argsort(ids)
        if n != scene.n_total or not np.array_equal(ids[order], np.arange(1, n + 1)):
            raise NumericalError(
                f"LAMMPS holds {n} atoms at step {self.step}, the scene {scene.n_total}: atoms "
                f"were lost; log: {self._log}"
            )
        names = ("x", "v", "omega", "rmass")
        return order, {name: np.asarray(lmp.numpy.extract_atom(name))[:n] for name in names}

    def frame(self) -> Frame:
        scene = self.scene
        order, atoms = self._per_atom()
        if not self._masses_checked:  # LAMMPS's masses are the scene's (density/disc)
            mass = atoms["rmass"][order]
            if not np.allclose(mass, scene.mass, rtol=1e-9, atol=0):
                raise LammpsRunError(
                    f"LAMMPS's masses differ from the scene's (first {mass[:3]} vs "
                    f"{scene.mass[:3]}); log: {self._log}"
                )
            self._masses_checked = True
        rotation = scene.config.has("rotation")
        return Frame(
            step=self.step,
            time=self.time,
            position=atoms["x"][order, :2],
            velocity=atoms["v"][order, :2],
            diameter=scene.diameter,
            mass=scene.mass,
            fixed=scene.fixed,
            box=scene.box(),
            omega=atoms["omega"][order, 2] if rotation else None,
            ids=scene.ids,
        )

    def measure_contacts(self, grid) -> None:
        """Define the per-contact computes; :meth:`contact_sums` reads them at each sample."""
        self._grid = grid
        self._call(lambda: self.lmp.commands_list([*PAIR_COMPUTES, "run 0 post no"]))

    def contact_sums(self):
        """The contact sums of the state now (a snapshot, ``duration = 0``: LAMMPS integrates
        nothing between samples), from LAMMPS's own per-contact forces, split along the branch
        lines as a reader's ``dump local`` is (granflow_reader_lammps.pairs)."""
        from granflow_reader_lammps.pairs import PairTable, contacts_for

        from granflow.stress import LayerContactSums, contact_layer_sums

        lmp = self.lmp
        rows = int(lmp.extract_compute("granflow_pf", _LOCAL, _ROWS) or 0)
        ids = np.zeros((0, 2), np.int64)
        forces = np.zeros((0, 4))
        if rows:
            ids = np.asarray(lmp.numpy.extract_compute("granflow_pid", _LOCAL, _ARRAY))[:rows]
            forces = np.asarray(lmp.numpy.extract_compute("granflow_pf", _LOCAL, _ARRAY))[:rows]
        frame = self.frame()  # rows in LAMMPS id order (1, 2, ...): the ids the computes give
        frame = replace(frame, ids=np.arange(1, frame.n_particles + 1, dtype=np.int64))
        table = PairTable(self.step, ids.astype(np.int64), forces[:, :2], forces[:, 2:4])
        contacts = contacts_for(frame, table, 1.0, self._log)
        sums = contact_layer_sums(contacts, frame.position[:, 1], self._grid)
        return LayerContactSums(self._grid, sums, 0.0)

    def observables(self) -> dict[str, float]:
        """granflow's definitions (docs/lammps-engine.md), from the atoms and two computes
        (unwrapped x, contacts per atom) that the library brings up to date on request."""
        scene, lmp = self.scene, self.lmp
        order, atoms = self._per_atom()
        flow = ~scene.fixed
        m = scene.mass[flow]
        v = atoms["v"][order, :2][flow]
        w = atoms["omega"][order, 2][flow]
        r = scene.diameter[flow] / 2
        n = order.size
        xu = np.asarray(lmp.numpy.extract_compute("spin", _ATOM, _ARRAY))[:n][order, 2][flow]
        y = atoms["x"][order, 1][flow]
        contacts = np.asarray(lmp.numpy.extract_compute("cflow", _ATOM, _VECTOR))[:n].sum()
        contacts = (
            0.5 * contacts
            + np.asarray(lmp.numpy.extract_compute("cfixed", _ATOM, _VECTOR))[:n].sum()
        )
        return {
            "kinetic_energy_translational": 0.5 * float(np.sum(m * np.einsum("ij,ij->i", v, v))),
            "kinetic_energy_rotational": 0.5 * float(np.sum(0.5 * m * r**2 * w**2)),
            "potential_energy": -float(np.sum(m * (scene.gx * xu + scene.gy * y))),
            "contact_count": float(contacts),
        }

    def close(self) -> None:
        """Close LAMMPS; leave the stand-alone input of the steps run (or no files at all)."""
        self.lmp.close()
        if self.scene.config.keep_files:
            self.scene.write_input(self.folder / INPUT_FILE, self.scene.scene_commands(), self.step)
        else:
            _empty(self.folder)


def _empty(folder: Path) -> None:
    for path in folder.iterdir():
        path.unlink()


# ---------------------------------------------------------------------------- several ranks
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


def _run_mpi(scene, folder: Path, schedule: Schedule, progress, should_stop) -> bool:
    """``mpiexec -n R lmp -in in.granflow`` in the run folder, progress read from the
    observables table as it grows; False when ``should_stop`` turned true first."""
    import os

    from granflow_engine_lammps.library import mpi_commands

    command = [*mpi_commands(scene.config.mpi_ranks), "-in", INPUT_FILE]
    command += ["-log", LOG_FILE, "-screen", "none", "-nocite"]
    env = {**os.environ, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "1")}
    t_end = schedule.end_step * schedule.dt
    with open(folder / "mpiexec.out", "wb") as out:
        proc = subprocess.Popen(command, cwd=folder, env=env, stdout=out, stderr=subprocess.STDOUT)
        while proc.poll() is None:
            if should_stop():
                proc.terminate()
                proc.wait()
                return False
            time.sleep(POLL_SECONDS)
            step = _last_step(folder / OBSERVABLES_FILE)
            if step is not None:
                report(progress, "simulate", step * scene.dt, t_end, unit="tau")
    if proc.returncode != 0 and should_stop():  # a terminal's Ctrl-C reached mpiexec too
        return False
    if proc.returncode != 0:
        message = _log_error(folder / LOG_FILE)
        if message == "(no log)":
            message = (folder / "mpiexec.out").read_text(errors="replace").strip()[-500:]
        _raise_for(f"exit status {proc.returncode}: {message}", folder / LOG_FILE, scene)
    return True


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


def _dump_frames(path: Path, scene: LammpsScene) -> Iterator[Frame]:
    """Frames of one of our dumps, as granflow frames of the scene (ids, box, statics)."""
    from granflow_reader_lammps import LammpsDumpReader
    from granflow_reader_lammps.reader import LammpsDumpConfig

    reader = LammpsDumpReader()
    cfg = LammpsDumpConfig(dt=scene.dt, base_types=[FIXED_TYPE])
    box = scene.box()
    rotation = scene.config.has("rotation")
    expected_ids = np.arange(1, scene.n_total + 1)
    for frame in reader.frames([path], cfg):
        if frame.ids is None or not np.array_equal(frame.ids, expected_ids):
            raise InputFileError(
                path,
                f"frame at step {frame.step} does not hold atoms 1..{scene.n_total} in order "
                "(atoms were lost or the dump is not sorted)",
            )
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


class _Dump:
    """A dump read forward: the frame at a step, when the dump has one."""

    def __init__(self, frames: Iterator[Frame]):
        self.frames = frames
        self.head: Frame | None = None

    def at(self, step: int) -> Frame | None:
        while self.head is None or self.head.step < step:
            self.head = next(self.frames, None)
            if self.head is None:
                return None
        return self.head if self.head.step == step else None


class ReplayStepper(_SceneStepper):
    """A finished run on several ranks, replayed to the driver from its dumps and table."""

    def __init__(self, scene: LammpsScene, folder: Path, schedule: Schedule, samples: str):
        super().__init__(scene, folder)
        self.version = _log_version(folder / LOG_FILE)
        steps, values = _read_observables(folder / OBSERVABLES_FILE)
        self._observables = {int(s): row for s, row in zip(steps, values, strict=True)}
        self._dumps = [
            _Dump(_dump_frames(folder / name, scene))
            for name in dict.fromkeys((FRAMES_DUMP, samples))
            if (folder / name).exists()
        ]

    def advance(self, n_steps: int) -> None:
        self.step += n_steps

    def frame(self) -> Frame:
        found = [d.at(self.step) for d in self._dumps]
        frame = next((f for f in found if f is not None), None)
        if frame is None:
            raise InputFileError(self.folder, f"the dumps hold no frame at step {self.step}")
        return frame

    def observables(self) -> dict[str, float]:
        row = self._observables.get(self.step)
        if row is None:
            raise InputFileError(
                self.folder / OBSERVABLES_FILE, f"no observables at step {self.step}"
            )
        return {name: float(v) for name, v in zip(OBSERVABLES, row, strict=True)}

    def close(self) -> None:
        if not self.scene.config.keep_files:
            _empty(self.folder)


def simulate(config: LammpsConfig, output: str | Path, **options: Any) -> dict[str, Any]:
    """Run ``config`` in LAMMPS to ``run.t_end`` and write ``output`` (a granflow run file),
    with the LAMMPS files in ``<output>.lammps``: the core's :func:`granflow.driver.simulate`
    with this engine (options ``run``, ``profile``, ``resume``, ``progress``, ...)."""
    return drive(LammpsEngine(), config, output, **options)
