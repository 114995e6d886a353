"""MercuryDPM ``.data`` files (``DPMBase::writeDataFile``), streamed frame by frame.

Each frame is a header line ``N time xmin ymin xmax ymax`` (2D; ``N time xmin ymin zmin xmax
ymax zmax`` in 3D) followed by N particle lines:

- 2D: ``x y vx vy radius orientation omega_z species``
- 3D: ``x y z vx vy vz radius qx qy qz omega_x omega_y omega_z species``

The file holds no masses (give ``density``, mass per area of a disk, or ``mass``) and no fixed
flag: pick the base by species (``base_species``) or by height (``base_below``: particles whose
normal coordinate is below this value, in file units). MercuryDPM's 3D ``Chute`` has z normal
to the slope: use ``axes = ["x", "z"]``; its quasi-2D chutes (one diameter wide, a tiny jitter
across) are read as 2D data (``flat_tolerance``). A file written before the first insertion
starts with empty frames; they are read (and profiled) as frames without particles. Rows are
parsed by :func:`granflow.reading.parse_block`.
"""

from __future__ import annotations

import contextlib
import gzip
import math
import zlib
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import Field as PydanticField
from pydantic import model_validator

from granflow.data import Box, Frame, SceneMeta
from granflow.errors import InputFileError
from granflow.plugin import PluginConfig
from granflow.reading import (
    FLAT_TOLERANCE,
    RowStatus,
    first_populated,
    flatness_problem,
    parse_block,
)
from granflow_reader_mercury import MercuryDataReader

CHUNK = 1 << 22
Axis = Literal["x", "y", "z"]
AXIS_INDEX = {"x": 0, "y": 1, "z": 2}

# column layout per dimension: (position, velocity, radius, spin about z-like axes, species)
LAYOUT = {
    2: {
        "n_cols": 8,
        "pos": (0, 1),
        "vel": (2, 3),
        "radius": 4,
        "omega": (None, None, 6),
        "species": 7,
    },
    3: {
        "n_cols": 14,
        "pos": (0, 1, 2),
        "vel": (3, 4, 5),
        "radius": 6,
        "omega": (10, 11, 12),
        "species": 13,
    },
}


class MercuryDataConfig(PluginConfig):
    axes: tuple[Axis, Axis] = PydanticField(
        ("x", "y"), description="file axes giving the slope frame's x and y (3D Chute: x, z)"
    )
    base_species: list[int] = PydanticField(
        default_factory=list, description="species indices of the fixed base particles"
    )
    base_below: float | None = PydanticField(
        None, description="particles whose normal coordinate is below this are the base"
    )
    density: float | None = PydanticField(None, gt=0, description="mass per area of a disk")
    mass: float | None = PydanticField(None, gt=0, description="mass of every particle")
    sin_theta: float | None = PydanticField(None, gt=-1, lt=1, description="inclination sinθ")
    g: float = PydanticField(1.0, gt=0, description="gravity, granflow units")
    length_unit: float = PydanticField(1.0, gt=0, description="σ in the file's length units")
    time_unit: float = PydanticField(1.0, gt=0, description="τ in the file's time units")
    mass_unit: float = PydanticField(1.0, gt=0, description="m in the file's mass units")
    periodic: tuple[bool, bool] = PydanticField(
        (True, False), description="periodicity of the slope frame's x and y (not in the file)"
    )
    flat_tolerance: float = PydanticField(
        FLAT_TOLERANCE,
        ge=0,
        description="largest spread normal to the plane, in median particle diameters, that is "
        "still 2D (quasi-2D) data",
    )

    @model_validator(mode="after")
    def _check(self) -> MercuryDataConfig:
        if self.axes[0] == self.axes[1]:
            raise ValueError(f"axes must be two different axes (got {list(self.axes)})")
        if self.mass is not None and self.density is not None:
            raise ValueError("give density or mass, not both")
        return self


def _open(path: Path):
    with open(path, "rb") as fh:
        magic = fh.read(2)
    return gzip.open(path, "rb") if magic == b"\x1f\x8b" else open(path, "rb")


def _header(line: bytes) -> tuple[int, float, list[float]] | None:
    parts = line.split()
    if len(parts) not in (6, 8):
        return None
    try:
        n = int(parts[0])
        values = [float(p) for p in parts[1:]]
    except ValueError:
        return None
    if n < 0:
        return None
    return n, values[0], values[1:]


class MercuryDataReaderImpl(MercuryDataReader):
    """The methods of :class:`granflow_reader_mercury.MercuryDataReader` (its
    ``implementation``)."""

    @classmethod
    def can_read(cls, path: Path) -> bool:
        try:
            p = Path(path)
            if not p.is_file():
                return False
            with _open(p) as fh:
                head = fh.read(4096)
            lines = head.split(b"\n")
            if len(lines) < 2:
                return False
            parsed = _header(lines[0])
            if parsed is None:
                return False
            dim = 2 if len(lines[0].split()) == 6 else 3
            if parsed[0] == 0:
                return True
            return len(lines[1].split()) == LAYOUT[dim]["n_cols"]
        except Exception:
            return False

    def scene(self, paths: Sequence[Path], config: MercuryDataConfig) -> SceneMeta | None:
        if config.sin_theta is None:
            return None
        with contextlib.closing(self.frames(paths[:1], config)) as frames:
            frame = first_populated(frames)
        return SceneMeta.from_frame(frame, sin_theta=config.sin_theta, g=config.g)

    def frames(self, paths: Sequence[Path], config: MercuryDataConfig) -> Iterator[Frame]:
        paths = [Path(p) for p in paths]
        for p in paths:
            if not p.is_file():
                raise InputFileError(p, "file not found")
        if config.mass is None and config.density is None:
            raise InputFileError(
                paths[0],
                "MercuryDPM .data files hold no masses: give the density (mass per disk area, "
                "--set reader.density=1.2732) or the mass (--set reader.mass=1.0)",
            )
        last = -math.inf
        for p in sorted(paths, key=self._first_time):
            for frame in self._frames_of(p, config):
                if frame.time <= last:
                    continue  # overlap of restarted runs
                last = frame.time
                yield frame

    def _first_time(self, path: Path) -> float:
        try:
            with _open(path) as fh:
                parsed = _header(fh.readline())
            return parsed[1] if parsed else 0.0
        except (OSError, EOFError, zlib.error):  # the reading proper says what is wrong
            return 0.0

    def _frames_of(self, path: Path, cfg: MercuryDataConfig) -> Iterator[Frame]:
        with _open(path) as fh:
            buf, pos, line_no, eof, index = b"", 0, 1, False, 0
            dim = None

            def fill() -> bool:
                nonlocal buf, pos, eof
                if eof:
                    return False
                try:
                    data = fh.read(CHUNK)
                except (OSError, EOFError, zlib.error) as exc:
                    raise InputFileError(path, f"cannot read ({exc})", line=line_no) from None
                if not data:
                    eof = True
                    return False
                buf, pos = buf[pos:] + data, 0
                return True

            while True:
                while buf.find(b"\n", pos) < 0 and fill():
                    pass
                end = buf.find(b"\n", pos)
                line = buf[pos:] if end < 0 else buf[pos:end]
                if not line.strip():
                    if end < 0:
                        return
                    pos, line_no = end + 1, line_no + 1
                    continue
                parsed = _header(line)
                if parsed is None:
                    raise InputFileError(
                        path,
                        "expected a frame header 'N time xmin ymin [zmin] xmax ymax [zmax]', got "
                        f"{line[:60].decode(errors='replace')!r}",
                        line=line_no,
                    )
                n, t, bounds = parsed
                this_dim = len(bounds) // 2
                if dim is None:
                    dim = this_dim
                elif this_dim != dim:
                    raise InputFileError(
                        path, f"a {this_dim}D header in a {dim}D file", line=line_no
                    )
                header_line = line_no
                pos = len(buf) if end < 0 else end + 1
                line_no += 1
                while buf.count(b"\n", pos) < n and fill():
                    pass
                layout = LAYOUT[dim]
                status, row, col, offset, values = parse_block(
                    buf,
                    n,
                    layout["n_cols"],
                    np.arange(layout["n_cols"]),
                    layout["n_cols"],
                    start=pos,
                    check_trailing=False,
                )
                if status != RowStatus.OK:
                    bad_line = line_no + buf.count(b"\n", pos, pos + offset)
                    if status == RowStatus.TOO_FEW_ROWS:
                        raise InputFileError(
                            path,
                            f"truncated: the frame at t = {t} declares {n} particles but only "
                            f"{row} particle lines follow",
                            line=bad_line,
                        )
                    what = (
                        "a value that is not a number"
                        if status == RowStatus.BAD_NUMBER
                        else (f"not {layout['n_cols']} values (the {dim}D .data layout)")
                    )
                    raise InputFileError(path, f"particle line with {what}", line=bad_line)
                line_no += buf.count(b"\n", pos, pos + offset)
                pos += offset
                yield self._make_frame(path, header_line, index, t, bounds, values, dim, cfg)
                index += 1

    def _make_frame(self, path, line, index, t, bounds, values, dim, cfg) -> Frame:
        layout = LAYOUT[dim]
        ia, ib = AXIS_INDEX[cfg.axes[0]], AXIS_INDEX[cfg.axes[1]]
        if max(ia, ib) >= dim:
            raise InputFileError(path, f"reader.axes {list(cfg.axes)} needs 3D data; this is 2D")
        lo, hi = np.array(bounds[:dim]), np.array(bounds[dim:])
        pos = values[:, [layout["pos"][ia], layout["pos"][ib]]]
        vel = values[:, [layout["vel"][ia], layout["vel"][ib]]]
        diameter = 2.0 * values[:, layout["radius"]]
        if dim == 3:
            (ic,) = {0, 1, 2} - {ia, ib}
            problem = flatness_problem(values[:, layout["pos"][ic]], diameter, cfg.flat_tolerance)
            if problem is not None:
                raise InputFileError(path, f"axis {'xyz'[ic]} {problem}", line=line)
            omega = values[:, layout["omega"][ic]]
        else:
            omega = values[:, layout["omega"][2]]
        if (ia, ib) in ((1, 0), (2, 1), (0, 2)):
            omega = -omega
        if cfg.mass is not None:
            mass = np.full(values.shape[0], cfg.mass)
        else:
            mass = cfg.density * 0.25 * math.pi * diameter**2
        species = values[:, layout["species"]]
        fixed = np.zeros(values.shape[0], dtype=bool)
        if cfg.base_species:
            fixed |= np.isin(species, np.asarray(cfg.base_species, float))
        if cfg.base_below is not None:
            fixed |= pos[:, 1] < cfg.base_below
        for label, arr in (("position", pos), ("velocity", vel), ("spin", omega)):
            finite = np.isfinite(arr)
            bad = ~finite.all(axis=1) if finite.ndim == 2 else ~finite
            if bad.any():
                raise InputFileError(
                    path, f"non-finite {label}", line=line + 1 + int(np.argmax(bad))
                )
        L, T, M = cfg.length_unit, cfg.time_unit, cfg.mass_unit
        return Frame(
            step=index,
            time=t / T,
            position=pos / L,
            velocity=vel * (T / L),
            diameter=diameter / L,
            mass=mass / M,
            fixed=fixed,
            box=Box(
                lo=np.array([lo[ia], lo[ib]]) / L,
                hi=np.array([hi[ia], hi[ib]]) / L,
                periodic=cfg.periodic,
            ),
            omega=omega * T,
        )
