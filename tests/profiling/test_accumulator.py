"""LayerAccumulator: agreement with a plain numpy reference, checkpoints, bounded memory,
empty layers, time windows, weighting, coarse graining, steadiness, bad input."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from granflow.config import validate
from granflow.data import Box, Frame
from granflow.errors import ConfigError
from granflow.profiling import (
    LayerAccumulator,
    ProfileSettings,
    ProfileWarning,
    ProfilingError,
    profile_frames,
    velocity_gradient,
)

from .profiling_synthetic import SCENE, Truth, make_frames


def reference_profile(frames, origin_lab, y_lo_rel, width, n_layers):
    """Slow, readable numpy reference: pool every flowing particle of every frame by layer."""
    ys, vxs, vys, oms, ms, ds, n_frames, area = [], [], [], [], [], [], 0, 0.0
    for fr in frames:
        flow = ~fr.fixed
        ys.append(fr.position[flow, 1])
        vxs.append(fr.velocity[flow, 0])
        vys.append(fr.velocity[flow, 1])
        oms.append(fr.omega[flow])
        ms.append(fr.mass[flow])
        ds.append(fr.diameter[flow])
        n_frames += 1
        area += fr.box.length[0] * width
    y, vx, vy, om, m, d = map(np.concatenate, (ys, vxs, vys, oms, ms, ds))
    layer = np.floor((y - origin_lab - y_lo_rel) / width).astype(int)
    out = {k: np.full(n_layers, np.nan) for k in ("n", "u", "v", "omega", "T", "T_xx", "T_rot")}
    for k in range(n_layers):
        sel = layer == k
        if not sel.any():
            continue
        mk = m[sel]
        u = np.sum(mk * vx[sel]) / mk.sum()
        v = np.sum(mk * vy[sel]) / mk.sum()
        inertia = mk * d[sel] ** 2 / 8
        wbar = np.sum(inertia * om[sel]) / inertia.sum()
        out["n"][k] = sel.sum() / area
        out["u"][k] = u
        out["v"][k] = v
        out["omega"][k] = np.sum(mk * om[sel]) / mk.sum()
        out["T_xx"][k] = np.mean(mk * (vx[sel] - u) ** 2)
        out["T"][k] = np.mean(mk * ((vx[sel] - u) ** 2 + (vy[sel] - v) ** 2)) / 2
        out["T_rot"][k] = np.mean(inertia * (om[sel] - wbar) ** 2)
    return out


def _polydisperse_frames(n_frames=12, seed=3):
    """Frames with two masses and two sizes, so the weighting is visible."""
    rng = np.random.default_rng(seed)
    for fr in make_frames(Truth(n_flow=200), n_frames, seed=seed):
        flow = ~fr.fixed
        heavy = flow & (rng.random(fr.n_particles) < 0.4)
        fr.mass = np.where(heavy, 2.5, 1.0)
        fr.diameter = np.where(heavy, 1.3, 1.0)
        fr.velocity[heavy, 0] += 0.7  # heavy ones faster: number and mass means differ
        yield fr


def test_matches_plain_numpy_reference_to_round_off():
    frames = list(_polydisperse_frames())
    ps = profile_frames(frames, ProfileSettings(n_layers=9), SCENE)
    ref = reference_profile(frames, ps.attrs["origin_lab_y"], -1.0, 1.0, 9)
    for name, want in ref.items():
        got = ps.fields[name].mean
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14, err_msg=name)
    # the mass-weighted mean is not the number mean here
    assert not np.allclose(ps.fields["u"].mean[:4], _number_mean_u(frames, ps)[:4], rtol=1e-3)


def _number_mean_u(frames, ps):
    y = np.concatenate([f.position[~f.fixed, 1] for f in frames])
    vx = np.concatenate([f.velocity[~f.fixed, 0] for f in frames])
    k = np.floor(y - ps.attrs["origin_lab_y"] + 1.0).astype(int)
    return np.array([vx[k == i].mean() for i in range(9)])


@pytest.mark.parametrize("cut", [33, 5], ids=["in-the-window", "before-the-window"])
def test_checkpoint_restore_is_bit_identical(tmp_path, cut):
    """A state saved part way, or before the window opened (no layers yet: a checkpoint of a
    run interrupted early), continues to exactly the uninterrupted profile."""
    import h5py

    frames = list(make_frames(Truth(n_flow=120), 70, seed=5))
    # max_bins forces several pairwise merges of the time series
    s = ProfileSettings(max_bins=16, t_start=frames[10].time)
    whole = LayerAccumulator(s, SCENE)
    for fr in frames:
        whole.add(fr)
    first = LayerAccumulator(s, SCENE)
    for fr in frames[:cut]:
        first.add(fr)
    # through an HDF5 checkpoint, as the DEM engine stores it
    with h5py.File(tmp_path / "ck.h5", "w") as f:
        for key, value in first.state().items():
            f.create_dataset(key, data=value)
    with h5py.File(tmp_path / "ck.h5", "r") as f:
        state = {k: f[k][()] for k in f}
    resumed = LayerAccumulator.from_state(state, s, SCENE)
    for fr in frames[cut:]:
        resumed.add(fr)
    a, b = whole.result(), resumed.result()
    np.testing.assert_array_equal(a.y, b.y)
    for name in a.fields:
        for part in ("mean", "stderr", "count"):
            np.testing.assert_array_equal(
                getattr(a.fields[name], part), getattr(b.fields[name], part), err_msg=name
            )


def test_restore_refuses_other_settings():
    acc = LayerAccumulator(ProfileSettings(), SCENE)
    for fr in make_frames(Truth(), 3, seed=1):
        acc.add(fr)
    with pytest.raises(ProfilingError, match="settings differ"):
        LayerAccumulator.from_state(acc.state(), ProfileSettings(layer_width=0.5), SCENE)


def test_time_series_memory_is_bounded_and_means_unchanged():
    frames = list(make_frames(Truth(n_flow=80), 200, seed=9))
    small = LayerAccumulator(ProfileSettings(max_bins=16), SCENE)
    big = LayerAccumulator(ProfileSettings(max_bins=4096), SCENE)
    for fr in frames:
        small.add(fr)
        big.add(fr)
    assert small.state()["series"].shape[0] <= 16
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ProfileWarning)  # few blocks in the coarse series
        a, b = small.result(), big.result()
    ratios = []
    for name in ("n", "u", "T", "T_rot", "omega", "kinetic_stress_xy"):
        np.testing.assert_allclose(
            a.fields[name].mean, b.fields[name].mean, rtol=1e-11, atol=1e-13, err_msg=name
        )
        ok = np.isfinite(b.fields[name].stderr) & (b.fields[name].count > 30)
        ok &= np.isfinite(a.fields[name].stderr)
        ratios.append(a.fields[name].stderr[ok] / b.fields[name].stderr[ok])
    # coarser time bins still give errors of the same size (the frames are independent here);
    # each estimate from ~13 coarse blocks scatters by ~20%
    assert 0.8 < np.median(np.concatenate(ratios)) < 1.25


def _frame_with_gap(t):
    rng = np.random.default_rng(int(t * 10))
    # base tops at 0.5, origin at 1.5, first layer from 0.5: particles fill layers 0-1 and 4-5
    y = np.concatenate([rng.uniform(0.5, 2.5, 30), rng.uniform(4.5, 6.5, 30)])
    n = y.size + 10
    pos = np.column_stack(
        [np.r_[np.arange(10) + 0.5, rng.uniform(0, 10, y.size)], np.r_[np.zeros(10), y]]
    )
    vel = np.column_stack(
        [
            np.r_[np.zeros(10), 1 + 0.3 * y + rng.normal(0, 0.5, y.size)],
            np.r_[np.zeros(10), rng.normal(0, 0.5, y.size)],
        ]
    )
    return Frame(
        step=int(t),
        time=t,
        position=pos,
        velocity=vel,
        diameter=np.ones(n),
        mass=np.ones(n),
        fixed=np.arange(n) < 10,
        box=Box(np.array([0.0, -1.0]), np.array([10.0, 20.0])),
        omega=np.r_[np.zeros(10), rng.normal(-0.2, 0.3, y.size)],
    )


def test_empty_layers_are_marked_and_never_poison_the_profile():
    ps = profile_frames([_frame_with_gap(t) for t in range(30)], ProfileSettings(), SCENE)
    n = ps.fields["n"]
    assert n.mean.size == 6
    empty = n.count == 0
    assert list(np.flatnonzero(empty)) == [2, 3]
    for name, f in ps.fields.items():
        assert np.all(np.isnan(f.mean[f.count == 0])), name
        assert np.all(np.isnan(f.stderr[f.count == 0])), name
        assert np.isfinite(f.mean[f.count > 0]).all(), name
    # the gradient next to the gap uses differences inside each run of layers
    sd = ps.fields["spin_deviation"]
    assert np.isfinite(sd.mean[[0, 1, 4, 5]]).all()
    assert ps.valid("u").sum() == 4


def test_velocity_gradient_is_exact_for_quadratic_profiles():
    from granflow.data import Field

    y = np.arange(8) + 0.5
    u = 0.3 * y**2 - y + 2.0
    u[4] = np.nan  # a gap splits the grid into runs of 4 and 3 layers
    f = Field.known("u", u, np.full(8, 0.01), np.where(np.isnan(u), 0, 50.0))
    grad, err, cnt = velocity_gradient(f, 1.0)
    want = 0.6 * y - 1.0
    ok = ~np.isnan(u)
    np.testing.assert_allclose(grad[ok], want[ok], rtol=1e-12)
    assert np.isnan(grad[4]) and cnt[4] == 0
    # central differences: sqrt(2) * 0.01 / 2
    assert err[1] == pytest.approx(0.01 * math.sqrt(2) / 2)


@pytest.mark.filterwarnings("ignore::granflow.profiling.ProfileWarning")  # few frames
def test_time_window_selects_frames_and_empty_window_is_a_clear_error():
    frames = list(make_frames(Truth(n_flow=50), 20, seed=2, dt=1.0, t0=0.0))
    ps = profile_frames(frames, ProfileSettings(t_start=5.0, t_end=12.0), SCENE)
    assert ps.n_frames == 7 and ps.attrs["frames_skipped"] == 13
    assert ps.t_start == 5.0 and ps.t_end == 12.0
    with pytest.raises(
        ProfilingError, match=r"none of the 20 frames.*\[100.0, 200.0\).*0 \.\.\. 19"
    ):
        profile_frames(frames, ProfileSettings(t_start=100.0, t_end=200.0), SCENE)


@pytest.mark.filterwarnings("ignore::granflow.profiling.ProfileWarning")  # few frames
def test_window_on_frames_without_time_asks_for_the_timestep():
    frames = list(make_frames(Truth(n_flow=50), 3, seed=2))
    for fr in frames:
        fr.time = math.nan
    with pytest.raises(ProfilingError, match="reader.dt"):
        profile_frames(frames, ProfileSettings(t_start=1.0), SCENE)
    assert profile_frames(frames, ProfileSettings(), SCENE).n_frames == 3


@pytest.mark.parametrize(
    ("data", "key"),
    [
        ({"layer_width": 0.0}, "profile.layer_width"),
        ({"layer_width": -1.0}, "profile.layer_width"),
        ({"t_start": 5.0, "t_end": 5.0}, "profile"),
        ({"cg_width": 0}, "profile.cg_width"),
        ({"origin": "top"}, "profile.origin"),
        ({"y_max": 5.0, "n_layers": 3}, "profile"),
        ({"layer_wdth": 1.0}, "profile.layer_wdth"),
    ],
)
def test_bad_settings_name_the_key(data, key):
    with pytest.raises(ConfigError) as err:
        validate(ProfileSettings, data, source="cfg.toml", prefix="profile")
    assert f"cfg.toml: {key}" in str(err.value)


def test_layer_width_must_be_positive_directly():
    with pytest.raises(ValidationError):
        ProfileSettings(layer_width=0)


@pytest.mark.filterwarnings("ignore::granflow.profiling.ProfileWarning")  # few frames
def test_origin_follows_the_paper_convention_and_can_be_explicit():
    truth = Truth(base_y=3.0)
    frames = list(make_frames(truth, 5, seed=4))
    ps = profile_frames(frames, ProfileSettings(), SCENE)
    assert ps.attrs["origin_lab_y"] == pytest.approx(3.0 + 0.5 + 1.0)
    assert ps.y[0] == pytest.approx(-0.5)
    ps2 = profile_frames(frames, ProfileSettings(origin=4.5), SCENE)
    np.testing.assert_array_equal(ps.fields["n"].mean, ps2.fields["n"].mean)
    for fr in frames:
        fr.fixed[:] = False
    with pytest.raises(ProfilingError, match="base"):
        profile_frames(frames, ProfileSettings(), SCENE)


def test_unsteady_flow_is_flagged():
    frames = list(make_frames(Truth(n_flow=200), 60, seed=8))
    for i, fr in enumerate(frames):  # the flow accelerates
        fr.velocity[~fr.fixed, 0] += 0.02 * i
    with pytest.warns(ProfileWarning, match="not steady"):
        ps = profile_frames(frames, ProfileSettings(n_layers=6), SCENE)
    assert ps.attrs["steady"] is False
    assert ps.attrs["steadiness_u_p"] < 1e-4
    assert "not steady" in " ".join(ps.attrs["warnings"])


def test_a_single_frame_has_no_error_bars_and_says_so():
    frames = list(make_frames(Truth(n_flow=100), 1, seed=1))
    with pytest.warns(ProfileWarning, match="no error bars"):
        ps = profile_frames(frames, ProfileSettings(n_layers=4), SCENE)
    assert np.isnan(ps.fields["u"].stderr).all()
    assert np.isfinite(ps.fields["u"].mean[:3]).all()


def test_non_finite_velocity_is_a_clear_error():
    frames = list(make_frames(Truth(n_flow=20), 2, seed=1))
    frames[1].velocity[25, 0] = np.nan
    with pytest.raises(ProfilingError, match="particle 25 has a non-finite velocity"):
        profile_frames(frames, ProfileSettings(), SCENE)


@pytest.mark.filterwarnings("ignore::granflow.profiling.ProfileWarning")  # few frames
def test_runaway_particle_beyond_max_layers_is_an_error_not_a_huge_array():
    frames = list(make_frames(Truth(n_flow=20), 2, seed=1))
    frames[1].position[25, 1] = 1e9
    with pytest.raises(ProfilingError, match="max_layers"):
        profile_frames(frames, ProfileSettings(), SCENE)
    # with a fixed top the runaway is simply outside the profile
    ps = profile_frames(frames, ProfileSettings(y_max=10.0), SCENE)
    assert ps.attrs["fraction_above_last_layer"] > 0


def test_gaussian_coarse_graining_conserves_particles_and_recovers_fields():
    truth = Truth(n_flow=300, h=3.0)
    frames = list(make_frames(truth, 60, seed=12))
    s = ProfileSettings(layer_width=0.25, cg_width=0.5, y_min=-3.0, y_max=40.0)
    ps = profile_frames(frames, s, SCENE)
    n = ps.fields["n"].mean
    # the kernel spreads each particle with total weight 1: ∫ n dy L_x = N
    assert np.nansum(n) * 0.25 * truth.L_x == pytest.approx(truth.n_flow, rel=1e-9)
    # away from the base, CG of an exponential is the exponential times exp(sd²/2h²)
    y = ps.y
    inside = (y > 1.5) & (y < 6)
    want = (
        truth.n_flow
        / (truth.L_x * truth.h)
        * np.exp(-(y + 1.0) / truth.h)
        * math.exp(0.5**2 / (2 * truth.h**2))
    )
    np.testing.assert_allclose(n[inside], want[inside], rtol=0.08)
    # a linear velocity profile is recovered: the density-weighted kernel shifts it by
    # -shear·sd²/h
    u = ps.fields["u"]
    want_u = truth.u0 + truth.shear * (y - 0.5**2 / truth.h)
    z = (u.mean[inside] - want_u[inside]) / u.stderr[inside]
    assert np.all(np.abs(z) < 5)
    assert ps.attrs["coarse_graining"].startswith("gaussian")


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    width=st.sampled_from([0.5, 1.0, 1.5]),
    shift=st.floats(-3, 3),
)
def test_shuffling_particles_changes_nothing(seed, width, shift):
    frames = list(make_frames(Truth(n_flow=40), 4, seed=seed))
    rng = np.random.default_rng(seed)
    shuffled = []
    for fr in frames:
        p = rng.permutation(fr.n_particles)
        shuffled.append(
            Frame(
                fr.step,
                fr.time,
                fr.position[p],
                fr.velocity[p],
                fr.diameter[p],
                fr.mass[p],
                fr.fixed[p],
                fr.box,
                fr.omega[p],
                fr.ids[p],
            )
        )
    s = ProfileSettings(layer_width=width, origin=1.5 + shift, n_layers=8, y_min=-2.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ProfileWarning)
        a = profile_frames(frames, s, SCENE)
        b = profile_frames(shuffled, s, SCENE)
    for name in a.fields:
        np.testing.assert_allclose(
            a.fields[name].mean, b.fields[name].mean, rtol=1e-10, atol=1e-12, err_msg=name
        )
        np.testing.assert_array_equal(a.fields[name].count == 0, b.fields[name].count == 0)


def test_contact_stress_is_summed_per_unit_area_where_frames_carry_it():
    frames = list(make_frames(Truth(n_flow=100), 10, seed=6))
    for fr in frames:
        cs = np.zeros((fr.n_particles, 2, 2))
        cs[:, 0, 0], cs[:, 0, 1], cs[:, 1, 0], cs[:, 1, 1] = 1.0, 0.25, 0.5, 2.0
        fr.contact_stress = cs
    ps = profile_frames(frames, ProfileSettings(n_layers=5), SCENE)
    n = ps.fields["n"].mean
    for comp, value in (("xx", 1.0), ("xy", 0.25), ("yx", 0.5), ("yy", 2.0)):
        np.testing.assert_allclose(ps.fields[f"contact_stress_{comp}"].mean, value * n, rtol=1e-12)
    # the kinetic stress of an ideal gas is n T (yy component: T_yy = T here)
    ks, t_yy = ps.fields["kinetic_stress_yy"].mean, ps.fields["T_yy"].mean
    np.testing.assert_allclose(ks, n * t_yy, rtol=1e-12)
    frames[3].contact_stress = None
    with pytest.raises(ProfilingError, match="contact stresses"):
        profile_frames(frames, ProfileSettings(n_layers=5), SCENE)


@pytest.mark.filterwarnings("ignore::granflow.profiling.ProfileWarning")
def test_progress_is_reported_per_frame():
    events = []
    profile_frames(
        make_frames(Truth(n_flow=20), 4, seed=1), ProfileSettings(), SCENE, progress=events.append
    )
    assert [e.completed for e in events] == [1, 2, 3, 4]
    assert all(e.task == "profile" and e.unit == "frames" for e in events)
