"""The bench framework: knobs, their measurements, the registry of knobs, running them.

A knob module registers its knobs with :func:`register` when it is imported. The core's knobs
are the modules :mod:`granflow.bench.knobs` lists; a plugin brings its own through an entry
point in the group ``granflow.bench_knobs`` naming a module (``dem = "granflow_dem.knobs"``),
loaded the first time the knobs are asked for (:func:`load_knobs`), so the bench measures a
plugin's internals without the core importing them.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

# the progress reporter under another name: `report` is this package's submodule
# (granflow.bench.report), and importing it would otherwise overwrite the function
from granflow.progress import ProgressCallback
from granflow.progress import report as _progress


@dataclass
class Measurement:
    setting: float
    error: float  # against the knob's reference, in the knob's error unit
    seconds: float  # wall time this setting costs (per the knob's time unit)
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass
class KnobResult:
    knob: str
    description: str
    setting_label: str
    error_label: str
    time_label: str
    default: float
    rows: list[Measurement]
    #: "error" if the error must fall as the setting grows, "-error" if it must rise,
    #: None when the knob trades time only (errors at round-off level)
    monotone: str | None
    notes: list[str] = field(default_factory=list)

    @property
    def default_row(self) -> Measurement | None:
        return next((r for r in self.rows if r.setting == self.default), None)

    def relative_cost(self, row: Measurement) -> float:
        d = self.default_row
        return row.seconds / d.seconds if d is not None and d.seconds > 0 else float("nan")

    def to_json(self) -> dict[str, Any]:
        out = asdict(self)
        out["rows"] = [{**asdict(r), "relative_cost": self.relative_cost(r)} for r in self.rows]
        return out


@dataclass(frozen=True)
class Knob:
    name: str
    description: str
    setting_label: str
    error_label: str
    time_label: str
    default: float
    quick_settings: tuple[float, ...]
    full_settings: tuple[float, ...]
    #: measure(settings, quick) -> rows, one per setting, same order
    measure: Callable[[Sequence[float], bool], list[Measurement]]
    monotone: str | None = "error"
    #: tolerance for the monotonicity check: errors within this factor count as equal (noise)
    slack: float = 1.0
    notes: tuple[str, ...] = ()


KNOBS: dict[str, Knob] = {}
#: the entry-point group of plugins' knob modules
ENTRY_POINT_GROUP = "granflow.bench_knobs"


def load_knobs() -> dict[str, Knob]:
    """Import the core's knob modules and every plugin's (entry points of
    :data:`ENTRY_POINT_GROUP`), once; a plugin's module that fails to import is skipped with a
    warning, as a plugin that fails to load is."""
    import importlib
    import warnings
    from importlib.metadata import entry_points

    importlib.import_module("granflow.bench.knobs")
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.value in _LOADED:
            continue
        _LOADED.add(ep.value)
        try:
            importlib.import_module(ep.value)
        except Exception as exc:  # third-party code must not break the bench
            warnings.warn(
                f"granflow bench knobs {ep.name!r} ({ep.value}) failed to load "
                f"({type(exc).__name__}: {exc}); they are skipped",
                RuntimeWarning,
                stacklevel=2,
            )
    return KNOBS


_LOADED: set[str] = set()


def register(knob: Knob) -> Knob:
    if knob.name in KNOBS:
        raise ValueError(f"knob {knob.name!r} registered twice")
    if knob.default not in knob.quick_settings or knob.default not in knob.full_settings:
        raise ValueError(f"knob {knob.name!r}: the default must be among the measured settings")
    KNOBS[knob.name] = knob
    return knob


def monotonicity_violations(result: KnobResult, slack: float = 1.0) -> list[str]:
    """Where a curve that must be monotone is not (beyond ``slack``, a factor for noise)."""
    if result.monotone is None:
        return []
    rows = sorted(result.rows, key=lambda r: r.setting)
    sign = 1 if result.monotone == "error" else -1
    problems = []
    for a, b in zip(rows, rows[1:], strict=False):
        # error must not grow (sign=1) / shrink (sign=-1) when the setting grows
        grows = b.error > a.error * slack if sign == 1 else b.error * slack < a.error
        if grows:
            problems.append(
                f"{result.knob}: error {'rose' if sign == 1 else 'fell'} from {a.error:.3g} at "
                f"{result.setting_label} = {a.setting:g} to {b.error:.3g} at {b.setting:g}"
            )
    return problems


def run(
    names: Sequence[str] | None = None,
    *,
    quick: bool = False,
    progress: ProgressCallback | None = None,
) -> list[KnobResult]:
    """Measure the named knobs (all when ``names`` is empty)."""
    from granflow.errors import ConfigError

    load_knobs()
    names = list(names or KNOBS)
    unknown = [n for n in names if n not in KNOBS]
    if unknown:
        raise ConfigError(
            f"unknown knob(s) {', '.join(unknown)}; knobs: {', '.join(sorted(KNOBS))}",
            source="KNOBS",
        )
    results = []
    for i, name in enumerate(names):
        knob = KNOBS[name]
        _progress(progress, "bench", i, len(names), unit="knobs", info={"knob": name})
        settings = knob.quick_settings if quick else knob.full_settings
        rows = knob.measure(settings, quick)
        results.append(
            KnobResult(
                knob=name,
                description=knob.description,
                setting_label=knob.setting_label,
                error_label=knob.error_label,
                time_label=knob.time_label,
                default=knob.default,
                rows=rows,
                monotone=knob.monotone,
                notes=list(knob.notes),
            )
        )
    _progress(progress, "bench", len(names), len(names), unit="knobs")
    return results
