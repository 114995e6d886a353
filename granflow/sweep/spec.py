"""The sweep file: a base scene, the axes to vary, profile and fit settings (docs/sweep.md).

First stage of validation (this module): the shape of the file. The second stage, each run's
full scene, goes through the real ``granflow simulate`` path (:mod:`granflow.sweep.plan`).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, field_validator

from granflow.config import StrictModel
from granflow.errors import ConfigError

#: a scene key path: ``section.key`` or deeper, in one of the scene's sections
KEY_PATH = re.compile(r"(engine|run|profile)(\.[A-Za-z0-9_-]+)+")
DEFAULT_MODELS = ("density", "navier-stokes", "micropolar")


class SweepFile(StrictModel):
    """Top level of a sweep file."""

    scene: str | dict[str, Any] = Field(
        description="base scene: a simulate scene file (relative to the sweep file) or an "
        "inline table with [scene.engine], [scene.run], [scene.profile]"
    )
    combine: Literal["product", "zip"] = Field(
        "product", description="'product': every combination; 'zip': i-th values together"
    )
    axes: dict[str, list[Any]] = Field(
        description="scene key path -> list of values, e.g. 'engine.gravity.sin_theta'"
    )
    fixed: dict[str, Any] = Field(
        default_factory=dict,
        alias="set",
        description="scene key path -> value, applied to every run (before the axes)",
    )
    profile: dict[str, Any] | None = Field(
        None, description="on-the-fly profile settings, merged over the scene's [profile]"
    )
    fit: dict[str, Any] = Field(
        default_factory=dict,
        description="models = [...] and one optional table of options per model",
    )

    @field_validator("axes", "fixed", mode="before")
    @classmethod
    def _flatten(cls, table: Any) -> Any:
        # nested tables ([axes.engine.gravity] sin_theta = [...], or what --set axes.run.seed=[1]
        # builds) mean the same as quoted key paths ("engine.gravity.sin_theta" = [...])
        if not isinstance(table, dict):
            return table
        flat: dict[str, Any] = {}

        def walk(prefix: str, node: dict[str, Any]) -> None:
            for key, value in node.items():
                path = f"{prefix}.{key}" if prefix else str(key)
                if isinstance(value, dict):
                    walk(path, value)
                else:
                    flat[path] = value

        walk("", table)
        return flat

    @field_validator("axes")
    @classmethod
    def _axes(cls, axes: dict[str, list[Any]]) -> dict[str, list[Any]]:
        if not axes:
            raise ValueError('at least one axis is needed, e.g. "run.seed" = [1, 2, 3]')
        for key, values in axes.items():
            if not values:
                raise ValueError(f"axis {key!r} has no values")
        return axes


def check_key_paths(sweep: SweepFile, *, source: str) -> None:
    """Axis and ``set`` keys must be key paths into the scene's sections."""
    for table, keys in (("axes", sweep.axes), ("set", sweep.fixed)):
        for key in keys:
            if not KEY_PATH.fullmatch(key):
                raise ConfigError(
                    f"{key!r} is not a scene key path: expected SECTION.KEY[.KEY...] with "
                    'SECTION one of engine, run, profile (e.g. "engine.gravity.sin_theta")',
                    source=source,
                    key=f"{table}.{key}",
                )
    if sweep.combine == "product":  # (zipped axes may repeat values: the combinations differ)
        for key, values in sweep.axes.items():
            for i, v in enumerate(values):
                if v in values[:i]:
                    raise ConfigError(
                        f"the value {v!r} is listed twice (a product would run the same "
                        "combinations twice)",
                        source=source,
                        key=f"axes.{key}",
                    )
    both = sorted(set(sweep.axes) & set(sweep.fixed))
    if both:
        raise ConfigError(
            f"{both[0]!r} is both an axis and fixed in the set table; keep one",
            source=source,
            key=f"set.{both[0]}",
        )
    for key in sweep.axes:
        for other in sweep.axes:
            if other != key and other.startswith(key + "."):
                raise ConfigError(
                    f"axes {key!r} and {other!r} overlap (one is inside the other)",
                    source=source,
                    key=f"axes.{other}",
                )


def scene_data(sweep: SweepFile, sweep_path: Path) -> tuple[dict[str, Any], str]:
    """The base scene as a dict, and a label saying where it came from."""
    from granflow.config import load_toml

    if isinstance(sweep.scene, dict):
        return dict(sweep.scene), f"{sweep_path}, table scene"
    path = Path(sweep.scene)
    if not path.is_absolute():
        path = sweep_path.parent / path
    if not path.is_file():
        raise ConfigError(
            f"base scene file {str(path)!r} not found (relative paths are relative to the "
            "sweep file)",
            source=str(sweep_path),
            key="scene",
        )
    return load_toml(path), str(path)


def load_sweep(path: Path, overrides: tuple[str, ...] = ()) -> tuple[SweepFile, dict[str, Any]]:
    """Read, override (``--set``) and validate a sweep file; returns the model and raw data."""
    from granflow.config import load_config

    model, data = load_config(path, SweepFile, overrides)
    check_key_paths(model, source=str(path))
    return model, data
