"""`granflow reproduce`: the paper end to end.

Stages, each cached by a hash of its inputs (:mod:`granflow.reproduce.cache`):

1. ``simulate``: the embedded MN01 preset to its t_end with the built-in DEM, profiles
   accumulated on the fly over the paper's window (resuming an unfinished run file);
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
from typing import Any

from granflow.paper import PAPER  # noqa: F401  (the paper's numbers, re-exported)
from granflow.progress import ProgressCallback, report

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


def resolve_preset(preset: str, overrides: tuple[str, ...] = ()):
    """Both validation stages for the preset's scene (same path as ``granflow simulate``)."""
    from granflow.run import resolve_scene as resolve

    return resolve(preset_path(preset), overrides)


def run_pipeline(
    out_dir: str | Path,
    *,
    preset: str = "paper",
    overrides: tuple[str, ...] = (),
    force: bool = False,
    progress: ProgressCallback | None = None,
) -> Outcome:
    from granflow import __version__
    from granflow.config import to_toml
    from granflow.provenance import collect
    from granflow.reproduce.cache import StageCache

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cache = StageCache(out)
    outcome = Outcome(out, preset)
    engine_cls, engine_cfg, run, profile, resolved = resolve_preset(preset, overrides)
    scene_toml = to_toml(resolved)
    run_file = out / "run.h5"
    profiles_h5, profiles_csv = out / "profiles.h5", out / "profiles.csv"
    fitted_h5 = out / "fitted.h5"  # the profiles with every fit in /fits
    figures = out / "figures"

    def stage(name: str, inputs: dict, outputs: list[Path], work) -> dict:
        report(progress, "reproduce", len(outcome.stages), 4, unit="stages", info={"stage": name})
        t0 = time.perf_counter()
        reused, summary = cache.run(name, inputs, outputs, work, force=force)
        outcome.stages[name] = {
            "reused": reused,
            "seconds": time.perf_counter() - t0,
            **summary,
        }
        return summary

    # 1. simulate ------------------------------------------------------------------------
    def simulate() -> dict:
        resume = False if force else _resumable(run_file, engine_cfg, run.t_end)
        provenance = collect(config_toml=scene_toml, seed=run.seed, plugins=[engine_cls])
        summary = engine_cls().run(
            engine_cfg,
            run_file,
            resume=resume,
            progress=progress,
            provenance=provenance,
            run=run,
            profile=profile,
        )
        summary["resumed"] = bool(resume)
        summary["particles"] = engine_cfg.particles.count
        return summary

    sim_key = {"scene": scene_toml, "granflow": __version__}
    sim_summary = stage("simulate", sim_key, [run_file], simulate)

    # 2. profiles ------------------------------------------------------------------------
    def profiles_stage() -> dict:
        from granflow.schema import read_profiles, write_profiles, write_profiles_csv

        ps = read_profiles(run_file)
        ps.provenance = collect(config_toml=scene_toml, seed=run.seed, plugins=[engine_cls])
        ps.fits = {}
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
        result = analyse(fitted_h5, figures)
        comparison.update(result)
        with atomic_output(out / "comparison.json") as tmp:
            tmp.write_text(json.dumps(result, indent=1) + "\n")
        return {"figures": sorted(str(p) for p in figures.glob("*.png"))}

    stage(
        "compare",
        {"profiles": profiles_h5, "granflow": __version__, "models": MODEL_SETTINGS},
        [out / "comparison.json", fitted_h5],
        compare_stage,
    )
    if not comparison:
        comparison.update(json.loads((out / "comparison.json").read_text()))

    # 4. report --------------------------------------------------------------------------
    from granflow.reproduce.report import write_report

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


def _resumable(run_file: Path, engine_cfg, t_end: float) -> bool | Path:
    """Resume an earlier run of the same scene that stopped before ``t_end``."""
    if not run_file.exists():
        return False
    import h5py

    try:
        with h5py.File(run_file, "r") as f:
            g = f.get("checkpoint")
            if g is None:
                return False
            same = json.loads(g.attrs["engine_config"]) == engine_cfg.model_dump(mode="json")
            earlier = float(g.attrs["time"]) < t_end
    except (OSError, KeyError, json.JSONDecodeError):
        return False
    return run_file if same and earlier else False
