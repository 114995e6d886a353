"""The same small scene in the dem engine and in LAMMPS gives the same layer profiles, within
statistical error.

Both engines start each replica from the same particles (same scene, same seed) and step with
the same dt, with LAMMPS's contact model on the dem side (``damping_convention``, no clipping,
no onset quadrature). Trajectories part within a few collisions, so only averages can agree,
and in a flow still in its transient the time blocks of one run underestimate the error (the
flow wanders as a whole; benchmarks/dem_vs_lammps.py measures it): the error of a layer's mean
is the spread over R replicas (seeds 0..R-1), never below what the runs' block errors give.
A field agrees when the smallest two-sided p of its layers (Welch-style t with 2R - 2 degrees
of freedom), times the number of layers compared, is above 0.01 (Bonferroni). The seeds are
fixed, so the test is deterministic; the same check must reject LAMMPS's profile with u
scaled by 1.15, which shows it has the power to see a real difference.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from granflow_dem import DEMEngine
from granflow_engine_lammps import LammpsEngine, lammps_available

from granflow.config import validate
from granflow.driver import simulate
from granflow.run import OnTheFlyProfile, RunSettings
from granflow.schema import read_profiles

pytestmark = pytest.mark.skipif(
    not lammps_available(), reason='LAMMPS is not importable (pip install "lammps[mpi]")'
)

FIELDS = ("n", "u", "T", "omega")
MIN_COUNT = 200  # particle samples per layer, in every replica of both engines


def scene(convention: str, count: int, length: float) -> dict:
    return {
        "domain": {"length": length},
        "particles": {"count": count},
        "contact": {
            "k_n": 2e4,  # a softer spring than MN01's 2e5: a 3x larger dt
            "damping_convention": convention,
            "clip_normal_force": False,
            "onset_quadrature": False,
        },
    }


def replicas(engine, section: dict, tmp_path, t_end: float, n_replicas: int):
    cfg = validate(engine.Config, section, source="test", prefix="engine")
    profile = OnTheFlyProfile.from_section(
        {"sample_interval": 0.25, "t_start": t_end / 2, "y_min": -1.0, "y_max": 8.0},
        source="test",
    )
    out = []
    for seed in range(n_replicas):
        path = tmp_path / f"{engine.name}-{seed}.h5"
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # short windows warn about their few blocks
            simulate(
                engine(),
                cfg,
                path,
                run=RunSettings(t_end=t_end, frame_interval=0, seed=seed),
                profile=profile,
            )
        out.append(read_profiles(path))
    return out


def layer_stats(profiles, name: str, length: float):
    """(mean over replicas, its standard error, smallest per-run count) per layer."""
    means = np.array([p.fields[name].mean for p in profiles])
    block = np.array([p.fields[name].stderr for p in profiles])
    # particle samples per layer: n x layer area x frames (Field.count is an effective count)
    samples = [
        np.nan_to_num(p.fields["n"].mean) * length * p.layer_width * p.n_frames for p in profiles
    ]
    count = np.min(samples, axis=0)
    r = len(profiles)
    spread = means.std(axis=0, ddof=1) / np.sqrt(r)
    known = np.isfinite(block)
    squares = np.where(known, block, 0.0) ** 2
    with np.errstate(invalid="ignore", divide="ignore"):  # empty layers stay NaN
        floor = np.sqrt(squares.sum(axis=0) / known.sum(axis=0) / r)  # block errors of the mean
    return means.mean(axis=0), np.fmax(spread, floor), count


def agreement(a, b, name: str, length: float, scale_b: float = 1.0) -> tuple[float, int]:
    """Bonferroni-corrected smallest p over the layers compared, and their number."""
    from scipy import stats

    ma, ea, ca = layer_stats(a, name, length)
    mb, eb, cb = layer_stats(b, name, length)
    mb, eb = mb * scale_b, eb * scale_b
    use = (ca >= MIN_COUNT) & (cb >= MIN_COUNT) & np.isfinite(ma + mb + ea + eb)
    assert use.sum() >= 3, f"{name}: only {use.sum()} layers are populated enough to compare"
    t = (ma[use] - mb[use]) / np.hypot(ea[use], eb[use])
    p = 2 * stats.t.sf(np.abs(t), df=2 * len(a) - 2)
    return float(min(1.0, p.min() * use.sum())), int(use.sum())


def check(dem, lmp, length: float) -> None:
    for name in FIELDS:
        p, layers = agreement(dem, lmp, name, length)
        assert p > 0.01, f"{name} differs between the engines (p = {p:.3g} over {layers} layers)"
    p, _ = agreement(dem, lmp, "u", length, scale_b=1.15)
    assert p < 0.01, "the comparison cannot tell u from 1.15 u: it has no power"


def test_dem_and_lammps_agree_with_lammps_contacts(tmp_path):
    section = scene("lammps", count=120, length=30.0)
    dem = replicas(DEMEngine, section, tmp_path, t_end=30.0, n_replicas=8)
    lmp = replicas(LammpsEngine, section, tmp_path, t_end=30.0, n_replicas=8)
    check(dem, lmp, 30.0)


@pytest.mark.slow
def test_dem_and_lammps_agree_with_per_pair_restitution(tmp_path):
    section = scene("per_pair", count=300, length=60.0)
    dem = replicas(DEMEngine, section, tmp_path, t_end=100.0, n_replicas=8)
    lmp = replicas(LammpsEngine, section, tmp_path, t_end=100.0, n_replicas=8)
    check(dem, lmp, 60.0)
