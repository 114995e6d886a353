"""Calibrate the MN01 scene's silent choices to the paper's regime (h = 2.24, T̄ ≈ 2.0).

The paper gives no contact stiffness, friction, damping convention or base geometry, and they
decide the regime (MODEL.md §1, issue 7). Starting from the most literal reading of the paper
(e_n = 0.7 for every collision, a base of touching identical disks), this script varies one
silent choice at a time in granflow's own engine, measures h (exponential fit of n over
0.5 ≤ y ≤ 5.5, as in the issue's table), T in the first layer, the mean velocity and the
steadiness of the flow over 300 ≤ t < 400, and writes the table to
granflow/presets/mn01_calibration.json (read by docs/mn01-calibration.md and the report).

Run: .venv/bin/python benchmarks/calibrate_mn01.py [--t-end 400] [--only NAME ...]
Each run is N = 1000 disks to t = 400 (4e6 steps): about a minute or two on this machine.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "examples" / "mn01.toml"
OUT = ROOT / "granflow" / "presets" / "mn01_calibration.json"

BASE_SPACING = {n: 1002.0 / n for n in (955, 977, 1002, 1055, 1113)}
#: name -> (human-readable setting, --set overrides); the first is the literal reading
RUNS: dict[str, tuple[str, list[str]]] = {
    "literal": ("e_n = 0.7 every pair, F_n not clipped, touching base, mu = 0.5", []),
    "clip": ("literal + F_n clipped at zero", ["engine.contact.clip_normal_force=true"]),
    "clip-s1.05": (
        "clip + base spacing 1.049 (955 disks, gaps between them)",
        ["engine.contact.clip_normal_force=true", f"engine.base.spacing={BASE_SPACING[955]!r}"],
    ),
    "clip-s1.03": (
        "clip + base spacing 1.026 (977 disks, gaps between them)",
        ["engine.contact.clip_normal_force=true", f"engine.base.spacing={BASE_SPACING[977]!r}"],
    ),
    "clip-s0.95": (
        "clip + base spacing 0.950 (1055 disks)",
        ["engine.contact.clip_normal_force=true", f"engine.base.spacing={BASE_SPACING[1055]!r}"],
    ),
    "clip-s0.90": (
        "clip + base spacing 0.900 (1113 disks)",
        ["engine.contact.clip_normal_force=true", f"engine.base.spacing={BASE_SPACING[1113]!r}"],
    ),
    "clip-mu0.3": ("clip + mu = 0.3", ["engine.contact.clip_normal_force=true", "engine.contact.mu=0.3"]),  # noqa: E501
    "clip-mu0.8": ("clip + mu = 0.8", ["engine.contact.clip_normal_force=true", "engine.contact.mu=0.8"]),  # noqa: E501
    "clip-gt0.5": (
        "clip + tangential dashpot gamma_t = gamma_n / 2 (as LAMMPS' default)",
        ["engine.contact.clip_normal_force=true", "engine.contact.gamma_t_ratio=0.5"],
    ),
    "lammps": (
        "LAMMPS convention: one gamma_n (flow-base e_n = 0.60), not clipped",
        ["engine.contact.damping_convention=\"lammps\""],
    ),
}  # fmt: skip


def measure(name: str, overrides: list[str], t_end: float, window: float, workdir: Path) -> dict:
    from granflow_model_density import DensityConfig, DensityModel

    from granflow.driver import simulate
    from granflow.scene import resolve_scene as resolve
    from granflow.schema import read_profiles

    sets = [
        f"run.t_end={t_end}",
        f"profile.t_start={t_end - window}",
        f"profile.t_end={t_end}",
        "run.seed=1",
        *overrides,
    ]
    engine_cls, cfg, run, profile, _ = resolve(SCENE, tuple(sets))
    out = workdir / f"{name}.h5"
    t0 = time.perf_counter()
    summary = simulate(engine_cls(), cfg, out, run=run, profile=profile)
    wall = time.perf_counter() - t0
    ps = read_profiles(out)
    fit = DensityModel().fit(ps, DensityConfig(y_max=5.5))
    n, u, T = (ps.fields[k] for k in ("n", "u", "T"))
    ok = ps.valid("u") & ps.valid("n")
    first = int(np.flatnonzero(ps.valid("T"))[0])
    return {
        "name": name,
        "h": fit.parameters["h"][0],
        "h_err": fit.parameters["h"][1],
        "T_bar": fit.parameters["T"][0],
        "T_base": float(T.mean[first]),
        "T_base_err": float(T.stderr[first]),
        "u_mean": float(np.sum(n.mean[ok] * u.mean[ok]) / np.sum(n.mean[ok])),
        "u_base": float(u.mean[first]),
        "steady": bool(ps.attrs.get("steady", False)),
        "steps_per_s": summary["steps_per_s"],
        "wall_s": wall,
    }


FIGURE = ROOT / "docs" / "figures" / "mn01-calibration.png"


def _spacing(run: dict) -> float:
    for item in run.get("overrides", []):
        if item.startswith("engine.base.spacing="):
            return float(item.split("=", 1)[1])
    return 1.0  # touching disks, the scene's default


def plot(record: dict) -> Path:
    """h against each knob tried, one panel per knob, the paper's h and its ±10% band shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = {r["name"]: r for r in record["runs"]}
    panels = {
        "base spacing / σ (F_n clipped)": [
            (_spacing(runs[n]), n)
            for n in ("clip-s0.90", "clip-s0.95", "clip", "clip-s1.03", "clip-s1.05")
            if n in runs
        ],
        "friction μ (F_n clipped)": [(0.3, "clip-mu0.3"), (0.5, "clip"), (0.8, "clip-mu0.8")],
        "convention": [(0, "lammps"), (1, "literal"), (2, "clip"), (3, "clip-gt0.5")],
    }
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.6), layout="constrained", sharey=True)
    for ax, (label, points) in zip(axes, panels.items(), strict=True):
        pts = [(x, runs[n]) for x, n in points if n in runs]
        ax.axhspan(2.24 * 0.9, 2.24 * 1.1, color="0.9", label="paper h = 2.24 ± 10%")
        ax.axhline(2.24, color="0.5", lw=1)
        xs = [x for x, _ in pts]
        ax.errorbar(xs, [r["h"] for _, r in pts], yerr=[r["h_err"] for _, r in pts], fmt="o-")
        for x, r in pts:
            if not r["steady"]:
                ax.annotate("unsteady", (x, r["h"]), fontsize=7, xytext=(3, 3),
                            textcoords="offset points")  # fmt: skip
        if label == "convention":
            ax.set_xticks(range(4), ["LAMMPS\n(e_base 0.6)", "literal", "clip F_n", "clip +\nγ_t"])
        ax.set_xlabel(label)
    axes[0].set_ylabel("h / σ (fit of n over 0.5 ≤ y ≤ 5.5)")
    axes[0].legend(fontsize=7, loc="upper left")
    FIGURE.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(FIGURE, dpi=110)
    return FIGURE


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--t-end", type=float, default=400.0)
    parser.add_argument("--window", type=float, default=100.0)
    parser.add_argument("--only", nargs="*", default=None)
    parser.add_argument("--plot", action="store_true", help="only redraw the figure")
    args = parser.parse_args()
    if args.plot:
        print(plot(json.loads(OUT.read_text())))
        return
    names = args.only or list(RUNS)
    previous = json.loads(OUT.read_text()) if OUT.exists() else {"runs": []}
    rows = {r["name"]: r for r in previous.get("runs", [])}
    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            setting, overrides = RUNS[name]
            row = measure(name, overrides, args.t_end, args.window, Path(tmp))
            row["setting"] = setting
            row["overrides"] = overrides
            rows[name] = row
            print(
                f"{name:12s} h = {row['h']:.3f} ± {row['h_err']:.3f}  T_base = {row['T_base']:.2f}"
                f"  u_mean = {row['u_mean']:.2f}  steady = {row['steady']}"
                f"  ({row['wall_s']:.0f} s, {row['steps_per_s']:.3g} steps/s)",
                flush=True,
            )
            record = {
                "summary": (
                    f"One silent choice at a time from the literal reading, N = 1000, L = 1002, "
                    f"sin θ = 0.45, profiles over {args.t_end - args.window:g} ≤ t < "
                    f"{args.t_end:g}, h from an exponential fit of n over 0.5 ≤ y ≤ 5.5. "
                    "Made by benchmarks/calibrate_mn01.py."
                ),
                "t_end": args.t_end,
                "window": args.window,
                "runs": [rows[n] for n in RUNS if n in rows],
            }
            OUT.write_text(json.dumps(record, indent=1) + "\n")
    plot(record)


if __name__ == "__main__":
    main()
