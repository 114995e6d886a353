"""Profile extraction: wall time per frame of granflow.profiling against the particle count N.

A time-only knob: its "error" is the largest difference between granflow's layer density and
mean velocity and a plain numpy binning (np.bincount) of the same frames, which must sit at
round-off for every N.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from granflow import paper
from granflow.bench.framework import Knob, Measurement

FRAMES = 20
SIN_THETA = paper.SIN_THETA


def synthetic_frames(n_flow: int, n_frames: int, seed: int = 0):
    """MN01-like frames: N flowing disks on a slope N sigma long above a line of base disks,
    heights exponential (the paper's h), velocities a shear profile plus noise, random spins."""
    from granflow.data import Box, Frame

    rng = np.random.default_rng(seed)
    length = float(max(n_flow, 10))
    n_base = int(length)
    base = np.column_stack([np.arange(n_base) + 0.5, np.zeros(n_base)])
    frames = []
    for k in range(n_frames):
        x = rng.uniform(0, length, n_flow)
        y = 1.5 + rng.exponential(paper.H, n_flow) - 0.5
        v = np.column_stack([1.0 + 0.8 * y + rng.normal(0, 1, n_flow), rng.normal(0, 1, n_flow)])
        n = n_flow + n_base
        frames.append(
            Frame(
                step=k,
                time=0.5 * k,
                position=np.concatenate([np.column_stack([x, y]), base]),
                velocity=np.concatenate([v, np.zeros((n_base, 2))]),
                diameter=np.ones(n),
                mass=np.ones(n),
                fixed=np.arange(n) >= n_flow,
                box=Box(lo=np.zeros(2), hi=np.array([length, 50.0]), periodic=(True, False)),
                omega=np.concatenate([rng.normal(0, 1, n_flow), np.zeros(n_base)]),
            )
        )
    return frames


def numpy_binning(frames, width: float, y_lo: float, n_layers: int):
    """The plain reference: density and mass-weighted u per layer by np.bincount."""
    counts = np.zeros(n_layers)
    momentum = np.zeros(n_layers)
    area = 0.0
    for f in frames:
        flow = ~np.asarray(f.fixed, bool)
        k = np.floor((f.position[flow, 1] - y_lo) / width).astype(int)
        inside = (k >= 0) & (k < n_layers)
        counts += np.bincount(k[inside], minlength=n_layers)
        momentum += np.bincount(k[inside], weights=f.velocity[flow, 0][inside], minlength=n_layers)
        area += (f.box.hi[0] - f.box.lo[0]) * width
    with np.errstate(invalid="ignore"):
        return counts / area, momentum / counts


def measure_profile_frames(settings: Sequence[float], quick: bool) -> list[Measurement]:
    from granflow.data import SceneMeta
    from granflow.profiling import LayerAccumulator, ProfileSettings

    rows = []
    for n in settings:
        frames = synthetic_frames(int(n), FRAMES)
        settings_ = ProfileSettings(layer_width=1.0, y_max=30.0)
        best = float("inf")
        for _ in range(3):
            acc = LayerAccumulator(settings_, SceneMeta(sin_theta=SIN_THETA))
            t0 = time.perf_counter()
            for f in frames:
                acc.add(f)
            best = min(best, (time.perf_counter() - t0) / len(frames))
        prof = acc.result()
        # granflow's grid: origin one diameter above the base tops (0.5 + 1), first edge one
        # layer below it
        y_lo = 1.5 - 1.0
        n_ref, u_ref = numpy_binning(frames, 1.0, y_lo, prof.y.size)
        ok = np.isfinite(u_ref) & prof.valid("u")
        has_n = prof.valid("n")
        if np.any(n_ref[~has_n] > 0):
            raise AssertionError("granflow's profile lost layers that hold particles")
        err_n = float(np.max(np.abs(prof.fields["n"].mean[has_n] - n_ref[has_n]) / np.max(n_ref)))
        err_u = float(np.max(np.abs(prof.fields["u"].mean[ok] - u_ref[ok])))
        rows.append(
            Measurement(
                setting=float(n),
                error=max(err_n, err_u),
                seconds=best,
                extra={
                    "n_error": err_n,
                    "u_error": err_u,
                    "frames": FRAMES,
                    "seconds_per_particle": best / n,
                },  # fmt: skip
            )
        )
    return rows


PROFILE_FRAME = Knob(
    name="profile_frame",
    description="profile extraction: time per frame against N (granflow.profiling)",
    setting_label="N (flowing disks per frame)",
    error_label="max difference from plain numpy binning (n, u)",
    time_label="wall s per frame",
    default=1000.0,
    quick_settings=(100.0, 1000.0, 10000.0),
    full_settings=(100.0, 300.0, 1000.0, 3000.0, 10000.0, 30000.0, 100000.0),
    measure=measure_profile_frames,
    monotone=None,
    notes=("N = 1000 is MN01's; the error column must be round-off for every N",),
)
