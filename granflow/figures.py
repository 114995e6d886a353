"""Figures of profiles and fitted models (matplotlib, Agg, no global pyplot state).

Each figure function takes the profiles and a list of :class:`Curve` and returns a matplotlib
``Figure``; :func:`save` writes PNG and PDF atomically. ``granflow compare-models`` draws:

- ``spin``: the paper's Fig. 1(a), ω(y) with error bars, the fitted models, the finite series
  K = 1…5 dashed where it converges;
- ``spin_deviation``: Fig. 1(b), ½(∇×v)_z − ω;
- ``velocity``: u(y);
- ``density``: n(y) on a log axis with the exponential fit;
- ``alpha_beta_map``: the profile χ² over α and β with its Δχ² contours.

A model is drawn twice: as the profiler would measure it (a short segment across each layer,
what the fit compares with the data) and as its point values (a thin line). The y-limits come
from the data, never from the curves: a model far off the data leaves the frame rather than
squashing the data into a line.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from granflow.atomic import atomic_output
from granflow.data import ProfileSet

FORMATS = ("png", "pdf")
#: the PNGs' resolution (dots per inch)
DPI = 150
#: Δχ² of the 68.3 %, 95.4 % and 99.73 % regions for two parameters
MAP_LEVELS = (2.30, 6.18, 11.8)


@dataclass
class Curve:
    """One model: ``values`` maps field name -> array over ``y`` (point values on a fine grid);
    ``measured`` maps field name -> its layer values on the profile's grid, as the profiler
    measures them (NaN where not modelled)."""

    label: str
    y: np.ndarray
    values: dict[str, np.ndarray]
    style: dict[str, Any] = field(default_factory=dict)
    measured: dict[str, np.ndarray] = field(default_factory=dict)


def _figure(width: float = 5.0, height: float = 3.8):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _data(profiles: ProfileSet, name: str):
    f = profiles.fields[name]
    ok = profiles.valid(name)
    err = np.where(np.isfinite(f.stderr), f.stderr, 0.0)
    return np.asarray(profiles.y)[ok], np.asarray(f.mean)[ok], err[ok]


def spin_deviation_data(profiles: ProfileSet, *, y_min: float = 0.0):
    """½(∇×v)_z − ω = −½ du/dy − ω from the layers with y ≥ y_min, by the profiler's own
    finite differences over those layers (``granflow.profiling.spin_deviation``): the same
    stencil the fits' forward model applies to the model, so data and model are measured
    alike (the stored field's first layer differences across y = 0, below the models' domain).
    Errors from the profile's covariance of u and ω where it has one. Returns (y, value, err,
    label) or None."""
    from granflow.profiling import spin_deviation

    if "u" not in profiles.fields or "omega" not in profiles.fields:
        return None
    y = np.asarray(profiles.y, float)
    keep = y >= y_min

    def masked(name: str):
        from granflow.data import Field

        f = profiles.fields[name]
        return Field(
            np.where(keep, f.mean, np.nan), np.where(keep, f.stderr, np.nan),
            np.where(keep, f.count, 0.0), f.units, f.long_name,
        )  # fmt: skip

    width = float(profiles.layer_width) if profiles.layer_width > 0 else 1.0
    sd = spin_deviation(masked("u"), masked("omega"), width, covariance=profiles.covariance)
    ok = np.isfinite(sd.mean)
    if not ok.any():
        return None
    err = np.where(np.isfinite(sd.stderr), sd.stderr, 0.0)
    return y[ok], sd.mean[ok], err[ok], f"data (−½ du/dy − ω, layers y ≥ {y_min:g})"


def _errorbars(ax, y, v, e, label="data", *, fitted_from: float | None = 0.0):
    """Data with error bars; layers below ``fitted_from`` (the flow models' domain starts at
    y = 0) are drawn open: they are data no model here describes, not fitted."""
    y, v, e = (np.asarray(a, float) for a in (y, v, e))
    inside = np.ones(y.size, bool) if fitted_from is None else y >= fitted_from
    ax.errorbar(
        y[inside], v[inside], yerr=e[inside], fmt="o", ms=4, color="black", ecolor="0.4",
        capsize=2, label=label, zorder=5,
    )  # fmt: skip
    if (~inside).any():
        ax.errorbar(
            y[~inside], v[~inside], yerr=e[~inside], fmt="o", ms=4, mfc="white", color="black",
            ecolor="0.4", capsize=2, label=f"not fitted (y < {fitted_from:g})", zorder=5,
        )  # fmt: skip


def _limits_from_data(ax, values: np.ndarray, errors: np.ndarray, *, margin: float = 0.12):
    """y-limits that hold every data point with its error bar, plus a margin."""
    v = np.asarray(values, float)
    e = np.asarray(errors, float)
    ok = np.isfinite(v)
    if not ok.any():
        return
    lo = float(np.min(v[ok] - e[ok]))
    hi = float(np.max(v[ok] + e[ok]))
    pad = margin * (hi - lo) if hi > lo else max(abs(hi), 1.0) * 0.1
    ax.set_ylim(lo - pad, hi + pad)


def _curves(ax, curves: Sequence[Curve], name: str, profiles: ProfileSet | None = None):
    """Each model's point values (thin line) and, where given, its measured layer values
    (segments across the layers, labelled)."""
    width = profiles.layer_width if profiles is not None else 1.0
    for c in curves:
        if name not in c.values:
            continue
        measured = c.measured.get(name) if profiles is not None else None
        if measured is not None and np.isfinite(measured).any():
            style = dict(c.style)
            ax.plot(c.y, c.values[name], label="_nolegend_", alpha=0.45,
                    **{**style, "lw": 0.8})  # fmt: skip
            y = np.asarray(profiles.y, float)
            ok = np.isfinite(measured)
            xs = np.column_stack(
                [y[ok] - 0.5 * width, y[ok] + 0.5 * width, np.full(ok.sum(), np.nan)]
            )
            ys = np.column_stack([measured[ok], measured[ok], np.full(ok.sum(), np.nan)])
            ax.plot(xs.ravel(), ys.ravel(), label=c.label,
                    **{**style, "ls": "-", "lw": style.get("lw", 1.4) + 0.6})  # fmt: skip
        else:
            ax.plot(c.y, c.values[name], label=c.label, **c.style)


def _legend(ax):
    handles, labels = ax.get_legend_handles_labels()
    if handles:
        ax.legend(fontsize=7, frameon=False)


def spin_figure(profiles: ProfileSet, curves: Sequence[Curve], series: Sequence[Curve] = ()):
    """Fig. 1(a): ω(y)."""
    fig = _figure()
    ax = fig.add_subplot()
    if "omega" in profiles.fields:
        y, v, e = _data(profiles, "omega")
        _errorbars(ax, y, v, e)
    _curves(ax, series, "omega")
    _curves(ax, curves, "omega", profiles)
    ax.axhline(0, color="0.8", lw=0.8, zorder=0)
    if "omega" in profiles.fields:
        _limits_from_data(ax, v, e)
    ax.set_xlabel(r"$y/\sigma$")
    ax.set_ylabel(r"$\omega\ [1/\tau]$")
    ax.set_title(r"spin $\omega(y)$ (paper Fig. 1a)")
    _legend(ax)
    return fig


def spin_deviation_figure(profiles: ProfileSet, curves: Sequence[Curve]):
    """Fig. 1(b): ½(∇×v)_z − ω."""
    fig = _figure()
    ax = fig.add_subplot()
    data = spin_deviation_data(profiles)
    if data is not None:
        y, v, e, label = data
        _errorbars(ax, y, v, e, label)
    _curves(ax, curves, "spin_deviation", profiles)
    ax.axhline(0, color="0.8", lw=0.8, zorder=0)
    if data is not None:
        _limits_from_data(ax, v, e)
    ax.set_xlabel(r"$y/\sigma$")
    ax.set_ylabel(r"$\frac{1}{2}(\nabla\times v)_z - \omega\ [1/\tau]$")
    ax.set_title(r"$\frac{1}{2}(\nabla\times v)_z - \omega$ (paper Fig. 1b)")
    _legend(ax)
    return fig


def velocity_figure(profiles: ProfileSet, curves: Sequence[Curve]):
    fig = _figure()
    ax = fig.add_subplot()
    if "u" in profiles.fields:
        y, v, e = _data(profiles, "u")
        _errorbars(ax, y, v, e)
    _curves(ax, curves, "u", profiles)
    if "u" in profiles.fields:
        _limits_from_data(ax, v, e)
    ax.set_xlabel(r"$y/\sigma$")
    ax.set_ylabel(r"$u\ [\sigma/\tau]$")
    ax.set_title("down-slope velocity u(y)")
    _legend(ax)
    return fig


def temperature_figure(profiles: ProfileSet, t_bar: tuple[float, float] | None = None):
    """T(y) with error bars, and the mean temperature T̄ = m g cosθ h of the density fit."""
    fig = _figure()
    ax = fig.add_subplot()
    if "T" in profiles.fields:
        y, v, e = _data(profiles, "T")
        _errorbars(ax, y, v, e, fitted_from=None)
    if t_bar is not None:
        T, dT = t_bar
        ax.axhline(
            T, color="tab:purple", lw=1.4, label=rf"$\bar T = mg\cos\theta\,h$ = {T:.3g} ± {dT:.2g}"
        )
        if np.isfinite(dT) and dT > 0:
            ax.axhspan(T - dT, T + dT, color="tab:purple", alpha=0.12, lw=0)
    if "T" in profiles.fields:
        _limits_from_data(ax, np.append(v, t_bar[0] if t_bar else np.nan), np.append(e, 0.0))
    ax.set_xlabel(r"$y/\sigma$")
    ax.set_ylabel(r"$T\ [m\sigma^2/\tau^2]$")
    ax.set_title("granular temperature T(y)")
    _legend(ax)
    return fig


def density_figure(profiles: ProfileSet, fit_curve: Curve | None):
    fig = _figure()
    ax = fig.add_subplot()
    if "n" in profiles.fields:
        y, v, e = _data(profiles, "n")
        pos = v > 0
        # log axis: draw the lower bar no further than the point's own tenth
        lower = np.minimum(e[pos], 0.9 * v[pos])
        for part, style, label in (
            (y[pos] >= 0, {}, "data"),
            (y[pos] < 0, {"mfc": "white"}, "not fitted (y < 0)"),
        ):
            if part.any():
                ax.errorbar(
                    y[pos][part], v[pos][part], yerr=[lower[part], e[pos][part]], fmt="o", ms=4,
                    color="black", ecolor="0.4", capsize=2, label=label, zorder=5, **style,
                )  # fmt: skip
    if fit_curve is not None:
        _curves(ax, [fit_curve], "n", profiles)
    ax.set_yscale("log")
    if "n" in profiles.fields and pos.any():
        lo, hi = float(np.min(v[pos] - lower)), float(np.max(v[pos] + e[pos]))
        ax.set_ylim(lo / 1.5, hi * 1.5)
    ax.set_xlabel(r"$y/\sigma$")
    ax.set_ylabel(r"$n\ [\sigma^{-2}]$")
    ax.set_title(r"number density, $n_0\,e^{-y/h}$ fit")
    _legend(ax)
    return fig


def map_figure(m: dict[str, Any], *, title: str):
    """Δχ² over log α × log β (the other parameters profiled out): filled Δχ² up to 3× the
    last contour, the 68.3/95.4/99.73 % contours (Δχ² = 2.30, 6.18, 11.8, times the error
    scale² of a rejected fit), the best fit, the paper's point and the kinetic estimate."""
    fig = _figure(5.2, 4.2)
    ax = fig.add_subplot()
    a, b = np.asarray(m["alpha"], float), np.asarray(m["beta"], float)
    chi2 = np.asarray(m["chi2"], float)
    scale = float(m.get("scale", 1.0) or 1.0)
    delta = (chi2 - float(m["chi2_min"])) / scale
    shown = np.where(np.isfinite(delta), np.minimum(delta, 3 * MAP_LEVELS[-1]), np.nan)
    mesh = ax.pcolormesh(b, a, shown, shading="nearest", cmap="viridis_r")
    cbar = fig.colorbar(mesh, ax=ax)
    what = "Δχ²" if scale == 1.0 else f"Δχ² / {scale:.3g}"
    cbar.set_label(f"{what} (capped at {3 * MAP_LEVELS[-1]:g})")
    if np.isfinite(delta).sum() > 4:
        cs = ax.contour(b, a, np.where(np.isfinite(delta), delta, 1e9), levels=MAP_LEVELS,
                        colors=["white", "0.2", "0.2"], linewidths=[1.6, 1.1, 0.8],
                        linestyles=["-", "--", ":"])  # fmt: skip
        ax.clabel(cs, fmt={lv: f"{lv:g}" for lv in MAP_LEVELS}, fontsize=7)
    paper = m.get("paper")
    paper_label = (
        f"paper ({paper[0]:.2f}, {paper[1]:.2f})" if paper and None not in paper else "paper"
    )
    marks = [  # the paper's point and the kinetic estimate nearly coincide: open and small
        (paper, {"marker": "s", "ms": 11, "mfc": "none", "mec": "black", "mew": 1.6},
         paper_label),
        (m.get("kinetic"), {"marker": "D", "ms": 5, "color": "tab:orange", "mec": "black",
                            "mew": 0.6}, "kinetic estimate"),
        (m.get("best"), {"marker": "*", "ms": 12, "color": "tab:red", "mec": "white"},
         "best fit"),
    ]  # fmt: skip
    for point, style, label in marks:
        if point is None or point[0] is None or point[1] is None:
            continue
        ax.plot([point[1]], [point[0]], ls="none", label=label, **style)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlim(b.min(), b.max())
    ax.set_ylim(a.min(), a.max())
    ax.set_xlabel(r"$\beta = \mu_B/(\mu\sigma^2)$")
    ax.set_ylabel(r"$\alpha = \mu_r/\mu$ at $y = 0$")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="lower right", framealpha=0.8)
    return fig


def save(fig, directory: str | Path, stem: str) -> list[Path]:
    """Write ``stem.png`` and ``stem.pdf`` into ``directory`` (atomically)."""
    return write_formats(fig, Path(directory) / stem)


def write_formats(fig, stem: Path, dpi: float = DPI) -> list[Path]:
    """Write ``fig`` as ``stem`` with each suffix of FORMATS (atomically); returns the paths.
    Inside a ``granflow.background_figures`` block a worker process writes it, and the files
    are in place once the block is left."""
    from granflow.background_figures import active

    worker = active()
    if worker is None:
        write_now(fig, stem, dpi)
    else:
        worker.submit(write_now, fig, stem, dpi, figure_paths(stem))
    return figure_paths(stem)


def figure_paths(stem: Path) -> list[Path]:
    """``stem`` with each suffix of FORMATS, in that order."""
    return [stem.with_name(f"{stem.name}.{fmt}") for fmt in FORMATS]


def write_now(fig, stem: Path, dpi: float = DPI) -> None:
    """Lay ``fig`` out and write it as ``stem`` with each suffix of FORMATS (atomically).

    The figure is laid out once, then saved in each format with its layout engine removed:
    matplotlib would otherwise run the constrained layout twice per format (a dry draw, then
    the draw), which doubled the cost of a figure (0.6 against 0.36 s a PNG here; a figure's
    PNG and PDF together 1.22 s before, 0.82 s after, docs/performance.md)."""
    engine = fig.get_layout_engine()
    if engine is not None:
        dpi_before = fig.dpi
        fig.dpi = dpi  # (laid out at the PNG's resolution, as savefig would)
        engine.execute(fig)
        fig.dpi = dpi_before
        fig.set_layout_engine(None)
    for fmt, path in zip(FORMATS, figure_paths(stem), strict=True):
        with atomic_output(path) as tmp:
            fig.savefig(tmp, format=fmt, dpi=dpi)


def comparison_figures(
    profiles: ProfileSet,
    curves: Sequence[Curve],
    series: Sequence[Curve],
    density_curve: Curve | None,
    directory: str | Path,
) -> list[Path]:
    """The four profile figures of ``compare-models``; returns the files written."""
    paths: list[Path] = []
    paths += save(spin_figure(profiles, curves, series), directory, "spin")
    paths += save(spin_deviation_figure(profiles, curves), directory, "spin_deviation")
    paths += save(velocity_figure(profiles, curves), directory, "velocity")
    paths += save(density_figure(profiles, density_curve), directory, "density")
    return paths
