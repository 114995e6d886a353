"""The reproduction's figures of the measured constitutive law and the picture of the flow.

- ``stress``: S_yx and S_yy per layer (kinetic and contact parts, the total with its error)
  against sin θ W and −cos θ W;
- ``couple_stress``: C_yz (kinetic, contact, total) and the antisymmetric stress S_xy − S_yx,
  with the exact spin balance's prediction of C_yz;
- ``coefficients``: μ, μ_r, μ_B per layer against the paper's kinetic-theory estimates
  (eq. (mumu)), and α(y) e^{2y/h}, β(y) against the measured constants and the fit's;
- ``flow``: a stretch of the slope, every disk drawn to scale and coloured by its spin, the
  base disks grey.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from granflow.data import Frame, ProfileSet
from granflow.figures import _figure, save


def _band(ax, y, field, label, **style):
    ok = np.isfinite(field.mean)
    ax.errorbar(field.mean[ok], y[ok], xerr=np.nan_to_num(field.stderr[ok]), label=label,
                capsize=2, **style)  # fmt: skip


def stress_figure(ps: ProfileSet):
    """S_yx, S_yy and the exact momentum balances."""
    fig = _figure(8.0, 3.8)
    axes = fig.subplots(1, 2, sharey=True)
    W = ps.fields["weight_above"].mean
    sin_t, cos_t = ps.scene.sin_theta, ps.scene.cos_theta
    for ax, comp, predicted, text in (
        (axes[0], "yx", sin_t * W, "sin θ W"),
        (axes[1], "yy", -cos_t * W, "−cos θ W"),
    ):
        f = ps.fields
        kin = f.get("stress_xy_kinetic" if comp == "yx" else "stress_yy_kinetic")
        ax.plot(predicted, ps.y, "k-", lw=2.5, alpha=0.35, label=text + " (exact)")
        _band(ax, ps.y, f[f"stress_{comp}"], f"S_{comp} total", fmt="o", color="C0", ms=4)
        if kin is not None:
            ax.plot(kin.mean, ps.y, "--", color="C1", label="kinetic part")
        ax.plot(f[f"stress_{comp}_contact"].mean, ps.y, ":", color="C2", label="contact part")
        ax.set_xlabel(f"S_{comp} [m/τ²]")
        ax.axhline(0.0, color="0.8", lw=0.8)
        ax.legend(fontsize=7)
    axes[0].set_ylabel("y [σ]")
    fig.suptitle("stress: measured per layer against the weight above", fontsize=9)
    return fig


def couple_figure(ps: ProfileSet):
    """C_yz and its parts; the antisymmetric stress; C_yz predicted by the spin balance."""
    fig = _figure(8.0, 3.8)
    axes = fig.subplots(1, 2, sharey=True)
    f = ps.fields
    ax = axes[0]
    _band(ax, ps.y, f["couple_stress_yz"], "C_yz total", fmt="o", color="C0", ms=4)
    if "couple_stress_yz_kinetic" in f:
        ax.plot(f["couple_stress_yz_kinetic"].mean, ps.y, "--", color="C1", label="kinetic part")
    ax.plot(f["couple_stress_yz_contact"].mean, ps.y, ":", color="C2", label="contact part")
    if "balance_spin" in f:
        predicted = f["couple_stress_yz"].mean - f["balance_spin"].mean
        ax.plot(predicted, ps.y, "k-", lw=2.5, alpha=0.35, label="∫ (S_xy − S_yx) dy (exact)")
    ax.set_xlabel("C_yz [mσ/τ²]")
    ax.set_ylabel("y [σ]")
    ax.legend(fontsize=7)
    ax = axes[1]
    _band(ax, ps.y, f["stress_antisymmetric"], "S_xy − S_yx", fmt="s", color="C3", ms=4)
    ax.axvline(0.0, color="0.6", lw=0.8)
    ax.set_xlabel("S_xy − S_yx [m/τ²]")
    ax.legend(fontsize=7)
    fig.suptitle("couple stress and antisymmetric stress", fontsize=9)
    return fig


def coefficients_figure(coef, fitted: dict[str, tuple[float, float]] | None, paper: dict):
    """μ, μ_r, μ_B against the kinetic estimates; α(y)e^{2y/h} and β(y) against constants."""
    fig = _figure(9.0, 3.8)
    axes = fig.subplots(1, 3)
    y = coef.y
    for ax, names in ((axes[0], ("mu", "mu_B")), (axes[1], ("mu_r",))):
        for k, name in enumerate(names):
            e = coef.layers[name]
            ok = e.resolved & (e.mean > 0)
            ax.errorbar(y[ok], e.mean[ok], yerr=e.stderr[ok], fmt="o", ms=4, color=f"C{k}",
                        capsize=2, label=f"{name} measured")  # fmt: skip
            kin = coef.kinetic.get(name)
            if kin is not None:
                ax.plot(y, kin, "--", color=f"C{k}", label=f"{name} ~ kinetic estimate")
        ax.set_yscale("log")
        ax.set_xlabel("y [σ]")
        ax.legend(fontsize=7)
    axes[0].set_title("μ ~ √(Tm)/σ, μ_B ~ σ√(Tm)", fontsize=8)
    axes[1].set_title("μ_r ~ n²σ³√(Tm)", fontsize=8)
    ax = axes[2]
    grow = np.exp(2.0 * y / coef.h)
    for k, (name, scale, label) in enumerate(
        (("alpha", grow, "α(y) e^{2y/h}"), ("beta", np.ones_like(y), "β(y)"))
    ):
        e = coef.layers[name]
        ok = e.resolved
        ax.errorbar(y[ok], e.mean[ok] * scale[ok], yerr=e.stderr[ok] * scale[ok], fmt="o",
                    ms=4, color=f"C{k}", capsize=2, label=label)  # fmt: skip
    for k, (key, name) in enumerate((("alpha0", "alpha"), ("beta", "beta"))):
        v, err = coef.summary[key]
        if np.isfinite(v):
            ax.axhspan(v - err, v + err, color=f"C{k}", alpha=0.15)
            ax.axhline(v, color=f"C{k}", lw=1)
        if fitted and name in fitted and np.isfinite(fitted[name][0]):
            ax.axhline(fitted[name][0], color=f"C{k}", ls="--", lw=1, label=f"{name} fitted")
        ax.axhline(paper[name], color=f"C{k}", ls=":", lw=1, label=f"{name} paper")
    ax.set_xlabel("y [σ]")
    ax.set_title("measured: band; fit: dashed; paper: dotted", fontsize=8)
    ax.legend(fontsize=7)
    return fig


def flow_picture(frame: Frame, *, length: float = 60.0, origin_y: float | None = None):
    """A stretch ``length`` σ long of the slope in ``frame``: disks to scale, coloured by spin
    (a diverging map centred on 0), the base grey. The stretch starts at the x of the densest
    ``length`` of the slope, so the picture shows flow, not an empty gap."""
    from matplotlib.collections import PatchCollection
    from matplotlib.patches import Circle

    x, y = frame.position[:, 0], frame.position[:, 1]
    r = 0.5 * frame.diameter
    flow = ~frame.fixed
    Lx = float(frame.box.length[0])
    length = min(length, Lx)
    bins = np.histogram(x[flow] % Lx, bins=max(int(Lx), 1), range=(0, Lx))[0]
    window = max(int(round(length)), 1)
    counts = np.convolve(np.concatenate([bins, bins[:window]]), np.ones(window), "valid")
    x0 = float(np.argmax(counts[: bins.size]))
    rel = (x - x0) % Lx
    show = rel <= length
    top = float(np.max(y[flow & show] + r[flow & show])) if (flow & show).any() else 10.0
    bottom = float(np.min(y[show] - r[show])) if show.any() else 0.0
    height = top - bottom
    fig = _figure(10.0, max(2.0, 10.0 * height / length * 0.9 + 0.8))
    ax = fig.add_subplot()
    omega = frame.omega if frame.omega is not None else np.zeros(frame.n_particles)
    lim = float(np.percentile(np.abs(omega[flow & show]), 98)) if (flow & show).any() else 1.0
    lim = lim if lim > 0 else 1.0
    moving = [Circle((rel[i], y[i]), r[i]) for i in np.flatnonzero(flow & show)]
    base = [Circle((rel[i], y[i]), r[i]) for i in np.flatnonzero(~flow & show)]
    coll = PatchCollection(moving, cmap="coolwarm", edgecolor="0.25", linewidth=0.2)
    coll.set_array(omega[flow & show])
    coll.set_clim(-lim, lim)
    ax.add_collection(coll)
    ax.add_collection(PatchCollection(base, facecolor="0.55", edgecolor="0.3", linewidth=0.2))
    if origin_y is not None:
        ax.axhline(origin_y, color="0.4", lw=0.6, ls="--")
    ax.set_xlim(0, length)
    ax.set_ylim(bottom, top)
    ax.set_aspect("equal")
    ax.set_xlabel(f"x − {x0:.0f} [σ] (down the slope →)")
    ax.set_ylabel("y [σ]")
    bar = fig.colorbar(coll, ax=ax, fraction=0.02, pad=0.01)
    bar.set_label("spin ω [1/τ]")
    ax.set_title(f"the flow at t = {frame.time:g} τ: disks coloured by spin, the base grey",
                 fontsize=9)  # fmt: skip
    return fig


def draw_all(ps: ProfileSet, coef, fitted, paper, frame: Frame | None, directory: Path):
    """Every figure this module draws that the data allow; returns the files written."""
    out: list[Path] = []
    if "stress_yx" in ps.fields:
        out += save(stress_figure(ps), directory, "stress")
    if "couple_stress_yz" in ps.fields:
        out += save(couple_figure(ps), directory, "couple_stress")
    if coef is not None:
        out += save(coefficients_figure(coef, fitted, paper), directory, "coefficients")
    if frame is not None:
        origin = ps.attrs.get("origin_lab_y")
        out += save(flow_picture(frame, origin_y=origin), directory, "flow")
    return out
