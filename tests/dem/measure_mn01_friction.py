"""The MN01 profiles near the base with the working tree's step loop and with a git revision's
(the numbers of docs/dem.md, "What counting the slip from the touch changes in the flow"):

    .venv/bin/python tests/dem/measure_mn01_friction.py --rev main -o /tmp/mn01-friction
    .venv/bin/python tests/dem/measure_mn01_friction.py --rev main -o /tmp/mn01-friction \
        --seeds 1 2 3
    .venv/bin/python tests/dem/measure_mn01_friction.py --rev main -o /tmp/mn01-friction \
        --seeds 2 --loops rev --set engine.numerics.steps_per_contact=200 --set run.t_end=1000 \
        --set profile.t_start=750 --set profile.t_end=1000      # the old loop at n_c = 200

Runs the calibrated preset of ``granflow reproduce`` (granflow/presets/mn01_paper.toml: 1000
disks, on-the-fly profiles over 1000 <= t < 1500) for each seed and step loop, each as
``granflow simulate`` would, and prints T, u and omega in the layers below ``--top``: per seed
with the block standard errors, the difference in units of the combined error; then, with
several seeds, the mean over seeds with the standard error of that mean from the seeds'
scatter (which also sees the slow changes of state a run's blocks do not); and each run's
translational kinetic energy per 125 tau. About 4 minutes a run on the 2-core development
machine (n_c = 200: 9); runs already in the output folder are reused.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks"))

from dem_ab import step_loop, template_at  # noqa: E402

PRESET = ROOT / "granflow" / "presets" / "mn01_paper.toml"
FIELDS = ("T", "u", "omega")


def run(path: Path, template: str | None, seed: int, sets: list[str]) -> None:
    from granflow_dem import simulate

    try:  # where granflow simulate's scene resolution lives (it moves out of granflow.run)
        from granflow.scene import resolve_scene
    except ImportError:
        from granflow.run import resolve_scene

    _, cfg, settings, profile, _ = resolve_scene(PRESET, (f"run.seed={seed}", *sets))
    with step_loop(template):
        simulate(cfg, path, run=settings, profile=profile, source=str(PRESET))


def near_base(path: Path, top: float):
    """(y, {field: (mean, stderr)}) of the layers centred in 0 <= y < top."""
    from granflow.schema import read_profiles

    p = read_profiles(path)
    rows = (p.y >= 0) & (p.y < top)
    return p.y[rows], {k: (p.fields[k].mean[rows], p.fields[k].stderr[rows]) for k in FIELDS}


def kinetic_energy(path: Path, every: float = 125.0) -> list[float]:
    """The mean translational kinetic energy in each ``every`` tau of the run."""
    import h5py

    with h5py.File(path, "r") as f:
        g = f["observables/kinetic_energy_translational"]
        t, e = g["time"][()], g["value"][()]
    return [float(e[(t >= a) & (t < a + every)].mean()) for a in np.arange(0.0, t[-1], every)]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--rev", required=True, help="git revision of the other step loop")
    parser.add_argument("-o", "--output", type=Path, required=True, help="folder for the runs")
    parser.add_argument("--seeds", type=int, nargs="+", default=[1])
    parser.add_argument("--top", type=float, default=4.0, help="layers centred below this y")
    parser.add_argument("--set", action="append", default=[], help="override KEY=VALUE")
    parser.add_argument("--loops", choices=("both", "rev", "tree"), default="both")
    args = parser.parse_args(argv)
    args.output.mkdir(parents=True, exist_ok=True)
    loops = {args.rev: template_at(args.rev), "tree": None}
    if args.loops != "both":
        loops = {k: v for k, v in loops.items() if (k == "tree") == (args.loops == "tree")}
    tag = "".join(f"-{o.replace('/', '_')}" for o in args.set)
    data = {}
    print("translational kinetic energy, mean over each 125 tau from t = 0:")
    for seed in args.seeds:
        for name, template in loops.items():
            label = "tree" if template is None else "rev-" + name.replace("/", "_")
            path = args.output / f"{label}{tag}-seed{seed}.h5"
            if not path.exists():
                run(path, template, seed, args.set)
            energy = " ".join(f"{e:.0f}" for e in kinetic_energy(path))
            print(f"  {label}{tag} seed {seed}: {energy}")
            data[name, seed] = near_base(path, args.top)
    if len(loops) < 2:
        return 0
    y = data["tree", args.seeds[0]][0]
    print(f"MN01 preset 'paper', 1000 <= t < 1500: {args.rev} -> working tree")
    for seed in args.seeds:
        print(f"seed {seed}: {'field':>6} {'y':>5} {args.rev:>18} {'working tree':>18} diff/err")
        (_, a), (_, b) = data[args.rev, seed], data["tree", seed]
        for name in FIELDS:
            for k in range(y.size):
                (ma, ea), (mb, eb) = (a[name][0][k], a[name][1][k]), (b[name][0][k], b[name][1][k])
                print(
                    f"{'':8s}{name:>6} {y[k]:5.2f} {ma:10.4f} ± {ea:.4f} {mb:10.4f} ± {eb:.4f} "
                    f"{(mb - ma) / np.hypot(ea, eb):+8.2f}"
                )
    if len(args.seeds) > 1:
        n = len(args.seeds)
        print(f"mean over seeds {args.seeds} (error: the seeds' scatter / sqrt({n}))")
        for name in FIELDS:
            for k in range(y.size):
                stats = []
                for loop in loops:
                    values = np.array([data[loop, s][1][name][0][k] for s in args.seeds])
                    stats.append((values.mean(), values.std(ddof=1) / np.sqrt(n)))
                (ma, ea), (mb, eb) = stats
                print(
                    f"{'':8s}{name:>6} {y[k]:5.2f} {ma:10.4f} ± {ea:.4f} {mb:10.4f} ± {eb:.4f} "
                    f"{(mb - ma) / np.hypot(ea, eb):+8.2f}"
                )
    return 0


if __name__ == "__main__":
    sys.exit(main())
