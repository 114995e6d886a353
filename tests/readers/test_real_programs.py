"""Readers on files written by the real programs: LAMMPS dumps made here by the LAMMPS wheel,
MercuryDPM's own self-test data (tests/data/mercurydpm, sources in tests/data/README.md) and
H5MD written by pyh5md. Empty frames, files that start before the first particle, quasi-2D
data; every value checked against the program's own numbers or a plain ``float()`` reading."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from granflow_reader_h5md import H5MDConfig, H5MDReader
from granflow_reader_lammps import LammpsDumpConfig, LammpsDumpReader
from granflow_reader_mercury import MercuryDataConfig, MercuryDataReader

from granflow.cli import main
from granflow.errors import InputFileError
from granflow.profiling import ProfileWarning
from granflow.schema import read_profiles

from .lammps_scenes import insertion_dump, quasi2d_dump, read_dump_plainly

DATA = Path(__file__).resolve().parent.parent / "data"
CHUTE_DEMO = DATA / "mercurydpm" / "chute_demo_no_restart.data"
OVERLAP_2D = DATA / "mercurydpm" / "ExtremeOverlapUnitTest.data"
DT = 0.002  # the LAMMPS scenes' timestep


def cli(*args):
    return CliRunner().invoke(main, ["-q", *map(str, args)])


def assert_density(ps, expected: np.ndarray) -> None:
    """The profile's n against an independent count; layers nobody visited are empty (NaN)."""
    n = ps.fields["n"].mean
    assert n.shape == expected.shape
    np.testing.assert_array_equal(np.isnan(n), expected == 0)
    np.testing.assert_allclose(n[expected > 0], expected[expected > 0], rtol=1e-12, atol=0)


@pytest.fixture(scope="module")
def insertion(tmp_path_factory):
    return insertion_dump(tmp_path_factory.mktemp("lammps") / "insertion.dump")


@pytest.fixture(scope="module")
def quasi2d(tmp_path_factory):
    return quasi2d_dump(tmp_path_factory.mktemp("lammps") / "quasi2d.dump", jitter=1e-3)


# ------------------------------------------------------------------------------ LAMMPS
def test_lammps_dump_that_starts_before_any_atom_exists(insertion):
    cfg = LammpsDumpConfig(base_types=[2], dt=DT, sin_theta=0.45)
    frames = list(LammpsDumpReader().frames([insertion.path], cfg))
    assert {f.step: f.n_particles for f in frames} == insertion.counts
    assert [f.n_particles for f in frames] == [0, 0, 0, 50, 50, 50, 50, 50, 50, 0, 0]
    # the frame at the end of the populated run is LAMMPS's own state, bit for bit
    (last,) = [f for f in frames if f.step == 800]
    state = insertion.states[800]
    np.testing.assert_array_equal(last.ids, state["id"])
    np.testing.assert_array_equal(last.position, state["x"][:, :2])
    np.testing.assert_array_equal(last.velocity, state["v"][:, :2])
    np.testing.assert_array_equal(last.omega, state["omega"][:, 2])
    np.testing.assert_array_equal(last.diameter, 2 * state["radius"])
    np.testing.assert_array_equal(last.mass, state["rmass"])
    np.testing.assert_array_equal(last.fixed, state["type"] == 2)
    # the scene's particle size comes from the first frame that has particles
    scene = LammpsDumpReader().scene([insertion.path], cfg)
    assert (scene.diameter, scene.mass) == (1.0, pytest.approx(1.0, rel=1e-15))


def test_profiling_a_file_with_empty_frames_counts_them_as_empty(insertion, tmp_path):
    out = tmp_path / "p.h5"
    r = cli(
        "profile", insertion.path, "-o", out, "--sin-theta", 0.45,
        "--set", "reader.base_types=[2]", "--set", f"reader.dt={DT}",
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    ps = read_profiles(out)
    plain = read_dump_plainly(insertion.path)
    assert ps.n_frames == len(plain) == 11
    # independent count: flowing atoms per 1σ layer; origin one diameter above the base tops
    # (y = 1.0), the first layer one diameter under it; the empty frames weigh in as empty
    counts = np.zeros(ps.y.size)
    for f in plain:
        c = f["columns"]
        y = c["y"][c["type"] == 1]
        np.add.at(counts, np.floor(y - 1.0).astype(int), 1.0)
    assert_density(ps, counts / (len(plain) * insertion.length * 1.0))
    # a window holding only the frames before the first atom is an error, exit 2
    r = cli(
        "profile", insertion.path, "-o", tmp_path / "q.h5", "--sin-theta", 0.45,
        "--set", "reader.base_types=[2]", "--set", f"reader.dt={DT}",
        "--set", "profile.t_end=0.5",
    )  # fmt: skip
    assert r.exit_code == 2
    assert "all 3 frames in the time window are empty" in r.output
    assert not (tmp_path / "q.h5").exists()


def test_quasi_2d_lammps_slab_is_read_as_2d(quasi2d):
    cfg = LammpsDumpConfig(axes=("x", "z"), base_types=[2], dt=DT, sin_theta=0.45)
    frames = list(LammpsDumpReader().frames([quasi2d.path], cfg))
    assert [f.step for f in frames] == sorted(quasi2d.counts)
    state = quasi2d.states[2000]
    last = frames[-1]
    # LAMMPS's own doubles; the slope frame's (x, y) is the dump's (x, z), its z is -y
    np.testing.assert_array_equal(last.position, state["x"][:, [0, 2]])
    np.testing.assert_array_equal(last.velocity, state["v"][:, [0, 2]])
    np.testing.assert_array_equal(last.omega, -state["omega"][:, 1])
    spread = np.ptp(state["x"][:, 1])
    assert 1e-3 < spread < 2e-3  # the jitter across the one-diameter-wide slab
    # the limit is what the docs say: flat_tolerance diameters
    strict = cfg.model_copy(update={"flat_tolerance": 1e-3})
    with pytest.raises(InputFileError, match=r"column y spreads over .* particle diameters"):
        list(LammpsDumpReader().frames([quasi2d.path], strict))


def test_a_real_3d_slab_is_refused_with_the_reason(tmp_path):
    thick = quasi2d_dump(tmp_path / "thick.dump", jitter=0.4)
    cfg = LammpsDumpConfig(axes=("x", "z"), base_types=[2], dt=DT, sin_theta=0.45)
    with pytest.raises(InputFileError, match="3D data") as err:
        list(LammpsDumpReader().frames([thick.path], cfg))
    assert f"{thick.path}:" in str(err.value) and "reader.flat_tolerance" in str(err.value)


# ------------------------------------------------------------------------------ MercuryDPM
def read_mercury_plainly(path: Path) -> list[tuple[float, list[float], np.ndarray]]:
    """(time, bounds, rows) per frame, every value through ``float()``."""
    lines = path.read_text().split("\n")
    frames, i = [], 0
    while i < len(lines):
        head = lines[i].split()
        if not head:
            i += 1
            continue
        n = int(head[0])
        rows = [[float(v) for v in lines[i + 1 + k].split()] for k in range(n)]
        width = 14 if len(head) == 8 else 8
        frames.append(
            (float(head[1]), [float(v) for v in head[2:]], np.array(rows).reshape(n, width))
        )
        i += 1 + n
    return frames


def test_mercurydpm_chute_demo_quasi_2d_starting_empty():
    """MercuryDPM's Chute self-test: a chute one diameter (2 mm) wide in y, z normal to the
    slope, particles inserted from the top; the first frame is written before any exists."""
    plain = read_mercury_plainly(CHUTE_DEMO)
    cfg = MercuryDataConfig(axes=("x", "z"), mass=1.0, sin_theta=0.5)
    frames = list(MercuryDataReader().frames([CHUTE_DEMO], cfg))
    assert [f.n_particles for f in frames] == [len(rows) for _, _, rows in plain]
    assert frames[0].n_particles == 0 and frames[-1].n_particles == 68
    assert [f.time for f in frames] == [t for t, _, _ in plain]
    for frame, (_, bounds, rows) in zip(frames, plain, strict=True):
        np.testing.assert_array_equal(frame.position, rows[:, [0, 2]])
        np.testing.assert_array_equal(frame.velocity, rows[:, [3, 5]])
        np.testing.assert_array_equal(frame.diameter, 2 * rows[:, 6])
        np.testing.assert_array_equal(frame.omega, -rows[:, 11])  # slope z = x × z = -y
        np.testing.assert_array_equal(frame.box.lo, [bounds[0], bounds[2]])
        np.testing.assert_array_equal(frame.box.hi, [bounds[3], bounds[5]])
    # quasi-2D: in each frame y spreads over at most 1.6e-3 diameters (3.2e-06 m)
    spread = max(np.ptp(rows[:, 1]) for _, _, rows in plain if len(rows))
    assert 1e-3 < spread / 0.002 < 1.6e-3
    scene = MercuryDataReader().scene([CHUTE_DEMO], cfg)
    assert scene.diameter == 0.002  # from the first frame with particles, not the empty one
    with pytest.raises(InputFileError, match="axis y spreads over"):
        list(
            MercuryDataReader().frames(
                [CHUTE_DEMO], cfg.model_copy(update={"flat_tolerance": 1e-4})
            )
        )


def test_mercurydpm_chute_demo_profiles_through_the_cli(tmp_path):
    """The command of the issue, in granflow units: σ = 2 mm, τ = sqrt(σ/g), g = 9.81."""
    sigma, tau = 0.002, math.sqrt(0.002 / 9.81)
    out = tmp_path / "p.h5"
    r = cli(
        "profile", CHUTE_DEMO, "-o", out, "--sin-theta", 0.5,
        "--set", 'reader.axes=["x","z"]', "--set", "reader.mass=1.0",
        "--set", f"reader.length_unit={sigma}", "--set", f"reader.time_unit={tau}",
        "--set", "profile.origin=0.0",
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    ps = read_profiles(out)
    plain = read_mercury_plainly(CHUTE_DEMO)
    assert ps.n_frames == len(plain) == 21
    assert ps.scene.diameter == pytest.approx(1.0, rel=1e-15)
    counts = np.zeros(ps.y.size)
    for _, _, rows in plain:
        z = rows[:, 2] / sigma
        np.add.at(counts, np.floor(z + 1.0).astype(int), 1.0)  # first layer [-1, 0)
    length = 0.1 / sigma
    assert_density(ps, counts / (21 * length))


def test_mercurydpm_2d_file():
    """A 2D .data file from MercuryDPM's unit tests (two disks started with an extreme overlap)."""
    plain = read_mercury_plainly(OVERLAP_2D)
    cfg = MercuryDataConfig(mass=1.0)
    frames = list(MercuryDataReader().frames([OVERLAP_2D], cfg))
    assert len(frames) == len(plain) == 102
    for frame, (t, bounds, rows) in zip(frames, plain, strict=True):
        assert frame.time == t
        np.testing.assert_array_equal(frame.position, rows[:, [0, 1]])
        np.testing.assert_array_equal(frame.velocity, rows[:, [2, 3]])
        np.testing.assert_array_equal(frame.diameter, 2 * rows[:, 4])
        np.testing.assert_array_equal(frame.omega, rows[:, 6])
        np.testing.assert_array_equal(frame.box.hi, bounds[2:])


# ------------------------------------------------------------------------------ H5MD (pyh5md)
def _write_with_pyh5md(path: Path, plain_frames: list[dict], *, linear: bool) -> None:
    """The LAMMPS slab's frames, 3D as LAMMPS wrote them, in an H5MD file written by pyh5md:
    time-dependent position/velocity/angular velocity, fixed species/diameter/mass, a box."""
    pyh5md = pytest.importorskip("pyh5md")
    first = plain_frames[0]["columns"]
    n = first["id"].size
    with pyh5md.File(str(path), "w", creator="pyh5md test writer", author="granflow tests") as f:
        part = f.particles_group("all")
        lo = [b[0] for b in plain_frames[0]["bounds"]]
        edges = [b[1] - b[0] for b in plain_frames[0]["bounds"]]
        part.create_box(
            dimension=3, boundary=["periodic", "periodic", "none"], store="fixed", data=edges
        )
        part["box"].create_dataset("lo", data=lo)
        steps = [fr["step"] for fr in plain_frames]
        if linear:
            kw = {
                "store": "linear",
                "step": steps[1] - steps[0],
                "time": (steps[1] - steps[0]) * DT,
            }
        else:
            kw = {"store": "time", "time": True}
        pos = pyh5md.element(part, "position", shape=(n, 3), dtype=float, **kw)
        vel = pyh5md.element(part, "velocity", shape=(n, 3), dtype=float, **kw)
        omega = pyh5md.element(part, "angular_velocity", shape=(n, 3), dtype=float, **kw)
        pyh5md.element(part, "species", store="fixed", data=first["type"].astype(int))
        pyh5md.element(part, "diameter", store="fixed", data=2 * first["radius"])
        pyh5md.element(part, "mass", store="fixed", data=first["mass"])
        for fr in plain_frames:
            c = fr["columns"]
            for element, names in (
                (pos, ("x", "y", "z")),
                (vel, ("vx", "vy", "vz")),
                (omega, ("omegax", "omegay", "omegaz")),
            ):
                element.append(np.column_stack([c[k] for k in names]), fr["step"], fr["step"] * DT)


@pytest.mark.parametrize("linear", [False, True], ids=["time-element", "linear-element"])
def test_h5md_written_by_pyh5md_reads_like_the_lammps_dump(quasi2d, tmp_path, linear):
    path = tmp_path / "slab.h5"
    _write_with_pyh5md(path, read_dump_plainly(quasi2d.path), linear=linear)
    assert H5MDReader.can_read(path)
    h5 = list(H5MDReader().frames([path], H5MDConfig(axes=("x", "z"), base_species=[2])))
    dump = list(
        LammpsDumpReader().frames(
            [quasi2d.path], LammpsDumpConfig(axes=("x", "z"), base_types=[2], dt=DT)
        )
    )
    assert len(h5) == len(dump) == 21
    for a, b in zip(h5, dump, strict=True):
        assert a.step == b.step and a.time == pytest.approx(b.time, rel=1e-15)
        for name in ("position", "velocity", "omega", "diameter", "mass", "fixed"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
        np.testing.assert_array_equal(a.box.lo, b.box.lo)
        np.testing.assert_array_equal(a.box.hi, b.box.hi)
        assert a.box.periodic == b.box.periodic == (True, False)
    # the same quasi-2D rule as the other readers
    strict = H5MDConfig(axes=("x", "z"), base_species=[2], flat_tolerance=1e-3)
    with pytest.raises(InputFileError, match="axis y spreads over"):
        list(H5MDReader().frames([path], strict))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ProfileWarning)
        r = cli(
            "profile", path, "-o", tmp_path / "p.h5", "--sin-theta", 0.45,
            "--set", 'reader.axes=["x","z"]', "--set", "reader.base_species=[2]",
        )  # fmt: skip
    assert r.exit_code == 0, r.output
