"""The bench framework: knobs, their measurements, the installed knobs, running them.

Knobs come in sets, one per package, through the registry's plugin kind ``bench_knobs``
(:class:`granflow.plugin.BenchKnobs`, entry-point group ``granflow.bench_knobs``): the core's
own set ``granflow`` (:mod:`granflow.bench.knobs`) is registered exactly as a plugin's
(``dem = "granflow_dem.bench_knobs:DEMKnobs"``), so each knob is measured in the package whose
internals it needs and the core imports none of them. :func:`load_knobs` discovers them once.
"""

from __future__ import annotations

import functools
import warnings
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


def load_knobs() -> dict[str, Knob]:
    """Every installed knob by name, in the order ``granflow bench`` runs them: the sets by
    name, each set's knobs in its own order. Discovered once (:func:`clear_cache` forgets)."""
    return dict(_discover()[0])


@functools.cache
def _discover() -> tuple[dict[str, Knob], tuple[str, ...]]:
    """The knobs of every set that loads. A set that fails, a knob that is not a
    :class:`Knob` or whose default is not among its settings, and a second knob of one name
    are skipped with a warning, as a plugin that fails to load is: one broken package never
    breaks the bench. Returns the knobs and the names of the sets."""
    from granflow.plugin import available

    knobs: dict[str, Knob] = {}
    owner: dict[str, str] = {}
    sets = sorted(available("bench_knobs").items())
    for set_name, cls in sets:
        try:
            found = list(cls().knobs())
        except Exception as exc:  # third-party code must not break the bench
            _skip(f"the bench knobs of {set_name!r} failed to load ({type(exc).__name__}: {exc})")
            continue
        for knob in found:
            problem = _knob_problem(knob)
            if problem is None and knob.name in knobs:
                problem = f"the name is taken by a knob of {owner[knob.name]!r}"
            if problem is not None:
                label = getattr(knob, "name", repr(knob))
                _skip(f"bench knob {label!r} of {set_name!r}: {problem}")
                continue
            knobs[knob.name] = knob
            owner[knob.name] = set_name
    return knobs, tuple(name for name, _ in sets)


def _knob_problem(knob: object) -> str | None:
    if not isinstance(knob, Knob):
        return f"{type(knob).__name__} is not a granflow.bench.Knob"
    if knob.default not in knob.quick_settings or knob.default not in knob.full_settings:
        return "the default must be among the measured settings (quick and full)"
    if knob.monotone not in ("error", "-error", None):
        return f"monotone = {knob.monotone!r}; expected 'error', '-error' or None"
    return None


def _skip(message: str) -> None:
    warnings.warn(f"{message}; it is skipped", RuntimeWarning, stacklevel=3)


def clear_cache() -> None:
    """Forget the discovered knobs (tests that install fake entry points call this, with
    :func:`granflow.plugin.clear_cache`)."""
    _discover.cache_clear()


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

    knobs, sets = _discover()
    names = list(names or knobs)
    unknown = [n for n in names if n not in knobs]
    if unknown:
        raise ConfigError(
            f"unknown knob(s) {', '.join(unknown)}; knobs: {', '.join(sorted(knobs)) or 'none'} "
            f"(from the installed bench_knobs plugins: {', '.join(sets) or 'none'})",
            source="KNOBS",
        )
    results = []
    for i, name in enumerate(names):
        knob = knobs[name]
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
