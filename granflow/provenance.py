"""The provenance record every granflow file carries in its ``/provenance`` group."""

from __future__ import annotations

import datetime as _dt
import platform
import shlex
import sys
from collections.abc import Iterable
from importlib.metadata import PackageNotFoundError, version
from typing import Any

LIBRARIES = ("numpy", "scipy", "numba", "h5py", "pydantic", "click")


def _version(dist: str) -> str:
    try:
        return version(dist)
    except PackageNotFoundError:
        return "not installed"


def plugin_versions(plugins: Iterable[type]) -> dict[str, str]:
    """``{"model:micropolar": "granflow 0.1.0", ...}`` for the plugin classes used (those an
    entry point gave; no other installed plugin is imported to find them)."""
    from granflow.plugin import installed_as

    versions = {}
    for plugin in plugins:
        if (found := installed_as(plugin)) is not None:
            kind, package, version = found
            versions[f"{kind}:{plugin.name}"] = f"{package} {version}"
    return versions


def collect(config_toml: str = "", seed: int | None = None, plugins: Iterable[type] = ()) -> dict:
    """Everything needed to say how a file was made: versions, command line, config, seed."""
    from granflow import __version__

    record: dict[str, Any] = {
        "granflow_version": __version__,
        "command_line": shlex.join([sys.argv[0].rsplit("/", 1)[-1], *sys.argv[1:]]),
        "config_toml": config_toml,
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "python_version": platform.python_version(),
        "platform": platform.platform(),
        "plugins": plugin_versions(plugins),
    }
    if seed is not None:
        record["seed_entropy"] = int(seed)
    for lib in LIBRARIES:
        record[f"{lib}_version"] = _version(lib)
    return record
