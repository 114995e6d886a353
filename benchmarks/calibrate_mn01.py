"""Calibrate the MN01 scene's silent choices to the paper's regime (h = 2.24, T̄ ≈ 2.0, steady).

The paper gives no contact stiffness, friction, damping convention or base geometry, and they
decide the regime (docs/mn01-calibration.md). Starting from the most literal reading of the
paper (e_n = 0.7 for every collision, a base of touching identical disks), this script runs
one silent choice (or a named combination) at a time in granflow's own engine and measures,
over the paper's window 1000 <= t < 1500:

- h: the density fit of ``granflow reproduce`` (layer means, full covariance) over
  0 <= y <= 5.5, with its χ²/dof, and the same fit over 0 <= y <= 3.5 and 3.5 <= y <= 7.5
  (one h for an exponential; n(y) is curved where they differ);
- T and u in the first layer above the profile origin (y = 0.5) and the number-weighted mean u;
- the profile command's steadiness test (first against second half of the window, u and T:
  the p-values, docs/profiles.md);
- the trend of the translational kinetic energy over 700 <= t < 1500: the slope of a straight
  line through it in % of its mean per 100 τ, and its mean in each 100 τ (a flow that runs
  away gains energy steadily; the paper's uniform flow holds it).

The table goes to granflow/presets/mn01_calibration.json (read by the reproduce report and
docs/mn01-calibration.md) and the figure to docs/figures/mn01-calibration.png.

Run (each run is N = 1000 disks to t = 1500, 1.5e7 steps: 3.5–7 minutes on the 2-core
development machine; run one at a time there):

    .venv/bin/python benchmarks/calibrate_mn01.py --only clip-s1.05 literal --keep /tmp/cal
    .venv/bin/python benchmarks/calibrate_mn01.py --only clip-s1.05 --seeds 2 3 --keep /tmp/cal
    .venv/bin/python benchmarks/calibrate_mn01.py --plot        # redraw the figure only

Each row is merged into the JSON file under a lock (kept outside the repository), so two
processes may write it. With ``--keep DIR`` the run files are kept there: a finished run's
file is analysed again instead of rerun, and an interrupted run's file (a checkpoint) is
resumed.
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import json
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "examples" / "mn01.toml"
OUT = ROOT / "granflow" / "presets" / "mn01_calibration.json"
FIGURE = ROOT / "docs" / "figures" / "mn01-calibration.png"
#: outside the repository: guards the JSON file when two calibrations run at once
LOCK = Path(tempfile.gettempdir()) / "granflow-mn01-calibration.lock"
DENSITY_Y_MAX = 5.5  # as granflow reproduce (granflow/reproduce/analysis.py)
#: the density's scale height in a lower and an upper band of layers (an exponential has one)
LOCAL_H = {"h_lower": (0.0, 3.5), "h_upper": (3.5, 7.5)}
KE_FROM = 700.0  # the kinetic-energy trend is measured from here to t_end
PAPER_H = 2.24

CLIP = "engine.contact.clip_normal_force=true"


def spacing(n: int) -> str:
    """The --set of a base of ``n`` identical disks on L = 1002 (the spacing must divide L)."""
    return f"engine.base.spacing={1002.0 / n!r}"


def gaps(n: int) -> str:
    gap = 1002.0 / n - 1.0
    kind = "gaps" if gap >= 0 else "overlaps"
    return f"{n} disks, spacing {1002.0 / n:.4f}, {kind} of {abs(gap):.3f}σ"


#: name -> (human-readable setting, --set overrides); the first is the literal reading
RUNS: dict[str, tuple[str, list[str]]] = {
    "literal": ("e_n = 0.7 every pair, F_n not clipped, touching base (1002 disks), mu = 0.5", []),
    "clip": ("literal + F_n clipped at zero", [CLIP]),
    "clip-s1.03": (f"clip + base of {gaps(977)} (the preset before the friction fix)", [CLIP, spacing(977)]),  # noqa: E501
    "clip-s1.04": (f"clip + base of {gaps(963)}", [CLIP, spacing(963)]),
    "clip-s1.05": (f"clip + base of {gaps(955)}", [CLIP, spacing(955)]),
    "clip-s1.07": (f"clip + base of {gaps(937)}", [CLIP, spacing(937)]),
    "clip-s1.10": (f"clip + base of {gaps(911)}", [CLIP, spacing(911)]),
    "clip-dis": ("clip + disordered base: 1002 disks at jittered x (±σ/4), all at one height", [CLIP, 'engine.base.layout="disordered"', "engine.base.roughness=0.0"]),  # noqa: E501
    "s0.97": (f"literal + base of {gaps(1033)}", [spacing(1033)]),
    "s1.01": (f"literal + base of {gaps(992)}", [spacing(992)]),
    "s1.03": (f"literal + base of {gaps(977)}", [spacing(977)]),
    "s1.05": (f"literal + base of {gaps(955)}", [spacing(955)]),
    "clip-s1.03-mu0.6": ("clip-s1.03 + mu = 0.6", [CLIP, spacing(977), "engine.contact.mu=0.6"]),
    "clip-s1.03-mu0.8": ("clip-s1.03 + mu = 0.8", [CLIP, spacing(977), "engine.contact.mu=0.8"]),
    "clip-mu0.8": ("clip + mu = 0.8", [CLIP, "engine.contact.mu=0.8"]),
    "mu0.8": ("literal + mu = 0.8", ["engine.contact.mu=0.8"]),
    "clip-s1.03-gt0.5": ("clip-s1.03 + tangential dashpot gamma_t = gamma_n / 2", [CLIP, spacing(977), "engine.contact.gamma_t_ratio=0.5"]),  # noqa: E501
    "lammps": ("LAMMPS convention: one gamma_n (flow-base e_n = 0.60), not clipped", ['engine.contact.damping_convention="lammps"']),  # noqa: E501
    "clip-lammps": ("LAMMPS damping (flow-base e_n = 0.60), F_n clipped", [CLIP, 'engine.contact.damping_convention="lammps"']),  # noqa: E501
}  # fmt: skip


def run_file(name: str, seed: int, t_end: float, window: float, overrides: list[str],
             path: Path) -> dict:  # fmt: skip
    """Simulate one setting (as ``granflow simulate`` would) into ``path``; its cost. A file
    left there by an interrupted run holds a checkpoint: the run continues from it, bit for
    bit as if never stopped (``granflow simulate --resume``)."""
    from granflow.driver import simulate
    from granflow.scene import resolve_scene

    sets = (f"run.t_end={t_end}", f"profile.t_start={t_end - window}",
            f"profile.t_end={t_end}", f"run.seed={seed}", *overrides)  # fmt: skip
    engine_cls, cfg, run, profile, _ = resolve_scene(SCENE, sets)
    resume = path if path.exists() else None
    t0 = time.perf_counter()
    summary = simulate(engine_cls(), cfg, path, run=run, profile=profile, resume=resume,
                       source=str(SCENE))  # fmt: skip
    return {"steps_per_s": summary["steps_per_s"], "wall_s": time.perf_counter() - t0,
            "resumed": resume is not None}  # fmt: skip


def complete(path: Path) -> bool:
    """Whether ``path`` holds a finished run (a kept file may be a periodic checkpoint)."""
    import h5py

    if not path.exists():
        return False
    with h5py.File(path, "r") as f:
        return f.attrs.get("status") == "complete"


def kinetic_energy_trend(path: Path, t_from: float, block: float = 100.0) -> dict:
    """The translational kinetic energy from ``t_from`` on: its straight-line slope in % of
    its mean per 100 τ, and its mean in each ``block`` τ from t = 0."""
    import h5py

    with h5py.File(path, "r") as f:
        g = f["observables/kinetic_energy_translational"]
        t, e = g["time"][()], g["value"][()]
    late = t >= t_from
    slope = np.polyfit(t[late], e[late], 1)[0]
    starts = np.arange(0.0, t[-1], block)
    return {
        "ke_drift_pct_per_100": float(100.0 * slope * 100.0 / e[late].mean()),
        "ke_from": t_from,
        "ke_block": block,
        "ke_blocks": [float(e[(t >= a) & (t < a + block)].mean()) for a in starts],
    }


def analyse(path: Path) -> dict:
    """The calibration's measurements of one run file (see the module docstring)."""
    from granflow.density import DensitySettings, fit_density
    from granflow.schema import read_profiles

    ps = read_profiles(path)
    fit = fit_density(ps, DensitySettings(y_max=DENSITY_Y_MAX))
    (h, h_err), info = fit.parameters["h"], fit.info["parameter_details"]["h"]
    n, u, T = (ps.fields[k] for k in ("n", "u", "T"))
    ok = ps.valid("u") & ps.valid("n") & (ps.y >= 0)
    first = int(np.flatnonzero(np.isclose(ps.y, 0.5 * ps.layer_width))[0])
    local = {  # a curved log n(y) has different scale heights low and high
        key: fit_density(ps, DensitySettings(y_min=lo, y_max=hi)).parameters["h"][0]
        for key, (lo, hi) in LOCAL_H.items()
    }
    return {
        "h": h,
        "h_err": h_err,
        "h_err_unscaled": info.get("stderr_unscaled", h_err),
        "h_chi2_dof": fit.chi2_dof,
        "h_covariance": fit.info["uncertainty"]["covariance"],
        "T_bar": fit.parameters["T"][0],
        **local,
        "T_base": float(T.mean[first]),
        "T_base_err": float(T.stderr[first]),
        "u_base": float(u.mean[first]),
        "u_base_err": float(u.stderr[first]),
        "u_mean": float(np.sum(n.mean[ok] * u.mean[ok]) / np.sum(n.mean[ok])),
        "steady": bool(ps.attrs.get("steady", False)),
        "steadiness_u_p": float(ps.attrs.get("steadiness_u_p", np.nan)),
        "steadiness_T_p": float(ps.attrs.get("steadiness_T_p", np.nan)),
        **kinetic_energy_trend(path, KE_FROM),
    }


@contextlib.contextmanager
def locked_record():
    """The JSON record, read and written back under an exclusive lock (two runs at once)."""
    with open(LOCK, "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        record = json.loads(OUT.read_text()) if OUT.exists() else {"runs": []}
        yield record
        OUT.write_text(json.dumps(record, indent=1, allow_nan=False) + "\n")


def row_name(name: str, seed: int) -> str:
    return name if seed == 1 else f"{name}-seed{seed}"


def order(rows: list[dict]) -> list[dict]:
    """Rows in the order of RUNS (unknown names last), seed 1 first within a setting."""
    rank = {n: i for i, n in enumerate(RUNS)}
    return sorted(rows, key=lambda r: (rank.get(r.get("setting_name", r["name"]), len(rank)),
                                       r.get("seed", 1)))  # fmt: skip


def _spacing(run: dict) -> float:
    for item in run.get("overrides", []):
        if item.startswith("engine.base.spacing="):
            return float(item.split("=", 1)[1])
    return 1.0  # touching disks, the scene's default


def plot(record: dict) -> Path:
    """h (top) and the kinetic-energy trend (bottom) against each knob tried, one column per
    knob; the paper's h ± 10 % shaded; seed 1 joined by lines, other seeds as small squares;
    open markers: not steady."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = {r["name"]: r for r in record["runs"]}
    conventions = [  # the measured ones, in this order
        (n, tick)
        for n, tick in (
            ("lammps", "LAMMPS\n(e_base 0.6)"),
            ("clip-lammps", "LAMMPS\n+ clip"),
            ("literal", "literal"),
            ("clip", "clip F_n"),
            ("clip-s1.03-gt0.5", "clip, 977\n+ γ_t"),
            ("clip-dis", "clip,\ndisordered"),
        )
        if n in runs
    ]
    seeds: dict[str, list[dict]] = {}  # setting -> its rows of seeds other than 1
    for r in record["runs"]:
        if r.get("seed", 1) != 1:
            seeds.setdefault(r["setting_name"], []).append(r)
    by_spacing = lambda names: [(_spacing(runs[n]), n) for n in names if n in runs]  # noqa: E731
    panels = {
        "base spacing / σ": {
            "F_n clipped": by_spacing(
                ["clip", "clip-s1.03", "clip-s1.04", "clip-s1.05", "clip-s1.07", "clip-s1.10"]
            ),
            "not clipped": by_spacing(["s0.97", "literal", "s1.01", "s1.03", "s1.05"]),
        },  # fmt: skip
        "friction μ": {
            "clip, 977-disk base": [
                (0.5, "clip-s1.03"),
                (0.6, "clip-s1.03-mu0.6"),
                (0.8, "clip-s1.03-mu0.8"),
            ],
            "clip, touching base": [(0.5, "clip"), (0.8, "clip-mu0.8")],
            "not clipped, touching": [(0.5, "literal"), (0.8, "mu0.8")],
        },  # fmt: skip
        "convention (touching base unless said)": {
            "": [(i, n) for i, (n, _) in enumerate(conventions)]
        },
    }
    fig, axes = plt.subplots(2, 3, figsize=(12, 6.4), layout="constrained", sharey="row",
                             sharex="col")  # fmt: skip
    for col, (label, series) in enumerate(panels.items()):
        top, bottom = axes[0, col], axes[1, col]
        top.axhspan(PAPER_H * 0.9, PAPER_H * 1.1, color="0.9", label="paper h = 2.24 ± 10 %")
        top.axhline(PAPER_H, color="0.5", lw=1)
        bottom.axhspan(-1, 1, color="0.9", label="|trend| ≤ 1 %/100 τ")
        bottom.axhline(0, color="0.5", lw=1)
        for (name, points), colour in zip(series.items(), ("C0", "C1", "C2"), strict=False):
            pts = sorted((x, runs[n]) for x, n in points if n in runs)
            if not pts:
                continue
            xs = [x for x, _ in pts]
            for ax, key in ((top, "h"), (bottom, "ke_drift_pct_per_100")):
                ax.plot(xs, [r[key] for _, r in pts], "-", color=colour, label=name or None)
                for x, r in pts:
                    ax.plot(x, r[key], "o", color=colour,
                            mfc=colour if r["steady"] else "white")  # fmt: skip
            for x, r in pts:
                top.errorbar(x, r["h"], yerr=r["h_err"], color=colour, capsize=2)
            for x, n in points:
                for r in seeds.get(n, []):
                    for ax, key in ((top, "h"), (bottom, "ke_drift_pct_per_100")):
                        ax.plot(x, r[key], "s", ms=4, color=colour,
                                mfc=colour if r["steady"] else "white")  # fmt: skip
        if col == 2:
            bottom.set_xticks(range(len(conventions)), [tick for _, tick in conventions])
            bottom.set_xlim(-0.5, len(conventions) - 0.5)
        bottom.set_xlabel(label)
        top.legend(fontsize=7, loc="upper right")
    axes[0, 0].set_ylabel("h / σ (fit of n over 0 ≤ y ≤ 5.5)")
    axes[1, 0].set_ylabel("kinetic energy trend, 700 ≤ t < 1500\n[% of its mean per 100 τ]")
    axes[1, 0].legend(fontsize=7, loc="upper left")
    fig.suptitle(f"MN01 silent choices, friction from the touch (squares: seeds 2, 3), "
                 f"{record.get('t_end', 1500) - record.get('window', 500):g} ≤ t < "
                 f"{record.get('t_end', 1500):g} (open marker: the profile test finds it "
                 "unsteady)", fontsize=10)  # fmt: skip
    FIGURE.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(FIGURE, dpi=110)
    return FIGURE


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--t-end", type=float, default=1500.0)
    parser.add_argument("--window", type=float, default=500.0)
    parser.add_argument("--only", nargs="*", default=None, choices=list(RUNS))
    parser.add_argument("--seeds", type=int, nargs="+", default=[1])
    parser.add_argument("--keep", type=Path, default=None, help="keep (and reuse) run files")
    parser.add_argument("--plot", action="store_true", help="only redraw the figure")
    args = parser.parse_args()
    if args.plot:
        print(plot(json.loads(OUT.read_text())))
        return
    with contextlib.ExitStack() as stack:
        folder = args.keep or Path(stack.enter_context(tempfile.TemporaryDirectory()))
        folder.mkdir(parents=True, exist_ok=True)
        for name in args.only or list(RUNS):
            setting, overrides = RUNS[name]
            for seed in args.seeds:
                path = folder / f"{row_name(name, seed)}-t{args.t_end:g}.h5"
                cost = {}
                if not complete(path):
                    cost = run_file(name, seed, args.t_end, args.window, overrides, path)
                row = {"name": row_name(name, seed), "setting_name": name, "seed": seed,
                       "setting": setting, "overrides": overrides, **analyse(path),
                       **cost}  # fmt: skip
                print(
                    f"{row['name']:18s} h = {row['h']:.3f} ± {row['h_err']:.3f} "
                    f"(χ²/dof {row['h_chi2_dof']:.0f}; {row['h_lower']:.2f} low, "
                    f"{row['h_upper']:.2f} high)"
                    f"  T(0.5) = {row['T_base']:.3f}  "
                    f"u(0.5) = {row['u_base']:.3f}  u_mean = {row['u_mean']:.3f}  "
                    f"p_u = {row['steadiness_u_p']:.2g}  p_T = {row['steadiness_T_p']:.2g}  "
                    f"KE trend {row['ke_drift_pct_per_100']:+.2f} %/100τ  "
                    f"({row.get('wall_s', 0):.0f} s)\n    KE/100τ: "
                    + " ".join(f"{e:.0f}" for e in row["ke_blocks"]),
                    flush=True,
                )
                with locked_record() as record:
                    rows = {r["name"]: r for r in record.get("runs", [])}
                    rows[row["name"]] = {**rows.get(row["name"], {}), **row}  # keeps its cost
                    record.update(
                        summary=(
                            "Silent choices one at a time (and named combinations) from the "
                            "literal reading, friction counted from the touch; N = 1000, "
                            f"L = 1002, sin θ = 0.45, profiles over {args.t_end - args.window:g}"
                            f" ≤ t < {args.t_end:g}; h from the density fit of the report over "
                            f"0 ≤ y ≤ {DENSITY_Y_MAX}, T and u in the first layer (y = 0.5), "
                            f"KE trend: slope of the translational kinetic energy over "
                            f"{KE_FROM:g} ≤ t < {args.t_end:g} in % of its mean per 100 τ. "
                            "Made by benchmarks/calibrate_mn01.py."
                        ),
                        t_end=args.t_end,
                        window=args.window,
                        runs=order(list(rows.values())),
                    )
    plot(json.loads(OUT.read_text()))


if __name__ == "__main__":
    main()
