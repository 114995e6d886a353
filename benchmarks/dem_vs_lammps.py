"""The MN01 scene in granflow's DEM engine and in LAMMPS: speed side by side, profiles compared.

    .venv/bin/python benchmarks/dem_vs_lammps.py                        # LAMMPS's convention
    .venv/bin/python benchmarks/dem_vs_lammps.py --convention per-pair  # e_n = 0.7 for every pair
    .venv/bin/python benchmarks/dem_vs_lammps.py --control              # LAMMPS vs LAMMPS
    .venv/bin/python benchmarks/dem_vs_lammps.py --t-end 200 --window 100 200 --replicas 2

Both engines start from the same particles (one seeded initial state: positions, velocities,
spins), run the same scene for the same simulated time (default t = 0..40, profiles over
20 ≤ t < 40) with the same time step, one thread each, in this one process (for each replica
granflow first, then LAMMPS). The script prints both steps/s
(loop time only: granflow's compiled time loop, LAMMPS's "Loop time"), their ratio, granflow's
set-up time (kernel compile or cache load), the contact convention of each side, and whether
the layer profiles agree within statistical error: the density scale height h, and the
temperature T and mean velocity u layer by layer (and the density n, and the spin ω, which are
reported too). Profiles of both sides come from the same function
(``lammps_mn01.layer_profiles``), over frames taken at the same simulated times.

Contact conventions (``--convention``):

``lammps`` (default)
    LAMMPS ``gran/hooke/history`` + ``fix freeze``; granflow ``damping_convention = "lammps"``:
    one damping rate for every pair, so flow–flow e_n = 0.70 and flow–base e_n = 0.60;
    F_n not clipped; friction capped with μ|F_n|.
``per-pair``
    LAMMPS ``pair_style granular`` with ``damping coeff_restitution``; granflow
    ``damping_convention = "per_pair"``: every pair type has e_n = 0.70; F_n not clipped;
    friction capped with μ|F_n| in LAMMPS and μ max(F_n, 0) in granflow (they differ only in
    the last instants of a contact, when F_n < 0).

Both sides: granflow's ``clip_normal_force = false`` and ``onset_quadrature = false`` (no
dashpot correction at the start and end of a contact, as in LAMMPS), the tangential dashpot
the scene asks for as a fraction of each pair's normal dashpot (LAMMPS: γ_t = ratio × γ_n, or
x_γt = ratio), I = m d²/8. The two velocity-Verlet variants still differ slightly: at
dt = t_c/50 a head-on flow–flow collision rebounds with e_n = 0.6994 in granflow (dashpot on
the predicted end-of-step velocity) and 0.6971 in LAMMPS (on the half-step velocity).

Statistics: a flow that is still in its transient (h grows for a few hundred τ) wanders as a
whole, slowly, and time blocks inside one run do not see that: two LAMMPS runs whose starts
differ by 1e-9 disagree by several block errors (``--control`` measures it). So each engine
runs ``--replicas`` R times (default 3) from the same start with 1e-9 velocity noise (stream r
for replica r, replica 0 unperturbed, the same R starts on both sides), and the errors are the
replica spread: per layer (and for h, one value a replica) a pooled-variance t test with
2R − 2 degrees of freedom, its standard error never below what the runs' block errors give
(replicas that have not parted yet have no spread). A field agrees when its smallest p over
the compared layers, times their number, is above 0.01 (Bonferroni, valid however the layers
are correlated). Layers are
compared where every replica of both sides has at least ``--min-count`` particle-frames. With
``--replicas 1`` the single runs' block errors are used instead (a z test), which is quicker
and too strict. Agreement is statistical: the two engines' trajectories part within a few
collision times, so only averages can agree.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import lammps_mn01 as lm  # noqa: E402

CONVENTIONS = {"lammps": "gran/hooke/history", "per-pair": "granular"}
FIELDS = ("n", "u", "T", "omega")
P_AGREE = 0.01


# --------------------------------------------------------------------------- granflow's side


def granflow_skin() -> float:
    """granflow's default Verlet skin (numerics.skin), which its side of the comparison runs."""
    from granflow.scene import NumericsConfig

    return NumericsConfig().skin


def granflow_config(scene: lm.Scene, particle_file: Path, *, onset: bool = False):
    """granflow's SceneConfig for ``scene``: the same physics, time step and particles."""
    from granflow_dem.config import SceneConfig

    convention = "lammps" if scene.convention == "gran/hooke/history" else "per_pair"
    return SceneConfig.model_validate(
        {
            "domain": {"length": scene.length},
            "gravity": {"sin_theta": scene.sin_theta},
            "particles": {"source": "file", "file": str(particle_file), "diameter": 1.0},
            "contact": {
                "e_n": scene.e_n,
                "k_n": scene.k_n,
                "k_t": scene.k_t,
                "mu": scene.mu,
                "gamma_t_ratio": scene.gamma_t_over_gamma_n,
                "clip_normal_force": False,
                "damping_convention": convention,
                "onset_quadrature": onset,
            },
            "base": {
                "layout": "regular",
                "diameter": scene.base_diameter,
                "spacing": scene.base_spacing,
                "y": 0.0,
            },
            "numerics": {"dt": scene.dt},
        }
    )


@dataclass
class GranflowTiming:
    steps: int
    loop_seconds: float  # inside Simulation.advance only
    setup_seconds: float  # Simulation(...) + a first step: kernels compiled or loaded
    n_particles: int
    cpu_seconds: float  # CPU time of this thread inside Simulation.advance
    #: "built ahead of time" where `granflow compile` built this kernel (granflow_dem.ahead),
    #: else "JIT"; the same numbers either way
    kernels: str = "JIT"

    @property
    def steps_per_second(self) -> float:
        return self.steps / self.loop_seconds


def frame_columns(frame) -> lm.DumpFrame:
    """A granflow Frame in the column form ``layer_profiles`` reads (type 1 flow, 2 fixed)."""
    omega = frame.omega if frame.omega is not None else np.zeros(frame.n_particles)
    return lm.DumpFrame(
        int(frame.step),
        {
            "type": np.where(frame.fixed, 2.0, 1.0),
            "x": frame.position[:, 0],
            "y": frame.position[:, 1],
            "vx": frame.velocity[:, 0],
            "vy": frame.velocity[:, 1],
            "omegaz": omega,
        },
    )


def run_granflow(
    scene: lm.Scene, plan: lm.RunPlan, workdir: Path, *, onset: bool = False, ahead: bool = False
):
    """Run the scene in granflow's engine; return (timing, profiles, describe()). ``ahead``:
    build its kernels ahead of time first where they are not (what ``granflow compile`` of
    the scene does), so that the run uses that build."""
    from granflow_dem import Simulation, specialise

    particle_file = lm.flow_particles_csv(scene, workdir / "mn01_flow.csv")
    config = granflow_config(scene, particle_file, onset=onset)
    # numba compiles (or loads from its cache) part of the time loop on the first advance():
    # pay that on a throwaway copy, timed as set-up, so the loop time is the loop's
    start = time.perf_counter()
    first = Simulation(config, seed=scene.seed, source="benchmarks/dem_vs_lammps.py")
    first.advance(1)
    setup = time.perf_counter() - start
    if ahead and not isinstance(first.kernels, specialise.AheadKernels):
        specialise.build_ahead_of_time(first.kernels, first.flags)
        specialise._loaded.clear()  # (the next Simulation finds the build)
    sim = Simulation(config, seed=scene.seed, source="benchmarks/dem_vs_lammps.py")
    if abs(sim.dt - scene.dt) > 1e-12 * scene.dt:
        raise RuntimeError(f"granflow chose dt = {sim.dt}, LAMMPS runs {scene.dt}")
    n_before, n_window, every = plan.steps(scene.dt)
    n_total = round(plan.t_end / scene.dt)
    frames: list[lm.DumpFrame] = []
    loop = cpu = 0.0

    def advance(n: int) -> None:
        nonlocal loop, cpu
        t0, c0 = time.perf_counter(), time.thread_time()
        sim.advance(n)
        loop += time.perf_counter() - t0
        cpu += time.thread_time() - c0

    # LAMMPS's dump writes on the steps that are multiples of `every` (from n_before on, up to
    # the end of the window run); take granflow's frames on exactly those steps
    first = -(-n_before // every) * every
    for target in range(first, n_before + n_window + 1, every):
        advance(target - sim.state.step)
        frames.append(frame_columns(sim.frame()))
    advance(n_total - sim.state.step)
    profiles = lm.layer_profiles(
        frames,
        length=scene.length,
        origin=scene.profile_origin,
        dt=scene.dt,
        window=plan.window,
    )
    built = "built ahead of time" if isinstance(sim.kernels, specialise.AheadKernels) else "JIT"
    timing = GranflowTiming(n_total, loop, setup, sim.n_flow + scene.n_base, cpu, built)
    return timing, profiles, sim.describe()


# --------------------------------------------------------------------------- comparing


@dataclass
class Ensemble:
    """One engine's replicas: per-replica profiles, pooled into means and replica spreads."""

    name: str
    replicas: list[lm.Profiles]

    @property
    def y(self) -> np.ndarray:
        return self.replicas[0].y

    @property
    def count(self) -> np.ndarray:
        """Particle-frames per layer in the replica with the fewest."""
        return np.min([p.count for p in self.replicas], axis=0)

    def values(self, name: str) -> np.ndarray:
        """(replicas, layers) for a field; (replicas,) for ``"h"``."""
        if name == "h":
            return np.array([p.h[0] for p in self.replicas])
        return np.stack([p.fields[name][0] for p in self.replicas])

    def block_error(self, name: str) -> np.ndarray:
        """Standard error of the replica mean from the runs' own block errors."""
        if name == "h":
            errors = np.array([p.h[1] for p in self.replicas])
        else:
            errors = np.stack([p.fields[name][1] for p in self.replicas])
        return np.sqrt(np.mean(errors**2, axis=0) / len(self.replicas))

    def mean_and_error(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Mean over replicas and its standard error: the replica spread / sqrt(R) when there
        are several replicas (never below the block errors), else the single run's block
        error."""
        values = self.values(name)
        if len(self.replicas) == 1:
            p = self.replicas[0]
            return (values[0], p.h[1]) if name == "h" else p.fields[name]
        spread = values.std(axis=0, ddof=1) / math.sqrt(values.shape[0])
        return values.mean(axis=0), np.fmax(spread, self.block_error(name))


@dataclass
class Comparison:
    name: str
    tests: int  # layers compared (1 for h)
    min_p: float
    max_abs_t: float
    worst_y: float
    method: str

    @property
    def agrees(self) -> bool:
        # Bonferroni: valid however strongly neighbouring layers are correlated (a slow global
        # fluctuation moves them together)
        return self.tests > 0 and self.min_p * self.tests > P_AGREE


def compare(a: Ensemble, b: Ensemble, name: str, min_count: float) -> Comparison:
    """Two-sided tests of a == b, layer by layer (or for h).

    With R >= 2 replicas a side: a pooled-variance t test on the replica means (2R - 2 degrees
    of freedom). With one run a side: a z test on the block errors, which are too small while
    the flow is still in its transient (``--control`` shows by how much).
    """
    from scipy.stats import norm
    from scipy.stats import t as t_dist

    va, vb = a.values(name), b.values(name)
    ra, rb = va.shape[0], vb.shape[0]
    if name == "h":
        va, vb = va[:, None], vb[:, None]
        use = np.ones(1, bool)
        y = np.array([np.nan])
    else:
        use = (a.count >= min_count) & (b.count >= min_count)
        y = a.y
    use &= np.all(np.isfinite(va), axis=0) & np.all(np.isfinite(vb), axis=0)
    if ra >= 2 and rb >= 2:
        ma, mb = va.mean(axis=0), vb.mean(axis=0)
        dof = ra + rb - 2
        pooled = (np.sum((va - ma) ** 2, axis=0) + np.sum((vb - mb) ** 2, axis=0)) / dof
        se = np.sqrt(pooled * (1.0 / ra + 1.0 / rb))
        # floor: the block errors of the replica means. Replicas that have not yet parted
        # (a short run; a layer of disks in free flight) have almost no spread, which would
        # make any difference between the engines look significant.
        se = np.fmax(se, np.atleast_1d(np.hypot(a.block_error(name), b.block_error(name))))
        method = f"t test on {ra}+{rb} replicas ({dof} dof; block errors as a floor)"

        def p_of(t):
            return 2.0 * t_dist.sf(np.abs(t), dof)
    else:
        ma, ea = a.mean_and_error(name)
        mb, eb = b.mean_and_error(name)
        ma, mb = np.atleast_1d(ma), np.atleast_1d(mb)
        se = np.sqrt(np.atleast_1d(ea) ** 2 + np.atleast_1d(eb) ** 2)
        method = "z test on block errors (one run a side)"

        def p_of(t):
            return 2.0 * norm.sf(np.abs(t))

    use &= np.isfinite(se) & (se > 0)
    if not use.any():
        return Comparison(name, 0, float("nan"), float("nan"), float("nan"), method)
    t = (ma[use] - mb[use]) / se[use]
    p = p_of(t)
    worst = int(np.argmin(p))
    return Comparison(
        name, int(use.sum()), float(p[worst]), float(abs(t[worst])), float(y[use][worst]), method
    )


def print_agreement(a: Ensemble, b: Ensemble, min_count: float) -> list[Comparison]:
    """Print the h, n, u, T, ω comparisons; return them."""
    results = []
    for name in ("h", *FIELDS):
        c = compare(a, b, name, min_count)
        results.append(c)
        verdict = "agree" if c.agrees else "DIFFER"
        if name == "h":
            (ha, ea), (hb, eb) = a.mean_and_error("h"), b.mean_and_error("h")
            print(f"  {c.method}; agreement: every p > {P_AGREE} / tests (Bonferroni)")
            print(
                f"      h: {a.name} {ha:.3f} ± {ea:.3f}, {b.name} {hb:.3f} ± {eb:.3f}: "
                f"|t| = {c.max_abs_t:.2f}, p = {c.min_p:.3g} -> {verdict}"
            )
        else:
            print(
                f"  {c.name:>5}: {c.tests} layers, smallest p = {c.min_p:.3g} "
                f"(|t| = {c.max_abs_t:.2f} at y = {c.worst_y:g}) -> {verdict}"
            )
    asked = [c.agrees for c in results if c.name in ("h", "u", "T")]
    print(f"  verdict (h, T, u): {'AGREE' if all(asked) else 'DISAGREE'} within statistical error")
    return results


def side_by_side(a: Ensemble, b: Ensemble, min_count: float) -> str:
    head = f"{'y':>5} " + "".join(f"{f + ' ' + a.name:>20}{f + ' ' + b.name:>20}" for f in FIELDS)
    rows = [head]
    for k, y in enumerate(a.y):
        if a.count[k] < min_count and b.count[k] < min_count:
            continue
        cells = ""
        for f in FIELDS:
            for e in (a, b):
                mean, err = (np.atleast_1d(v)[k] for v in e.mean_and_error(f))
                cells += f"{mean:>11.4g}±{err:<8.2g}"
        rows.append(f"{y:5.1f} {cells}")
    return "\n".join(rows)


def replica_scene(scene: lm.Scene, r: int) -> lm.Scene:
    """Replica r: replica 0 is the scene itself, the others add 1e-9 velocity noise (stream r)."""
    if r == 0:
        return scene
    return replace(scene, perturbation=1e-9, perturbation_stream=r)


# --------------------------------------------------------------------------- the script


def main(argv: list[str] | None = None) -> int:
    # one thread each, decided before numba (imported by granflow_dem) or LAMMPS is loaded
    os.environ.setdefault("NUMBA_NUM_THREADS", "1")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--convention", choices=sorted(CONVENTIONS), default="lammps")
    parser.add_argument("--t-end", type=float, default=40.0, help="simulated time, tau")
    parser.add_argument(
        "--window",
        type=float,
        nargs=2,
        default=(20.0, 40.0),
        metavar=("START", "END"),
        help="profile window, tau",
    )
    parser.add_argument("--dump-interval", type=float, default=0.5, help="tau between frames")
    parser.add_argument(
        "--replicas",
        type=int,
        default=3,
        help="runs per engine from the same start to within 1e-9 (errors from their spread)",
    )
    parser.add_argument("--n-flow", type=int, default=1000)
    parser.add_argument("--length", type=float, default=1002.0)
    parser.add_argument("--base-spacing", type=float, default=1.0)
    parser.add_argument(
        "--gamma-t-ratio",
        type=float,
        default=0.0,
        help="tangential dashpot / normal dashpot (granflow's MN01 default 0)",
    )
    parser.add_argument("--seed", type=int, default=2002)
    parser.add_argument(
        "--lammps-skin",
        type=float,
        help="LAMMPS's neighbour skin, sigma; default granflow's numerics.skin, which granflow "
        "runs (0.1: LAMMPS's own fastest here, docs/performance.md)",
    )
    parser.add_argument(
        "--min-count",
        type=float,
        default=100.0,
        help="particle-frames a layer needs in every replica on both sides to be compared",
    )
    parser.add_argument(
        "--ahead-of-time",
        dest="ahead",
        action="store_true",
        help="build granflow's kernels ahead of time first, as `granflow compile` would "
        "(else the run uses them only where they were built)",
    )
    parser.add_argument(
        "--onset-quadrature",
        action="store_true",
        help="keep granflow's onset quadrature on (LAMMPS has none)",
    )
    parser.add_argument(
        "--control",
        action="store_true",
        help="calibrate the agreement test: LAMMPS replicas against other LAMMPS replicas "
        "instead of granflow against LAMMPS; they must agree",
    )
    parser.add_argument("--workdir", type=Path, help="keep LAMMPS's inputs, logs, dumps here")
    parser.add_argument("--json", type=Path, help="also write the numbers to this file")
    args = parser.parse_args(argv)
    if args.replicas < 1:
        parser.error(f"--replicas must be >= 1, got {args.replicas}")
    try:
        scene = lm.Scene(
            n_flow=args.n_flow,
            length=args.length,
            base_spacing=args.base_spacing,
            gamma_t_over_gamma_n=args.gamma_t_ratio,
            seed=args.seed,
            convention=CONVENTIONS[args.convention],
            neighbor_skin=args.lammps_skin if args.lammps_skin is not None else granflow_skin(),
        )
        plan = lm.RunPlan(
            t_end=args.t_end, window=tuple(args.window), dump_interval=args.dump_interval
        )
    except ValueError as err:
        parser.error(str(err))

    n_steps = round(plan.t_end / scene.dt)
    print(
        f"MN01 scene: N = {scene.n_flow} flowing disks, L = {scene.length:g}, {scene.n_base} "
        f"base disks (spacing {scene.base_spacing:g}), sin θ = {scene.sin_theta}, "
        f"k_n = {scene.k_n:g}, k_t = {scene.k_t:g}, e_n = {scene.e_n}, μ = {scene.mu}, "
        f"γ_t/γ_n = {scene.gamma_t_over_gamma_n:g}, seed {scene.seed}"
    )
    print(
        f"dt = t_c/{scene.n_c} = {scene.dt:.6g}; t = 0 .. {plan.t_end:g} ({n_steps} steps); "
        f"profiles over {plan.window[0]:g} <= t < {plan.window[1]:g}, a frame every "
        f"{plan.dump_interval:g}; {args.replicas} replica(s) per engine"
    )
    print(
        f"Verlet skins (time only, not the trajectory): granflow {granflow_skin():g} "
        f"(its default), LAMMPS {scene.neighbor_skin:g}"
    )
    load_before = os.getloadavg()[0]
    print(f"load average before: {load_before:.2f} (2 cores shared; timings move with it)")
    g_runs, l_runs = [], []
    with contextlib.ExitStack() as stack:
        workdir = args.workdir or Path(stack.enter_context(tempfile.TemporaryDirectory()))
        for r in range(args.replicas):
            rep = replica_scene(scene, r)
            sub = workdir / f"replica{r}"
            sub.mkdir(parents=True, exist_ok=True)
            if args.control:
                g_runs.append(lm.run_mn01(replica_scene(scene, args.replicas + r), plan, sub / "b"))
            else:
                g_runs.append(
                    run_granflow(rep, plan, sub, onset=args.onset_quadrature, ahead=args.ahead)
                )
            l_runs.append(lm.run_mn01(rep, plan, sub))
    load_after = os.getloadavg()[0]
    print(f"load average after: {load_after:.2f}")

    l_timing = l_runs[0].timing
    l_steps = sum(r.timing.steps for r in l_runs)
    l_loop = sum(r.timing.loop_seconds for r in l_runs)
    lammps_ens = Ensemble("LAMMPS", [r.profiles for r in l_runs])
    if args.control:
        other = Ensemble("LAMMPS'", [r.profiles for r in g_runs])
        print(
            f"\ncontrol: LAMMPS against LAMMPS' (other 1e-9 noise streams); "
            f"{scene.describe_convention()}"
        )
        print(
            f"\nprofiles ({other.replicas[0].n_frames} frames a replica; y = 0 one diameter "
            "above the base tops)"
        )
        results = print_agreement(other, lammps_ens, args.min_count)
        print("\n" + side_by_side(other, lammps_ens, args.min_count))
        write_json(args, scene, plan, results, {"control": True})
        return 0

    g_conv = (
        f"granflow dem: damping_convention = "
        f"{'lammps' if scene.convention == 'gran/hooke/history' else 'per_pair'}, "
        f"clip_normal_force = false, onset_quadrature = {str(args.onset_quadrature).lower()}, "
        f"gamma_t_ratio = {scene.gamma_t_over_gamma_n:g}"
    )
    print("\ncontact conventions")
    print("  " + g_conv)
    print("  " + scene.describe_convention())
    e_ff = lm.measure_restitution(scene, base=False)
    e_fb = lm.measure_restitution(scene, base=True)
    print(f"  LAMMPS measured head-on e_n at this dt: flow-flow {e_ff:.4f}, flow-base {e_fb:.4f}")

    g_steps = sum(t.steps for t, _, _ in g_runs)
    g_loop = sum(t.loop_seconds for t, _, _ in g_runs)
    g_rate, l_rate = g_steps / g_loop, l_steps / l_loop
    g_cpu = sum(t.cpu_seconds for t, _, _ in g_runs)
    l_cpu = sum(r.timing.cpu_seconds for r in l_runs)
    g_cpu_rate, l_cpu_rate = g_steps / g_cpu, l_steps / l_cpu
    setups = ", ".join(f"{t.setup_seconds:.2f}" for t, _, _ in g_runs)
    print("\nspeed (one thread each; all replicas)")
    print(
        f"  granflow: {g_steps} steps in {g_loop:.2f} s: {g_rate:,.0f} steps/s, "
        f"{g_rate * scene.n_flow / 1e6:.2f} M flowing-particle-steps/s; set-up per replica "
        f"(kernel compile or cache load) {setups} s; kernels "
        + ", ".join(sorted({t.kernels for t, _, _ in g_runs}))
    )
    print(
        f"  LAMMPS:   {l_steps} steps in {l_loop:.2f} s: {l_rate:,.0f} steps/s, "
        f"{l_rate * scene.n_flow / 1e6:.2f} M flowing-particle-steps/s"
    )
    print("  LAMMPS, first replica: " + lm.format_timing(l_timing, scene.n_flow))
    print(
        "  per replica, steps/s (granflow, LAMMPS): "
        + "; ".join(
            f"{t.steps_per_second:,.0f}, {r.timing.steps_per_second:,.0f}"
            for (t, _, _), r in zip(g_runs, l_runs, strict=True)
        )
    )
    ratio = g_rate / l_rate
    cpu_ratio = g_cpu_rate / l_cpu_rate
    print(f"  ratio granflow / LAMMPS = {ratio:.2f}x (wall clock)")
    print(
        f"  CPU time (this thread only; steadier on a shared machine): granflow "
        f"{g_cpu_rate:,.0f} steps/s, LAMMPS {l_cpu_rate:,.0f} steps/s (with its setup): "
        f"ratio {cpu_ratio:.2f}x"
    )

    granflow_ens = Ensemble("granflow", [p for _, p, _ in g_runs])
    print(
        f"\nprofiles ({granflow_ens.replicas[0].n_frames} frames a replica; y = 0 one diameter "
        "above the base tops)"
    )
    results = print_agreement(granflow_ens, lammps_ens, args.min_count)
    print("\n" + side_by_side(granflow_ens, lammps_ens, args.min_count))
    write_json(
        args,
        scene,
        plan,
        results,
        {
            "conventions": {"granflow": g_conv, "lammps": scene.describe_convention()},
            "granflow": {
                "steps": g_steps,
                "loop_seconds": g_loop,
                "steps_per_second": g_rate,
                "setup_seconds": [t.setup_seconds for t, _, _ in g_runs],
                "h": [p.h[0] for p in granflow_ens.replicas],
            },
            "lammps": {
                "steps": l_steps,
                "loop_seconds": l_loop,
                "steps_per_second": l_rate,
                "breakdown_percent": {k: l_timing.percent(k) for k in l_timing.breakdown},
                "neighbours_per_atom": l_timing.neighbours_per_atom,
                "h": [p.h[0] for p in lammps_ens.replicas],
                "e_n_flow_flow": e_ff,
                "e_n_flow_base": e_fb,
            },
            "ratio": ratio,
            "cpu": {
                "granflow_steps_per_second": g_cpu_rate,
                "lammps_steps_per_second": l_cpu_rate,
                "ratio": cpu_ratio,
            },
            "load_average": [load_before, load_after],
        },
    )
    return 0


def write_json(args, scene, plan, results, extra) -> None:
    if not args.json:
        return
    record = {
        "scene": asdict(scene),
        "granflow_skin": granflow_skin(),
        "plan": {
            "t_end": plan.t_end,
            "window": list(plan.window),
            "dump_interval": plan.dump_interval,
            "replicas": args.replicas,
        },
        "lammps_version": lm.lammps_version(),
        "agreement": {
            c.name: {
                "tests": c.tests,
                "min_p": c.min_p,
                "max_abs_t": c.max_abs_t,
                "agrees": c.agrees,
                "method": c.method,
            }
            for c in results
        },
    } | extra
    with atomic_json(args.json) as path:
        path.write_text(json.dumps(record, indent=2, default=float) + "\n")


@contextlib.contextmanager
def atomic_json(path: Path):
    """granflow's write-then-rename, so an interrupted run leaves no half-written JSON."""
    from granflow.atomic import atomic_output

    with atomic_output(path) as tmp:
        yield tmp


if __name__ == "__main__":
    sys.exit(main())
