"""Fit several models on the same profiles and compare them: the work behind
``granflow compare-models`` and the comparison stage of ``granflow reproduce``.

The command prints; this module only computes, draws and returns.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from granflow.data import FitResult, ProfileSet

#: parameters shown in the comparison table, in order
SHOWN = ("alpha", "beta", "mu_over_rho0", "domega0", "omega0", "u0")
KINETIC_LABEL = "micropolar (kinetic α, β)"
STYLES = {
    "navier-stokes": {"color": "tab:blue", "ls": "-.", "lw": 1.4},
    "micropolar": {"color": "tab:red", "ls": "-", "lw": 1.6},
    KINETIC_LABEL: {"color": "tab:green", "ls": ":", "lw": 1.6},
}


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
    notes: list[str] = field(default_factory=list)  # e.g. a series order that could not be drawn

    @property
    def best(self) -> ModelFit:
        return min(self.fits, key=lambda f: f.aic)

    def fit(self, label: str) -> ModelFit | None:
        return next((f for f in self.fits if f.label == label), None)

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


def finite(obj):
    """JSON-safe copy: NaN and inf become null."""
    if isinstance(obj, dict):
        return {k: finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite(v) for v in obj]
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def compare(
    profiles: ProfileSet,
    chosen: Sequence[tuple[str, type, Any]],
    *,
    kinetic: bool = True,
    figures_dir: str | Path | None = None,
    on_fit: Callable[[str], None] | None = None,
) -> Comparison:
    """Fit the density and every ``(name, plugin class, config)`` in ``chosen``; for the
    micropolar model with fitted parameters also the paper's kinetic estimates of α and β.
    Figures (PNG and PDF) go to ``figures_dir`` when given."""
    from granflow_model_density import DensityConfig, DensityModel

    from granflow.fitting import information_criteria

    first_cfg = chosen[0][2]
    density = DensityModel().fit(
        profiles,
        DensityConfig(
            weights=getattr(first_cfg, "weights", "stderr"),
            y_max=getattr(first_cfg, "density_y_max", None),
        ),
    )
    fits: list[ModelFit] = []
    for name, cls, cfg in chosen:
        model = cls()
        if on_fit:
            on_fit(name)
        fits.append(ModelFit(name, model, cfg, model.fit(profiles, cfg)))
        if name == "micropolar" and kinetic and getattr(cfg, "parameters", "") == "fitted":
            kcfg = cfg.model_copy(update={"parameters": "kinetic"})
            if on_fit:
                on_fit(KINETIC_LABEL)
            fits.append(ModelFit(KINETIC_LABEL, model, kcfg, model.fit(profiles, kcfg)))
    for f in fits:
        r = f.result
        n = r.info.get("n_data", r.dof + len(r.free))
        f.aic, f.bic = information_criteria(r.chi2, len(r.free), n)
    result = Comparison(profiles, density, fits)
    if figures_dir is not None:
        result.figures = draw(result, figures_dir)
    return result


def draw(cmp: Comparison, directory: str | Path) -> list[Path]:
    """The paper's Fig. 1(a) and 1(b), u(y) and n(y): curves on a fine grid, the K = 1…5
    series of the micropolar fit dashed."""
    from granflow_model_density import DensityConfig, DensityModel

    from granflow.figures import Curve, comparison_figures

    ps = cmp.profiles
    grid = np.linspace(0.0, float(np.nanmax(ps.y)) + 0.5, 400)
    curves, series = [], []
    for f in cmp.fits:
        values = f.model.evaluate(f.result, grid, ps, f.config)
        style = STYLES.get(f.label, {"lw": 1.2})
        curves.append(Curve(f"{f.label} (χ²/dof {f.result.chi2_dof:.3g})", grid, values, style))
        if f.label != "micropolar":
            continue
        for K in range(1, 6):
            kcfg = f.config.model_copy(update={"series_order": K, "solver": "series"})
            try:
                sv = f.model.evaluate(f.result, grid, ps, kcfg)
            except Exception as exc:  # the finite series is an illustration only
                cmp.notes.append(f"series K={K} not drawn: {exc}")
                continue
            shade = 0.75 - 0.13 * K
            series.append(
                Curve(
                    f"series K={K}" if K in (1, 5) else "_nolegend_",
                    grid,
                    {"omega": sv["omega"]},
                    {"color": (1.0, shade, shade), "ls": "--", "lw": 1.0},
                )
            )
    h = cmp.density.parameters["h"][0]
    dens_curve = Curve(
        f"n0 exp(-y/h), h = {h:.3g}",
        grid,
        DensityModel().evaluate(cmp.density, grid, ps, DensityConfig()),
        {"color": "tab:purple", "lw": 1.4},
    )
    return comparison_figures(ps, curves, series, dens_curve, directory)
