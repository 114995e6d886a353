"""Figures of profiles and fitted models (matplotlib, Agg, no global pyplot state).

Each figure function takes the profiles and a list of :class:`Curve` and returns a matplotlib
``Figure``; :func:`save` writes PNG and PDF atomically. ``granflow compare-models`` draws:

- ``spin``: the paper's Fig. 1(a), ω(y) with error bars, the fitted models, the finite series
  K = 1…5 dashed;
- ``spin_deviation``: Fig. 1(b), ½(∇×v)_z − ω;
- ``velocity``: u(y);
- ``density``: n(y) on a log axis with the exponential fit.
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


@dataclass
class Curve:
    """One model curve set on a fine grid: ``values`` maps field name -> array over ``y``."""

    label: str
    y: np.ndarray
    values: dict[str, np.ndarray]
    style: dict[str, Any] = field(default_factory=dict)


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


def spin_deviation_data(profiles: ProfileSet):
    """½(∇×v)_z − ω = −½ du/dy − ω from the profiles: the field itself when present, else
    central differences of u (errors propagated, layers independent). Returns (y, value, err,
    label)."""
    if "spin_deviation" in profiles.fields:
        y, v, e = _data(profiles, "spin_deviation")
        return y, v, e, "data"
    if "u" not in profiles.fields or "omega" not in profiles.fields:
        return None
    y = np.asarray(profiles.y, float)
    ok = profiles.valid("u") & profiles.valid("omega")
    u, su = profiles.fields["u"].mean, np.nan_to_num(profiles.fields["u"].stderr)
    w, sw = profiles.fields["omega"].mean, np.nan_to_num(profiles.fields["omega"].stderr)
    out_y, out_v, out_e = [], [], []
    for i in range(1, y.size - 1):
        if ok[i - 1] and ok[i] and ok[i + 1]:
            dy = y[i + 1] - y[i - 1]
            dudy = (u[i + 1] - u[i - 1]) / dy
            err_dudy = np.hypot(su[i + 1], su[i - 1]) / dy
            out_y.append(y[i])
            out_v.append(-0.5 * dudy - w[i])
            out_e.append(np.hypot(0.5 * err_dudy, sw[i]))
    if not out_y:
        return None
    return np.array(out_y), np.array(out_v), np.array(out_e), "data (−½ du/dy by differences)"


def _errorbars(ax, y, v, e, label="data"):
    ax.errorbar(
        y, v, yerr=e, fmt="o", ms=4, color="black", ecolor="0.4", capsize=2, label=label, zorder=5
    )


def _curves(ax, curves: Sequence[Curve], name: str):
    for c in curves:
        if name in c.values:
            ax.plot(c.y, c.values[name], label=c.label, **c.style)


def spin_figure(profiles: ProfileSet, curves: Sequence[Curve], series: Sequence[Curve] = ()):
    """Fig. 1(a): ω(y)."""
    fig = _figure()
    ax = fig.add_subplot()
    if "omega" in profiles.fields:
        _errorbars(ax, *_data(profiles, "omega"))
    _curves(ax, series, "omega")
    _curves(ax, curves, "omega")
    ax.axhline(0, color="0.8", lw=0.8, zorder=0)
    ax.set_xlabel(r"$y/\sigma$")
    ax.set_ylabel(r"$\omega\ \tau$")
    ax.set_title(r"spin $\omega(y)$ (paper Fig. 1a)")
    ax.legend(fontsize=7, frameon=False)
    return fig


def spin_deviation_figure(profiles: ProfileSet, curves: Sequence[Curve]):
    """Fig. 1(b): ½(∇×v)_z − ω."""
    fig = _figure()
    ax = fig.add_subplot()
    data = spin_deviation_data(profiles)
    if data is not None:
        y, v, e, label = data
        _errorbars(ax, y, v, e, label)
    _curves(ax, curves, "spin_deviation")
    ax.axhline(0, color="0.8", lw=0.8, zorder=0)
    ax.set_xlabel(r"$y/\sigma$")
    ax.set_ylabel(r"$(\frac{1}{2}\nabla\times v)_z - \omega$  $[1/\tau]$")
    ax.set_title("spin minus half vorticity (paper Fig. 1b)")
    ax.legend(fontsize=7, frameon=False)
    return fig


def velocity_figure(profiles: ProfileSet, curves: Sequence[Curve]):
    fig = _figure()
    ax = fig.add_subplot()
    if "u" in profiles.fields:
        _errorbars(ax, *_data(profiles, "u"))
    _curves(ax, curves, "u")
    ax.set_xlabel(r"$y/\sigma$")
    ax.set_ylabel(r"$u\ [\sigma/\tau]$")
    ax.set_title("down-slope velocity u(y)")
    ax.legend(fontsize=7, frameon=False)
    return fig


def temperature_figure(profiles: ProfileSet, t_bar: tuple[float, float] | None = None):
    """T(y) with error bars, and the mean temperature T̄ = m g cosθ h of the density fit."""
    fig = _figure()
    ax = fig.add_subplot()
    if "T" in profiles.fields:
        _errorbars(ax, *_data(profiles, "T"))
    if t_bar is not None:
        T, dT = t_bar
        ax.axhline(
            T, color="tab:purple", lw=1.4, label=rf"$\bar T = mg\cos\theta\,h$ = {T:.3g} ± {dT:.2g}"
        )
    ax.set_xlabel(r"$y/\sigma$")
    ax.set_ylabel(r"$T\ [m\sigma^2/\tau^2]$")
    ax.set_title("granular temperature T(y)")
    ax.legend(fontsize=7, frameon=False)
    return fig


def density_figure(profiles: ProfileSet, fit_curve: Curve | None):
    fig = _figure()
    ax = fig.add_subplot()
    if "n" in profiles.fields:
        y, v, e = _data(profiles, "n")
        pos = v > 0
        # log axis: draw the lower bar no further than the point's own tenth
        lower = np.minimum(e[pos], 0.9 * v[pos])
        ax.errorbar(
            y[pos],
            v[pos],
            yerr=[lower, e[pos]],
            fmt="o",
            ms=4,
            color="black",
            ecolor="0.4",
            capsize=2,
            label="data",
            zorder=5,
        )
    if fit_curve is not None:
        _curves(ax, [fit_curve], "n")
    ax.set_yscale("log")
    ax.set_xlabel(r"$y/\sigma$")
    ax.set_ylabel(r"$n\ [\sigma^{-2}]$")
    ax.set_title(r"number density, $n_0\,e^{-y/h}$ fit")
    ax.legend(fontsize=7, frameon=False)
    return fig


def save(fig, directory: str | Path, stem: str) -> list[Path]:
    """Write ``stem.png`` and ``stem.pdf`` into ``directory`` (atomically)."""
    out = []
    for fmt in FORMATS:
        path = Path(directory) / f"{stem}.{fmt}"
        with atomic_output(path) as tmp:
            fig.savefig(tmp, format=fmt, dpi=150)
        out.append(path)
    return out


def comparison_figures(
    profiles: ProfileSet,
    curves: Sequence[Curve],
    series: Sequence[Curve],
    density_curve: Curve | None,
    directory: str | Path,
) -> list[Path]:
    """All four figures of ``compare-models``; returns the files written."""
    paths: list[Path] = []
    paths += save(spin_figure(profiles, curves, series), directory, "spin")
    paths += save(spin_deviation_figure(profiles, curves), directory, "spin_deviation")
    paths += save(velocity_figure(profiles, curves), directory, "velocity")
    paths += save(density_figure(profiles, density_curve), directory, "density")
    return paths
