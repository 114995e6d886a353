"""The ``dem`` engine's knobs of `granflow bench`: steps per collision n_c (binary collisions;
MN01 profiles) and the Verlet skin.

The collisions are set up exactly in a :class:`~granflow_dem.simulation.Simulation` (two disks,
or one on a base disk, at a chosen phase of a step); the profiles, the skin and every time are
measured on the core's bench flow (:mod:`granflow.bench.flow`: MN01's physics in a box of N
disks on a slope N sigma long, its steady state started through ``Engine.start``).

There is no thread-count knob: the threaded loop of the large scenes never changes a number
(tests/dem/test_threads.py), so threads cost no accuracy; see docs/accuracy.md.
"""

from __future__ import annotations

import functools
import time
import warnings
from collections.abc import Sequence

import numpy as np

from granflow.bench.flow import (
    DEFAULT_N_C,
    DEFAULT_SKIN,
    MN01_ENGINE,
    bench_scene,
    flow_stepper,
    scene_config,
    seconds_per_tau,
)
from granflow.bench.framework import Knob, Measurement
from granflow.bench.knobs_timing import relative_rms
from granflow.run import DEFAULT_CONTACT_STRESS_INTERVAL
from granflow_dem.config import SceneConfig
from granflow_dem.scene import Particles

# ---------------------------------------------------------------------- n_c: restitution
PHASES = (np.arange(8) + 0.5) / 8


def head_on_restitution(n_c: float, phase: float) -> float:
    """Two MN01 disks meeting head on at relative speed 2 (far above the base; gravity acts on
    both alike, so it leaves the relative motion alone); the contact starts at ``phase`` of a
    step after two full steps. Returns the measured normal restitution."""
    from granflow_dem.simulation import Simulation

    cfg = scene_config(100, n_c=n_c)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # coarse n_c on purpose
        probe = Simulation(cfg, particles=_disks([[10, 30], [12, 30]], [[0, 0], [0, 0]], [0, 0]))
        gap = 2 * probe.dt * (2 + phase)
        x, v = [[10, 30], [11 + gap, 30]], [[1, 0], [-1, 0]]
        sim = Simulation(cfg, particles=_disks(x, v, [0, 0]))
    sim.advance(int(4 * n_c) + 10)
    v = sim.velocities()
    return float((v[1, 0] - v[0, 0]) / 2.0)


#: oblique MN01 collisions with spins, each as the state at the instant of touching: the
#: partner, the direction of the contact normal (towards disk 0, degrees), v0, w0, v1, w1.
#: Sticking, then sliding as the normal force fades (flow-flow), and a slide on a base disk.
OBLIQUE = (
    ("flow-flow", 200.0, (0.6, 0.3), 2.0, (-0.4, -0.1), -1.0),
    ("flow-base", 80.0, (0.8, -1.0), 3.0, (0.0, 0.0), 0.0),
)
#: the oblique collisions' reference: the engine at 64 times the default n_c, whose own error
#: is 64^2 times smaller (second order: tests/dem/test_oblique.py holds the engine to an
#: independent integration of the contact law)
REFERENCE_OBLIQUE_N_C = 3200.0


def oblique_rebound(n_c: float, phase: float, collision: tuple) -> np.ndarray:
    """One oblique MN01 collision (k_n = 2e5, k_t = 2 k_n / 7, mu = 0.5, e_n = 0.7, no gravity)
    started so that the contact begins at ``phase`` of a step after two full steps. Returns the
    rebound: the relative velocity of the flowing disks (the velocity on a base disk) and the
    spins times the radius, all in units of the relative speed at touching."""
    from granflow_dem.simulation import Simulation

    partner, angle, v0, w0, v1, w1 = collision
    base = scene_config(100, n_c=n_c).model_dump()
    cfg = SceneConfig.model_validate(
        {**base, "effects": [e for e in base["effects"] if e != "gravity"]}
    )
    n = np.array([np.cos(np.radians(angle)), np.sin(np.radians(angle))])
    v = np.array([v0, v1], float)
    speed = float(np.hypot(*(v[0] - v[1])))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # coarse n_c on purpose
        dt = Simulation(cfg, particles=_disks([[10, 30]], [[0, 0]], [0.0])).dt
        t0 = (2.0 + phase) * dt
        if partner == "flow-flow":
            x1 = np.array([50.0, 30.0])
            x = [x1 + n - v[0] * t0, x1 - v[1] * t0]
            sim = Simulation(cfg, particles=_disks(x, v, [w0, w1]))
        else:  # base disk 50 of the regular MN01 base (touching disks of diameter 1 at y = 0)
            x = [np.array([50.5, 0.0]) + n - v[0] * t0]
            sim = Simulation(cfg, particles=_disks(x, v[:1], [w0]))
    sim.advance(int(4 * n_c) + 10)
    vel, spin = sim.velocities(), sim.spins()
    if partner == "flow-flow":
        return np.concatenate([vel[0] - vel[1], 0.5 * spin]) / speed
    return np.concatenate([vel[0], 0.5 * spin]) / speed


def _disks(x, v, w) -> Particles:
    """Unit disks at ``x`` with velocities ``v`` and spins ``w``, all flowing."""
    k = len(x)
    return Particles(np.array(x, float), np.array(v, float), np.array(w, float), np.ones(k), k,
                     np.arange(k))  # fmt: skip


def tangential_errors(n_c: float) -> np.ndarray:
    """The largest rebound error of each oblique collision over the 8 phases, against the
    collision at REFERENCE_OBLIQUE_N_C."""
    out = []
    for collision in OBLIQUE:
        ref = _oblique_reference(collision)
        out.append(max(np.max(np.abs(oblique_rebound(n_c, p, collision) - ref)) for p in PHASES))
    return np.array(out)


@functools.cache
def _oblique_reference(collision: tuple) -> np.ndarray:
    return oblique_rebound(REFERENCE_OBLIQUE_N_C, 0.5, collision)


def measure_nc_restitution(settings: Sequence[float], quick: bool) -> list[Measurement]:
    e_n = MN01_ENGINE["contact"]["e_n"]
    rows = []
    for n_c in settings:
        measured = np.array([head_on_restitution(n_c, p) for p in PHASES])
        errors = np.abs(measured / e_n - 1.0)
        tangential = tangential_errors(n_c)
        rows.append(
            Measurement(
                setting=float(n_c),
                error=float(max(errors.max(), tangential.max())),
                seconds=seconds_per_tau(quick, n_c=n_c),
                extra={
                    "restitution_error": float(errors.max()),
                    "mean_relative_error": float(errors.mean()),
                    "restitution_min": float(measured.min()),
                    "restitution_max": float(measured.max()),
                    **{
                        f"tangential_error_{c[0].replace('-', '_')}": float(t)
                        for c, t in zip(OBLIQUE, tangential, strict=True)
                    },
                    "tangential_reference_n_c": REFERENCE_OBLIQUE_N_C,
                    "phases": len(PHASES),
                },
            )
        )
    return rows


# ---------------------------------------------------------------------- n_c: profiles
#: top of the fixed layer grid of the short runs, sigma (the flow is ~2-3 h = 5-7 sigma deep)
PROFILE_TOP = 20.0


def short_run_profiles(quick: bool, n_c: float, duration: float):
    """u, omega, T profiles of ``duration`` tau from the steady state, sampled every 0.5 tau."""
    from granflow.profiling import LayerAccumulator, ProfileSettings

    with flow_stepper(quick, n_c=n_c) as sim:
        # a fixed grid, so profiles of different runs line up layer by layer
        acc = LayerAccumulator(ProfileSettings(y_max=PROFILE_TOP), sim.scene_meta())
        every = max(1, int(round(0.5 / sim.dt)))
        n_samples = int(round(duration / 0.5))
        for _ in range(n_samples):
            sim.advance(every)
            acc.add(sim.frame())
    with warnings.catch_warnings():
        # a short run warns about drift and few blocks; the noise floor it reports says so
        warnings.simplefilter("ignore")
        return acc.result()


def dense_layers(profiles, fraction: float = 0.05) -> np.ndarray:
    """Layers at or above the origin whose density is at least ``fraction`` of the densest."""
    n = profiles.fields["n"].mean
    ok = profiles.valid("u") & profiles.valid("T") & (profiles.y >= 0)
    return ok & (np.nan_to_num(n) >= fraction * np.nanmax(n[ok]))


def profile_change(test, ref) -> dict[str, float]:
    """Relative RMS difference of u, omega and T over the dense layers, each scaled by the
    reference field's largest magnitude there; and the same for the statistical error."""
    mask = dense_layers(ref) & test.valid("u") & test.valid("T")
    out = {}
    for name in ("u", "omega", "T"):
        r = ref.fields[name].mean[mask]
        t = test.fields[name].mean[mask]
        scale = float(np.max(np.abs(r)))
        out[name] = relative_rms(t, r, scale)
        err = np.hypot(test.fields[name].stderr[mask], ref.fields[name].stderr[mask])
        out[f"{name}_noise"] = float(np.sqrt(np.nanmean(err**2)) / scale)
    return out


REFERENCE_N_C = 200.0


def measure_nc_profiles(settings: Sequence[float], quick: bool) -> list[Measurement]:
    duration = 20.0 if quick else 100.0
    ref = short_run_profiles(quick, REFERENCE_N_C, duration)
    rows = []
    for n_c in settings:
        t0 = time.perf_counter()
        prof = short_run_profiles(quick, n_c, duration)
        seconds = (time.perf_counter() - t0) / duration
        change = profile_change(prof, ref)
        rows.append(
            Measurement(
                setting=float(n_c),
                error=max(change["u"], change["omega"], change["T"]),
                seconds=seconds,
                extra={**change, "reference_n_c": REFERENCE_N_C, "duration": duration},
            )
        )
    return rows


# ---------------------------------------------------------------------- skin
REFERENCE_SKIN = 0.25


def final_positions(quick: bool, skin: float, steps: int) -> np.ndarray:
    """The flowing disks' positions after ``steps`` steps (a frame's order: the input's,
    whatever the memory order)."""
    with flow_stepper(quick, skin=skin) as sim:
        sim.advance(steps)
        frame = sim.frame()
    return frame.position[~np.asarray(frame.fixed, bool)]


def measure_skin(settings: Sequence[float], quick: bool) -> list[Measurement]:
    length = bench_scene(quick).count  # the slope length, sigma
    # a short piece (0.2 tau, ~2000 steps, a few collisions per disk) keeps chaos from
    # amplifying the round-off differences of a different summation order into O(1)
    steps = 2000
    ref = final_positions(quick, REFERENCE_SKIN, steps)
    rows = []
    for skin in settings:
        x = final_positions(quick, skin, steps)
        dx = x - ref
        dx[:, 0] -= length * np.round(dx[:, 0] / length)  # periodic images
        rows.append(
            Measurement(
                setting=float(skin),
                error=float(np.max(np.abs(dx))),
                seconds=seconds_per_tau(quick, skin=skin),
                extra={"reference_skin": REFERENCE_SKIN, "steps": steps},
            )
        )
    return rows


# ---------------------------------------------------------------------- contact stress interval
#: the time between the profiled states of the interval knob's runs, tau (MN01's); an interval
#: this long integrates over the sampled states alone, as ``contact_stress_interval`` unset does
STRESS_SAMPLE = 0.5


def near_base_stress(quick: bool, interval: float) -> tuple[np.ndarray, float]:
    """The contact sums' antisymmetric stress S_xy - S_yx and S_yx of the lowest layer above
    the base, one row per state profiled every STRESS_SAMPLE over the bench duration, from the
    steady bench flow measuring them every ``interval`` (integrated); and the wall seconds
    per tau of the fastest of those pieces of flow, measuring included (the machine is shared:
    other load only ever adds time)."""
    from granflow.stress import C_XY, C_YX, LayerGrid

    duration = 20.0 if quick else 100.0
    with flow_stepper(quick) as sim:
        base_top = float(sim.describe()["base_top"])
        sim.measure_contacts(LayerGrid(base_top, 1.0, 8), max(1, round(interval / sim.dt)))
        sample = max(1, round(STRESS_SAMPLE / sim.dt))
        sim.advance(sample)
        sim.contact_sums()  # (the integration starts at a profiled state)
        rows, seconds = [], []
        for _ in range(int(round(duration / STRESS_SAMPLE))):
            t0 = time.perf_counter()
            sim.advance(sample)
            sums = sim.contact_sums()
            seconds.append((time.perf_counter() - t0) / (sample * sim.dt))
            layer = sums.mean()[0]
            rows.append((layer[C_XY] - layer[C_YX], layer[C_YX]))
    return np.array(rows), float(np.min(seconds))


def measure_stress_interval(settings: Sequence[float], quick: bool) -> list[Measurement]:
    from granflow.blocking import ratio_estimate
    from granflow.profiling import ProfileSettings

    block_factor = ProfileSettings().block_factor
    rows = []
    for interval in settings:
        series, seconds = near_base_stress(quick, interval)
        stats = ratio_estimate(series, np.ones((series.shape[0], 1)), block_factor)
        antisym, shear = stats.mean
        rows.append(
            Measurement(
                setting=float(interval),
                error=float(stats.stderr[0] / abs(shear)),
                seconds=seconds,
                extra={
                    "antisymmetric": float(antisym),
                    "antisymmetric_stderr": float(stats.stderr[0]),
                    "shear_stress": float(shear),
                    "shear_stress_stderr": float(stats.stderr[1]),
                    "samples": int(series.shape[0]),
                    "sample_interval": STRESS_SAMPLE,
                },
            )
        )
    return rows


NC_RESTITUTION = Knob(
    name="nc_restitution",
    description="DEM steps per collision: collision error (head-on e_n, oblique rebound "
    "with friction and spin)",
    setting_label="n_c (steps per contact)",
    error_label="worst of |e/e_n - 1| and the oblique rebound error, 8 phases",
    time_label="wall s per tau (steady MN01 box)",
    default=DEFAULT_N_C,
    quick_settings=(10.0, 25.0, 50.0, 100.0),
    full_settings=(5.0, 10.0, 20.0, 35.0, 50.0, 75.0, 100.0, 200.0),
    measure=measure_nc_restitution,
    monotone="error",
    slack=1.05,
    notes=(
        "flow-flow head-on collisions of MN01 disks (k_n = 2e5, e_n = 0.7), contact "
        "starting at 8 phases of a step; and oblique ones with spins (k_t = 2k_n/7, "
        "mu = 0.5), flow-flow and on a base disk: the largest rebound velocity or spin x "
        "radius error over the phases, in units of the collision speed, against n_c = 3200 "
        "(extra: restitution_error, tangential_error_*); time: the same n_c on the steady "
        "MN01 box",
    ),
)

NC_PROFILES = Knob(
    name="nc_profiles",
    description="DEM steps per collision: change of the u, omega, T profiles vs n_c = 200",
    setting_label="n_c (steps per contact)",
    error_label="max over u, omega, T of relative RMS change",
    time_label="wall s per tau (steady MN01 box)",
    default=DEFAULT_N_C,
    quick_settings=(10.0, 50.0),
    full_settings=(5.0, 10.0, 20.0, 50.0, 100.0),
    measure=measure_nc_profiles,
    monotone=None,
    notes=(
        "chaotic dynamics: past the noise floor (extra: *_noise, the combined standard "
        "error) the change is statistical, so this curve is not required to be monotone",
    ),
)

SKIN = Knob(
    name="skin",
    description="DEM Verlet-list skin: time only (trajectories agree to round-off)",
    setting_label="skin (sigma)",
    error_label="max |x - x(skin = 0.25)| after 2000 steps",
    time_label="wall s per tau (steady MN01 box)",
    default=DEFAULT_SKIN,
    quick_settings=(0.1, 0.3, 0.6),
    full_settings=(0.05, 0.1, 0.2, 0.3, 0.5, 0.8, 1.2),
    measure=measure_skin,
    monotone=None,
    notes=("no thread knob: threads never change a number (tests/dem/test_threads.py)",),
)


STRESS_INTERVAL = Knob(
    name="contact_stress_interval",
    description="DEM contact stress integrated every so much time: the near-base "
    "antisymmetric stress's standard error",
    setting_label="contact_stress_interval (tau)",
    error_label="block stderr of S_xy - S_yx (contact) over |S_yx|, lowest layer, 100 tau",
    time_label="wall s per tau (steady MN01 box, measuring)",
    default=DEFAULT_CONTACT_STRESS_INTERVAL,
    quick_settings=(0.5, 0.05, 0.005),
    full_settings=(0.5, 0.2, 0.05, 0.02, 0.01, 0.005, 0.002, 0.0005),
    measure=measure_stress_interval,
    monotone=None,
    notes=(
        "0.5 tau = the profiled states alone (as contact_stress_interval = "
        "sample_interval); shorter intervals add more states to each sample at one measured "
        "force pass each (a fifth of a step: benchmarks/dem_ab.py --stress-every). The "
        "error is statistical (a 20 tau run for --quick), so the curve is not required to be "
        "monotone",
    ),
)
