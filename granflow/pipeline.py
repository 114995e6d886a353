"""simulate -> profile -> fit, written once: what ``granflow simulate``, ``granflow reproduce``
and a sweep's runs share.

- :func:`simulate`: a resolved scene run through the run driver, with its provenance record;
- :func:`simulate_stage`: the same as a cached stage (:mod:`granflow.cache`), keyed by the
  scene's content (:func:`scene_key`), continuing an earlier unfinished run of the same scene;
- :func:`run_profiles`: the on-the-fly profiles of a run file, with the provenance of the run;
- :func:`fit_models`: fit each model to the profiles, one failure never losing the others.
"""

from __future__ import annotations

import traceback
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from granflow.cache import StageCache
from granflow.data import FitResult, ProfileSet
from granflow.errors import GranflowError
from granflow.progress import ProgressCallback
from granflow.scene import ResolvedScene


def scene_key(scene: ResolvedScene) -> dict[str, Any]:
    """What a simulation's result depends on: the fully resolved scene (seed included), the
    granflow version and the engine plugin's version."""
    from granflow import __version__
    from granflow.provenance import plugin_versions

    return {
        "granflow": __version__,
        "plugins": plugin_versions([scene.engine_cls]),
        "scene": scene.resolved,
    }


def provenance(
    scene: ResolvedScene,
    *,
    command_line: str | None = None,
    extra_toml: str = "",
    models: Sequence[type] = (),
) -> dict[str, Any]:
    """The provenance record of a run of ``scene`` (and of what is made from it: the settings
    in ``extra_toml``, the ``models`` fitted)."""
    from granflow.provenance import collect

    record = collect(
        config_toml=scene.toml + (f"\n{extra_toml}" if extra_toml else ""),
        seed=scene.run.seed,
        plugins=[scene.engine_cls, *models],
    )
    if command_line is not None:  # a sweep's worker: its own argv says nothing about the run
        record["command_line"] = command_line
    return record


def simulate(
    scene: ResolvedScene,
    output: str | Path,
    *,
    resume: str | Path | None = None,
    progress: ProgressCallback | None = None,
    command_line: str | None = None,
) -> dict[str, Any]:
    """Run ``scene`` with its engine and write ``output`` (granflow.driver)."""
    from granflow.driver import simulate as drive

    return drive(
        scene.engine_cls(),
        scene.engine_cfg,
        output,
        run=scene.run,
        profile=scene.profile,
        resume=resume,
        progress=progress,
        provenance=provenance(scene, command_line=command_line),
        source=scene.source,
    )


def simulate_stage(
    cache: StageCache,
    name: str,
    scene: ResolvedScene,
    output: Path,
    *,
    force: bool = False,
    progress: ProgressCallback | None = None,
    command_line: str | None = None,
) -> tuple[bool, dict[str, Any]]:
    """The simulation of ``scene`` to ``output`` as a cached stage: reused while the scene and
    the versions are unchanged; otherwise run, continuing ``output`` when it is an unfinished
    earlier run of the same scene (a larger ``run.t_end``, or a run that was interrupted).
    Returns (reused, summary)."""
    from granflow.driver import RunInterrupted, resumable

    finished_interrupted: list[RunInterrupted] = []

    def work() -> dict[str, Any]:
        engine = scene.engine_cls()
        resume = not force and resumable(output, engine, scene.engine_cfg, scene.run.t_end)
        try:
            summary = simulate(
                scene,
                output,
                resume=output if resume else None,
                progress=progress,
                command_line=command_line,
            )
        except RunInterrupted as exc:
            if not exc.complete:
                raise
            # the signal came as the run ended: its output is complete, so the stage is done
            finished_interrupted.append(exc)
            summary = exc.summary
        summary["resumed"] = bool(resume)
        return summary

    result = cache.run(name, scene_key(scene), [output], work, force=force)
    if finished_interrupted:
        raise finished_interrupted[0]
    return result


def run_profiles(run_file: Path, scene: ResolvedScene, **provenance_args) -> ProfileSet:
    """The profiles a run accumulated on the fly, carrying the run's provenance record."""
    from granflow.schema import read_profiles

    profiles = read_profiles(run_file)
    profiles.provenance = provenance(scene, **provenance_args)
    profiles.fits = {}
    return profiles


def fit_models(
    profiles: ProfileSet, models: Sequence[tuple[str, type, Any]]
) -> tuple[dict[str, FitResult], dict[str, str], str]:
    """Fit each (name, model class, validated config) to ``profiles``, the density (a
    precondition of the flow models) once for all of them. Returns the fits, the
    error of each model that failed (a GranflowError's message, or the type and message of
    anything else) and the tracebacks of the failures that are bugs."""
    from granflow.comparison import density_for, fit_with_density, takes_density

    fits: dict[str, FitResult] = {}
    errors: dict[str, str] = {}
    tracebacks = ""
    density = None  # fitted once, with the first flow model's density settings
    for name, cls, config in models:
        try:
            model = cls()
            if density is None and takes_density(model) and "n" in profiles.fields:
                density = density_for(profiles, config)
            fits[name] = fit_with_density(model, profiles, config, density)
        except Exception as exc:  # one model failing must not lose the others
            errors[name] = error_text(exc)
            if not isinstance(exc, GranflowError):
                tracebacks += traceback.format_exc()
    return fits, errors, tracebacks


def error_text(exc: BaseException) -> str:
    """A GranflowError's message is meant for the user; anything else is a bug: name its type."""
    return str(exc) if isinstance(exc, GranflowError) else f"{type(exc).__name__}: {exc}"
