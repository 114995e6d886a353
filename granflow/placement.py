"""The initial particles of a scene: the base, and flowing particles placed at random or from a
file. Every engine of the scene model starts from these, drawn from the run seed in the same
order (regular base, disordered base, then random or file particles), so one scene and seed
start every engine from the same particles."""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from granflow.errors import ConfigError, InputFileError
from granflow.scene import Scene

PARTICLE_COLUMNS = ("x", "y", "vx", "vy", "omega", "diameter", "fixed")
REQUIRED_COLUMNS = ("x", "y", "diameter")


@dataclass
class RegularBase:
    """Base disks on a line: centre j at (x0 + j spacing, y), j = 0 .. count-1."""

    x0: float
    spacing: float
    y: float
    diameter: float
    count: int

    def positions(self) -> np.ndarray:
        x = self.x0 + self.spacing * np.arange(self.count)
        return np.column_stack([x, np.full(self.count, self.y)])

    @property
    def top(self) -> float:
        return self.y + self.diameter / 2


@dataclass
class Particles:
    """Explicit particles, flowing first, then fixed (disordered base, fixed rows of a file)."""

    x: np.ndarray
    v: np.ndarray
    omega: np.ndarray
    diameter: np.ndarray
    n_flow: int
    ids: np.ndarray


def regular_base(cfg: Scene, source: str) -> RegularBase:
    b = cfg.base
    length = cfg.domain.length
    spacing = b.spacing if b.spacing is not None else b.diameter
    count = length / spacing
    if cfg.has("periodic_x"):
        if abs(count - round(count)) > 1e-9 * max(1.0, count):
            n = max(1, round(count))
            raise ConfigError(
                f"base spacing {spacing:g} does not divide the periodic length {length:g} "
                f"({count:.6g} disks); use spacing = {length / n:.10g} ({n} disks) or change "
                "domain.length",
                source=source,
                key="engine.base.spacing",
            )
    count = max(1, round(count)) if cfg.has("periodic_x") else int(math.floor(count)) + 1
    x0 = spacing / 2 if cfg.has("periodic_x") else 0.0
    return RegularBase(x0, spacing, b.y, b.diameter, int(count))


def disordered_base(cfg: Scene, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Fixed disks a jittered spacing apart (at most 1.5 spacings, so no flowing particle of
    the base's size falls through) at heights y +- roughness d / 2."""
    b = cfg.base
    spacing = b.spacing if b.spacing is not None else b.diameter
    count = max(1, int(round(cfg.domain.length / spacing)))
    spacing = cfg.domain.length / count
    x = (np.arange(count) + 0.5 + rng.uniform(-0.25, 0.25, count)) * spacing
    y = b.y + rng.uniform(-1, 1, count) * b.roughness * b.diameter / 2
    return np.column_stack([x, y]), np.full(count, b.diameter)


def floor_top(cfg: Scene) -> float:
    if cfg.has("bumpy_base"):
        extra = cfg.base.roughness * cfg.base.diameter / 2 if cfg.base.layout == "disordered" else 0
        return cfg.base.y + cfg.base.diameter / 2 + extra
    if cfg.has("flat_wall"):
        return cfg.wall.y
    return 0.0


def random_particles(cfg: Scene, rng: np.random.Generator, source: str) -> Particles:
    """Non-overlapping by construction: a jittered square lattice whose sites are a spacing
    ``a`` apart, each particle moved at most (a - d_max)/2 from its site."""
    p = cfg.particles
    n = p.count
    d = p.diameter * (1 + p.polydispersity * rng.uniform(-1, 1, n))
    d_max = p.diameter * (1 + p.polydispersity)
    r = p.region
    x_lo = 0.0 if r.x_min is None else r.x_min
    x_hi = cfg.domain.length if r.x_max is None else r.x_max
    y_lo = floor_top(cfg) + d_max if r.y_min is None else r.y_min
    a = max(d_max * 1.02, math.sqrt(math.pi * p.diameter**2 / (4 * p.packing)))
    ncol = int(math.floor((x_hi - x_lo) / a))
    if ncol < 1 and n > 0:
        raise ConfigError(
            f"the placement region is narrower ({x_hi - x_lo:g}) than one site ({a:.3g})",
            source=source,
            key="engine.particles.region",
        )
    nrow = math.ceil(n / ncol) if n else 0
    y_hi = r.y_max
    if cfg.has("lid"):
        lid_room = cfg.lid.y - d_max / 2
        y_hi = lid_room if y_hi is None else min(y_hi, lid_room)
    if y_hi is not None and nrow * a > y_hi - y_lo + 1e-12:
        raise ConfigError(
            f"{n} particles at packing {p.packing:g} need a region {nrow * a:.4g} high, "
            f"but y runs from {y_lo:g} to {y_hi:g}; lower count, raise packing or region.y_max",
            source=source,
            key="engine.particles.count",
        )
    sites = rng.permutation(ncol * nrow)[:n]
    col, row = sites % ncol, sites // ncol
    slack = (a - d) / 2 * 0.999
    x = x_lo + (col + 0.5) * a + rng.uniform(-1, 1, n) * slack
    y = y_lo + (row + 0.5) * a + rng.uniform(-1, 1, n) * slack
    v = rng.normal(0.0, p.velocity_std, (n, 2)) if p.velocity_std > 0 else np.zeros((n, 2))
    return Particles(np.column_stack([x, y]), v, np.zeros(n), d, n, np.arange(n))


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputFileError(path, f"cannot read particle file ({exc})") from None
    lines = [ln for ln in text.splitlines()]
    rows = [(i + 1, ln) for i, ln in enumerate(lines) if ln.strip() and not ln.startswith("#")]
    if not rows:
        raise InputFileError(
            path, "empty particle file; expected a header line " + ",".join(PARTICLE_COLUMNS)
        )
    header_line, header = rows[0]
    names = [h.strip() for h in next(csv.reader([header]))]
    unknown = [h for h in names if h not in PARTICLE_COLUMNS]
    if unknown:
        raise InputFileError(
            path,
            f"unknown column(s) {unknown}; columns are {', '.join(PARTICLE_COLUMNS)}",
            line=header_line,
        )
    data = {h: [] for h in names}
    for lineno, ln in rows[1:]:
        cells = next(csv.reader([ln]))
        if len(cells) != len(names):
            raise InputFileError(
                path,
                f"{len(cells)} values, but the header names {len(names)} columns",
                line=lineno,
            )
        for h, c in zip(names, cells, strict=True):
            try:
                value = float(c)
            except ValueError:
                raise InputFileError(
                    path, f"column {h}: {c.strip()!r} is not a number", line=lineno
                ) from None
            if not math.isfinite(value):
                raise InputFileError(path, f"column {h}: {c.strip()} is not finite", line=lineno)
            data[h].append(value)
    return {h: np.asarray(v, float) for h, v in data.items()}


def _read_h5(path: Path) -> dict[str, np.ndarray]:
    import h5py

    try:
        with h5py.File(path, "r") as f:
            group = (
                f["particles"] if "particles" in f and isinstance(f["particles"], h5py.Group) else f
            )
            out = {}
            for name in PARTICLE_COLUMNS:
                if name in group:
                    out[name] = np.asarray(group[name][()], float).reshape(-1)
            return out
    except OSError as exc:
        raise InputFileError(path, f"cannot read HDF5 particle file ({exc})") from None


def file_particles(cfg: Scene, source: str) -> Particles:
    path = Path(cfg.particles.file)
    if not path.exists():
        raise ConfigError(
            f"particle file {path} not found", source=source, key="engine.particles.file"
        )
    data = _read_h5(path) if path.suffix.lower() in (".h5", ".hdf5") else _read_csv(path)
    missing = [c for c in REQUIRED_COLUMNS if c not in data]
    if missing:
        raise InputFileError(
            path,
            f"missing column(s) {missing}; needed {', '.join(REQUIRED_COLUMNS)}, optional "
            "vx, vy, omega, fixed (default 0)",
        )
    n = data["x"].size
    for name, col in data.items():
        if col.size != n:
            raise InputFileError(path, f"column {name} has {col.size} values, x has {n}")
        if not np.all(np.isfinite(col)):
            bad = int(np.flatnonzero(~np.isfinite(col))[0])
            raise InputFileError(path, f"column {name}, particle {bad}: value is not finite")
    if np.any(data["diameter"] <= 0):
        bad = int(np.flatnonzero(data["diameter"] <= 0)[0])
        raise InputFileError(path, f"particle {bad}: diameter must be > 0")
    zeros = np.zeros(n)
    fixed = data.get("fixed", zeros) != 0
    order = np.concatenate([np.flatnonzero(~fixed), np.flatnonzero(fixed)])
    x = np.column_stack([data["x"], data["y"]])[order]
    v = np.column_stack([data.get("vx", zeros), data.get("vy", zeros)])[order]
    v[int((~fixed).sum()) :] = 0.0
    omega = data.get("omega", zeros)[order].copy()
    omega[int((~fixed).sum()) :] = 0.0
    if cfg.has("periodic_x"):
        x[:, 0] = np.mod(x[:, 0], cfg.domain.length)
    return Particles(x, v, omega, data["diameter"][order], int((~fixed).sum()), order)


def check_overlaps(x, diameter, n_flow, length, periodic, path: str) -> None:
    """Stop with the first overlapping pairs named (by their position in the input): pairs of a
    flowing particle with any other (fixed ones never move, so their overlaps are the scene's).
    """
    from scipy.spatial import cKDTree

    x = np.asarray(x, float)
    rad = np.asarray(diameter, float) / 2
    if x.shape[0] < 2:
        return
    pts = x.copy()
    pts[:, 1] -= pts[:, 1].min()
    box = None
    if periodic:  # x wraps; y spans more than any pair's reach, so it never does
        pts[:, 0] = np.mod(pts[:, 0], length)
        pts[pts[:, 0] >= length, 0] = 0.0
        box = [length, pts[:, 1].max() + 4 * rad.max() + 1.0]
    pairs = cKDTree(pts, boxsize=box).query_pairs(2 * rad.max(), output_type="ndarray")
    pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))] if pairs.size else pairs.reshape(0, 2)
    pi, pj = pairs[:, 0], pairs[:, 1]
    dx = x[pi] - x[pj]
    if periodic:
        dx[:, 0] -= length * np.round(dx[:, 0] / length)
    overlap = rad[pi] + rad[pj] - np.hypot(dx[:, 0], dx[:, 1])
    keep = (overlap > 0) & (pi < n_flow)
    pi, pj, overlap = pi[keep], pj[keep], overlap[keep]
    if pi.size:
        worst = np.argsort(-overlap)[:3]
        listed = "; ".join(f"{pi[k]} and {pj[k]} by {overlap[k]:.3g}" for k in worst)
        raise ConfigError(
            f"{pi.size} pair(s) of particles overlap at the start ({listed}); move them apart "
            "or set engine.particles.initial_overlap = 'allow'",
            source=path,
            key="engine.particles",
        )
