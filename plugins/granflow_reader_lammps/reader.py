"""LAMMPS / LIGGGHTS text dumps (``dump custom`` / ``dump atom``), streamed frame by frame.

The slope frame is LAMMPS's own frame for the usual chute set-up (``fix gravity ... vector
sinθ −cosθ 0`` in 2D, x down the slope, y normal to it), so columns map straight across;
``axes = ["x", "z"]`` serves a 3D chute whose normal is z. Units: LAMMPS ``lj`` units with σ = 1,
m = 1, g = 1 are granflow's; other units are scaled by ``length_unit``, ``time_unit`` and
``mass_unit`` (the size of σ, τ and m in the dump's units).
"""

from __future__ import annotations

import contextlib
import gzip
import math
import warnings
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
from granflow.reading import FLAT_TOLERANCE, first_populated, flatness_problem
from granflow_reader_lammps import LammpsDumpReader

GZIP_MAGIC = b"\x1f\x8b"
CHUNK = 1 << 22  # bytes read at a time

Axis = Literal["x", "y", "z"]


class LammpsDumpConfig(PluginConfig):
    dt: float | None = PydanticField(
        None, gt=0, description="timestep (dump time units): t = step·dt; default: ITEM: TIME"
    )
    base_types: list[int] = PydanticField(
        default_factory=list, description="atom types of the fixed base particles"
    )
    base_column: str | None = PydanticField(
        None, description="a dump column that is non-zero for base particles (e.g. a variable)"
    )
    axes: tuple[Axis, Axis] = PydanticField(
        ("x", "y"), description="dump axes giving the slope frame's x (down-slope) and y (normal)"
    )
    sin_theta: float | None = PydanticField(None, gt=-1, lt=1, description="inclination sinθ")
    g: float = PydanticField(1.0, gt=0, description="gravity, granflow units")
    diameter: float | None = PydanticField(
        None,
        gt=0,
        description="particle diameter (dump units) when the dump has no diameter/radius column",
    )
    mass: float | None = PydanticField(
        None, gt=0, description="particle mass (dump units) when the dump has no mass column"
    )
    density: float | None = PydanticField(
        None, gt=0, description="mass per area (2D disks) when the dump has no mass column"
    )
    length_unit: float = PydanticField(1.0, gt=0, description="σ in the dump's length units")
    time_unit: float = PydanticField(1.0, gt=0, description="τ in the dump's time units")
    mass_unit: float = PydanticField(1.0, gt=0, description="m in the dump's mass units")
    pairs: list[Path] = PydanticField(
        default_factory=list,
        description="LAMMPS 'dump local' files of every contact (compute property/local patom1 "
        "patom2, compute pair/local fx fy p1 p2) at the atom dump's timesteps: the contact "
        "parts of the stress (docs/profiles.md)",
    )
    pair_columns: dict[str, str] = PydanticField(
        default_factory=dict,
        description="pair-dump column names by role (id1, id2, fx, fy, ftx, fty: atom ids, "
        "normal and tangential force on atom id1), where they differ from the role names",
    )
    flat_tolerance: float = PydanticField(
        FLAT_TOLERANCE,
        ge=0,
        description="largest spread normal to the plane, in median particle diameters, that is "
        "still 2D (quasi-2D) data",
    )

    @model_validator(mode="after")
    def _check(self) -> LammpsDumpConfig:
        if self.axes[0] == self.axes[1]:
            raise ValueError(f"axes must be two different axes (got {list(self.axes)})")
        if self.mass is not None and self.density is not None:
            raise ValueError("give mass or density, not both")
        from granflow_reader_lammps.pairs import roles_for

        unknown = sorted(set(self.pair_columns) - set(roles_for(self.axes)))
        if unknown:
            raise ValueError(
                f"pair_columns has unknown role(s) {', '.join(unknown)}; roles for axes "
                f"{list(self.axes)}: {', '.join(roles_for(self.axes))}"
            )
        return self


def _open(path: Path):
    with open(path, "rb") as fh:
        magic = fh.read(2)
    return gzip.open(path, "rb") if magic == GZIP_MAGIC else open(path, "rb")


class _Stream:
    """A buffered byte stream that knows the line number of its read position."""

    def __init__(self, fh, path: Path):
        self.fh, self.path = fh, path
        self.buf = b""
        self.pos = 0
        self.eof = False
        self.line = 1  # line number of buf[pos]
        self.bytes_per_line = 80.0  # running estimate, sizes the reads for an ATOMS block

    def _fill(self) -> bool:
        if self.eof:
            return False
        try:
            data = self.fh.read(CHUNK)
        except (OSError, EOFError, zlib.error) as exc:  # corrupt or truncated gzip stream
            raise InputFileError(self.path, f"cannot read ({exc})", line=self.line) from None
        if not data:
            self.eof = True
            return False
        self.buf = self.buf[self.pos :] + data
        self.pos = 0
        return True

    def readline(self) -> bytes | None:
        """The next line without its newline; None at the end of the file."""
        while True:
            i = self.buf.find(b"\n", self.pos)
            if i >= 0:
                line = self.buf[self.pos : i]
                self.pos = i + 1
                self.line += 1
                return line.rstrip(b"\r")
            if not self._fill():
                if self.pos >= len(self.buf):
                    return None
                line = self.buf[self.pos :]
                self.pos = len(self.buf)
                self.line += 1
                return line.rstrip(b"\r")

    def parse_rows(self, n_rows: int, n_cols: int, col_map: np.ndarray, n_out: int):
        """Parse the next ``n_rows`` lines in place (no copy of the block). Returns (status,
        row, column, line number of the problem or of the first row, values)."""
        from granflow.reading import RowStatus, parse_block

        first = self.line
        need = int(self.bytes_per_line * n_rows * 1.1) + 1024
        while True:
            while len(self.buf) - self.pos < need and self._fill():
                pass
            status, row, col, offset, values = parse_block(
                self.buf, n_rows, n_cols, col_map, n_out, start=self.pos, check_trailing=False
            )
            end = self.pos + offset
            complete = status == RowStatus.OK and (end <= len(self.buf) or self.eof)
            if complete:
                break
            # a failure (or a last row without its newline) at the end of the buffer may only
            # mean that the buffer ends inside the block: read on before calling it an error
            if not self.eof and self.buf.count(b"\n", self.pos) < n_rows:
                need = 2 * max(need, len(self.buf) - self.pos)
                continue
            if status == RowStatus.OK:
                break
            return status, row, col, first + self.buf.count(b"\n", self.pos, end), values
        if n_rows:
            self.bytes_per_line = (min(end, len(self.buf)) - self.pos) / n_rows
        self.pos = min(end, len(self.buf))
        self.line += n_rows
        return status, row, col, first, values


def _column_plan(names: list[str], cfg: LammpsDumpConfig, path: Path, line: int):
    """Which dump columns are read, and where they go: (col_map, slots, how)."""
    index: dict[str, int] = {}
    for i, name in enumerate(names):  # a repeated name (LIGGGHTS examples: "type type") is
        index.setdefault(name, i)  # read from its first column
    slots: dict[str, int] = {}

    def want(name: str) -> None:
        if name not in slots:
            slots[name] = len(slots)

    how: dict[str, str] = {}
    a, b = cfg.axes
    (c,) = {"x", "y", "z"} - {a, b}
    for axis in (a, b):
        for variant, kind in (
            (axis, "plain"),
            (f"{axis}u", "plain"),
            (f"{axis}s", "scaled"),
            (f"{axis}su", "scaled"),
        ):
            if variant in index:
                want(variant)
                how[f"pos_{axis}"] = variant
                how[f"pos_{axis}_kind"] = kind
                break
        else:
            raise InputFileError(
                path,
                f"no {axis} coordinate column (looked for {axis}, {axis}u, {axis}s, {axis}su); "
                f"the ATOMS header has: {' '.join(names)}",
                line=line,
            )
        if f"v{axis}" not in index:
            raise InputFileError(
                path,
                f"no velocity column v{axis}: profiles need velocities (dump custom ... v{axis}); "
                f"the ATOMS header has: {' '.join(names)}",
                line=line,
            )
    for axis in (a, b):  # slots 0-3: positions then velocities, so the frame takes views
        want(f"v{axis}")
    for variant in (c, f"{c}u", f"{c}s", f"{c}su"):
        if variant in index:
            want(variant)
            how["pos_out"] = variant
            break
    if f"omega{c}" in index:
        want(f"omega{c}")
        how["omega"] = f"omega{c}"
    if "diameter" in index:
        want("diameter")
        how["diameter"] = "diameter"
    elif "radius" in index:
        want("radius")
        how["diameter"] = "radius"
    elif cfg.diameter is None:
        raise InputFileError(
            path,
            "no diameter or radius column: add one to the dump, or give the diameter "
            "(--set reader.diameter=1.0)",
            line=line,
        )
    if "mass" in index:
        want("mass")
        how["mass"] = "mass"
    elif cfg.mass is None and cfg.density is None:
        raise InputFileError(
            path,
            "no mass column: add one to the dump, or give the mass (--set reader.mass=1.0) or "
            "the 2D density (--set reader.density=...)",
            line=line,
        )
    if cfg.base_types:
        if "type" not in index:
            raise InputFileError(
                path, "reader.base_types is set but the dump has no type column", line=line
            )
        want("type")
    if cfg.base_column is not None:
        if cfg.base_column not in index:
            raise InputFileError(
                path,
                f"reader.base_column = {cfg.base_column!r} is not a column of this dump "
                f"(columns: {' '.join(names)})",
                line=line,
            )
        want(cfg.base_column)
    if "id" in index:
        want("id")
    col_map = np.full(len(names), -1, dtype=np.int64)
    for name, slot in slots.items():
        col_map[index[name]] = slot
    return col_map, slots, how


def _box_from_header(flags: list[str], bounds: list[list[float]]):
    """Orthogonal lo/hi per dump axis from BOX BOUNDS (triclinic bounds converted)."""
    lo = np.array([b[0] for b in bounds])
    hi = np.array([b[1] for b in bounds])
    tilt = np.zeros(3)
    if all(len(b) >= 3 for b in bounds):  # triclinic: xy xz yz in the third column
        xy, xz, yz = (bounds[i][2] for i in range(3))
        tilt = np.array([xy, xz, yz])
        lo[0] -= min(0.0, xy, xz, xy + xz)
        hi[0] -= max(0.0, xy, xz, xy + xz)
        lo[1] -= min(0.0, yz)
        hi[1] -= max(0.0, yz)
    periodic = [f == "pp" for f in flags] if len(flags) == 3 else [True, True, True]
    return lo, hi, periodic, tilt


class LammpsDumpReaderImpl(LammpsDumpReader):
    """The methods of :class:`granflow_reader_lammps.LammpsDumpReader` (its ``implementation``)."""

    @classmethod
    def can_read(cls, path: Path) -> bool:
        try:
            p = Path(path)
            if not p.is_file():
                return False
            with _open(p) as fh:
                head = fh.read(256)
            return head.lstrip().startswith(b"ITEM: ")
        except Exception:  # a sniff must never raise
            return False

    def scene(self, paths: Sequence[Path], config: LammpsDumpConfig) -> SceneMeta | None:
        if config.sin_theta is None:
            return None
        with contextlib.closing(self._frames_of(Path(paths[0]), config)) as frames:
            frame = first_populated(frames)
        return SceneMeta.from_frame(frame, sin_theta=config.sin_theta, g=config.g)

    def frames(self, paths: Sequence[Path], config: LammpsDumpConfig) -> Iterator[Frame]:
        """Frames of every file in time order; a frame whose step repeats or goes back (the
        overlap of restarted runs) is skipped with a warning."""
        paths = [Path(p) for p in paths]
        for p in paths:
            if not p.is_file():
                raise InputFileError(p, "file not found")
        paths.sort(key=lambda p: self._first_step(p))
        pairs = self._pair_stream(config)
        last = None
        skipped = 0
        for p in paths:
            for frame in self._frames_of(p, config):
                if last is not None and frame.step <= last:
                    skipped += 1
                    continue
                last = frame.step
                if pairs is not None:
                    from granflow_reader_lammps.pairs import contacts_for

                    table = pairs.at(frame.step)
                    frame.contacts = contacts_for(frame, table, pairs.scale, pairs.paths[0])
                yield frame
        if skipped:
            warnings.warn(
                f"{skipped} frame(s) repeated an earlier timestep (overlapping dumps) and were "
                "skipped",
                UserWarning,
                stacklevel=2,
            )

    @staticmethod
    def _pair_stream(cfg: LammpsDumpConfig):
        if not cfg.pairs:
            return None
        from granflow_reader_lammps.pairs import PairStream

        for p in cfg.pairs:
            if not Path(p).is_file():
                raise InputFileError(Path(p), "pair dump (reader.pairs) not found")
        paths = sorted((Path(p) for p in cfg.pairs), key=LammpsDumpReaderImpl._first_step)
        scale = cfg.time_unit**2 / (cfg.mass_unit * cfg.length_unit)  # force → m σ/τ²
        return PairStream(paths, dict(cfg.pair_columns), cfg.axes, scale)

    @staticmethod
    def _first_step(path: Path) -> int:
        with _open(path) as fh:
            stream = _Stream(fh, path)
            while (line := stream.readline()) is not None:
                if line.startswith(b"ITEM: TIMESTEP"):
                    value = stream.readline()
                    try:
                        return int(value) if value is not None else 0
                    except ValueError:
                        return 0
        return 0

    def _frames_of(self, path: Path, cfg: LammpsDumpConfig) -> Iterator[Frame]:
        from granflow.reading import RowStatus

        with _open(path) as fh:
            s = _Stream(fh, path)
            plan_cache: dict[tuple[str, ...], tuple] = {}
            while True:
                step = None
                time = math.nan
                n_atoms = None
                box = None
                while True:
                    at = s.line
                    line = s.readline()
                    if line is None:
                        if step is None and n_atoms is None:
                            return
                        raise InputFileError(
                            path, "truncated: the file ends inside a frame header", line=at
                        )
                    text = line.decode("ascii", "replace").strip()
                    if not text:
                        continue
                    if not text.startswith("ITEM:") and text[0] in "0123456789+-.":
                        raise InputFileError(
                            path,
                            "more atom lines than the previous frame's ITEM: NUMBER OF ATOMS "
                            "declares",
                            line=at,
                        )
                    if not text.startswith("ITEM:"):
                        raise InputFileError(
                            path, f"expected an 'ITEM:' line, got {text[:60]!r}", line=at
                        )
                    item = text[5:].strip()
                    if item.startswith("ATOMS"):
                        names = item[5:].split()
                        break
                    value_line = s.line
                    if item == "TIMESTEP":
                        step = int(self._value(s, path, value_line, int))
                    elif item == "TIME":
                        time = float(self._value(s, path, value_line, float))
                    elif item == "UNITS":
                        s.readline()
                    elif item == "NUMBER OF ATOMS":
                        n_atoms = int(self._value(s, path, value_line, int))
                    elif item.startswith("BOX BOUNDS"):
                        flags = item[len("BOX BOUNDS") :].split()
                        flags = [f for f in flags if f not in ("xy", "xz", "yz", "abc", "origin")]
                        bounds = []
                        for _ in range(3):
                            at = s.line
                            raw = s.readline()
                            try:
                                bounds.append([float(v) for v in (raw or b"").split()])
                                if len(bounds[-1]) < 2:
                                    raise ValueError
                            except ValueError:
                                raise InputFileError(
                                    path,
                                    "malformed BOX BOUNDS line "
                                    f"{(raw or b'').decode(errors='replace')!r}",
                                    line=at,
                                ) from None
                        box = _box_from_header(flags, bounds)
                    else:
                        raise InputFileError(path, f"unknown header item 'ITEM: {item}'", line=at)
                header_line = s.line - 1
                missing = [
                    n
                    for n, v in (
                        ("TIMESTEP", step),
                        ("NUMBER OF ATOMS", n_atoms),
                        ("BOX BOUNDS", box),
                    )
                    if v is None
                ]
                if missing:
                    raise InputFileError(
                        path,
                        f"frame header lacks ITEM: {', ITEM: '.join(missing)}",
                        line=header_line,
                    )
                key = tuple(names)
                if key not in plan_cache:
                    plan_cache[key] = _column_plan(names, cfg, path, header_line)
                col_map, slots, how = plan_cache[key]
                status, row, col, line_no, values = s.parse_rows(
                    n_atoms, len(names), col_map, len(slots)
                )
                if status != RowStatus.OK:
                    at_end = s.eof and s.buf.count(b"\n", s.pos) < n_atoms
                    if status == RowStatus.TOO_FEW_ROWS or (
                        at_end and status == RowStatus.TOO_FEW_TOKENS
                    ):
                        raise InputFileError(
                            path,
                            f"truncated: the frame at step {step} declares {n_atoms} atoms but "
                            f"the file ends after {row} complete atom lines",
                            line=line_no,
                        )
                    columns = f"'ITEM: ATOMS {' '.join(names)}'"
                    if status == RowStatus.TOO_FEW_TOKENS:
                        message = (
                            f"{col} values, expected {len(names)} (one per column of {columns})"
                        )
                    elif status == RowStatus.TOO_MANY_TOKENS:
                        message = f"more than {len(names)} values (one per column of {columns})"
                    else:
                        k = line_no - s.line  # the stream has not moved past the block
                        tokens = s.buf[s.pos :].split(b"\n", k + 1)[k].split()
                        token = tokens[col] if col < len(tokens) else b"?"
                        message = (
                            f"column {names[min(col, len(names) - 1)]!r}: "
                            f"{token.decode(errors='replace')!r} is not a number"
                        )
                    raise InputFileError(path, message, line=line_no)
                first = line_no
                yield self._make_frame(path, first, step, time, box, values, slots, how, cfg)

    @staticmethod
    def _value(s: _Stream, path: Path, line_no: int, kind):
        raw = s.readline()
        try:
            return kind((raw or b"").strip())
        except ValueError:
            shown = (raw or b"").decode(errors="replace")
            raise InputFileError(path, f"expected a number, got {shown!r}", line=line_no) from None

    def _make_frame(self, path, first_line, step, time, box, values, slots, how, cfg) -> Frame:
        lo3, hi3, periodic3, tilt = box
        axis_index = {"x": 0, "y": 1, "z": 2}
        a, b = cfg.axes
        ia, ib = axis_index[a], axis_index[b]
        n = values.shape[0]

        def col(name: str) -> np.ndarray:
            return values[:, slots[name]]

        pos = values[:, 0:2]  # views into the parsed block: no copies on the hot path
        vel = values[:, 2:4]
        for out, axis, i in ((0, a, ia), (1, b, ib)):
            if how[f"pos_{axis}_kind"] == "scaled":
                if np.any(tilt != 0):
                    raise InputFileError(
                        path,
                        "scaled coordinates in a triclinic box are not "
                        "supported; dump unscaled x y",
                        line=first_line,
                    )
                pos[:, out] = lo3[i] + pos[:, out] * (hi3[i] - lo3[i])
        if "diameter" in how:
            diameter = col(how["diameter"]) * (2.0 if how["diameter"] == "radius" else 1.0)
        else:
            diameter = np.full(n, float(cfg.diameter))
        if "pos_out" in how and n:
            third = col(how["pos_out"])
            if how["pos_out"].endswith(("s", "su")):
                (ic,) = {0, 1, 2} - {ia, ib}
                third = third * (hi3[ic] - lo3[ic])
            problem = flatness_problem(third, diameter, cfg.flat_tolerance)
            if problem is not None:
                raise InputFileError(path, f"column {how['pos_out']} {problem}", line=first_line)
        if "mass" in how:
            mass = col("mass")
        elif cfg.mass is not None:
            mass = np.full(n, float(cfg.mass))
        else:
            mass = float(cfg.density) * 0.25 * math.pi * diameter**2
        omega = None
        if "omega" in how:
            omega = col(how["omega"])
            # the slope frame's z is a × b; when that is minus the dump's third axis, flip
            if (ia, ib) in ((1, 0), (2, 1), (0, 2)):
                omega = -omega
        fixed = np.zeros(n, dtype=bool)
        if cfg.base_types:
            fixed |= np.isin(col("type"), np.asarray(cfg.base_types, float))
        if cfg.base_column is not None:
            fixed |= col(cfg.base_column) != 0
        ids = col("id").astype(np.int64) if "id" in slots else None
        checks = {"position": pos, "velocity": vel}
        if omega is not None:
            checks["omega"] = omega
        if np.isfinite(values[:, :4]).all():
            checks.pop("position")
            checks.pop("velocity")
        for label, arr in checks.items():
            finite = np.isfinite(arr)
            if not finite.all():
                row = int(np.flatnonzero(~finite.reshape(n, -1).all(axis=1))[0])
                raise InputFileError(
                    path, f"non-finite {label} (the run may have blown up)", line=first_line + row
                )
        L, T, M = cfg.length_unit, cfg.time_unit, cfg.mass_unit
        if cfg.dt is not None:
            t = step * cfg.dt / T
        else:
            t = time / T  # NaN when the dump has no ITEM: TIME
        return Frame(
            step=int(step),
            time=float(t),
            position=pos if L == 1 else pos / L,
            velocity=vel if T == L else vel * (T / L),
            diameter=diameter if L == 1 else diameter / L,
            mass=mass if M == 1 else mass / M,
            fixed=fixed,
            box=Box(
                lo=np.array([lo3[ia], lo3[ib]]) / L,
                hi=np.array([hi3[ia], hi3[ib]]) / L,
                periodic=(bool(periodic3[ia]), bool(periodic3[ib])),
            ),
            omega=omega if omega is None or T == 1 else omega * T,
            ids=ids,
        )
