"""Write the same frames in every format a reader plugin reads (test helpers).

Floats are written with 17 significant digits, so every reader gets back the very same float64
values and profiles can be compared bit for bit across formats.
"""

from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np

from granflow.data import Frame

#: reader config that tells each reader what the writers above leave implicit
READER_CONFIG = {
    "granflow": {},
    "h5md": {"base_species": [2], "sin_theta": 0.45},
    "lammps-dump": {"base_types": [2], "dt": 0.0078125, "sin_theta": 0.45},
    "mercurydpm": {"base_species": [1], "mass": 1.0, "sin_theta": 0.45},
}


LAMMPS_FIXTURES = Path(__file__).resolve().parent.parent / "fixtures" / "lammps"

DEFAULT_COLUMNS = ("id", "type", "x", "y", "z", "vx", "vy", "vz", "omegaz", "radius", "mass")


def _fmt(x: float) -> str:
    return repr(float(x))


def write_lammps_dump(
    frames: list[Frame],
    path: Path,
    *,
    columns=DEFAULT_COLUMNS,
    dt: float = 0.01,
    compress: bool = False,
    shuffle_seed: int | None = None,
    with_time: bool = False,
) -> Path:
    """A ``dump custom`` text file; atoms of type 2 are the fixed ones; step = time / dt."""
    rng = np.random.default_rng(shuffle_seed)
    out = []
    for fr in frames:
        n = fr.n_particles
        order = rng.permutation(n) if shuffle_seed is not None else np.arange(n)
        lo, hi = fr.box.lo, fr.box.hi
        step = int(round(fr.time / dt))
        if with_time:
            out.append(f"ITEM: TIME\n{_fmt(fr.time)}\n")
        out.append(f"ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ATOMS\n{n}\n")
        out.append(
            f"ITEM: BOX BOUNDS pp fm pp\n{_fmt(lo[0])} {_fmt(hi[0])}\n"
            f"{_fmt(lo[1])} {_fmt(hi[1])}\n-0.5 0.5\n"
        )
        out.append("ITEM: ATOMS " + " ".join(columns) + "\n")
        ids = fr.ids if fr.ids is not None else np.arange(1, n + 1)
        values = {
            "id": ids,
            "type": np.where(fr.fixed, 2, 1),
            "x": fr.position[:, 0],
            "y": fr.position[:, 1],
            "z": np.zeros(n),
            "xs": (fr.position[:, 0] - lo[0]) / (hi[0] - lo[0]),
            "ys": (fr.position[:, 1] - lo[1]) / (hi[1] - lo[1]),
            "vx": fr.velocity[:, 0],
            "vy": fr.velocity[:, 1],
            "vz": np.zeros(n),
            "omegax": np.zeros(n),
            "omegay": np.zeros(n),
            "omegaz": fr.omega if fr.omega is not None else np.zeros(n),
            "radius": fr.diameter / 2,
            "diameter": fr.diameter,
            "mass": fr.mass,
            "fx": np.zeros(n),
        }
        cols = [values[c] for c in columns]
        for i in order:
            out.append(
                " ".join(
                    str(int(c[i])) if name in ("id", "type") else _fmt(c[i])
                    for name, c in zip(columns, cols, strict=True)
                )
                + "\n"
            )
    text = "".join(out).encode()
    if compress:
        path.write_bytes(gzip.compress(text))
    else:
        path.write_bytes(text)
    return path


def write_granflow_run(
    frames: list[Frame], path: Path, *, sin_theta: float = 0.45, h5md_version=(1, 1)
) -> Path:
    """The granflow run layout of docs/architecture.md (fixed particle count)."""
    import h5py

    n = frames[0].n_particles
    with h5py.File(path, "w") as f:
        h = f.create_group("h5md")
        h.attrs["version"] = np.array(h5md_version)
        c = h.create_group("creator")
        c.attrs["name"] = "granflow"
        c.attrs["version"] = "0.1.0"
        g = f.create_group("particles/all")
        box = g.create_group("box")
        box.attrs["dimension"] = 2
        box.attrs["boundary"] = np.array([b"periodic", b"none"])
        box.create_dataset("edges", data=frames[0].box.length)
        box.create_dataset("lo", data=frames[0].box.lo)
        steps = np.array([fr.step for fr in frames], np.int64)
        times = np.array([fr.time for fr in frames])
        for name, getter in (
            ("position", lambda fr: fr.position),
            ("velocity", lambda fr: fr.velocity),
            ("omega", lambda fr: fr.omega),
        ):
            el = g.create_group(name)
            el.create_dataset("step", data=steps)
            el.create_dataset("time", data=times)
            el.create_dataset("value", data=np.stack([getter(fr) for fr in frames]))
        g.create_dataset("diameter", data=frames[0].diameter)
        g.create_dataset("mass", data=frames[0].mass)
        g.create_dataset("fixed", data=frames[0].fixed.astype(np.uint8))
        g.create_dataset("id", data=frames[0].ids if frames[0].ids is not None else np.arange(n))
        p = f.create_group("parameters")
        p.attrs["sin_theta"] = sin_theta
        p.attrs["g"] = 1.0
        p.attrs["diameter"] = 1.0
        p.attrs["mass"] = 1.0
    return path


def write_h5md_lammps_style(frames: list[Frame], path: Path) -> Path:
    """H5MD as LAMMPS ``dump h5md`` writes it: 3D positions (z = 0), species, time-dependent
    box edges, creator LAMMPS, no spins."""
    import h5py

    with h5py.File(path, "w") as f:
        h = f.create_group("h5md")
        h.attrs["version"] = np.array([1, 0])
        h.create_group("creator").attrs["name"] = "LAMMPS"
        g = f.create_group("particles/all")
        box = g.create_group("box")
        box.attrs["dimension"] = 3
        box.attrs["boundary"] = np.array([b"periodic", b"none", b"periodic"])
        steps = np.array([fr.step for fr in frames], np.int64)
        times = np.array([fr.time for fr in frames])
        edges = box.create_group("edges")
        edges.create_dataset("step", data=steps)
        edges.create_dataset("time", data=times)
        edges.create_dataset(
            "value", data=np.stack([np.array([*fr.box.length, 1.0]) for fr in frames])
        )
        box.create_dataset("lo", data=np.array([*frames[0].box.lo, -0.5]))
        for name, getter in (
            ("position", lambda fr: fr.position),
            ("velocity", lambda fr: fr.velocity),
        ):
            el = g.create_group(name)
            el.create_dataset("step", data=steps)
            el.create_dataset("time", data=times)
            el.create_dataset(
                "value",
                data=np.stack(
                    [np.column_stack([getter(fr), np.zeros(fr.n_particles)]) for fr in frames]
                ),
            )
        sp = g.create_group("species")
        sp.create_dataset("step", data=steps)
        sp.create_dataset("time", data=times)
        sp.create_dataset("value", data=np.stack([np.where(fr.fixed, 2, 1) for fr in frames]))
        g.create_dataset("mass", data=frames[0].mass)
        g.create_dataset("diameter", data=frames[0].diameter)
    return path


def write_mercury_data(frames: list[Frame], path: Path, *, dim: int = 2) -> Path:
    """A MercuryDPM .data file; species 1 marks the fixed particles."""
    out = []
    for fr in frames:
        lo, hi = fr.box.lo, fr.box.hi
        n = fr.n_particles
        if dim == 2:
            out.append(
                f"{n} {_fmt(fr.time)} {_fmt(lo[0])} {_fmt(lo[1])} {_fmt(hi[0])} {_fmt(hi[1])}\n"
            )
        else:
            out.append(
                f"{n} {_fmt(fr.time)} {_fmt(lo[0])} 0 {_fmt(lo[1])} {_fmt(hi[0])} 1 {_fmt(hi[1])}\n"
            )
        om = fr.omega if fr.omega is not None else np.zeros(n)
        for i in range(n):
            x, y = fr.position[i]
            vx, vy = fr.velocity[i]
            r = fr.diameter[i] / 2
            sp = 1 if fr.fixed[i] else 0
            if dim == 2:
                out.append(
                    f"{_fmt(x)} {_fmt(y)} {_fmt(vx)} {_fmt(vy)} {_fmt(r)} 0 {_fmt(om[i])} {sp}\n"
                )
            else:  # slope normal along z: (x, z) plane, spin about -y
                out.append(
                    f"{_fmt(x)} 0 {_fmt(y)} {_fmt(vx)} 0 {_fmt(vy)} {_fmt(r)} 0 0 0 "
                    f"0 {_fmt(-om[i])} 0 {sp}\n"
                )
    path.write_text("".join(out))
    return path
