"""Configuration files: TOML in, pydantic models, messages that say exactly what is wrong.

Two-stage validation: a command's top-level model checks the shape of the file; a section that
selects a plugin (``kind = "dem"``) is then validated by that plugin's own ``Config``
(:func:`granflow.plugin.resolve_plugin_section`, the registry's half). Every
error is a :class:`ConfigError` naming the file, the key path (``engine.contact.e_n``), the bad
value and what is allowed.
"""

from __future__ import annotations

import datetime as _dt
import math
import tomllib
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, TypeVar

from pydantic import BaseModel, ConfigDict, ValidationError

from granflow.errors import ConfigError

M = TypeVar("M", bound=BaseModel)


class StrictModel(BaseModel):
    """The project-wide base of every config model (command files, scene sections, plugin
    ``Config`` s): unknown keys are errors, never silently ignored, and defaults are
    validated too. Plugins know it as :class:`granflow.plugin.PluginConfig`.

    ``defer_build``: a model's validator is built when it first validates, not when its class
    is made, so a command pays only for the models it uses (``granflow plugins`` imports every
    plugin's ``Config`` and validates none; docs/performance.md, "Start-up")."""

    model_config = ConfigDict(extra="forbid", validate_default=True, defer_build=True)


def load_toml(path: str | Path) -> dict[str, Any]:
    """Read a TOML file; a missing or malformed file is a :class:`ConfigError` with the line."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError("file not found", source=str(p)) from None
    except IsADirectoryError:
        raise ConfigError("is a directory, expected a TOML file", source=str(p)) from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"not UTF-8 text ({exc.reason})", source=str(p)) from None
    return parse_toml(text, source=str(p))


def parse_toml(text: str, *, source: str = "<string>") -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        # tomllib's message already ends in "(at line L, column C)"
        raise ConfigError(f"malformed TOML: {exc}", source=source) from None


def _parse_value(text: str) -> Any:
    """``--set`` values are TOML literals (``1e-3``, ``true``, ``[1, 2]``, ``"s"``); anything that
    does not parse as one is taken as a plain string (``kind=dem``)."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(
    data: Mapping[str, Any], overrides: Iterable[str], *, source: str = "--set"
) -> dict[str, Any]:
    """Return a copy of ``data`` with each ``a.b.c=value`` override applied."""
    out = _deep_copy(data)
    for item in overrides:
        key, sep, raw = item.partition("=")
        key = key.strip()
        if not sep or not key or any(not part for part in key.split(".")):
            raise ConfigError(
                f"bad override {item!r}: expected KEY.PATH=VALUE, e.g. engine.contact.e_n=0.8",
                source=source,
            )
        set_path(out, key, _parse_value(raw.strip()), source=source)
    return out


def set_path(
    data: dict[str, Any], key: str, value: Any, *, source: str, where: str | None = None
) -> dict[str, Any]:
    """Set the dotted ``key`` (``a.b.c``) in the nested dict ``data``, creating tables on the
    way; returns the table that received the value. ``where`` names the key in errors."""
    node = data
    parts = key.split(".")
    for i, part in enumerate(parts[:-1]):
        child = node.setdefault(part, {})
        if not isinstance(child, dict):
            raise ConfigError(
                f"cannot set {key!r}: {'.'.join(parts[: i + 1])!r} is a value, not a table",
                source=source,
                key=where or key,
            )
        node = child
    node[parts[-1]] = value
    return node


def _deep_copy(data: Mapping[str, Any]) -> dict[str, Any]:
    return {k: _deep_copy(v) if isinstance(v, Mapping) else v for k, v in data.items()}


def _format_loc(prefix: str, loc: tuple) -> str:
    parts = [prefix] if prefix else []
    for item in loc:
        if isinstance(item, int):
            parts[-1:] = [f"{parts[-1]}[{item}]"] if parts else [f"[{item}]"]
        else:
            parts.append(str(item))
    return ".".join(parts)


def _describe(err: dict[str, Any], model: type[BaseModel]) -> str:
    kind = err["type"]
    msg = err["msg"]
    if kind == "extra_forbidden":
        allowed = _allowed_keys(model, err["loc"][:-1])
        hint = f"; allowed keys here: {', '.join(allowed)}" if allowed else ""
        return f"unknown key{hint}"
    if kind == "missing":
        return "required key is missing"
    value = err.get("input")
    shown = repr(value)
    if len(shown) > 60:
        shown = shown[:57] + "..."
    return f"{msg} (got {shown})"


def _allowed_keys(model: type[BaseModel], loc: tuple) -> list[str]:
    """Field names valid at ``loc`` inside ``model``, best effort for nested models."""
    current: Any = model
    for part in loc:
        if isinstance(part, int):
            continue
        fields = getattr(current, "model_fields", None)
        if not fields or part not in fields:
            return []
        ann = fields[part].annotation
        current = _first_model(ann)
        if current is None:
            return []
    fields = getattr(current, "model_fields", None) or {}
    return sorted(f.alias or name for name, f in fields.items())


def _first_model(annotation: Any) -> type[BaseModel] | None:
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in getattr(annotation, "__args__", ()) or ():
        found = _first_model(arg)
        if found is not None:
            return found
    return None


def validate(model: type[M], data: Mapping[str, Any], *, source: str, prefix: str = "") -> M:
    """Validate ``data`` against ``model``; errors name ``source``, the key path and the value."""
    try:
        return model.model_validate(dict(data))
    except ValidationError as exc:
        lines = []
        for err in exc.errors():
            lines.append(
                f"{_format_loc(prefix, err['loc']) or '(top level)'}: {_describe(err, model)}"
            )
        first, *rest = lines
        key, _, message = first.partition(": ")
        extra = "".join(f"\n  also {line}" for line in rest)
        raise ConfigError(message + extra, source=source, key=key) from None


def _toml_key(key: str) -> str:
    import re

    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else _toml_scalar(key)


def _escape_char(c: str) -> str:
    if c == "\\":
        return "\\\\"
    if c == '"':
        return '\\"'
    if ord(c) < 0x20 or ord(c) == 0x7F:  # TOML forbids raw control characters
        return f"\\u{ord(c):04x}"
    return c


def _toml_scalar(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return '"' + "".join(_escape_char(c) for c in value) + '"'
    if isinstance(value, (_dt.datetime, _dt.date, _dt.time)):
        return value.isoformat()
    if isinstance(value, Path):
        return _toml_scalar(str(value))
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_scalar(v) for v in value) + "]"
    if isinstance(value, Mapping):
        return (
            "{" + ", ".join(f"{_toml_key(k)} = {_toml_scalar(v)}" for k, v in value.items()) + "}"
        )
    if hasattr(value, "item"):  # numpy scalars
        return _toml_scalar(value.item())
    raise TypeError(f"cannot write {type(value).__name__} as TOML")


def to_toml(data: Mapping[str, Any]) -> str:
    """Write a (nested) mapping as TOML; ``None`` values are left out (TOML has no null)."""
    lines: list[str] = []

    def emit(table: Mapping[str, Any], path: list[str]) -> None:
        scalars = [(k, v) for k, v in table.items() if v is not None and not isinstance(v, Mapping)]
        tables = [(k, v) for k, v in table.items() if isinstance(v, Mapping)]
        if path and (scalars or not tables):
            lines.append(f"[{'.'.join(_toml_key(p) for p in path)}]")
        for k, v in scalars:
            lines.append(f"{_toml_key(k)} = {_toml_scalar(v)}")
        if scalars:
            lines.append("")
        for k, v in tables:
            emit(v, [*path, k])

    emit(data, [])
    return "\n".join(lines).rstrip() + "\n"


def dump_model(model: BaseModel) -> dict[str, Any]:
    """A validated config as plain TOML-able data (enums and paths as strings)."""
    return model.model_dump(mode="json")


def resolve_seed(seed: int | None) -> int:
    """A seed left unset is drawn from the OS entropy pool; the caller records the result in the
    resolved config so the run can be repeated exactly."""
    if seed is not None:
        if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
            raise ConfigError(f"seed must be a non-negative integer (got {seed!r})", key="seed")
        return seed
    import numpy as np

    # 63 bits keeps the value a TOML integer (signed 64-bit)
    return int(np.random.SeedSequence().entropy) % (2**63)


def load_config(
    path: str | Path | None,
    model: type[M],
    overrides: Iterable[str] = (),
    *,
    defaults: Mapping[str, Any] | None = None,
) -> tuple[M, dict[str, Any]]:
    """The whole first stage for a command: read ``path`` (or start from ``defaults``), apply
    ``--set`` overrides, validate against ``model``. Returns the model and the merged raw data
    (for plugin sections that a second stage validates)."""
    source = str(path) if path is not None else "<built-in defaults>"
    data: dict[str, Any] = _deep_copy(defaults or {})
    if path is not None:
        data = _merge(data, load_toml(path))
    data = apply_overrides(data, overrides, source=f"{source} (--set)")
    return validate(model, data, source=source), data


def _merge(base: dict[str, Any], top: Mapping[str, Any]) -> dict[str, Any]:
    out = _deep_copy(base)
    for key, value in top.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = _deep_copy(value) if isinstance(value, Mapping) else value
    return out
