"""The lammps-dump reader: real LAMMPS output, column layouts, gzip, order, errors, parsing."""

from __future__ import annotations

import gzip
import json
import warnings

import numpy as np
import pytest
from granflow_reader_h5md import GranflowRunConfig, GranflowRunReader
from granflow_reader_lammps import LammpsDumpConfig, LammpsDumpReader
from hypothesis import given, settings
from hypothesis import strategies as st

from granflow.data import SceneMeta
from granflow.errors import InputFileError
from granflow.profiling import ProfileSettings, ProfileWarning, profile_frames
from granflow.reading import parse_block

from .reader_writers import LAMMPS_FIXTURES, write_granflow_run, write_lammps_dump

META = json.loads((LAMMPS_FIXTURES / "fixtures.json").read_text())
SCENE = SceneMeta(sin_theta=0.45)


def _profiles(frames, **settings):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ProfileWarning)
        return profile_frames(frames, ProfileSettings(**settings), SCENE)


def plain_numpy_profile(path, base_type, width=1.0):
    """Independent reference: np.loadtxt frame by frame, then plain binning of flowing atoms."""
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt") as fh:
        lines = fh.read().splitlines()
    frames = []
    i = 0
    while i < len(lines):
        if lines[i].startswith("ITEM: NUMBER OF ATOMS"):
            n = int(lines[i + 1])
            lx = np.diff([float(v) for v in lines[i + 3].split()])[0]
            cols = lines[i + 6].split()[2:]
            data = np.loadtxt(lines[i + 7 : i + 7 + n], ndmin=2)
            frames.append((lx, {c: data[:, j] for j, c in enumerate(cols)}))
            i += 7 + n
        else:
            i += 1
    base = frames[0][1]["type"] == base_type
    origin = np.max(frames[0][1]["y"][base] + frames[0][1]["radius"][base]) + 1.0
    y, vx, vy, om, area = [], [], [], [], 0.0
    for lx, c in frames:
        flow = c["type"] != base_type
        y.append(c["y"][flow])
        vx.append(c["vx"][flow])
        vy.append(c["vy"][flow])
        om.append(c["omegaz"][flow])
        area += lx * width
    y, vx, vy, om = map(np.concatenate, (y, vx, vy, om))
    k = np.floor((y - origin + 1.0) / width).astype(int)
    out = {"n": [], "u": [], "omega": [], "T": []}
    for layer in range(k.max() + 1):
        s = k == layer
        u, v = vx[s].mean(), vy[s].mean()
        out["n"].append(s.sum() / area)
        out["u"].append(u)
        out["omega"].append(om[s].mean())
        out["T"].append(np.mean((vx[s] - u) ** 2 + (vy[s] - v) ** 2) / 2)
    return origin, {key: np.array(v) for key, v in out.items()}


@pytest.mark.parametrize("name", ["chute_small.dump", "chute_varying.dump.gz"])
def test_real_lammps_dump_equals_plain_numpy_binning(name):
    meta = META[name]
    path = LAMMPS_FIXTURES / name
    reader = LammpsDumpReader()
    cfg = LammpsDumpConfig(base_types=[meta["base_type"]], dt=meta["timestep"], sin_theta=0.45)
    frames = list(reader.frames([path], cfg))
    assert [f.n_particles for f in frames] == meta["atom_counts"]
    assert frames[1].time == pytest.approx(meta["dump_every"] * meta["timestep"])
    ps = _profiles(frames, min_samples=1)
    origin, ref = plain_numpy_profile(path, meta["base_type"])
    assert ps.attrs["origin_lab_y"] == pytest.approx(meta["profile_origin_y"])
    assert origin == pytest.approx(meta["profile_origin_y"])
    n_ref = ref["n"].size
    for key, want in ref.items():
        got = ps.fields[key].mean[:n_ref]
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14, err_msg=key)
    scene = reader.scene([path], cfg)
    assert scene.sin_theta == 0.45 and scene.diameter == 1.0 and scene.mass == 1.0


def test_time_from_item_time_when_no_dt():
    path = LAMMPS_FIXTURES / "chute_varying.dump.gz"
    frames = list(LammpsDumpReader().frames([path], LammpsDumpConfig(base_types=[2])))
    assert frames[0].time == 0.0 and frames[-1].time > 2.0
    plain = LAMMPS_FIXTURES / "chute_small.dump"
    frames = list(LammpsDumpReader().frames([plain], LammpsDumpConfig(base_types=[2])))
    assert all(np.isnan(f.time) for f in frames)  # no dt, no ITEM: TIME: the time is unknown


def test_granflow_run_and_lammps_dump_of_the_same_particles_give_identical_profiles(
    tmp_path, small_frames
):
    dump = write_lammps_dump(small_frames, tmp_path / "a.dump", dt=0.0078125)
    run = write_granflow_run(small_frames, tmp_path / "a.h5")
    a = _profiles(LammpsDumpReader().frames([dump], LammpsDumpConfig(base_types=[2], dt=0.0078125)))
    b = _profiles(GranflowRunReader().frames([run], GranflowRunConfig()))
    assert a.n_frames == b.n_frames == len(small_frames)
    for name in b.fields:
        for part in ("mean", "stderr", "count"):
            np.testing.assert_array_equal(
                getattr(a.fields[name], part), getattr(b.fields[name], part), err_msg=name
            )


@pytest.mark.parametrize(
    "columns",
    [
        ("type", "vy", "omegaz", "x", "id", "mass", "y", "vx", "diameter"),  # any order
        ("id", "type", "xs", "ys", "vx", "vy", "omegaz", "radius", "mass"),  # scaled coords
        (
            "id",
            "type",
            "x",
            "y",
            "z",
            "fx",
            "vx",
            "vy",
            "vz",
            "omegax",
            "omegay",
            "omegaz",
            "radius",
            "mass",
        ),  # extra columns are skipped
    ],
)
def test_any_column_layout_gives_the_same_profiles(tmp_path, small_frames, columns):
    cfg = LammpsDumpConfig(base_types=[2], dt=0.0078125)
    ref = _profiles(
        LammpsDumpReader().frames(
            [write_lammps_dump(small_frames, tmp_path / "ref.dump", dt=0.0078125)], cfg
        )
    )
    other = write_lammps_dump(small_frames, tmp_path / "other.dump", columns=columns, dt=0.0078125)
    got = _profiles(LammpsDumpReader().frames([other], cfg))
    for name in ref.fields:
        np.testing.assert_allclose(
            got.fields[name].mean, ref.fields[name].mean, rtol=1e-12, atol=1e-13, err_msg=name
        )


def test_shuffled_atoms_and_gzip_change_nothing(tmp_path, small_frames):
    cfg = LammpsDumpConfig(base_types=[2], dt=0.0078125)
    ref = _profiles(
        LammpsDumpReader().frames(
            [write_lammps_dump(small_frames, tmp_path / "ref.dump", dt=0.0078125)], cfg
        )
    )
    shuffled = write_lammps_dump(
        small_frames, tmp_path / "s.dump.gz", dt=0.0078125, shuffle_seed=4, compress=True
    )
    got = _profiles(LammpsDumpReader().frames([shuffled], cfg))
    for name in ref.fields:
        np.testing.assert_allclose(
            got.fields[name].mean, ref.fields[name].mean, rtol=1e-12, atol=1e-13, err_msg=name
        )
        np.testing.assert_allclose(
            got.fields[name].stderr, ref.fields[name].stderr, rtol=1e-9, atol=1e-13, err_msg=name
        )


def test_varying_atom_count_equals_profiling_the_frames_themselves(tmp_path, small_frames):
    rng = np.random.default_rng(1)
    thinned = []
    for fr in small_frames:  # drop a random 20% of the flowing atoms in each frame
        keep = fr.fixed | (rng.random(fr.n_particles) > 0.2)
        thinned.append(
            type(fr)(
                fr.step,
                fr.time,
                fr.position[keep],
                fr.velocity[keep],
                fr.diameter[keep],
                fr.mass[keep],
                fr.fixed[keep],
                fr.box,
                fr.omega[keep],
                fr.ids[keep],
            )
        )
    assert len({f.n_particles for f in thinned}) > 1
    path = write_lammps_dump(thinned, tmp_path / "v.dump", dt=0.0078125)
    got = _profiles(
        LammpsDumpReader().frames([path], LammpsDumpConfig(base_types=[2], dt=0.0078125))
    )
    want = _profiles(thinned)
    for name in want.fields:
        np.testing.assert_array_equal(got.fields[name].mean, want.fields[name].mean)


def test_several_files_are_read_in_time_order_and_overlaps_skipped(tmp_path, small_frames):
    first = write_lammps_dump(small_frames[:5], tmp_path / "part1.dump", dt=0.0078125)
    second = write_lammps_dump(small_frames[3:], tmp_path / "part2.dump", dt=0.0078125)
    cfg = LammpsDumpConfig(base_types=[2], dt=0.0078125)
    with pytest.warns(UserWarning, match="2 frame"):
        frames = list(LammpsDumpReader().frames([second, first], cfg))
    assert [f.time for f in frames] == [f.time for f in small_frames]


def test_base_by_mask_column(tmp_path, small_frames):
    path = write_lammps_dump(
        small_frames,
        tmp_path / "m.dump",
        dt=0.0078125,
        columns=("id", "type", "x", "y", "vx", "vy", "omegaz", "radius", "mass"),
    )
    text = path.read_text().replace("ITEM: ATOMS id type", "ITEM: ATOMS id v_isbase")
    # type 2 (base) -> mask 1, type 1 -> 0
    lines = []
    for line in text.splitlines():
        parts = line.split()
        if len(parts) == 9 and not line.startswith("ITEM"):
            parts[1] = "1" if parts[1] == "2" else "0"
        lines.append(" ".join(parts))
    path.write_text("\n".join(lines) + "\n")
    frames = list(LammpsDumpReader().frames([path], LammpsDumpConfig(base_column="v_isbase")))
    np.testing.assert_array_equal(frames[0].fixed, small_frames[0].fixed)


def _dump_text(tmp_path, small_frames, **kw):
    path = write_lammps_dump(small_frames[:2], tmp_path / "x.dump", dt=0.0078125, **kw)
    return path, path.read_text()


@pytest.mark.parametrize(
    ("mutate", "message", "line"),
    [
        (lambda t: t[: t.rindex("\n", 0, len(t) - 300)] + "\n", "truncated", None),
        (lambda t: t.replace(" vx ", " fx ", 1), "no velocity column vx", 9),
        (
            lambda t: t.replace("ITEM: ATOMS id type x y z", "ITEM: ATOMS id type q y z", 1),
            "no x coordinate column",
            9,
        ),
        (lambda t: t.replace(" radius mass", " foo mass", 1), "no diameter or radius", 9),
        (
            lambda t: _replace_nth_line(t, 12, "1 2 abc 0 0 0 0 0 0 0.5 1"),
            "'abc' is not a number",
            12,
        ),
        (lambda t: _replace_nth_line(t, 13, "1 2 3"), "3 values, expected 11", 13),
        (lambda t: _replace_nth_line(t, 2, "zero"), "expected a number", 2),
        (lambda t: t.replace("ITEM: TIMESTEP", "ITEM: TIMESTOP", 1), "unknown header item", 1),
    ],
)
def test_bad_dumps_give_clear_errors_with_file_and_line(
    tmp_path, small_frames, mutate, message, line
):
    path, text = _dump_text(tmp_path, small_frames)
    path.write_text(mutate(text))
    with pytest.raises(InputFileError, match=message) as err:
        list(LammpsDumpReader().frames([path], LammpsDumpConfig(base_types=[2])))
    assert err.value.path == str(path)
    if line is not None:
        assert err.value.line == line
    else:
        assert err.value.line is not None


def _replace_nth_line(text, n, new):
    lines = text.split("\n")
    lines[n - 1] = new
    return "\n".join(lines)


def test_3d_data_is_refused(tmp_path, small_frames):
    path, text = _dump_text(
        tmp_path,
        small_frames,
        columns=("id", "type", "x", "y", "z", "vx", "vy", "vz", "radius", "mass"),
    )
    lines = text.split("\n")
    parts = lines[12].split()
    parts[4] = "0.3"
    lines[12] = " ".join(parts)
    path.write_text("\n".join(lines))
    with pytest.raises(InputFileError, match="3D data") as err:
        list(LammpsDumpReader().frames([path], LammpsDumpConfig()))
    assert "column z spreads over 0.3" in str(err.value)
    # seen in the x-z plane, y is the out-of-plane axis, and y varies too: still 3D
    with pytest.raises(InputFileError, match="column y spreads"):
        list(LammpsDumpReader().frames([path], LammpsDumpConfig(axes=("x", "z"))))


def test_non_finite_values_name_the_line(tmp_path, small_frames):
    path, text = _dump_text(tmp_path, small_frames)
    path.write_text(_replace_nth_line(text, 15, "99 1 1.0 2.0 0 nan 0 0 0 0.5 1"))
    with pytest.raises(InputFileError, match="non-finite velocity") as err:
        list(LammpsDumpReader().frames([path], LammpsDumpConfig()))
    assert err.value.line == 15


def test_units_are_scaled_to_granflow_units(tmp_path, small_frames):
    path = write_lammps_dump(small_frames[:1], tmp_path / "u.dump", dt=0.0078125)
    plain = next(LammpsDumpReader().frames([path], LammpsDumpConfig(dt=0.0078125)))
    scaled = next(
        LammpsDumpReader().frames(
            [path], LammpsDumpConfig(dt=0.0078125, length_unit=2.0, time_unit=0.5, mass_unit=4.0)
        )
    )
    np.testing.assert_allclose(scaled.position, plain.position / 2)
    np.testing.assert_allclose(scaled.velocity, plain.velocity * 0.25)
    np.testing.assert_allclose(scaled.omega, plain.omega * 0.5)
    np.testing.assert_allclose(scaled.mass, plain.mass / 4)
    assert scaled.time == pytest.approx(plain.time / 0.5)


finite = st.floats(allow_nan=False, allow_infinity=False, width=64)


@settings(max_examples=60, deadline=None)
@given(
    values=st.lists(finite, min_size=1, max_size=40),
    fmt=st.sampled_from(["%.17g", "%g", "%.6e", "%.15g", "%.3f", "%.10E", "%r"]),
)
def test_parser_equals_python_float_bit_for_bit(values, fmt):
    tokens = [repr(v) if fmt == "%r" else fmt % v for v in values]
    text = "\n".join(" ".join([t, "7"]) for t in tokens) + "\n"
    status, _, _, _, out = parse_block(text.encode(), len(tokens), 2, np.array([0, 1]), 2)
    assert status == 0
    want = np.array([float(t) for t in tokens])
    np.testing.assert_array_equal(out[:, 0].view(np.int64), want.view(np.int64))
    assert np.all(out[:, 1] == 7)


@pytest.mark.parametrize("chunk", [7, 64, 1000])
def test_reads_split_at_any_byte_are_identical(tmp_path, small_frames, monkeypatch, chunk):
    """The stream refills its buffer mid-line, mid-number and mid-header: nothing changes."""
    import granflow_reader_lammps.reader as reader_module

    path = write_lammps_dump(small_frames, tmp_path / "c.dump", dt=0.0078125)
    cfg = LammpsDumpConfig(base_types=[2], dt=0.0078125)
    ref = list(LammpsDumpReader().frames([path], cfg))
    monkeypatch.setattr(reader_module, "CHUNK", chunk)
    got = list(LammpsDumpReader().frames([path], cfg))
    assert len(got) == len(ref)
    for a, b in zip(got, ref, strict=True):
        np.testing.assert_array_equal(a.position, b.position)
        np.testing.assert_array_equal(a.velocity, b.velocity)
        np.testing.assert_array_equal(a.omega, b.omega)
    # and errors still point at the right line
    lines = path.read_text().split("\n")
    lines[30] = "1 2 abc 0 0 0 0 0 0 0.5 1"
    path.write_text("\n".join(lines))
    with pytest.raises(InputFileError, match="'abc' is not a number") as err:
        list(LammpsDumpReader().frames([path], cfg))
    assert err.value.line == 31


def test_extra_atom_lines_are_reported(tmp_path, small_frames):
    path = write_lammps_dump(small_frames[:2], tmp_path / "e.dump", dt=0.0078125)
    text = path.read_text().replace("ITEM: NUMBER OF ATOMS\n70", "ITEM: NUMBER OF ATOMS\n69", 1)
    path.write_text(text)
    with pytest.raises(InputFileError, match="more atom lines") as err:
        list(LammpsDumpReader().frames([path], LammpsDumpConfig()))
    assert err.value.line == 79


def test_triclinic_bounds_and_repeated_columns(tmp_path, small_frames):
    path = write_lammps_dump(small_frames[:1], tmp_path / "t.dump", dt=0.0078125)
    text = path.read_text()
    lo, hi = small_frames[0].box.lo, small_frames[0].box.hi
    # a tilt xy = 2: LAMMPS writes the bounding box, xlo_bound = xlo + min(0, xy, ...)
    text = text.replace("ITEM: BOX BOUNDS pp fm pp", "ITEM: BOX BOUNDS xy xz yz pp fm pp")
    first, rest = text.split("ITEM: ATOMS", 1)
    head = first.split("\n")
    head[5] = f"{float(lo[0])!r} {float(hi[0]) + 2.0!r} 2.0"
    head[6] = f"{float(lo[1])!r} {float(hi[1])!r} 0.0"
    head[7] = "-0.5 0.5 0.0"
    rest = rest.replace(" type ", " type type ", 1)
    lines = rest.split("\n")
    lines[1:] = [
        " ".join([ln.split()[0], ln.split()[1], *ln.split()[1:]]) if ln else ln for ln in lines[1:]
    ]
    path.write_text("\n".join(head) + "ITEM: ATOMS" + "\n".join(lines))
    frame = next(LammpsDumpReader().frames([path], LammpsDumpConfig(base_types=[2])))
    assert frame.box.length[0] == pytest.approx(small_frames[0].box.length[0])
    np.testing.assert_array_equal(frame.position, small_frames[0].position)
    np.testing.assert_array_equal(frame.fixed, small_frames[0].fixed)
