"""Axis expansion: which parameter combinations a sweep runs, and in which order.

``product``: every combination, the first axis varying slowest (``itertools.product`` order, the
order of nested loops written in the file's order). ``zip``: the i-th value of every axis
together; all axes must then have the same length.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from typing import Any

from granflow.config import set_path as config_set_path
from granflow.errors import ConfigError

COMBINE = ("product", "zip")


def expand(axes: Mapping[str, Sequence[Any]], combine: str, *, source: str) -> list[dict[str, Any]]:
    """One ``{key path: value}`` dict per run, in run-index order."""
    names = list(axes)
    if combine == "product":
        return [dict(zip(names, combo, strict=True)) for combo in itertools.product(*axes.values())]
    if combine == "zip":
        lengths = {name: len(values) for name, values in axes.items()}
        if len(set(lengths.values())) > 1:
            shown = ", ".join(f"{k} has {n}" for k, n in lengths.items())
            raise ConfigError(
                f"combine = 'zip' needs axes of equal length ({shown}); use combine = 'product' "
                "for every combination",
                source=source,
                key="combine",
            )
        return [dict(zip(names, combo, strict=True)) for combo in zip(*axes.values(), strict=True)]
    raise ConfigError(f"unknown combine {combine!r}; allowed: product, zip", source=source)


def set_path(data: dict[str, Any], key: str, value: Any, *, source: str, where: str) -> None:
    """Set ``a.b.c`` in the nested dict ``data``; tables on the way are created. A table value
    merges into an existing table (sets only the keys it names)."""
    if isinstance(value, Mapping):
        existing: Any = data
        for part in key.split("."):
            existing = existing.get(part) if isinstance(existing, dict) else None
        if isinstance(existing, dict):
            for sub, v in value.items():
                set_path(existing, str(sub), v, source=source, where=where)
            return
    config_set_path(data, key, value, source=source, where=where)
