"""Averaging knobs: the statistical error of u, omega and T against the averaging window and
against the layer width, all from ONE long run of the bench's MN01 box (simulated once and
cached: :func:`granflow.bench.flow.long_run`, the core's run driver with the engine found
through the registry), profiled by granflow.profiling.

The error of a profile is its own block-averaged standard error (what `granflow profile`
reports), RMS over the layers centred in 0 <= y < 4 sigma and divided by the field's largest
magnitude there in the whole run at the default width; the
largest of the three fields is the knob's error. For windows short enough that the run holds
several of them, the scatter of independent windows about the whole run's profile is recorded
beside it (``extra``) as a check of those error bars.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Sequence
from functools import lru_cache

import numpy as np

from granflow.bench.flow import bench_scene, long_run, seconds_per_tau
from granflow.bench.framework import Knob, Measurement

FIELDS = ("u", "omega", "T")
DEFAULT_WINDOW = 500.0  # the paper: 1000 <= t < 1500
DEFAULT_WIDTH = 1.0  # the paper: layers one sigma wide
PROFILE_TOP = 20.0


@lru_cache(maxsize=2)
def _frames(quick: bool):
    """The long run's frames from t_settle on (kept in memory: a few tens of MB), and the
    slope's sin(theta)."""
    import h5py

    from granflow.trajectory import iter_frames

    path = long_run(quick)
    bs = bench_scene(quick)
    start = int(round(bs.t_settle / bs.frame_interval))
    frames = list(iter_frames(path, start=start))
    with h5py.File(path, "r") as f:
        sin_theta = float(f["parameters"].attrs["sin_theta"])
    return tuple(frames), sin_theta


def profile_window(quick: bool, t_start: float, length: float, width: float):
    """Profiles of [t_start, t_start + length) with layers ``width`` wide; and the wall time
    the profiling took."""
    from granflow.data import SceneMeta
    from granflow.profiling import ProfileSettings, profile_frames

    frames, sin_theta = _frames(quick)
    settings = ProfileSettings(
        layer_width=width, y_max=PROFILE_TOP, t_start=t_start, t_end=t_start + length
    )
    chosen = [f for f in frames if t_start - 1e-9 <= f.time < t_start + length - 1e-9]
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        # short windows warn (few blocks, drift): the bench measures exactly that regime
        warnings.simplefilter("ignore")
        prof = profile_frames(chosen, settings, SceneMeta(sin_theta=sin_theta))
    return prof, time.perf_counter() - t0


#: the errors are taken over layers centred in 0 <= y < BAND sigma: the dense part of the flow
#: (about 1.8 h, 84% of the disks), the same heights whatever the layer width
BAND = 4.0


def band_layers(prof) -> np.ndarray:
    ok = np.ones(prof.y.size, bool)
    for name in FIELDS:
        ok &= prof.valid(name)
    return ok & (prof.y >= 0) & (prof.y < BAND)


def field_scales(whole) -> dict[str, float]:
    """Each field's largest magnitude in the band, from the whole run: one scale for all
    settings, so the errors of different windows and widths compare like for like."""
    mask = band_layers(whole)
    return {name: float(np.max(np.abs(whole.fields[name].mean[mask]))) for name in FIELDS}


def statistical_error(prof, scales: dict[str, float]) -> dict[str, float]:
    """RMS over the band's layers of stderr / scale, per field."""
    mask = band_layers(prof)
    out = {}
    for name in FIELDS:
        err = prof.fields[name].stderr[mask]
        err = err[np.isfinite(err)]
        out[name] = float(np.sqrt(np.mean(err**2)) / scales[name]) if err.size else float("inf")
    return out


def window_scatter(quick: bool, length: float, width: float, whole) -> dict[str, float]:
    """RMS deviation of independent windows from the whole run, corrected for the whole run
    containing them (Var(x_i - xbar) = s^2 (1 - 1/M)), per field; empty when M < 2."""
    bs = bench_scene(quick)
    m = int((bs.t_end - bs.t_settle) // length)
    if m < 2:
        return {}
    mask = band_layers(whole)
    scales = field_scales(whole)
    devs = {name: [] for name in FIELDS}
    for i in range(m):
        prof, _ = profile_window(quick, bs.t_settle + i * length, length, width)
        for name in FIELDS:
            devs[name].append(prof.fields[name].mean[mask] - whole.fields[name].mean[mask])
    out = {}
    for name in FIELDS:
        d = np.concatenate(devs[name])
        d = d[np.isfinite(d)]
        out[f"{name}_scatter"] = float(np.sqrt(np.mean(d**2) / (1 - 1 / m)) / scales[name])
    out["windows"] = m
    return out


def measure_window(settings: Sequence[float], quick: bool) -> list[Measurement]:
    bs = bench_scene(quick)
    total = bs.t_end - bs.t_settle
    whole, _ = profile_window(quick, bs.t_settle, total, DEFAULT_WIDTH)
    scales = field_scales(whole)
    # what one tau of the steady flow costs to simulate (default n_c and skin), on this
    # machine now: the price of a longer window
    sim_cost = seconds_per_tau(quick)
    rows = []
    for requested in settings:
        # the quick run is shorter than the paper's window: it stands in with what it has
        length = min(float(requested), total)
        prof, profiling_s = profile_window(quick, bs.t_settle, length, DEFAULT_WIDTH)
        err = statistical_error(prof, scales)
        rows.append(
            Measurement(
                setting=float(requested),
                error=max(err.values()),
                seconds=length * sim_cost + profiling_s,
                extra={
                    "window_used": length,
                    "setting_used": length,  # what the plots label (requested -> used)
                    **err,
                    **window_scatter(quick, length, DEFAULT_WIDTH, whole),
                    "simulate_s": length * sim_cost,
                    "profile_s": profiling_s,
                    "box_length": bs.count,
                },
            )
        )
    return rows


def measure_width(settings: Sequence[float], quick: bool) -> list[Measurement]:
    bs = bench_scene(quick)
    length = min(DEFAULT_WINDOW, bs.t_end - bs.t_settle)
    scales = field_scales(profile_window(quick, bs.t_settle, length, DEFAULT_WIDTH)[0])
    rows = []
    for width in settings:
        prof, profiling_s = profile_window(quick, bs.t_settle, length, float(width))
        err = statistical_error(prof, scales)
        rows.append(
            Measurement(
                setting=float(width),
                error=max(err.values()),
                seconds=profiling_s,
                extra={**err, "window": length, "layers": int(band_layers(prof).sum())},
            )
        )
    return rows


WINDOW = Knob(
    name="window",
    description="averaging window: statistical error of u, omega, T (one long run)",
    setting_label="window length (tau)",
    error_label="max over u, omega, T of RMS stderr / max|field|",
    time_label="wall s (simulate the window + profile it)",
    default=DEFAULT_WINDOW,
    # quick: the 150 tau of the quick run stand in; 500 is clipped to what exists
    quick_settings=(25.0, 75.0, 500.0),
    full_settings=(25.0, 50.0, 100.0, 250.0, 500.0, 1000.0),
    measure=measure_window,
    monotone="error",
    slack=1.3,
    notes=(
        "bench box L = N = 200 (full) / 100 (quick): MN01's errors are sqrt(L/1002) of these",
        "quick: the run holds 150 tau after t_settle = 100; longer windows are clipped to "
        "it (extra: window_used)",
    ),
)

LAYER_WIDTH = Knob(
    name="layer_width",
    description="layer width: statistical error of u, omega, T (one long run)",
    setting_label="layer width (sigma)",
    error_label="max over u, omega, T of RMS stderr / max|field|",
    time_label="wall s to profile the window",
    default=DEFAULT_WIDTH,
    quick_settings=(0.5, 1.0, 2.0),
    full_settings=(0.25, 0.5, 1.0, 2.0),
    measure=measure_width,
    # measured: the error barely falls with the width, since the fluctuations of a
    # collisional flow are collective (whole layers move together), not per disk
    monotone=None,
    notes=(
        "the statistical error is not required to fall with the width: fluctuations are "
        "correlated across neighbouring layers, so wider layers average little more",
        "wider layers also blur the profile (u changes by ~40% per h = 2.24 sigma); that "
        "resolution cost is not in this curve",
    ),
)
