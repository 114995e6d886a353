"""`granflow profile INPUT... -o profiles.h5`: trajectories to layer profiles (issue 4)."""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any, NamedTuple

import click

from granflow.atomic import check_output_file
from granflow.commands._common import (
    config_options,
    console,
    dry_run_exit,
    progress_bar,
    verbosity,
)


def _detect_reader(paths: list[Path]) -> str:
    """The one installed reader that claims every input, or a clear error."""
    from granflow import plugin as registry
    from granflow.errors import ConfigError

    readers = registry.available("reader")
    chosen: str | None = None
    for p in paths:
        claims = sorted(name for name, cls in readers.items() if cls.can_read(p))
        if not claims:
            raise ConfigError(
                f"{p}: no installed reader recognises this file; choose one with --reader "
                f"(installed: {', '.join(sorted(readers))})",
                key="reader.kind",
            )
        if len(claims) > 1:
            raise ConfigError(
                f"{p}: several readers recognise this file ({', '.join(claims)}); choose one "
                "with --reader",
                key="reader.kind",
            )
        if chosen is not None and claims[0] != chosen:
            raise ConfigError(
                f"the inputs need different readers ({chosen} and {claims[0]}); profile one "
                "kind of file at a time",
                key="reader.kind",
            )
        chosen = claims[0]
    assert chosen is not None
    return chosen


class Resolved(NamedTuple):
    settings: Any  # granflow.profiling.ProfileSettings
    reader_cls: type
    reader_cfg: Any
    resolved: dict[str, Any]  # the resolved config, as plain data
    user_profile_keys: tuple[str, ...]  # [profile] keys given by -c / --set
    defaults_source: str | None  # where the run's own [profile] defaults came from


def resolve(
    inputs: list[Path],
    config_path: Path | None,
    overrides: tuple[str, ...],
    reader_name: str | None,
    sin_theta: float | None,
) -> Resolved:
    """Validated settings, reader class and config. A reader that knows the profile settings
    its files were made with (a granflow run's [profile] section) supplies the defaults, which
    -c and --set override."""
    from granflow.config import StrictModel, apply_overrides, dump_model, load_toml, validate
    from granflow.errors import ConfigError, InputFileError
    from granflow.plugin import resolve_plugin_section
    from granflow.profiling import ProfileSettings

    class ProfileCommandConfig(StrictModel):
        profile: dict[str, Any] = {}
        reader: dict[str, Any] = {}

    for p in inputs:
        if not p.exists():
            raise InputFileError(p, "file not found")
        if p.is_dir():
            raise InputFileError(p, "is a directory, expected a trajectory file")
    source = str(config_path) if config_path else "--set"
    data = load_toml(config_path) if config_path else {}
    data = apply_overrides(data, overrides)
    top = validate(ProfileCommandConfig, data, source=source)
    section = dict(top.reader)
    if reader_name:
        section["kind"] = reader_name
    if "kind" not in section:
        section["kind"] = _detect_reader(inputs)
    from granflow import plugin as registry

    try:
        reader_cls = registry.get("reader", str(section["kind"]))
    except Exception as exc:
        raise ConfigError(str(exc), source=source, key="reader.kind") from None
    if sin_theta is not None and "sin_theta" in reader_cls.Config.model_fields:
        section["sin_theta"] = sin_theta
    reader_cls, reader_cfg = resolve_plugin_section(
        "reader", section, source=source, prefix="reader"
    )
    defaults, defaults_source = {}, None
    reader = reader_cls()  # an instance: a light plugin class's methods are its implementation's
    if hasattr(reader, "profile_defaults"):
        defaults, defaults_source = reader.profile_defaults(inputs)
    settings = validate(
        ProfileSettings,
        {**defaults, **top.profile},
        source=source if not defaults_source else f"{source} over {defaults_source}",
        prefix="profile",
    )
    resolved = {
        "profile": dump_model(settings),
        "reader": {"kind": reader_cls.name, **dump_model(reader_cfg)},
    }
    return Resolved(settings, reader_cls, reader_cfg, resolved, tuple(top.profile), defaults_source)


def _ignored_settings_warning(keys: tuple[str, ...], path: Path, stored, asked: bool) -> str:
    window = f"[{stored.t_start:g}, {stored.t_end:g})"
    why = "reader.profiles = 'stored'" if asked else "the file holds no trajectory to profile"
    return (
        f"{', '.join(f'profile.{k}' for k in keys)} ignored: the on-the-fly profiles stored in "
        f"{path} are used as they are ({why}); they were made with layers "
        f"{stored.layer_width:g} sigma wide over the window {window}, the run's own [profile] "
        "settings"
    )


@click.command("profile")
@click.argument("inputs", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option(
    "-o",
    "--output",
    required=True,
    type=click.Path(path_type=Path),
    help="Profile file to write (HDF5, the common profile schema).",
)
@click.option(
    "--csv",
    "csv_path",
    type=click.Path(path_type=Path),
    help="Also write the CSV exchange format here.",
)
@click.option(
    "--reader",
    "reader_name",
    metavar="NAME",
    help="Reader plugin to use (default: detected from the files).",
)
@click.option(
    "-c",
    "--config",
    "config_path",
    type=click.Path(path_type=Path),
    help="TOML file with [profile] and [reader] sections.",
)
@click.option("--sin-theta", type=float, help="Inclination sinθ when the files do not say.")
@config_options
def command(inputs, output, csv_path, reader_name, config_path, sin_theta, overrides, dry_run):
    """Turn trajectories into layer profiles in the common schema.

    Layers are parallel to the slope (default 1σ wide, y = 0 one diameter above the tops of the
    base); every field gets a block-averaged standard error. Settings: --set profile.KEY=VALUE
    (layer_width, origin, t_start, t_end, y_max, cg_width, ...) and --set reader.KEY=VALUE
    (see docs/profiles.md).
    """
    from rich.markup import escape

    from granflow.errors import ConfigError
    from granflow.profiling import ProfileWarning, profile_frames

    paths = [Path(p) for p in inputs]
    r = resolve(paths, config_path, overrides, reader_name, sin_theta)
    settings, reader_cls, reader_cfg, resolved = r.settings, r.reader_cls, r.reader_cfg, r.resolved
    for target in [output, csv_path]:
        if target is not None and any(target.resolve() == p.resolve() for p in paths):
            raise ConfigError(f"{target} is also an input; refusing to overwrite it", key="output")
        if target is not None:
            check_output_file(target)
    reader = reader_cls()
    if dry_run:
        s = settings
        window = f"[{s.t_start if s.t_start is not None else '-inf'}, "
        window += f"{s.t_end if s.t_end is not None else 'inf'})"
        plan = [
            f"read {len(paths)} file(s) with reader {reader_cls.name}: "
            + ", ".join(map(str, paths)),
            f"layers {s.layer_width} sigma wide, origin {s.origin!r}, time window {window}",
            *(
                [f"profile settings: the run's own ({r.defaults_source}), then -c / --set"]
                if r.defaults_source
                else []
            ),
            "coarse graining: "
            + (f"Gaussian, sd {s.cg_width} sigma" if s.cg_width else "none (bins)"),
            f"write {output}" + (f" and {csv_path}" if csv_path else ""),
        ]
        dry_run_exit(resolved, plan)

    from granflow.atomic import atomic_output
    from granflow.config import to_toml
    from granflow.provenance import collect
    from granflow.schema import profiles_to_csv_text, write_profiles

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", ProfileWarning)
        stored = None
        if hasattr(reader, "stored_profiles"):
            stored = reader.stored_profiles(paths, reader_cfg)
        if stored is not None:
            profiles = stored
            if r.user_profile_keys:
                warnings.warn(
                    _ignored_settings_warning(
                        r.user_profile_keys,
                        paths[0],
                        stored,
                        asked=getattr(reader_cfg, "profiles", None) == "stored",
                    ),
                    UserWarning,
                    stacklevel=1,
                )
            if verbosity() >= 0:
                console.print(f"using the on-the-fly profiles stored in {paths[0]}")
        else:
            if r.defaults_source and verbosity() >= 0:
                s = settings
                window = f"[{s.t_start if s.t_start is not None else '-inf'}, "
                window += f"{s.t_end if s.t_end is not None else 'inf'})"
                console.print(
                    f"profile settings from the run's own [profile] section (window {window}); "
                    "--set profile.KEY=VALUE overrides them",
                    highlight=False,
                    markup=False,
                )
            scene = reader.scene(paths, reader_cfg)
            if scene is not None and sin_theta is not None:
                scene.sin_theta = sin_theta
            if scene is None:
                raise ConfigError(
                    "the inputs do not give the inclination: pass --sin-theta (fits need it)",
                    source="--sin-theta",
                )
            source = {
                "kind": "reader",
                "name": reader_cls.name,
                "inputs": [str(p) for p in paths],
                "reader_config": resolved["reader"],
                "profile_settings": resolved["profile"],
            }
            with progress_bar("profile") as progress:
                profiles = profile_frames(
                    reader.frames(paths, reader_cfg), settings, scene, progress, source=source
                )
        profiles.provenance = collect(config_toml=to_toml(resolved), plugins=[reader_cls])
        # everything that can fail is done before the first file appears
        csv_text = profiles_to_csv_text(profiles) if csv_path is not None else None
        write_profiles(output, profiles)
        if csv_path is not None:
            with atomic_output(csv_path) as tmp:
                tmp.write_text(csv_text, encoding="utf-8")
    for w in caught:
        if issubclass(w.category, UserWarning):
            console.print(
                f"[yellow]warning:[/yellow] {escape(str(w.message))}", markup=True, highlight=False
            )
    n_layers = int(profiles.y.size)
    occupied = int((profiles.fields["n"].count > 0).sum()) if "n" in profiles.fields else n_layers
    console.print(
        f"{profiles.n_frames} frames, {occupied}/{n_layers} layers with data -> {output}"
        + (f" and {csv_path}" if csv_path else "")
    )
