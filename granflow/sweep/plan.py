"""From a validated sweep file to the list of runs: each one fully resolved through the real
``granflow simulate`` path, with its cache keys.

A run whose scene is invalid (an axis value out of range, say) is kept in the plan with its
error: it is reported as failed and the other runs go ahead. Only when *every* run is invalid,
or the sweep file itself is wrong, is the whole sweep refused (ConfigError, exit 2).
"""

from __future__ import annotations

import json
import shlex
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from granflow.cache import StageCache, content_key
from granflow.errors import ConfigError, GranflowError
from granflow.scene import ResolvedScene
from granflow.sweep.axes import expand, set_path
from granflow.sweep.spec import DEFAULT_MODELS, SweepFile, load_sweep, scene_data

#: a sweep's stages live in ``<DIR>/cache`` (granflow.cache): ``sim-<key>.h5``, the engine's
#: run file (key: granflow.pipeline.scene_key), and ``result-<key>.h5``, a profile file with
#: the run's fits (key: the simulation key and the resolved fit settings), so changing only
#: the fit settings re-fits without re-simulating
CACHE_DIR = "cache"


def cache_dir(out_dir: Path) -> Path:
    return Path(out_dir) / CACHE_DIR


def sim_path(out_dir: Path, key: str) -> Path:
    return cache_dir(out_dir) / f"sim-{key}.h5"


def result_path(out_dir: Path, key: str) -> Path:
    return cache_dir(out_dir) / f"result-{key}.h5"


def result_done(path: str | Path, key: str) -> bool:
    """The result of run ``key`` is in the cache: its file, every fit of it successful (only
    then is the stage recorded), unchanged since."""
    path = Path(path)
    return StageCache(path.parent).is_fresh(f"result-{key}", key, [path])


@dataclass
class FitSpec:
    name: str
    cls: type
    config: Any  # the model's validated Config


@dataclass
class RunTask:
    """Everything a worker needs for one run (pickled to it); paths are strings."""

    index: int
    values: dict[str, Any]
    scene: ResolvedScene
    fits: list[FitSpec]
    fit_toml: str
    sim_path: str
    result_path: str
    sim_key: str
    run_key: str
    granflow_version: str
    command_line: str  # the client's: a worker's own argv says nothing about the run

    @property
    def engine_cls(self) -> type:
        return self.scene.engine_cls

    @property
    def engine_cfg(self) -> Any:
        return self.scene.engine_cfg

    @property
    def run(self) -> Any:
        return self.scene.run

    @property
    def profile(self) -> Any:
        return self.scene.profile

    @property
    def scene_toml(self) -> str:
        """The fully resolved scene, as ``granflow simulate --dry-run`` prints it."""
        return self.scene.toml


@dataclass
class RunPlan:
    index: int
    values: dict[str, Any]
    task: RunTask | None = None  # None: the run's config is invalid
    error: str | None = None

    @property
    def label(self) -> str:
        return ", ".join(f"{k} = {v!r}" for k, v in self.values.items())


@dataclass
class SweepPlan:
    sweep_path: Path
    sweep: SweepFile
    base_source: str
    out_dir: Path
    runs: list[RunPlan]
    fits: list[FitSpec]
    resolved: dict[str, Any] = field(default_factory=dict)  # the sweep file, resolved

    @property
    def axes(self) -> dict[str, list[Any]]:
        return self.sweep.axes

    def valid_runs(self) -> list[RunPlan]:
        return [r for r in self.runs if r.task is not None]


def _strip_where(exc: ConfigError) -> str:
    where = ": ".join(p for p in (exc.source, exc.key) if p)
    text = str(exc)
    return text[len(where) + 2 :] if where and text.startswith(where + ": ") else text


def resolve_fits(fit: dict[str, Any], *, source: str) -> tuple[list[FitSpec], dict[str, Any]]:
    """``[fit]``: ``models`` (default density, navier-stokes, micropolar) and one table of
    options per model, validated by that model's own Config."""
    from granflow.config import dump_model
    from granflow.plugin import resolve_plugin_section

    body = dict(fit)
    models = body.pop("models", list(DEFAULT_MODELS))
    if not isinstance(models, list) or not all(isinstance(m, str) for m in models):
        raise ConfigError(
            f"expected a list of model names, got {models!r}", source=source, key="fit.models"
        )
    if len(set(models)) != len(models):
        raise ConfigError(f"a model is listed twice: {models}", source=source, key="fit.models")
    for name, options in body.items():
        if name not in models:
            raise ConfigError(
                f"options for model {name!r}, which is not in fit.models = {models}; allowed "
                f"keys here: models, {', '.join(models)}",
                source=source,
                key=f"fit.{name}",
            )
        if not isinstance(options, dict):
            raise ConfigError(
                f"expected a table of {name} options, got {options!r}",
                source=source,
                key=f"fit.{name}",
            )
    specs, resolved = [], {"models": list(models)}
    for name in models:
        options = body.get(name, {})
        if "kind" in options:
            raise ConfigError(
                "the model is named by the table, not by 'kind'",
                source=source,
                key=f"fit.{name}.kind",
            )
        cls, cfg = resolve_plugin_section(
            "model", {**options, "kind": name}, source=source, prefix=f"fit.{name}"
        )
        specs.append(FitSpec(name, cls, cfg))
        resolved[name] = dump_model(cfg)
    return specs, resolved


def _base_scene(sweep: SweepFile, sweep_path: Path) -> tuple[dict[str, Any], str]:
    from granflow.config import _merge

    data, label = scene_data(sweep, sweep_path)
    source = str(sweep_path)
    for key, value in sweep.fixed.items():
        set_path(data, key, value, source=source, where=f"set.{key}")
    if sweep.profile is not None:
        base_profile = data.get("profile")
        data["profile"] = _merge(
            base_profile if isinstance(base_profile, dict) else {}, sweep.profile
        )
    if not isinstance(data.get("profile"), dict):
        raise ConfigError(
            f"the base scene ({label}) has no profile section and the sweep file none either: "
            "a sweep fits profiles, so add a profile table (sample_interval, t_start, ...)",
            source=source,
            key="profile",
        )
    run = data.get("run") if isinstance(data.get("run"), dict) else {}
    if run.get("seed") is None and "run.seed" not in sweep.axes:
        raise ConfigError(
            "run.seed is unset in the base scene and not an axis: a sweep needs fixed seeds so "
            "that a repeated or interrupted sweep finds its finished runs; set run.seed in the "
            'set table or add an axis "run.seed" = [1, 2, ...]',
            source=source,
            key="set.run.seed",
        )
    return data, label


def _resolve_run(
    index: int,
    values: dict[str, Any],
    base: dict[str, Any],
    *,
    sweep_path: Path,
    tmp: Path,
    fits: list[FitSpec],
    fit_toml: str,
    out_dir: Path,
) -> RunPlan:
    from granflow import __version__
    from granflow.config import _deep_copy, to_toml
    from granflow.pipeline import scene_key
    from granflow.provenance import plugin_versions
    from granflow.scene import resolve_scene

    plan = RunPlan(index, values)
    data = _deep_copy(base)
    try:
        for key, value in values.items():
            set_path(data, key, value, source=str(sweep_path), where=f"axes.{key}")
        scene_file = tmp / f"run-{index}.toml"
        scene_file.write_text(to_toml(data), encoding="utf-8")
        scene = resolve_scene(scene_file, ())
    except ConfigError as exc:
        plan.error = f"{exc.key + ': ' if exc.key else ''}{_strip_where(exc)}"
        return plan
    except GranflowError as exc:
        plan.error = str(exc)
        return plan
    sim_key = content_key(scene_key(scene))
    model_versions = plugin_versions([f.cls for f in fits])
    run_key = content_key(
        {"simulation": sim_key, "fit": json.loads(fit_toml), "plugins": model_versions}
    )
    plan.task = RunTask(
        index=index,
        values=values,
        scene=scene,
        fits=fits,
        fit_toml=fit_toml,
        sim_path=str(sim_path(out_dir, sim_key)),
        result_path=str(result_path(out_dir, run_key)),
        sim_key=sim_key,
        run_key=run_key,
        granflow_version=__version__,
        command_line=shlex.join([sys.argv[0].rsplit("/", 1)[-1], *sys.argv[1:]]),
    )
    return plan


def build_plan(sweep_path: Path, out_dir: Path, overrides: tuple[str, ...] = ()) -> SweepPlan:
    """Validate the sweep file and resolve every run; raises ConfigError for a bad file."""
    sweep_path = Path(sweep_path)
    sweep, _ = load_sweep(sweep_path, overrides)
    source = str(sweep_path)
    fits, fit_resolved = resolve_fits(sweep.fit, source=source)
    fit_toml = json.dumps(fit_resolved, sort_keys=True)
    base, base_source = _base_scene(sweep, sweep_path)
    combos = expand(sweep.axes, sweep.combine, source=source)
    with tempfile.TemporaryDirectory(prefix="granflow-sweep-") as tmp:
        runs = [
            _resolve_run(
                i,
                values,
                base,
                sweep_path=sweep_path,
                tmp=Path(tmp),
                fits=fits,
                fit_toml=fit_toml,
                out_dir=out_dir,
            )
            for i, values in enumerate(combos)
        ]
    if all(r.task is None for r in runs):
        first = runs[0]
        raise ConfigError(
            f"every run of the sweep is invalid; run 0 ({first.label}): {first.error}",
            source=source,
        )
    resolved = {
        "scene": sweep.scene if isinstance(sweep.scene, str) else "(inline table)",
        "combine": sweep.combine,
        "axes": dict(sweep.axes),
        "set": dict(sweep.fixed),
        "profile": base["profile"],
        "fit": fit_resolved,
    }
    return SweepPlan(sweep_path, sweep, base_source, Path(out_dir), runs, fits, resolved)
