"""Sweep figures: h, T̄, ū, α, β, μ/ρ₀ of every run against each axis, with error bars.

One figure per axis. Runs that differ in the other axes are separate series (colours), shifted
a little sideways so that their error bars do not hide each other; failed fits leave gaps.
Non-numeric axis values (e.g. damping conventions) are placed at equally spaced categories.
A value without a finite error is a cross; for the flow-fit parameters (where that means the
parameter ran to its bound) it is left out of the scale, and off-scale ones are triangles on
the panel's edge.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

#: (panel, quantities, whether a value without a finite error is left out of the scale: a
#: flow-fit parameter without one ran to its bound, and its value is a limit, not an estimate)
PANELS = (
    ("h", ("h",), False),
    ("T", ("T",), False),
    ("u_mean", ("u_mean",), False),
    ("alpha", ("alpha",), True),
    ("beta", ("beta",), True),
    ("mu_over_rho0", ("mu_over_rho0_navier-stokes", "mu_over_rho0_micropolar"), True),
)


def _positions(values: list) -> tuple[np.ndarray, list[str] | None]:
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        return np.asarray(values, float), None
    labels = list(dict.fromkeys(str(v) for v in values))
    return np.array([labels.index(str(v)) for v in values], float), labels


def axis_figure(plan, summary: dict[int, dict[str, tuple[float, float]]], axis: str):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from granflow.sweep.quantities import QUANTITIES

    quantities = {q.name: q for q in QUANTITIES}
    runs = plan.runs
    x, categories = _positions([r.values[axis] for r in runs])
    others = [k for k in plan.axes if k != axis]
    groups: dict[tuple, list[int]] = {}
    for r in runs:
        groups.setdefault(tuple(repr(r.values[k]) for k in others), []).append(r.index)
    unique = np.unique(x)
    step = float(np.min(np.diff(unique))) if unique.size > 1 else 1.0
    width = 0.25 * step
    fig = Figure(figsize=(11.0, 6.2), layout="constrained")  # no pyplot: no global state
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 3, sharex=True)
    markers = ("o", "s")
    for ax, (panel, names, rescale) in zip(axes.flat, PANELS, strict=True):
        bounded: list[float] = []  # v - e and v + e of every point with a finite error
        unbounded: list[tuple[float, float]] = []  # (x, v) of points without one
        n_slots = len(groups) * len(names)
        for m, name in enumerate(names):
            q = quantities[name]
            for g, (key, members) in enumerate(groups.items()):
                slot = g * len(names) + m  # every series and model its own sideways slot
                shift = (slot - (n_slots - 1) / 2) * width / max(n_slots, 1)
                xs, ys, es = [], [], []
                for i in members:
                    v, e = summary.get(i, {}).get(name, (math.nan, math.nan))
                    if not math.isfinite(v):
                        continue  # a failed or missing fit: a gap
                    if math.isfinite(e):
                        xs.append(x[i] + shift)
                        ys.append(v)
                        es.append(e)
                        bounded += [v - e, v + e]
                    else:  # e.g. a parameter that ran to its bound
                        unbounded.append((x[i] + shift, v))
                if not xs:
                    continue
                order = np.argsort(xs)
                parts = [f"{k.rsplit('.', 1)[-1]}={v}" for k, v in zip(others, key, strict=True)]
                label = ", ".join(parts) if parts else None
                if len(names) > 1:
                    label = f"{q.label}" + (f" {label}" if label else "")
                ax.errorbar(
                    np.asarray(xs)[order],
                    np.asarray(ys)[order],
                    yerr=np.asarray(es)[order],
                    fmt=markers[m] + ("-" if len(members) > 1 else ""),
                    ms=4,
                    lw=0.8,
                    capsize=2,
                    color=f"C{g % 10}",
                    mfc="white" if m else None,
                    label=label,
                )
        if unbounded:
            # scale the panel to the points with error bars; points without a finite error
            # are drawn as crosses, off-scale ones as triangles on the panel's edge
            ux, uv = (np.asarray(a) for a in zip(*unbounded, strict=True))
            if bounded and rescale:
                lo, hi = min(bounded), max(bounded)
                pad = 0.08 * (hi - lo or abs(hi) or 1.0)
                lo, hi = lo - pad, hi + pad
                ax.set_ylim(lo, hi)
            else:
                lo, hi = -math.inf, math.inf
            inside = (uv >= lo) & (uv <= hi)
            ax.plot(ux[inside], uv[inside], "x", color="k", ms=6, label="no finite error")
            for side, marker, where in ((uv > hi, "^", hi), (uv < lo, "v", lo)):
                if side.any():
                    ax.plot(
                        ux[side],
                        np.full(side.sum(), where),
                        marker,
                        color="k",
                        ms=6,
                        clip_on=False,
                        label="off scale, no finite error",
                    )
        units = quantities[names[0]].units
        ylabel = "μ/ρ₀" if panel == "mu_over_rho0" else quantities[names[0]].label
        ax.set_ylabel(f"{ylabel} [{units}]")
        handles, labels = ax.get_legend_handles_labels()
        if labels and (len(groups) > 1 or len(names) > 1 or unbounded) and len(labels) <= 8:
            ax.legend(fontsize=6, frameon=False)
    for ax in axes[1]:
        ax.set_xlabel(axis)
        if categories is not None:
            ax.set_xticks(range(len(categories)), categories)
    fig.suptitle(f"sweep over {axis} ({len(runs)} runs; error bars: one standard error)")
    return fig


def sweep_figures(plan, summary, directory: Path) -> list[Path]:
    """One figure per axis (PNG and PDF) in ``directory``; returns the files written."""
    from granflow.figures import save

    written = []
    for axis in plan.axes:
        fig = axis_figure(plan, summary, axis)
        stem = "sweep_" + axis.replace(".", "_")
        written += save(fig, directory, stem)
    return written
