"""Plugin kinds, their contracts, and their discovery through entry points.

Four kinds, one small base class each (after xarray's ``BackendEntrypoint``):

- :class:`Engine` (group ``granflow.engines``): starts a scene as a :class:`Stepper`; the core's
  :class:`granflow.driver.RunDriver` runs it (outputs, profiles, checkpoints, signals).
- :class:`Reader` (group ``granflow.readers``): turns trajectory files into :class:`Frame` s.
- :class:`Model` (group ``granflow.models``): fits a continuum model to a :class:`ProfileSet`.
- :class:`BenchKnobs` (group ``granflow.bench_knobs``): a package's knobs of ``granflow bench``
  (:mod:`granflow.bench`), measured where their internals live.

Built-in plugins live in ``plugins/`` and are registered in ``pyproject.toml`` through the very
same entry-point groups a third-party package uses; nothing here knows their names. The second
stage of config validation, a section whose ``kind`` picks a plugin, is
:func:`resolve_plugin_section`.

Listing plugins is cheap (``granflow plugins`` imports no numpy, pydantic, numba or h5py): an
entry point's class may live in a light module and name its heavy parts by ``"module:attr"``,
imported on first use: its ``Config`` through :class:`lazy_import` and its methods through
:attr:`Plugin.implementation` (docs/architecture.md, "Keeping discovery light").
"""

from __future__ import annotations

import functools
import importlib
import inspect
import sys
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from importlib.metadata import EntryPoint, EntryPoints, entry_points
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

from granflow.errors import ConfigError, PluginNotFoundError

if TYPE_CHECKING:
    from granflow.config import StrictModel
    from granflow.data import FitResult, Frame, ProfileSet, SceneMeta
    from granflow.progress import ProgressCallback
    from granflow.run import Schedule
    from granflow.stress import LayerContactSums, LayerGrid


def _import(target: str) -> Any:
    """The object ``"module:attr"`` names (``attr`` may be dotted), its module imported."""
    module, _, attr = target.partition(":")
    value = importlib.import_module(module)
    for part in filter(None, attr.split(".")):
        value = getattr(value, part)
    return value


def __getattr__(name: str) -> Any:
    if name == "PluginConfig":
        # the base of every plugin's ``Config``: granflow's strict model (unknown keys are
        # errors); looked up on first use, as importing pydantic is a tenth of a second
        from granflow.config import StrictModel

        return StrictModel
    raise AttributeError(f"module 'granflow.plugin' has no attribute {name!r}")


def lazy_exports(exports: Mapping[str, str]) -> Callable[[str], Any]:
    """A module's ``__getattr__`` that gives each name of ``exports`` (name -> the module that
    defines it) from that module, imported on first use: a plugin package keeps its public
    names (``from granflow_dem import RunSettings``) without importing them when an entry point
    loads only its class."""

    def __getattr__(name: str) -> Any:
        try:
            module = exports[name]
        except KeyError:
            raise AttributeError(name) from None
        return getattr(importlib.import_module(module), name)

    return __getattr__


class lazy_import:  # noqa: N801 (used as a class attribute, like functools.cached_property)
    """A class attribute that is the object ``"module:attr"`` names, imported on first access:
    ``Config = lazy_import("my_plugin.config:MyConfig")`` keeps pydantic (and whatever the
    config module imports) out of plugin discovery. ``cls.Config`` gives the class itself."""

    def __init__(self, target: str):
        self.target = target

    def __get__(self, instance: object, owner: type | None = None) -> Any:
        return _import(self.target)

    def __repr__(self) -> str:
        return f"lazy_import({self.target!r})"


class Plugin:
    """What every plugin declares: a name, a pydantic ``Config``, capabilities, a description.

    ``implementation``: ``"module:Class"`` of a subclass that holds the methods and their heavy
    imports, or empty (the default) when this class holds them. When set, instantiating the
    plugin class gives an instance of that subclass (as ``pathlib.Path()`` gives a
    ``PosixPath``), so the entry point's class can live in a light module: listing plugins reads
    its name, capabilities and description and imports nothing more. A plugin's own subclass
    of such a class should subclass the implementation instead."""

    name: ClassVar[str] = ""
    Config: ClassVar[type[StrictModel]] = lazy_import("granflow.config:StrictModel")
    capabilities: ClassVar[frozenset[str]] = frozenset()
    description: ClassVar[str] = ""
    implementation: ClassVar[str] = ""

    def __new__(cls, *args: Any, **kwargs: Any):
        if cls.__dict__.get("implementation"):  # the declaring class, not its implementation
            cls = cls.implementation_class()
        return super().__new__(cls)

    def __init__(self) -> None:
        # a plugin class takes no arguments unless it says so (object's own check is off once
        # __new__ is overridden)
        super().__init__()

    @classmethod
    def implementation_class(cls) -> type[Plugin]:
        """The class whose instances do the work: ``implementation`` imported, else ``cls``."""
        if not cls.implementation:
            return cls
        impl = _import(cls.implementation)
        if not (isinstance(impl, type) and issubclass(impl, cls)):
            raise TypeError(
                f"{cls.__name__}.implementation {cls.implementation!r} is not a subclass"
            )
        return impl


class Stepper:
    """A scene running in an engine: what the core's run driver needs of it, and no more.

    The driver (:class:`granflow.driver.RunDriver`) owns everything around the stepping: the
    seed, the output schedule, the trajectory file, on-the-fly profiles, checkpoints, signals,
    progress and provenance. It calls :meth:`advance` in chunks that end exactly on the steps
    where it wants an output, and between two chunks looks at the state through :meth:`frame`
    and :meth:`observables`. A subclass provides ``dt`` (the time step, tau) and ``step`` (the
    steps taken since t = 0) as attributes or properties.
    """

    dt: float
    step: int

    @property
    def time(self) -> float:
        return self.step * self.dt

    def advance(self, n_steps: int) -> None:
        """Take ``n_steps`` steps (one compiled call where the engine has one: the driver
        handles signals between calls, never inside one)."""
        raise NotImplementedError

    def build_ahead_of_time(self) -> str | None:
        """Build for later runs of this scene what the engine can compile ahead of time,
        beyond the kernel cache its first run fills (``granflow compile`` calls it after its
        step); what happened, in a few words, or None where the engine builds nothing."""
        return None

    def frame(self) -> Frame:
        """A snapshot of every particle now (flowing and fixed, the same particles in the same
        order every time); arrays the driver may keep, never views the next step changes."""
        raise NotImplementedError

    def scene_meta(self) -> SceneMeta:
        """g, sin θ, the flowing particles' diameter and mass (profiles and fits need them)."""
        raise NotImplementedError

    def observables(self) -> dict[str, float]:
        """Whole-scene numbers now, by the names of :data:`granflow.trajectory.OBSERVABLES`;
        an engine reports those it can measure (the same ones every time)."""
        return {}

    def state(self) -> dict[str, Any]:
        """Everything needed to continue exactly (engines with the ``resume`` capability):
        numpy arrays (copies, not the live state), numbers and strings by name. The driver
        stores it, engine-private, in the run file's ``/checkpoint/state``."""
        raise NotImplementedError

    def restore(self, state: Mapping[str, Any]) -> None:
        """Continue from a :meth:`state` of a stepper started from the same scene and seed."""
        raise NotImplementedError

    def describe(self) -> dict[str, Any]:
        """Scalars recorded in the run file's ``/parameters`` beside the scene (``base_top``,
        the engine's version, ...)."""
        return {}

    def progress_info(self) -> dict[str, Any]:
        """A few numbers for the progress display (``{"contacts": 311}``)."""
        return {}

    def measure_contacts(self, grid: LayerGrid, every: int = 0) -> None:
        """Start measuring the per-layer contact sums of :mod:`granflow.stress` on ``grid``
        (engines with the ``contact_stress`` capability; the driver calls it once, before the
        first :meth:`advance`, and after :meth:`restore` the sums restored from a checkpoint go
        on). ``every`` > 0 (engines with ``integrated_contact_stress``; the driver passes it
        only then): integrate them over every step whose number is a multiple of ``every``;
        else the sums of the sampled state alone."""
        raise NotImplementedError

    def contact_sums(self) -> LayerContactSums:
        """The contact sums integrated since the previous call (a snapshot of the present state,
        ``duration = 0``, when no step was taken since), and start the next interval. Their
        state belongs in :meth:`state`, so a resumed run continues them."""
        raise NotImplementedError

    def close(self) -> None:
        """Release what :meth:`Engine.start` acquired (a library instance, a child process)."""


class Engine(Plugin):
    """A simulation engine: starts a scene as a :class:`Stepper`. Capabilities name the effects
    it can simulate and what its steppers can do: ``resume`` (:meth:`Stepper.state` and
    :meth:`Stepper.restore`), ``on_the_fly_profiles``, ``whole_run`` (some scenes run in one
    piece: :meth:`whole_run`), ``contact_stress`` (:meth:`Stepper.measure_contacts`),
    ``integrated_contact_stress`` (its ``every``)."""

    #: the stepper writes files of its own (input decks, logs): the driver gives it a folder,
    #: kept as ``<output>.<engine name>`` beside the output when the stepper leaves files in it
    writes_files: ClassVar[bool] = False

    def start(self, config: StrictModel, seed: int, *, workdir: Path | None = None) -> Stepper:
        """Build the scene of ``config`` (initial placement and the like drawn from ``seed``)
        at step 0, ready to :meth:`Stepper.advance`. An engine with the ``contact_stress``
        capability also takes ``measures``, a frozenset: ``{"contact_stress"}`` when the run
        will ask its stepper to measure the contact stress (``measure_contacts``), so that it
        can build for that from the start (the built-in engine then compiles one kernel, not
        two); the run still calls ``measure_contacts``. Other engines, and engines whose
        ``start`` has no such parameter, are never passed it (:meth:`start_measuring`)."""
        raise NotImplementedError

    def start_measuring(
        self, config: StrictModel, seed: int, measures: frozenset[str], **options: Any
    ) -> Stepper:
        """:meth:`start` for a run that will measure ``measures`` (the run driver's and
        ``granflow compile``'s call): they are announced to an engine whose ``start`` takes
        them, and a ``start`` written without the parameter is called as before."""
        if measures and "measures" in inspect.signature(self.start).parameters:
            return self.start(config, seed, measures=measures, **options)
        return self.start(config, seed, **options)

    def time_step(self, config: StrictModel, seed: int = 0) -> float:
        """The time step a run of ``config`` from ``seed`` takes, found without starting it
        (dry runs; a polydisperse scene's dt may depend on the particles drawn)."""
        raise NotImplementedError

    def plan(self, config: StrictModel, seed: int = 0) -> list[str]:
        """Human-readable lines describing the scene the engine would build (``--dry-run``);
        quick: nothing is compiled or started."""
        return [f"engine {self.name}"]

    def compiles(self, config: StrictModel) -> str | None:
        """What a first run of ``config`` compiles, in words for the notice the CLI shows while
        numba compiles a kernel that is not in its cache ("the DEM kernel for effects gravity,
        ...": granflow.compile_notice); None for an engine that compiles nothing."""
        return None

    def whole_run(self, config: StrictModel) -> bool:
        """True when ``config`` runs in one piece (e.g. a child process) instead of in steps:
        then :meth:`run_whole` replaces :meth:`start`, and the run cannot be resumed."""
        return False

    def run_whole(
        self,
        config: StrictModel,
        seed: int,
        schedule: Schedule,
        *,
        workdir: Path | None,
        progress: ProgressCallback | None,
        should_stop: Callable[[], bool],
    ) -> Stepper:
        """Run the whole of ``schedule`` at once, then return a stepper that replays the
        recorded outputs (frames at the frame and sample steps, observables at theirs)."""
        raise NotImplementedError


class Reader(Plugin):
    """A trajectory reader. Capabilities name the per-particle data it can provide
    (``spin``, ``contact_stress``, ...)."""

    @classmethod
    def can_read(cls, path: Path) -> bool:
        """Cheap sniff of ``path`` (extension, first bytes). Must never raise. A class with an
        ``implementation`` asks that class."""
        impl = cls.implementation_class()
        return impl.can_read(path) if impl is not cls else False

    def frames(self, paths: Sequence[Path], config: StrictModel) -> Iterator[Frame]:
        """Yield frames in time order, one at a time, so memory stays bounded."""
        raise NotImplementedError

    def scene(self, paths: Sequence[Path], config: StrictModel) -> SceneMeta | None:
        """Scene metadata found in the files (g, sin θ, diameter, mass), if any."""
        return None


class Model(Plugin):
    """A continuum model fitted to layer profiles."""

    #: names of the parameters the model reports (``h``, ``alpha``, ...), in fit order
    parameters: ClassVar[tuple[str, ...]] = ()

    def fit(self, profiles: ProfileSet, config: StrictModel) -> FitResult:
        raise NotImplementedError

    def evaluate(
        self, result: FitResult, y, profiles: ProfileSet, config: StrictModel
    ) -> dict[str, Any]:
        """Model curves (``u``, ``omega``, ``spin_deviation``, ``n`` ...) on an arbitrary grid."""
        raise NotImplementedError


class BenchKnobs(Plugin):
    """A set of knobs of ``granflow bench``: the numerical settings of one package, each with
    its error-versus-time measurement (docs/accuracy.md). The set's ``name`` is its entry
    point's; the knobs' names are global (``granflow bench KNOB``)."""

    def knobs(self) -> Sequence[Any]:
        """The set's :class:`granflow.bench.Knob` s, in the order ``granflow bench`` runs them.
        Quick, and light to import: a knob's ``measure`` imports what it measures when it runs,
        so ``granflow bench --list`` and ``granflow plugins`` stay fast."""
        raise NotImplementedError


KINDS: dict[str, tuple[str, type[Plugin]]] = {
    "engine": ("granflow.engines", Engine),
    "reader": ("granflow.readers", Reader),
    "model": ("granflow.models", Model),
    "bench_knobs": ("granflow.bench_knobs", BenchKnobs),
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


@functools.cache
def _installed_entry_points() -> EntryPoints:
    """Every installed entry point, read once (each ``entry_points(group=...)`` reads every
    installed distribution's list again)."""
    return entry_points()


def _entry_points(group: str) -> tuple[EntryPoint, ...]:
    return tuple(_installed_entry_points().select(group=group))


def _package(ep: EntryPoint) -> tuple[str, str]:
    """(name, version) of the distribution that installed ``ep``."""
    return _distribution_package(ep.dist) if ep.dist is not None else ("?", "?")


@functools.cache
def _distribution_package(dist) -> tuple[str, str]:
    """(name, version) of ``dist``: its metadata file is parsed once per distribution, not once
    per entry point (granflow's own 12 share one)."""
    metadata = dist.metadata
    return metadata["Name"], metadata["Version"]


@functools.cache
def _load_group(kind: str) -> tuple[dict[str, type[Plugin]], tuple[PluginInfo, ...]]:
    """Load every entry point of one kind, once. A plugin that fails to import is reported with
    a warning and skipped, so one broken third-party package never breaks the others."""
    group, base = KINDS[kind]
    loaded: dict[str, type[Plugin]] = {}
    infos: list[PluginInfo] = []
    for ep in _entry_points(group):
        package, version = _package(ep)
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


@functools.cache
def _load_one(kind: str, name: str) -> type[Plugin] | None:
    """The plugin ``name`` alone when exactly one entry point has that name and it loads, else
    None (then the whole group is discovered, with its warnings): a command that names its
    plugin does not import every other one at start-up."""
    group, base = KINDS[kind]
    matches = [ep for ep in _entry_points(group) if ep.name == name]
    if len(matches) != 1:
        return None
    try:
        obj = matches[0].load()
    except Exception:  # reported by the full discovery
        return None
    return obj if isinstance(obj, type) and issubclass(obj, base) else None


def get(kind: str, name: str) -> type[Plugin]:
    """The plugin class ``name`` of ``kind``, or a :class:`PluginNotFoundError` listing what is
    installed."""
    if kind in KINDS and (only := _load_one(kind, name)) is not None:
        return only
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


def installed_as(plugin: type[Plugin]) -> tuple[str, str, str] | None:
    """``(kind, package, version)`` of the entry point ``plugin`` was loaded through, or None
    for a class no entry point gave. Loads nothing: only entry points whose module is imported
    already can have given it (provenance records the plugins a run used without importing
    every installed one)."""
    for kind, (group, base) in KINDS.items():
        if not (isinstance(plugin, type) and issubclass(plugin, base)):
            continue
        for ep in _entry_points(group):
            if ep.name == plugin.name and _gave(_imported_value(ep), plugin):
                return (kind, *_package(ep))
    return None


def _gave(value: Any, plugin: type[Plugin]) -> bool:
    """``plugin`` is the entry point's class ``value`` or (the type of an instance of a class
    with an ``implementation``) that class's implementation, imported already."""
    if value is plugin:
        return True
    return (
        isinstance(value, type)
        and issubclass(value, Plugin)
        and bool(value.implementation)
        and value.implementation.partition(":")[0] in sys.modules
        and value.implementation_class() is plugin
    )


def _imported_value(ep: EntryPoint) -> Any:
    """What ``ep.load()`` would give, if its module is imported already; else None."""
    value = sys.modules.get(ep.module)
    if value is None:
        return None
    for attr in filter(None, (ep.attr or "").split(".")):
        value = getattr(value, attr, None)
    return value


def clear_cache() -> None:
    """Forget discovered plugins (tests that install fake entry points call this)."""
    _installed_entry_points.cache_clear()
    _distribution_package.cache_clear()
    _load_group.cache_clear()
    _load_one.cache_clear()


def resolve_plugin_section(
    kind: str, section: Mapping[str, Any], *, source: str, prefix: str
) -> tuple[type[Plugin], StrictModel]:
    """Stage two of config validation: ``section["kind"]`` picks a plugin of ``kind``; its
    ``Config`` validates the rest of the section. Returns the plugin class and its validated
    config; a missing or unknown ``kind`` is a :class:`ConfigError` listing what is installed."""
    if not isinstance(section, Mapping):
        raise ConfigError(f"expected a table, got {section!r}", source=source, key=prefix)
    name = section.get("kind")
    if not isinstance(name, str):
        installed = ", ".join(sorted(available(kind))) or "none"
        raise ConfigError(
            f"missing 'kind' (which {kind} plugin to use); installed: {installed}",
            source=source,
            key=f"{prefix}.kind",
        )
    try:
        cls = get(kind, name)
    except PluginNotFoundError as exc:
        raise ConfigError(str(exc), source=source, key=f"{prefix}.kind") from None
    from granflow.config import validate

    body = {k: v for k, v in section.items() if k != "kind"}
    return cls, validate(cls.Config, body, source=source, prefix=prefix)
