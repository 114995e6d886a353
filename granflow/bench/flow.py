"""The bench's flow: MN01's physics in a narrow box, run once and cached, and steppers started
from its steady state. The averaging knobs profile its long run; the DEM engine's knobs
(granflow_dem.bench_knobs) time and compare pieces of steady flow.

Everything goes through the registry and the core's contracts: the scene is a section of the
engine ``dem`` (validated by that engine's ``Config``), the long run is the core's run driver
(:func:`granflow.driver.simulate`), and a stepper of the steady flow is ``Engine.start`` of the
scene with the steady state's particles as a particle file (``particles.source = "file"``).

The box: N flowing disks on a slope of length L = N sigma, so the number of disks per unit
slope length, and with it the depth of the flow, is MN01's (examples/mn01.toml: e_n = 0.7,
k_n = 2e5, k_t = 2k_n/7, mu = 0.5, bumpy base, periodic x). Statistical errors of such a box are
sqrt(1002/L) times MN01's.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import sys
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from granflow.bench.knobs_timing import best_time, cache_dir

if TYPE_CHECKING:
    from granflow.config import StrictModel
    from granflow.data import Frame
    from granflow.plugin import Engine, Stepper

#: the engine the bench's flow runs on (found through the registry)
ENGINE = "dem"
#: MN01's engine section (examples/mn01.toml), minus the box size, the particle count and the
#: numerics, which scene_config sets (the knobs' settings, by default DEFAULT_N_C / DEFAULT_SKIN)
MN01_ENGINE = {
    "effects": [
        "gravity", "normal_contact", "tangential_friction", "rotation", "bumpy_base", "periodic_x",
    ],
    "domain": {"length": 1002.0, "height": 50.0},
    "gravity": {"sin_theta": 0.45},
    "particles": {"count": 1000, "diameter": 1.0, "packing": 0.3, "velocity_std": 0.5},
    "contact": {
        "e_n": 0.7, "k_n": 2e5, "k_t": 2e5 * 2 / 7, "mu": 0.5, "gamma_t_ratio": 0.0,
        "clip_normal_force": False, "damping_convention": "per_pair",
    },
    "base": {"layout": "regular", "diameter": 1.0, "spacing": 1.0, "y": 0.0},
}  # fmt: skip
#: the defaults of granflow.scene.NumericsConfig (tests/bench/test_bench_quick.py checks it),
#: written out here: listing the knobs imports no pydantic
DEFAULT_N_C = 50.0
DEFAULT_SKIN = 0.1
#: the seed of every bench run
SEED = 1


@dataclass(frozen=True)
class BenchScene:
    """The narrow MN01 box of one bench mode, and its long run."""

    count: int  # flowing disks, = slope length in sigma
    t_settle: float  # the flow is taken as steady from here
    t_end: float  # end of the long run
    frame_interval: float = 0.5


#: quick: a 100-disk box run 250 tau (a smoke test, not yet steady); full: 200 disks, 1500 tau
QUICK_SCENE = BenchScene(count=100, t_settle=100.0, t_end=250.0)
FULL_SCENE = BenchScene(count=200, t_settle=500.0, t_end=1500.0)


def bench_scene(quick: bool) -> BenchScene:
    return QUICK_SCENE if quick else FULL_SCENE


def timing_tau(quick: bool) -> float:
    """Simulated time of each timed piece of flow."""
    return 0.5 if quick else 2.0


def bench_engine() -> Engine:
    from granflow.plugin import get

    return get("engine", ENGINE)()


def scene_config(count: int, *, n_c: float = DEFAULT_N_C, skin: float = DEFAULT_SKIN, **extra):
    """The MN01 scene with ``count`` disks on a slope ``count`` sigma long, validated by the
    bench engine's ``Config``; ``extra`` updates whole sections (``particles={...}``)."""
    from granflow.plugin import resolve_plugin_section

    data = json.loads(json.dumps(MN01_ENGINE))
    data["domain"]["length"] = float(count)
    data["particles"]["count"] = int(count)
    data["numerics"] = {"steps_per_contact": float(n_c), "skin": float(skin)}
    for section, values in extra.items():
        data[section] = {**data.get(section, {}), **values}
    _, config = resolve_plugin_section(
        "engine", {"kind": ENGINE, **data}, source="granflow bench", prefix="engine"
    )
    return config


# ---------------------------------------------------------------------- the long run
def engine_sources_hash(engine: Engine) -> str:
    """SHA-256 of the Python sources of the package the engine comes from, its bench knobs
    aside (they measure the engine and do not change what it computes): a changed engine never
    reuses an old run."""
    package = type(engine).__module__.partition(".")[0]
    root = Path(sys.modules[package].__file__).parent
    files = [p for p in sorted(root.rglob("*.py")) if not p.name.startswith("bench_knobs")]
    return hashlib.sha256("".join(p.read_text() for p in files).encode()).hexdigest()


def long_run(quick: bool, progress=None) -> Path:
    """Simulate the bench scene once (cached by its config, granflow's version and the
    engine's sources) and return the trajectory file."""
    from granflow import __version__
    from granflow.driver import simulate
    from granflow.run import RunSettings

    bs = bench_scene(quick)
    engine = bench_engine()
    config = scene_config(bs.count)
    run = RunSettings(t_end=bs.t_end, frame_interval=bs.frame_interval, seed=SEED)
    key = json.dumps(
        {
            "granflow": __version__,
            "engine": config.model_dump(mode="json"),
            "run": run.model_dump(mode="json"),
            "step_loop": engine_sources_hash(engine),
        },
        sort_keys=True,
    )
    digest = hashlib.sha256(key.encode()).hexdigest()[:16]
    path = cache_dir() / f"mn01-N{bs.count}-t{bs.t_end:g}-{digest}.h5"
    if not path.exists():
        simulate(engine, config, path, run=run, progress=progress)  # atomic: no half a cache
    return path


def steady_frame(quick: bool) -> Frame:
    """The long run's frame at t_settle (flowing and base disks)."""
    from granflow.trajectory import iter_frames

    bs = bench_scene(quick)
    index = int(round(bs.t_settle / bs.frame_interval))
    return next(iter_frames(long_run(quick), start=index, stop=index + 1))


def steady_file(quick: bool) -> Path:
    """The flowing disks of :func:`steady_frame` as a particle file (HDF5, columns x, y, vx,
    vy, omega, diameter: exact), cached beside the long run; the base is rebuilt from the
    config."""
    import h5py

    from granflow.atomic import atomic_output

    run = long_run(quick)
    path = run.with_name(f"{run.stem}-steady.h5")
    if path.exists():
        return path
    frame = steady_frame(quick)
    flow = ~np.asarray(frame.fixed, bool)
    omega = np.zeros(int(flow.sum())) if frame.omega is None else frame.omega[flow]
    columns = {
        "x": frame.position[flow, 0],
        "y": frame.position[flow, 1],
        "vx": frame.velocity[flow, 0],
        "vy": frame.velocity[flow, 1],
        "omega": omega,
        "diameter": frame.diameter[flow],
    }
    with atomic_output(path) as tmp, h5py.File(tmp, "w") as f:
        group = f.create_group("particles")
        for name, values in columns.items():
            group[name] = np.ascontiguousarray(values, float)
    return path


def steady_config(quick: bool, *, n_c: float = DEFAULT_N_C, skin: float = DEFAULT_SKIN):
    """The bench scene starting from the steady state; the overlaps of its disks are
    contacts, so they are allowed."""
    particles = {"source": "file", "file": str(steady_file(quick)), "initial_overlap": "allow"}
    return scene_config(bench_scene(quick).count, n_c=n_c, skin=skin, particles=particles)


@contextlib.contextmanager
def flow_stepper(
    quick: bool, *, n_c: float = DEFAULT_N_C, skin: float = DEFAULT_SKIN
) -> Iterator[Stepper]:
    """A stepper of the steady bench flow at ``n_c`` and ``skin`` (``Engine.start``)."""
    config: StrictModel = steady_config(quick, n_c=n_c, skin=skin)
    with warnings.catch_warnings():
        # coarse n_c is measured on purpose; the engine's warning about it is the bench's row
        warnings.simplefilter("ignore")
        stepper = bench_engine().start(config, SEED)
    try:
        yield stepper
    finally:
        stepper.close()


def seconds_per_tau(quick: bool, *, n_c: float = DEFAULT_N_C, skin: float = DEFAULT_SKIN):
    """Wall seconds per simulated tau of the steady bench flow: the best of five pieces of
    :func:`timing_tau` each (the machine is shared; other load only ever adds time)."""
    with flow_stepper(quick, n_c=n_c, skin=skin) as stepper:
        steps = max(1, int(round(timing_tau(quick) / stepper.dt)))
        seconds = best_time(lambda: stepper.advance(steps), min_seconds=0.0, repeats=5)
        return seconds / (steps * stepper.dt)
