"""H5MD trajectories: granflow's own run files (``granflow``) and H5MD from other programs
(``h5md``: LAMMPS ``dump h5md``, pyh5md, MDAnalysis' H5MD writer).

H5MD (https://www.nongnu.org/h5md/) stores each particle property as an *element*: either a
time-independent dataset, or a group with ``step``, ``time`` and ``value`` (first axis = frame).
``step``/``time`` may also be scalars with an ``offset`` attribute (fixed sampling interval).
Frames are read one at a time (one hyperslab per element), so memory stays bounded.
"""

from __future__ import annotations

import contextlib
import math
import warnings
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field as PydanticField
from pydantic import model_validator

from granflow.data import Box, Frame, ProfileSet, SceneMeta
from granflow.errors import InputFileError, SchemaVersionError
from granflow.plugin import PluginConfig, Reader
from granflow.reading import FLAT_TOLERANCE, first_populated, flatness_problem, hdf5_errors
from granflow_reader_h5md import GranflowRunReader, H5MDReader

HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
SUPPORTED_H5MD_MAJOR = 1

Axis = Literal["x", "y", "z"]
AXIS_INDEX = {"x": 0, "y": 1, "z": 2}


def _is_hdf5(path: Path) -> bool:
    try:
        with open(path, "rb") as fh:
            return fh.read(8) == HDF5_SIGNATURE
    except OSError:
        return False


def _creator(path: Path) -> str | None:
    """The H5MD creator name, or None when the file is not H5MD."""
    import h5py

    with h5py.File(path, "r") as f:
        if "h5md" not in f or "particles" not in f:
            return None
        creator = f["h5md"].get("creator")
        name = creator.attrs.get("name", "") if creator is not None else ""
        return name.decode() if isinstance(name, bytes) else str(name)


class _Element:
    """One H5MD element: per-frame access whether time-dependent or not."""

    def __init__(self, obj, path: Path, name: str):
        import h5py

        self.name = name
        self.path = path
        if isinstance(obj, h5py.Dataset):
            self.value, self.timed = obj, False
            self.step = self.time = None
            self.n_frames = None
            return
        if "value" not in obj:
            raise InputFileError(path, f"H5MD element {obj.name} has no 'value' dataset")
        self.value, self.timed = obj["value"], True
        self.n_frames = int(self.value.shape[0])
        self.step = self._series(obj, "step", int)
        self.time = self._series(obj, "time", float) if "time" in obj else None

    def _series(self, group, key: str, kind) -> np.ndarray | None:
        if key not in group:
            if key == "step":
                raise InputFileError(self.path, f"H5MD element {group.name} has no 'step'")
            return None
        ds = group[key]
        if ds.shape == ():  # fixed interval: value i = offset + i * interval
            offset = ds.attrs.get("offset", 0)
            return offset + np.arange(self.n_frames) * ds[()]
        arr = ds[()]
        if arr.shape[0] != self.n_frames:
            raise InputFileError(
                self.path,
                f"{group.name}/{key} has {arr.shape[0]} entries but value has "
                f"{self.n_frames} frames",
            )
        return arr.astype(kind)

    def at(self, i: int) -> np.ndarray:
        return np.asarray(self.value[i] if self.timed else self.value[()])


class H5MDConfig(PluginConfig):
    group: str | None = PydanticField(
        None, description="particle group under /particles (default: 'all', or the only one)"
    )
    axes: tuple[Axis, Axis] = PydanticField(
        ("x", "y"), description="file axes giving the slope frame's x (down-slope) and y (normal)"
    )
    base_species: list[int] = PydanticField(
        default_factory=list, description="species values of the fixed base particles"
    )
    diameter: float | None = PydanticField(
        None, gt=0, description="diameter (file units) when there is no diameter/radius element"
    )
    mass: float | None = PydanticField(
        None, gt=0, description="mass (file units) when there is no mass element"
    )
    sin_theta: float | None = PydanticField(None, gt=-1, lt=1, description="inclination sinθ")
    g: float = PydanticField(1.0, gt=0, description="gravity, granflow units")
    length_unit: float = PydanticField(1.0, gt=0, description="σ in the file's length units")
    time_unit: float = PydanticField(1.0, gt=0, description="τ in the file's time units")
    mass_unit: float = PydanticField(1.0, gt=0, description="m in the file's mass units")
    flat_tolerance: float = PydanticField(
        FLAT_TOLERANCE,
        ge=0,
        description="largest spread normal to the plane, in median particle diameters, that is "
        "still 2D (quasi-2D) data",
    )

    @model_validator(mode="after")
    def _check(self) -> H5MDConfig:
        if self.axes[0] == self.axes[1]:
            raise ValueError(f"axes must be two different axes (got {list(self.axes)})")
        return self


class GranflowRunConfig(PluginConfig):
    profiles: Literal["auto", "recompute", "stored"] = PydanticField(
        "auto",
        description="'recompute' from the trajectory, 'stored': the run's on-the-fly /profiles, "
        "'auto': the trajectory when present, else the stored profiles",
    )


def _pick_group(f, path: Path, name: str | None):
    parts = f["particles"]
    if name is not None:
        if name not in parts:
            raise InputFileError(
                path, f"no particle group {name!r}; groups: {', '.join(parts) or 'none'}"
            )
        return parts[name]
    if "all" in parts:
        return parts["all"]
    if len(parts) == 1:
        return parts[next(iter(parts))]
    raise InputFileError(
        path, f"several particle groups ({', '.join(parts)}): choose one with reader.group"
    )


def _box_of(group, path: Path, dim: int):
    """(edges element or array, boundary list, lo array) of an H5MD box."""
    if "box" not in group:
        raise InputFileError(path, f"{group.name} has no 'box' (H5MD requires one)")
    box = group["box"]
    boundary = [
        b.decode() if isinstance(b, bytes) else str(b) for b in box.attrs.get("boundary", [])
    ]
    if len(boundary) != dim:
        boundary = ["periodic"] * dim
    edges = _Element(box["edges"], path, "box/edges") if "edges" in box else None
    lo = box["lo"][()] if "lo" in box else np.zeros(dim)
    return edges, boundary, np.asarray(lo, float)


class _H5MDBase(Reader):
    """Shared frame iteration; subclasses say how fixed particles and scene are found."""

    def _check_version(self, f, path: Path) -> None:
        version = f["h5md"].attrs.get("version")
        if version is None:
            raise InputFileError(path, "/h5md has no 'version' attribute")
        major = int(np.asarray(version).reshape(-1)[0])
        if major != SUPPORTED_H5MD_MAJOR:
            raise SchemaVersionError(
                path,
                f"H5MD version {np.asarray(version).reshape(-1).tolist()} is not supported "
                f"(this granflow reads H5MD {SUPPORTED_H5MD_MAJOR}.x)",
            )

    def frames(self, paths: Sequence[Path], config: PluginConfig) -> Iterator[Frame]:
        paths = [Path(p) for p in paths]
        for p in paths:
            if not p.is_file():
                raise InputFileError(p, "file not found")
        for p in sorted(paths, key=self._first_time):
            yield from self._frames_of(p, config)

    def _first_time(self, path: Path) -> float:
        import h5py

        try:
            with h5py.File(path, "r") as f:
                el = _Element(_pick_group(f, path, None)["position"], path, "position")
                t = el.time if el.time is not None else el.step
                return float(t[0]) if t is not None and len(t) else 0.0
        except Exception:
            return 0.0

    @contextlib.contextmanager
    def _open(self, path: Path) -> Iterator[Any]:
        """The open file; whatever a damaged file makes h5py raise while it is read (also
        between the frames a generator yields) is an InputFileError naming it."""
        import h5py

        if not _is_hdf5(path):
            raise InputFileError(path, "not an HDF5 file")
        try:
            f = h5py.File(path, "r")
        except OSError as exc:
            raise InputFileError(path, f"cannot open as HDF5 ({exc})") from None
        with hdf5_errors(path), f:
            yield f

    # hooks -------------------------------------------------------------------------------
    def _axes(self, config) -> tuple[int, int]:
        a, b = getattr(config, "axes", ("x", "y"))
        return AXIS_INDEX[a], AXIS_INDEX[b]

    def _units(self, config) -> tuple[float, float, float]:
        return (
            getattr(config, "length_unit", 1.0),
            getattr(config, "time_unit", 1.0),
            getattr(config, "mass_unit", 1.0),
        )

    def _fixed(self, group, path, config, n, i) -> np.ndarray:
        raise NotImplementedError

    def _constant(self, group, path, config, names: tuple[str, ...], fallback, what: str):
        for name in names:
            if name in group:
                return _Element(group[name], path, name), name
        if fallback is None:
            raise InputFileError(
                path,
                f"{group.name} has no {' or '.join(names)} element; give the {what} "
                f"(--set reader.{what}=...)",
            )
        return None, None

    def _frames_of(self, path: Path, config) -> Iterator[Frame]:
        with self._open(path) as f:
            if "h5md" not in f or "particles" not in f:
                raise InputFileError(path, "not an H5MD file (no /h5md and /particles groups)")
            self._check_version(f, path)
            group = _pick_group(f, path, config.group)
            for required in ("position", "velocity"):
                if required not in group:
                    raise InputFileError(
                        path, f"{group.name} has no '{required}' element: profiles need it"
                    )
            pos = _Element(group["position"], path, "position")
            vel = _Element(group["velocity"], path, "velocity")
            if not pos.timed:
                raise InputFileError(path, f"{group.name}/position is not time-dependent")
            dim = int(pos.value.shape[-1])
            if dim not in (2, 3):
                raise InputFileError(path, f"positions have {dim} components, expected 2 or 3")
            ia, ib = self._axes(config)
            if max(ia, ib) >= dim:
                raise InputFileError(
                    path, f"reader.axes asks for axis {max(ia, ib)} of {dim}-D data"
                )
            edges, boundary, lo = _box_of(group, path, dim)
            diam_el, diam_name = self._constant(
                group,
                path,
                config,
                ("diameter", "radius"),
                getattr(config, "diameter", None),
                "diameter",
            )
            mass_el, _ = self._constant(
                group, path, config, ("mass",), getattr(config, "mass", None), "mass"
            )
            omega_el = None
            for name in ("omega", "angular_velocity"):
                if name in group:
                    omega_el = _Element(group[name], path, name)
                    break
            stress_el = (
                _Element(group["contact_stress"], path, "contact_stress")
                if "contact_stress" in group
                else None
            )
            id_el = _Element(group["id"], path, "id") if "id" in group else None
            L, T, M = self._units(config)
            steps = pos.step
            times = pos.time if pos.time is not None else np.full(pos.n_frames, math.nan)
            flat_tol = getattr(config, "flat_tolerance", FLAT_TOLERANCE)
            for i in range(pos.n_frames):
                p = pos.at(i)
                n = p.shape[0]
                v = vel.at(i)
                if v.shape != p.shape:
                    raise InputFileError(
                        path, f"frame {i}: velocity shape {v.shape} differs from position {p.shape}"
                    )
                if diam_el is not None:
                    d = diam_el.at(i).astype(float) * (2.0 if diam_name == "radius" else 1.0)
                else:
                    d = np.full(n, float(config.diameter))
                if dim == 3:
                    (ic,) = {0, 1, 2} - {ia, ib}
                    problem = flatness_problem(p[:, ic], d, flat_tol)
                    if problem is not None:
                        raise InputFileError(path, f"frame {i}: axis {'xyz'[ic]} {problem}")
                m = (
                    mass_el.at(i).astype(float)
                    if mass_el is not None
                    else np.full(n, float(config.mass))
                )
                omega = None
                if omega_el is not None:
                    om = omega_el.at(i).astype(float)
                    if om.ndim == 2:  # vector angular velocity: the slope-normal component
                        (ic,) = {0, 1, 2} - {ia, ib}
                        om = om[:, ic] if om.shape[1] == 3 else om[:, 0]
                    sign = -1.0 if (ia, ib) in ((1, 0), (2, 1), (0, 2)) else 1.0
                    omega = sign * om * T
                e = edges.at(i) if edges is not None else np.full(dim, np.inf)
                e = np.asarray(e, float)
                if e.ndim == 2:
                    e = np.diag(e)
                box = Box(
                    lo=np.array([lo[ia], lo[ib]]) / L,
                    hi=np.array([lo[ia] + e[ia], lo[ib] + e[ib]]) / L,
                    periodic=(boundary[ia] == "periodic", boundary[ib] == "periodic"),
                )
                yield Frame(
                    step=int(steps[i]),
                    time=float(times[i]) / T,
                    position=np.column_stack([p[:, ia], p[:, ib]]).astype(float) / L,
                    velocity=np.column_stack([v[:, ia], v[:, ib]]).astype(float) * (T / L),
                    diameter=d / L,
                    mass=m / M,
                    fixed=self._fixed(group, path, config, n, i),
                    box=box,
                    omega=omega,
                    ids=None if id_el is None else id_el.at(i).astype(np.int64),
                    contact_stress=(
                        None if stress_el is None else stress_el.at(i).astype(float) / M * T * T
                    ),
                )


class GranflowRunReaderImpl(_H5MDBase, GranflowRunReader):
    """The methods of :class:`granflow_reader_h5md.GranflowRunReader` (its ``implementation``)."""

    def _frames_of(self, path: Path, config: GranflowRunConfig) -> Iterator[Frame]:
        """Frames through the trajectory module's own iterator (one format, one reader)."""
        from granflow.trajectory import iter_frames

        with self._open(path) as f:  # name what is missing before the iterator trips on it
            if "h5md" in f:
                self._check_version(f, path)
            for name in ("position", "velocity", "diameter", "mass", "fixed", "box"):
                if f"particles/all/{name}" not in f:
                    what = "profiles need it" if name == "velocity" else "the run layout has it"
                    raise InputFileError(
                        path,
                        f"/particles/all has no '{name}' element ({what}; docs/architecture.md)",
                    )
        yield from iter_frames(path)

    @classmethod
    def can_read(cls, path: Path) -> bool:
        try:
            p = Path(path)
            return p.is_file() and _is_hdf5(p) and _creator(p) == "granflow"
        except Exception:
            return False

    def _fixed(self, group, path, config, n, i) -> np.ndarray:
        if "fixed" not in group:
            return np.zeros(n, dtype=bool)
        fixed = _Element(group["fixed"], path, "fixed").at(i).astype(bool)
        if fixed.shape != (n,):
            raise InputFileError(
                path, f"{group.name}/fixed has shape {fixed.shape}, expected ({n},)"
            )
        return fixed

    def has_trajectory(self, path: Path) -> bool:
        import h5py

        with self._open(path) as f:
            return "particles" in f and any(
                "position" in g for g in f["particles"].values() if isinstance(g, h5py.Group)
            )

    def scene(self, paths: Sequence[Path], config: GranflowRunConfig) -> SceneMeta | None:
        path = Path(paths[0])
        with self._open(path) as f:
            if "parameters" not in f:
                return None
            attrs = f["parameters"].attrs
            if "sin_theta" not in attrs:
                return None
            values: dict[str, Any] = {"sin_theta": float(attrs["sin_theta"])}
            for key in ("g", "diameter", "mass"):
                if key in attrs:
                    values[key] = float(attrs[key])
            return SceneMeta(**values)

    def profile_defaults(self, paths: Sequence[Path]) -> tuple[dict[str, Any], str | None]:
        """The ``[profile]`` settings the run was made with (its window, layer width, origin,
        ...; without ``sample_interval``) and where they were found, so that profiling the run
        again measures what the run itself measured. ``({}, None)`` when the run had none.

        Looked up in the scene TOML of ``/parameters`` (``scene_toml``), then in the resolved
        config of ``/provenance`` (``config_toml``, what ``granflow simulate`` ran)."""
        import tomllib

        path = Path(paths[0])
        with self._open(path) as f:
            for group, attr in (("parameters", "scene_toml"), ("provenance", "config_toml")):
                text = f[group].attrs.get(attr) if group in f else None
                if isinstance(text, bytes):
                    text = text.decode("utf-8", "replace")
                if not isinstance(text, str):
                    continue
                try:
                    section = tomllib.loads(text).get("profile")
                except tomllib.TOMLDecodeError:
                    continue
                if isinstance(section, dict):
                    run_only = ("sample_interval", "contact_stress")  # OnTheFlyProfile's keys
                    section = {k: v for k, v in section.items() if k not in run_only}
                    return section, f"{path} /{group} {attr} [profile]"
        return {}, None

    def _warn_contact_stress_lost(self, paths: Sequence[Path]) -> None:
        """Recomputing from frames cannot give the contact stress the run accumulated."""
        for p in paths:
            with self._open(Path(p)) as f:
                if "profiles/layers/stress_yx_contact" in f:
                    warnings.warn(
                        f"{p}: the run's stored profiles have contact stresses, which its frames "
                        "cannot give (the run file stores no contacts); the profiles recomputed "
                        "from the frames have kinetic stress parts only. Use "
                        "--set reader.profiles=stored for the run's own profiles",
                        UserWarning,
                        stacklevel=3,
                    )

    def stored_profiles(
        self, paths: Sequence[Path], config: GranflowRunConfig
    ) -> ProfileSet | None:
        """The run's on-the-fly profiles (``/profiles``), when ``config.profiles`` asks for them
        (``stored``) or allows them (``auto`` with no trajectory in the file)."""
        from granflow.schema import SCHEMA_NAME, check_version, read_profile_root

        if config.profiles == "recompute":
            return None
        if config.profiles == "auto" and all(self.has_trajectory(Path(p)) for p in paths):
            self._warn_contact_stress_lost(paths)
            return None
        if len(paths) != 1:
            raise InputFileError(
                paths[0], "stored profiles come from one run file at a time; give one input"
            )
        path = Path(paths[0])
        with self._open(path) as f:
            root = f.get("profiles")
            if root is None or root.attrs.get("schema") != SCHEMA_NAME:
                raise InputFileError(
                    path,
                    "no on-the-fly profiles (/profiles) in this run file"
                    + ("" if self.has_trajectory(path) else " and no trajectory either"),
                )
            check_version(root.attrs.get("schema_version", ""), path)
            return read_profile_root(root, path)


class H5MDReaderImpl(_H5MDBase, H5MDReader):
    """The methods of :class:`granflow_reader_h5md.H5MDReader` (its ``implementation``)."""

    @classmethod
    def can_read(cls, path: Path) -> bool:
        try:
            p = Path(path)
            if not (p.is_file() and _is_hdf5(p)):
                return False
            creator = _creator(p)
            return creator is not None and creator != "granflow"
        except Exception:
            return False

    def _fixed(self, group, path, config: H5MDConfig, n, i) -> np.ndarray:
        if not config.base_species:
            return np.zeros(n, dtype=bool)
        if "species" not in group:
            raise InputFileError(
                path, f"reader.base_species is set but {group.name} has no 'species' element"
            )
        species = _Element(group["species"], path, "species").at(i)
        return np.isin(species, np.asarray(config.base_species))

    def scene(self, paths: Sequence[Path], config: H5MDConfig) -> SceneMeta | None:
        if config.sin_theta is None:
            return None
        with contextlib.closing(self.frames(paths[:1], config)) as frames:
            frame = first_populated(frames)
        return SceneMeta.from_frame(frame, sin_theta=config.sin_theta, g=config.g)
