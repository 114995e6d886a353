"""Plugin kinds and their discovery through entry points.

Three kinds, one small base class each (after xarray's ``BackendEntrypoint``):

- :class:`Engine` (group ``granflow.engines``): runs a scene, writes a trajectory / profiles.
- :class:`Reader` (group ``granflow.readers``): turns trajectory files into :class:`Frame` s.
- :class:`Model` (group ``granflow.models``): fits a continuum model to a :class:`ProfileSet`.

Built-in plugins live in ``plugins/`` and are registered in ``pyproject.toml`` through the very
same entry-point groups a third-party package uses; nothing here knows their names.
"""

from __future__ import annotations

import functools
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from importlib.metadata import EntryPoint, entry_points
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

from pydantic import BaseModel, ConfigDict

from granflow.errors import PluginNotFoundError

if TYPE_CHECKING:
    from granflow.data import FitResult, Frame, ProfileSet, SceneMeta
    from granflow.progress import ProgressCallback
    from granflow.run import OnTheFlyProfile, RunSettings


class PluginConfig(BaseModel):
    """Base of every plugin's ``Config``: unknown keys are errors, never silently ignored."""

    model_config = ConfigDict(extra="forbid", validate_default=True)


class Plugin:
    """What every plugin declares: a name, a pydantic ``Config``, capabilities, a description."""

    name: ClassVar[str] = ""
    Config: ClassVar[type[PluginConfig]] = PluginConfig
    capabilities: ClassVar[frozenset[str]] = frozenset()
    description: ClassVar[str] = ""


class Engine(Plugin):
    """A simulation engine. Capabilities name the effects it can simulate."""

    def run(
        self,
        config: PluginConfig,
        output: Path,
        *,
        resume: bool | Path = False,
        progress: ProgressCallback | None = None,
        provenance: dict[str, Any] | None = None,
        run: RunSettings | None = None,
        profile: OnTheFlyProfile | None = None,
    ) -> dict[str, Any]:
        """Run the scene in ``config`` as ``run`` says (t_end, output intervals, seed), with
        on-the-fly ``profile`` s when given; write ``output``; return a summary with at least
        ``steps``, ``time``, ``wall_s``, ``steps_per_s`` and ``seed``. ``resume`` is False, or
        the run file to continue (True: ``output`` itself)."""
        raise NotImplementedError

    def plan(self, config: PluginConfig, run: RunSettings | None = None) -> list[str]:
        """Human-readable lines describing what :meth:`run` would do (for ``--dry-run``)."""
        return [f"engine {self.name}"]


class Reader(Plugin):
    """A trajectory reader. Capabilities name the per-particle data it can provide
    (``spin``, ``contact_stress``, ...)."""

    @classmethod
    def can_read(cls, path: Path) -> bool:
        """Cheap sniff of ``path`` (extension, first bytes). Must never raise."""
        return False

    def frames(self, paths: Sequence[Path], config: PluginConfig) -> Iterator[Frame]:
        """Yield frames in time order, one at a time, so memory stays bounded."""
        raise NotImplementedError

    def scene(self, paths: Sequence[Path], config: PluginConfig) -> SceneMeta | None:
        """Scene metadata found in the files (g, sin θ, diameter, mass), if any."""
        return None


class Model(Plugin):
    """A continuum model fitted to layer profiles."""

    #: names of the parameters the model reports (``h``, ``alpha``, ...), in fit order
    parameters: ClassVar[tuple[str, ...]] = ()

    def fit(self, profiles: ProfileSet, config: PluginConfig) -> FitResult:
        raise NotImplementedError

    def evaluate(
        self, result: FitResult, y, profiles: ProfileSet, config: PluginConfig
    ) -> dict[str, Any]:
        """Model curves (``u``, ``omega``, ``spin_deviation``, ``n`` ...) on an arbitrary grid."""
        raise NotImplementedError


KINDS: dict[str, tuple[str, type[Plugin]]] = {
    "engine": ("granflow.engines", Engine),
    "reader": ("granflow.readers", Reader),
    "model": ("granflow.models", Model),
}


@dataclass(frozen=True)
class PluginInfo:
    kind: str
    name: str
    package: str
    version: str
    value: str  # "module:attr" of the entry point
    capabilities: tuple[str, ...]
    description: str
    error: str | None = None  # set when the plugin failed to load


def _entry_points(group: str) -> tuple[EntryPoint, ...]:
    return tuple(entry_points(group=group))


@functools.cache
def _load_group(kind: str) -> tuple[dict[str, type[Plugin]], tuple[PluginInfo, ...]]:
    """Load every entry point of one kind, once. A plugin that fails to import is reported with
    a warning and skipped, so one broken third-party package never breaks the others."""
    group, base = KINDS[kind]
    loaded: dict[str, type[Plugin]] = {}
    infos: list[PluginInfo] = []
    for ep in _entry_points(group):
        dist = ep.dist
        package = dist.metadata["Name"] if dist is not None else "?"
        version = dist.version if dist is not None else "?"
        try:
            obj = ep.load()
            if not (isinstance(obj, type) and issubclass(obj, base)):
                raise TypeError(f"{ep.value} is not a subclass of granflow.plugin.{base.__name__}")
        except Exception as exc:  # any failure of third-party code must not break discovery
            msg = f"{type(exc).__name__}: {exc}"
            warnings.warn(
                f"granflow {kind} plugin {ep.name!r} from {package} failed to load ({msg}); "
                "it is skipped",
                RuntimeWarning,
                stacklevel=2,
            )
            infos.append(PluginInfo(kind, ep.name, package, version, ep.value, (), "", msg))
            continue
        if ep.name in loaded:
            warnings.warn(
                f"two {kind} plugins are named {ep.name!r}; keeping the first ({loaded[ep.name]})",
                RuntimeWarning,
                stacklevel=2,
            )
            continue
        loaded[ep.name] = obj
        infos.append(
            PluginInfo(
                kind,
                ep.name,
                package,
                version,
                ep.value,
                tuple(sorted(obj.capabilities)),
                obj.description or (obj.__doc__ or "").strip().split("\n")[0],
            )
        )
    return loaded, tuple(infos)


def available(kind: str) -> dict[str, type[Plugin]]:
    """The plugins of ``kind`` that loaded, by name."""
    if kind not in KINDS:
        raise ValueError(f"unknown plugin kind {kind!r}; kinds are {', '.join(KINDS)}")
    return dict(_load_group(kind)[0])


def plugin_infos(kind: str | None = None) -> list[PluginInfo]:
    """Everything discovered (including plugins that failed to load), for ``granflow plugins``."""
    kinds = [kind] if kind else list(KINDS)
    return [info for k in kinds for info in _load_group(k)[1]]


def get(kind: str, name: str) -> type[Plugin]:
    """The plugin class ``name`` of ``kind``, or a :class:`PluginNotFoundError` listing what is
    installed."""
    plugins = available(kind)
    try:
        return plugins[name]
    except KeyError:
        installed = ", ".join(sorted(plugins)) or "none"
        broken = [i.name for i in _load_group(kind)[1] if i.error and i.name == name]
        hint = " (a plugin of that name is installed but failed to load)" if broken else ""
        raise PluginNotFoundError(
            f"no {kind} plugin named {name!r}{hint}; installed {kind} plugins: {installed}. "
            "Run 'granflow plugins' for details."
        ) from None


def clear_cache() -> None:
    """Forget discovered plugins (tests that install fake entry points call this)."""
    _load_group.cache_clear()
