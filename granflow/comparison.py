"""Fit several models on the same profiles and compare them: the work behind
``granflow compare-models`` and the comparison stage of ``granflow reproduce``.

The density fit (core, :mod:`granflow.density`) runs once and every flow model takes h from it.
What a model adds to a comparison it says itself, through optional methods of its plugin (no
model is named here):

- ``comparison_variants(config) -> [(label, config), ...]``: further fits beside it (the
  micropolar model: the paper's kinetic estimates of α and β);
- ``illustrations(result, y, profiles, config) -> (curves, notes)``: extra curves for the
  figures (the micropolar model: the paper's finite series K = 1…5), and notes on what was
  not drawn;
- ``chi2_map(result, profiles, config, density=, points=) -> dict | None``: a χ² map over two
  parameters with the others profiled out (the micropolar model: the α–β valley).

The command prints; this module only computes, draws and returns.
"""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from granflow.data import FitResult, ProfileSet

#: line styles of the fits, in order
PALETTE = (
    {"color": "tab:blue", "ls": "-.", "lw": 1.4},
    {"color": "tab:red", "ls": "-", "lw": 1.6},
    {"color": "tab:green", "ls": ":", "lw": 1.6},
    {"color": "tab:orange", "ls": "--", "lw": 1.4},
    {"color": "tab:brown", "ls": "-", "lw": 1.2},
)


@dataclass
class ModelFit:
    label: str
    model: Any  # the plugin instance
    config: Any  # its validated Config
    result: FitResult
    aic: float = math.nan
    bic: float = math.nan


@dataclass
class Comparison:
    profiles: ProfileSet
    density: FitResult
    fits: list[ModelFit]
    figures: list[Path] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)  # e.g. a series that could not be drawn
    maps: dict[str, dict[str, Any]] = field(default_factory=dict)  # label -> chi2 map

    @property
    def best(self) -> ModelFit:
        return min(self.fits, key=lambda f: f.aic)

    def fit(self, label: str) -> ModelFit | None:
        return next((f for f in self.fits if f.label == label), None)

    def shown_parameters(self) -> list[str]:
        """Parameter names for a table, in the models' own order (each model's
        ``parameters``), followed by any others the fits report."""
        names: list[str] = []
        for f in self.fits:
            for n in getattr(f.model, "parameters", ()):
                if n in f.result.parameters and n not in names:
                    names.append(n)
        return names

    def summary(self) -> list[dict[str, Any]]:
        """JSON-safe records, one per fit (NaN and inf become null)."""
        out = []
        for f in self.fits:
            r = f.result
            out.append(
                finite(
                    {
                        **r.to_json(),
                        "label": f.label,
                        "aic": f.aic,
                        "bic": f.bic,
                        "runs_test": dict(r.info.get("runs_test", {})),
                        "free": list(r.free),
                    }
                )
            )
        return out

    def map_records(self) -> dict[str, Any]:
        """The χ² maps as JSON-safe lists."""
        return {label: finite(jsonable(m)) for label, m in self.maps.items()}


def finite(obj):
    """JSON-safe copy: NaN and inf become null."""
    if isinstance(obj, dict):
        return {k: finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def jsonable(obj, *, max_array: int | None = None):
    """Plain Python containers and numbers for JSON: arrays become lists (or, beyond
    ``max_array`` elements, a placeholder naming their shape); anything else unknown a str."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v, max_array=max_array) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v, max_array=max_array) for v in obj]
    if isinstance(obj, np.ndarray):
        if max_array is not None and obj.size > max_array:
            return f"array{obj.shape}"
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, (str, int, float, bool)) or obj is None:
        return obj
    return str(obj)


def takes_density(model) -> bool:
    """Whether ``model.fit`` takes a density fit (the flow models do; the density model and a
    third-party model of, say, u alone need not)."""
    return "density" in inspect.signature(model.fit).parameters


def fit_with_density(model, profiles: ProfileSet, config, density: FitResult | None) -> FitResult:
    """``model.fit``, handing it the comparison's density fit when its ``fit`` takes one."""
    if density is not None and takes_density(model):
        return model.fit(profiles, config, density=density)
    return model.fit(profiles, config)


def density_for(profiles: ProfileSet, config) -> FitResult:
    """The density fit a model config asks for (``config.density_settings()`` when it has it,
    else the defaults with the config's weights)."""
    from granflow.density import DensitySettings, fit_density

    if hasattr(config, "density_settings"):
        return fit_density(profiles, config.density_settings())
    return fit_density(profiles, DensitySettings(weights=getattr(config, "weights", "stderr")))


def compare(
    profiles: ProfileSet,
    chosen: Sequence[tuple[str, type, Any]],
    *,
    variants: bool = True,
    maps: bool = True,
    figures_dir: str | Path | None = None,
    on_fit: Callable[[str], None] | None = None,
    density: FitResult | None = None,
) -> Comparison:
    """Fit the density (once, with the first model's density settings, unless ``density`` is
    given) and every ``(name, plugin class, config)`` in ``chosen`` with it, plus each model's
    comparison variants; the models' χ² maps when ``maps``. Figures (PNG and PDF) go to
    ``figures_dir`` when given."""
    from granflow.fitting import information_criteria

    if density is None:
        density = density_for(profiles, chosen[0][2])
    fits: list[ModelFit] = []
    for name, cls, cfg in chosen:
        model = cls()
        if on_fit:
            on_fit(name)
        fits.append(ModelFit(name, model, cfg, fit_with_density(model, profiles, cfg, density)))
        if not variants:
            continue
        for label, vcfg in getattr(model, "comparison_variants", lambda c: [])(cfg):
            if on_fit:
                on_fit(label)
            fits.append(
                ModelFit(label, model, vcfg, fit_with_density(model, profiles, vcfg, density))
            )
    for f in fits:
        r = f.result
        n = r.info.get("n_data", r.dof + len(r.free))
        f.aic, f.bic = information_criteria(r.chi2, len(r.free), n)
    result = Comparison(profiles, density, fits)
    if figures_dir is not None:  # before the maps, which a figure worker may overlap
        result.figures = draw_profiles(result, figures_dir)
    if maps:
        for f in fits:
            draw_map = getattr(f.model, "chi2_map", None)
            if draw_map is None:
                continue
            if on_fit:
                on_fit(f"{f.label}: chi2 map")
            m = draw_map(f.result, profiles, f.config, density=density)
            if m is not None:
                result.maps[f.label] = m
    if figures_dir is not None:
        result.figures += draw_maps(result, figures_dir)
    return result


def draw_maps(cmp: Comparison, directory: str | Path) -> list[Path]:
    """Each model's χ² map over α and β, with its Δχ² contours."""
    from granflow.figures import map_figure, save

    paths = []
    for label, m in cmp.maps.items():
        stem = "alpha_beta_map" if len(cmp.maps) == 1 else f"chi2_map_{_slug(label)}"
        paths += save(map_figure(m, title=f"{label}: profile χ² over α, β"), directory, stem)
    return paths


def draw_profiles(cmp: Comparison, directory: str | Path) -> list[Path]:
    """The paper's Fig. 1(a) and 1(b), u(y) and n(y): each model as the profiler measured it
    (a segment across each layer) and its point values on a fine grid (a thin line), plus
    what the models add (``illustrations``)."""
    from granflow.figures import Curve, comparison_figures

    ps = cmp.profiles
    top = float(np.nanmax(ps.y)) + 0.5 * float(ps.layer_width if ps.layer_width > 0 else 1.0)
    grid = np.linspace(0.0, top, 400)
    curves, series = [], []
    for i, f in enumerate(cmp.fits):
        values = f.model.evaluate(f.result, grid, ps, f.config)
        style = PALETTE[i % len(PALETTE)]
        curves.append(
            Curve(
                f"{f.label}: χ²/dof = {f.result.chi2_dof:.3g}",
                grid,
                values,
                style,
                measured=dict(f.result.curves),
            )
        )
        illustrate = getattr(f.model, "illustrations", None)
        if illustrate is None or f.label != f.model.name:
            continue
        extra, notes = illustrate(f.result, grid, ps, f.config)
        cmp.notes.extend(notes)
        for k, (label, vals) in enumerate(extra):
            shade = 0.75 - 0.13 * (k + 1)
            first_or_last = k in (0, len(extra) - 1)
            series.append(
                Curve(
                    label if first_or_last else "_nolegend_",
                    grid,
                    vals,
                    {"color": (1.0, shade, shade), "ls": "--", "lw": 1.0},
                )
            )
    h = cmp.density.parameters["h"][0]
    n0 = cmp.density.parameters["n0"][0]
    dens_curve = Curve(
        f"n0 exp(-y/h), h = {h:.3g}: χ²/dof = {cmp.density.chi2_dof:.3g}",
        grid,
        {"n": n0 * np.exp(-grid / h)},
        {"color": "tab:purple", "lw": 1.4},
        measured={"n": np.asarray(cmp.density.curves.get("n", np.full(ps.y.size, np.nan)))},
    )
    return comparison_figures(ps, curves, series, dens_curve, directory)


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in text).strip("_")
