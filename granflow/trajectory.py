"""granflow trajectory files (H5MD 1.1 layout, docs/architecture.md): writer and frame iterator.

The writer appends frames to resizable datasets in an open ``h5py.File``; the caller owns the
file (and writes it through :func:`granflow.atomic.atomic_output`). :func:`iter_frames` reads
frames back one at a time, so memory stays bounded whatever the file's length.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from granflow.data import Box, Frame
from granflow.errors import InputFileError, SchemaVersionError

H5MD_VERSION = (1, 1)
PARTICLES = "/particles/all"
OBSERVABLES = (
    "kinetic_energy_translational",
    "kinetic_energy_rotational",
    "potential_energy",
    "elastic_energy",
    "dissipated_energy",
    "contact_count",
)
_UNITS = {
    "position": "sigma",
    "velocity": "sigma/tau",
    "omega": "1/tau",
    "kinetic_energy_translational": "m*sigma^2/tau^2",
    "kinetic_energy_rotational": "m*sigma^2/tau^2",
    "potential_energy": "m*sigma^2/tau^2",
    "elastic_energy": "m*sigma^2/tau^2",
    "dissipated_energy": "m*sigma^2/tau^2",
    "contact_count": "1",
}


def _time_series(group, name: str, shape: tuple[int, ...], dtype=np.float64):
    """An H5MD time-dependent element: step, time, value, all growing along axis 0."""
    g = group.create_group(name)
    g.create_dataset("step", shape=(0,), maxshape=(None,), dtype=np.int64, chunks=(256,))
    g.create_dataset("time", shape=(0,), maxshape=(None,), dtype=np.float64, chunks=(256,))
    chunk = (1, *shape) if shape else (256,)
    value = g.create_dataset(
        "value", shape=(0, *shape), maxshape=(None, *shape), dtype=dtype, chunks=chunk
    )
    if name in _UNITS:
        value.attrs["unit"] = _UNITS[name]
    g["time"].attrs["unit"] = "tau"
    return g


def _append(g, step, time, value) -> None:
    """Append one sample, or a block of them (1-D ``step``/``time``, values stacked)."""
    steps = np.atleast_1d(np.asarray(step, np.int64))
    times = np.atleast_1d(np.asarray(time, np.float64))
    values = np.asarray(value)
    if steps.size == 1 and values.shape == g["value"].shape[1:]:
        values = values[None]
    n = g["step"].shape[0]
    k = steps.size
    for key in ("step", "time", "value"):
        g[key].resize(n + k, axis=0)
    g["step"][n:] = steps
    g["time"][n:] = times
    g["value"][n:] = values


class TrajectoryWriter:
    """Writes one granflow trajectory into an open, writable ``h5py.File``."""

    #: observables are buffered and written in blocks: one h5py append per sample costs
    #: milliseconds, more than thousands of time steps
    OBSERVABLE_BLOCK = 4096

    def __init__(self, h5file, *, has_omega: bool, observables: Sequence[str] = OBSERVABLES):
        self.f = h5file
        self.has_omega = has_omega
        self.observables = tuple(observables)
        self._pending: list[tuple[int, float, dict[str, float]]] = []

    @classmethod
    def create(
        cls,
        h5file,
        *,
        diameter: np.ndarray,
        mass: np.ndarray,
        fixed: np.ndarray,
        ids: np.ndarray,
        box: Box,
        has_omega: bool,
        creator_version: str,
        parameters: Mapping[str, Any] | None = None,
        write_frames: bool = True,
        observables: Sequence[str] = OBSERVABLES,
    ) -> TrajectoryWriter:
        """Lay out a new trajectory in ``h5file``: the box, the time-independent particle
        data, growing datasets for frames (when ``write_frames``) and for each of the
        ``observables`` the engine measures (a subset of :data:`OBSERVABLES`)."""
        f = h5file
        h5md = f.create_group("h5md")
        h5md.attrs["version"] = np.array(H5MD_VERSION, np.int32)
        creator = h5md.create_group("creator")
        creator.attrs["name"] = "granflow"
        creator.attrs["version"] = creator_version
        author = h5md.create_group("author")
        author.attrs["name"] = "granflow user"
        part = f.require_group(PARTICLES)
        n = int(diameter.size)
        b = part.create_group("box")
        b.attrs["dimension"] = np.int32(2)
        b.attrs["boundary"] = np.array(
            ["periodic" if p else "none" for p in box.periodic], dtype="S8"
        )
        edges = np.asarray(box.hi, float) - np.asarray(box.lo, float)
        b.create_dataset("edges", data=edges)
        b.create_dataset("lo", data=np.asarray(box.lo, float))
        if write_frames:
            _time_series(part, "position", (n, 2))
            _time_series(part, "velocity", (n, 2))
            if has_omega:
                _time_series(part, "omega", (n,))
        part.create_dataset("diameter", data=np.asarray(diameter, float))
        part.create_dataset("mass", data=np.asarray(mass, float))
        part.create_dataset("fixed", data=np.asarray(fixed, np.uint8))
        part.create_dataset("id", data=np.asarray(ids, np.int64))
        obs = f.create_group("observables")
        for name in observables:
            _time_series(obs, name, ())
        params = f.create_group("parameters")
        for key, value in (parameters or {}).items():
            params.attrs[key] = value
        return cls(f, has_omega=has_omega, observables=observables)

    @classmethod
    def reopen(cls, h5file) -> TrajectoryWriter:
        """A writer that appends to a trajectory written earlier (``--resume``)."""
        if PARTICLES not in h5file:
            raise InputFileError(h5file.filename, "no /particles/all: not a granflow trajectory")
        names = [n for n in OBSERVABLES if n in h5file.get("observables", {})]
        return cls(h5file, has_omega=f"{PARTICLES}/omega" in h5file, observables=names)

    @property
    def n_frames(self) -> int:
        key = f"{PARTICLES}/position/step"
        return int(self.f[key].shape[0]) if key in self.f else 0

    def append_frame(self, frame: Frame) -> None:
        part = self.f[PARTICLES]
        if "position" not in part:
            return  # a profiles-only run: no frames stored
        _append(part["position"], frame.step, frame.time, frame.position)
        _append(part["velocity"], frame.step, frame.time, frame.velocity)
        if self.has_omega:
            _append(part["omega"], frame.step, frame.time, frame.omega)

    def append_observables(self, step: int, time: float, values: Mapping[str, float]) -> None:
        """Queue one sample of every observable; written by :meth:`flush` (call it before
        closing the file) or when the buffer is full."""
        self._pending.append((int(step), float(time), {k: values[k] for k in self.observables}))
        if len(self._pending) >= self.OBSERVABLE_BLOCK:
            self.flush()

    def flush(self) -> None:
        if not self._pending:
            return
        obs = self.f["observables"]
        steps = np.array([p[0] for p in self._pending], np.int64)
        times = np.array([p[1] for p in self._pending])
        for name in self.observables:
            _append(obs[name], steps, times, np.array([p[2][name] for p in self._pending]))
        self._pending.clear()


def _check_header(f, path: Path) -> None:
    if "h5md" not in f:
        raise InputFileError(path, "no /h5md group: not an H5MD file")
    version = tuple(int(v) for v in np.asarray(f["h5md"].attrs.get("version", (0, 0))))
    if version[0] != H5MD_VERSION[0]:
        raise SchemaVersionError(
            path, f"H5MD version {version} is not supported (this granflow reads 1.x)"
        )
    if f"{PARTICLES}/position" not in f:
        raise InputFileError(path, "no /particles/all/position: the file stores no frames")


def read_box(f) -> Box:
    b = f[f"{PARTICLES}/box"]
    edges = np.asarray(b["edges"][()], float)
    lo = np.asarray(b["lo"][()], float) if "lo" in b else np.zeros(edges.size)
    boundary = [s.decode() if isinstance(s, bytes) else str(s) for s in b.attrs["boundary"]]
    periodic = tuple(s == "periodic" for s in boundary)
    return Box(lo=lo, hi=lo + edges, periodic=periodic)


def frame_count(path: str | Path) -> int:
    """Frames stored in a granflow trajectory (0 for a run written without frames)."""
    import h5py

    with h5py.File(path, "r") as f:
        part = f.get(PARTICLES)
        if part is None or "position" not in part:
            return 0
        return int(part["position"]["step"].shape[0])


def iter_frames(
    path: str | Path, *, start: int = 0, stop: int | None = None, stride: int = 1
) -> Iterator[Frame]:
    """Yield the frames of a granflow trajectory in time order, one at a time."""
    import h5py

    from granflow.reading import hdf5_errors

    path = Path(path)
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise InputFileError(path, f"cannot open as HDF5 ({exc})") from None
    with hdf5_errors(path), f:
        _check_header(f, path)
        part = f[PARTICLES]
        box = read_box(f)
        diameter = np.asarray(part["diameter"][()], float)
        mass = np.asarray(part["mass"][()], float)
        fixed = np.asarray(part["fixed"][()]).astype(bool)
        ids = np.asarray(part["id"][()], np.int64) if "id" in part else None
        pos, vel = part["position"], part["velocity"]
        omega = part["omega"] if "omega" in part else None
        n_frames = pos["step"].shape[0]
        for k in range(start, n_frames if stop is None else min(stop, n_frames), stride):
            yield Frame(
                step=int(pos["step"][k]),
                time=float(pos["time"][k]),
                position=np.asarray(pos["value"][k], float),
                velocity=np.asarray(vel["value"][k], float),
                diameter=diameter,
                mass=mass,
                fixed=fixed,
                box=box,
                omega=None if omega is None else np.asarray(omega["value"][k], float),
                ids=ids,
            )
