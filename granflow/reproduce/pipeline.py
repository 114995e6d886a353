"""`granflow reproduce`: the paper end to end.

Stages, each cached by a hash of its inputs (:mod:`granflow.cache`; the simulation stage is
the core's :func:`granflow.pipeline.simulate_stage`, which a sweep's runs use too):

1. ``simulate``: the embedded MN01 preset to its t_end with the built-in DEM, profiles
   accumulated on the fly over the paper's window (resuming an unfinished run file), with the
   contact parts of the stress wherever the engine can measure them (:func:`with_stress`);
2. ``profiles``: the run's profiles as a profile file (``profiles.h5`` and ``.csv``);
3. ``compare``: density, Navier–Stokes and micropolar fits (and the paper's kinetic estimates),
   written with the profiles to ``fitted.h5``, and the figures;
4. ``report``: ``report.md``, ``report.html`` (figures inline) and ``summary.json``.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

from granflow.paper import PAPER
from granflow.progress import ProgressCallback, report

if TYPE_CHECKING:
    from granflow.signals import StopFlag

__all__ = ["PAPER", "Outcome", "preset_path", "resolve_preset", "run_pipeline"]

PRESETS = {"paper": "mn01_paper.toml", "quick": "mn01_quick.toml"}


def preset_path(name: str) -> Path:
    """The embedded scene file of a preset (package data)."""
    return Path(str(resources.files("granflow.presets").joinpath(PRESETS[name])))


@dataclass
class Outcome:
    out_dir: Path
    preset: str
    stages: dict[str, dict[str, Any]] = field(default_factory=dict)  # name -> {reused, seconds}
    summary: dict[str, Any] = field(default_factory=dict)
    files: list[Path] = field(default_factory=list)


def stop_before(stage: str, stop: StopFlag | None, outcome: Outcome) -> None:
    """Raise RunInterrupted before ``stage`` if a signal came (the stages before are done)."""
    if not stop:
        return
    from granflow.driver import RunInterrupted

    done = ", ".join(outcome.stages) or "none"
    message = (
        f"interrupted by {stop.name} before the {stage} stage (stages done: {done}); run "
        "the same command again to continue"
    )
    raise RunInterrupted({"stage": stage}, stop.signum, message)


def last_frame(run_file: Path):
    """The run's last stored frame (the picture of the flow), None when it stores none."""
    from granflow.trajectory import frame_count, iter_frames

    n = frame_count(run_file)
    return next(iter_frames(run_file, start=n - 1), None) if n else None


def resolve_preset(preset: str, overrides: tuple[str, ...] = ()):
    """Both validation stages for the preset's scene (same path as ``granflow simulate``),
    with the contact stress measured where the engine can (:func:`with_stress`)."""
    from granflow.scene import resolve_scene

    path = preset_path(preset)
    scene = resolve_scene(path, overrides)
    measured = with_stress(overrides, scene)
    return scene if measured == overrides else resolve_scene(path, measured)


def preset_plan(preset: str, scene) -> list[str]:
    """What the preset's simulation would do (granflow.driver.plan), for ``--dry-run`` and
    before a run starts: a scene that cannot be run (a run too long to end, a profile window
    outside it) is refused here, naming the preset's file as the run would, before any output
    folder is made or kernel compiled."""
    from granflow.driver import plan

    source = str(preset_path(preset))
    return plan(scene.engine_cls(), scene.engine_cfg, scene.run, scene.profile, source=source)


#: the override that asks the engine for the contact parts of the stress
CONTACT_STRESS = "profile.contact_stress"


def with_stress(overrides: tuple[str, ...], scene) -> tuple[str, ...]:
    """``overrides`` with ``profile.contact_stress=true`` added where the scene's engine can
    measure contact stresses in this process (capability ``contact_stress``, not run in one
    piece): the report's "constitutive law, measured" needs them. An explicit setting of the
    key on the command line is kept as it is."""
    if scene.profile is None or scene.profile.contact_stress:
        return overrides
    if any(o.partition("=")[0].strip() == CONTACT_STRESS for o in overrides):
        return overrides
    engine = scene.engine_cls()
    if "contact_stress" not in engine.capabilities or engine.whole_run(scene.engine_cfg):
        return overrides
    return (*overrides, f"{CONTACT_STRESS}=true")


def run_pipeline(
    out_dir: str | Path,
    *,
    preset: str = "paper",
    overrides: tuple[str, ...] = (),
    force: bool = False,
    progress: ProgressCallback | None = None,
    stop: StopFlag | None = None,
) -> Outcome:
    """Run the stages (module docstring) into ``out_dir``. ``stop``: a flag set by SIGINT /
    SIGTERM (granflow.signals); the simulation stops at the end of its chunk with a
    checkpoint, the other stages are never cut: the pipeline stops before the next one,
    raising :class:`granflow.driver.RunInterrupted`. Run again, it continues."""
    from granflow import __version__
    from granflow.cache import StageCache
    from granflow.pipeline import run_profiles, simulate_stage

    scene = resolve_preset(preset, overrides)
    preset_plan(preset, scene)  # refused before any output exists
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cache = StageCache(out)
    outcome = Outcome(out, preset)
    scene_toml = scene.toml
    run_file = out / "run.h5"
    profiles_h5, profiles_csv = out / "profiles.h5", out / "profiles.csv"
    fitted_h5 = out / "fitted.h5"  # the profiles with every fit in /fits
    figures = out / "figures"

    def begin(name: str) -> float:
        stop_before(name, stop, outcome)
        report(progress, "reproduce", len(outcome.stages), 4, unit="stages", info={"stage": name})
        return time.perf_counter()

    def record(name: str, t0: float, reused: bool, summary: dict) -> dict:
        outcome.stages[name] = {"reused": reused, "seconds": time.perf_counter() - t0, **summary}
        return summary

    def stage(name: str, inputs: dict, outputs: list[Path], work) -> dict:
        t0 = begin(name)
        reused, summary = cache.run(name, inputs, outputs, work, force=force)
        return record(name, t0, reused, summary)

    # 1. simulate ------------------------------------------------------------------------
    t0 = begin("simulate")
    reused, sim_summary = simulate_stage(
        cache, "simulate", scene, run_file, force=force, progress=progress
    )
    record("simulate", t0, reused, sim_summary)

    # 2. profiles ------------------------------------------------------------------------
    def profiles_stage() -> dict:
        from granflow.schema import write_profiles, write_profiles_csv

        ps = run_profiles(run_file, scene)
        write_profiles(profiles_h5, ps)
        write_profiles_csv(profiles_csv, ps)
        return {"n_frames": ps.n_frames, "steady": bool(ps.attrs.get("steady", False))}

    stage("profiles", {"run": run_file}, [profiles_h5, profiles_csv], profiles_stage)

    # 3. compare -------------------------------------------------------------------------
    from granflow.reproduce.analysis import MODEL_SETTINGS

    comparison: dict[str, Any] = {}

    def compare_stage() -> dict:
        import shutil

        from granflow.atomic import atomic_output
        from granflow.reproduce.analysis import analyse

        with atomic_output(fitted_h5) as tmp:
            shutil.copyfile(profiles_h5, tmp)
        result = analyse(fitted_h5, figures, frame=last_frame(run_file))
        comparison.update(result)
        with atomic_output(out / "comparison.json") as tmp:
            tmp.write_text(json.dumps(result, indent=1) + "\n")
        return {"figures": sorted(str(p) for p in figures.glob("*.png"))}

    stage(
        "compare",
        {
            "profiles": profiles_h5,
            "run": run_file,
            "granflow": __version__,
            "models": MODEL_SETTINGS,
        },  # fmt: skip
        [out / "comparison.json", fitted_h5],
        compare_stage,
    )
    if not comparison:
        comparison.update(json.loads((out / "comparison.json").read_text()))

    # 4. report --------------------------------------------------------------------------
    from granflow.reproduce.report import write_report

    stop_before("report", stop, outcome)
    report(progress, "reproduce", 3, 4, unit="stages", info={"stage": "report"})
    outcome.summary = write_report(
        out,
        preset=preset,
        scene_toml=scene_toml,
        scene_path=preset_path(preset),
        sim=sim_summary,
        stages=outcome.stages,
        comparison=comparison,
    )
    report(progress, "reproduce", 4, 4, unit="stages")
    outcome.files = [out / "report.md", out / "report.html", out / "summary.json"]
    return outcome
