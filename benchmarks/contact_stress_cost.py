"""What per-step contact-stress accumulation would cost the built-in DEM engine: an estimate.

    .venv/bin/python benchmarks/contact_stress_cost.py                 # MN01, N = 1000
    .venv/bin/python benchmarks/contact_stress_cost.py --n 4000 --rounds 20

The built-in engine has no ``contact_stress`` capability yet (docs/profiles.md, "Readers and
what they provide"): the sums of granflow.stress would have to be integrated inside its force
loop, every step, on the profile's grid. This benchmark measures the arithmetic and scatter of
that accumulation without touching the kernel: a compiled loop (``_accumulate``) that splits
each contact's branch line between the layers and adds its six sums, the way a force loop
would, over the contacts of a real state of the scene (found geometrically from the
Simulation's frame: every overlapping pair, base disks included; the forces are stand-ins, the
cost does not depend on their values). Rounds alternate (ABAB) between ``--steps`` DEM steps
and the same number of accumulation passes over that round's contacts, in one process; the
ratio accumulation / step is reported with a bootstrap 90 % interval. It leaves out what only
the real kernel shows (registers and cache traffic the extra work takes from the force loop),
so read it as a lower bound on the in-kernel cost, not the cost.
"""

from __future__ import annotations

import argparse
import math
import sys
import time

import numba
import numpy as np


@numba.njit(cache=True)
def _accumulate(ya, b, f, ti, tj, y_lo, w, out, dt):
    """Add dt × the contact sums of granflow.stress.contact_layer_sums (branch split)."""
    L = out.shape[0]
    for c in range(ya.size):
        y0, dy = ya[c], b[c, 1]
        k0 = int(math.floor((y0 - y_lo) / w))
        k1 = int(math.floor((y0 + dy - y_lo) / w))
        lo, hi = max(min(k0, k1), 0), min(max(k0, k1), L - 1)
        gamma = b[c, 0] * f[c, 1] - b[c, 1] * f[c, 0]
        for k in range(lo, hi + 1):
            if k0 == k1:
                s1, s2 = 0.0, 1.0
            else:
                e = y_lo + k * w
                a = min(max((e - y0) / dy, 0.0), 1.0)
                z = min(max((e + w - y0) / dy, 0.0), 1.0)
                s1, s2 = min(a, z), max(a, z)
            lam = s2 - s1
            if lam <= 0.0:
                continue
            mom = 0.5 * (s2 * s2 - s1 * s1)
            ramp = ((y0 - y_lo - k * w) * lam + dy * mom) / w
            out[k, 0] += dt * b[c, 0] * f[c, 0] * lam
            out[k, 1] += dt * b[c, 0] * f[c, 1] * lam
            out[k, 2] += dt * dy * f[c, 0] * lam
            out[k, 3] += dt * dy * f[c, 1] * lam
            out[k, 4] += dt * dy * (ti[c] * lam - (ti[c] + tj[c]) * mom)
            out[k, 5] += dt * gamma * ramp


@numba.njit(cache=True)
def _repeat(n_steps, ya, b, f, ti, tj, y_lo, w, out, dt):
    """``n_steps`` passes in one compiled call: no call overhead, as inside a force loop."""
    for _ in range(n_steps):
        _accumulate(ya, b, f, ti, tj, y_lo, w, out, dt)


def touching(frame):
    """(i, branch) of every overlapping pair of a frame (periodic in x), base disks included."""
    x = np.asarray(frame.position, float)
    r = 0.5 * np.asarray(frame.diameter, float)
    Lx = float(frame.box.length[0])
    order = np.argsort(x[:, 0])
    xs = x[order]
    i_out, b_out = [], []
    reach = 2.0 * r.max()
    for a in range(len(xs)):
        for shift in (0.0, Lx, -Lx):
            dx = xs[:, 0] + shift - xs[a, 0]
            near = np.flatnonzero((np.abs(dx) < reach) & (np.arange(len(xs)) > a))
            d = np.column_stack([dx[near], xs[near, 1] - xs[a, 1]])
            hit = np.hypot(d[:, 0], d[:, 1]) < r[order[a]] + r[order[near]]
            i_out += [order[a]] * int(hit.sum())
            b_out += list(d[hit])
    return np.asarray(i_out, np.int64), np.asarray(b_out, float).reshape(-1, 2)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--n", type=int, default=1000, help="flowing disks (L = 1.002 N)")
    parser.add_argument(
        "--warm", type=int, default=200000, help="steps before timing (20 tau: the flow has formed)"
    )
    parser.add_argument("--steps", type=int, default=1000, help="steps per round")
    parser.add_argument("--rounds", type=int, default=10)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args(argv)
    if min(args.n, args.steps, args.rounds) < 1 or args.warm < 0:
        parser.error("--n, --steps and --rounds must be >= 1, --warm >= 0")
    from dem_scaling import mn01  # this folder: the same scene as the scaling benchmark
    from granflow_dem.simulation import Simulation

    from granflow.stress import Contacts, LayerGrid, contact_layer_sums

    sim = Simulation(mn01(args.n), seed=args.seed, source="benchmarks/contact_stress_cost.py")
    sim.advance(args.warm)
    rng = np.random.default_rng(0)
    grid = LayerGrid(-0.5, 1.0, 64)
    out = np.zeros((grid.n_layers, 6))
    step_t, acc_t, counts = [], [], []
    for _ in range(args.rounds):
        t0 = time.perf_counter()
        sim.advance(args.steps)
        step_t.append(time.perf_counter() - t0)
        fr = sim.frame()
        i, b = touching(fr)
        k = len(i)
        counts.append((k, sim.contact_count))
        ya = np.asarray(fr.position, float)[i, 1]
        f, ti, tj = rng.normal(0, 1, (k, 2)), rng.normal(0, 1, k), rng.normal(0, 1, k)
        check = np.zeros_like(out)  # compiles outside the timing, and is granflow.stress's sum
        _accumulate(ya, b, f, ti, tj, -0.5, 1.0, check, 1.0)
        _repeat(1, ya, b, f, ti, tj, -0.5, 1.0, check.copy(), 1.0)
        want = contact_layer_sums(Contacts(i, i, b, f, ti, tj), fr.position[:, 1], grid)
        if not np.allclose(check, want, rtol=1e-12, atol=1e-12):
            raise SystemExit("contact_stress_cost: _accumulate differs from granflow.stress")
        t0 = time.perf_counter()
        _repeat(args.steps, ya, b, f, ti, tj, -0.5, 1.0, out, sim.dt)
        acc_t.append(time.perf_counter() - t0)
    ratio = np.asarray(acc_t) / np.asarray(step_t)
    boot = np.median(rng.choice(ratio, (2000, ratio.size)), axis=1)
    lo, hi = np.percentile(boot, [5, 95])
    print(
        f"MN01-type scene, N = {sim.n_flow}, from step {args.warm}: {args.rounds} rounds of "
        f"{args.steps} steps; {np.mean([c[0] for c in counts]):.0f} overlapping pairs per state "
        f"(base included; the engine counts {np.mean([c[1] for c in counts]):.0f} contacts)"
    )
    print(
        f"DEM step: median {1e9 * np.median(step_t) / (args.steps * sim.n_flow):.1f} "
        f"ns/particle-step; accumulation: {1e9 * np.median(acc_t) / args.steps:.0f} ns/step, "
        f"{1e9 * np.median(acc_t) / args.steps / max(np.mean([c[0] for c in counts]), 1):.0f} "
        "ns/contact"
    )
    print(
        f"accumulation / step time: median {np.median(ratio):.4f} "
        f"(90 % interval [{lo:.4f}, {hi:.4f}])"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
