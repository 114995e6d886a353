"""The compiled step loop against its numpy mirror (tests/dem/bookkeeping_mirror.py) on random
scenes: a check of the loop's bookkeeping, not of the physics (the mirror copies the
discretisation; tests/dem/test_oblique.py holds the physics to an independent integration)."""

from __future__ import annotations

import numpy as np
from granflow_dem.simulation import Simulation
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from granflow.stress import LayerGrid

from . import bookkeeping_mirror as mirror
from .conftest import particles, scene

LENGTH = 6.0


def kernel_springs(sim):
    s = sim.state
    out = {}
    if s.pair_xi is not None:
        for i, j, xi in zip(s.pair_i, s.pair_j, s.pair_xi, strict=True):
            if xi != 0:
                out[("pair", int(i), int(j))] = float(xi)
        if s.base_j is not None:
            for i in range(sim.n_flow):
                for slot in range(s.base_j.shape[1]):
                    if s.base_j[i, slot] >= 0 and s.base_xi[i, slot] != 0:
                        out[("base", i, int(s.base_j[i, slot]))] = float(s.base_xi[i, slot])
        if s.wall_xi is not None:
            for i in np.flatnonzero(s.wall_xi):
                out[("wall", int(i))] = float(s.wall_xi[i])
    return out


def mirror_params(sim):
    prm = law = sim.params
    b = sim.regular_base
    fl = sim.flags
    return {
        "dt": prm.dt,
        "L": prm.length,
        "gx": prm.gx,
        "gy": prm.gy,
        "kn": law.k_n,
        "kt": law.k_t,
        "mu": law.mu,
        "gcoef": law.gamma_coef,
        "gt_ratio": law.gamma_t_ratio,
        "friction": fl.friction,
        "rotation": fl.rotation,
        "clip": prm.clip_normal_force,
        "lammps": prm.lammps_damping,
        "onset": fl.onset,
        "base": fl.base,
        "wall": fl.wall,
        "wall_y": prm.wall_y,
        "base_x0": b.x0 if b else 0,
        "base_spacing": b.spacing if b else 1,
        "base_count": b.count if b else 0,
        "base_y": b.y if b else 0,
        "base_r": b.diameter / 2 if b else 0,
    }


def mirror_state(sim):
    s = sim.state
    n = sim.n_total
    return {
        "x": s.x.copy(),
        "v": s.v.copy(),
        "w": s.w.copy() if s.w is not None else np.zeros(n),
        "f": s.f.copy(),
        "tq": s.tq.copy() if s.tq is not None else np.zeros(n),
        "springs": kernel_springs(sim),
        "n_flow": sim.n_flow,
        "rad": sim.radius,
        "inv_m": sim.inv_m,
        "inv_I": sim.inv_I,
    }


configs = st.fixed_dictionaries(
    {
        "n": st.integers(1, 10),
        "seed": st.integers(0, 2**31),
        # (floor, (clip, lammps, onset)): each combination is its own compiled kernel, so the
        # contact-law variants are paired with one floor each to keep the compile time down;
        # on the base they are MN01's kernels: examples/mn01.toml's, the reproduction's
        # (clipped, run as the reproduction runs it: measuring the contact stress, the kernel
        # `make install` compiles) and tests/engine_lammps/test_compare.py's (LAMMPS')
        "case": st.sampled_from(
            [
                ("bumpy_base", (False, False, True)),
                ("flat_wall", (False, False, True)),
                ("bumpy_base", (True, False, True)),
                ("bumpy_base", (False, True, False)),
            ]
        ),
        "gamma_t": st.sampled_from([0.0, 0.5]),
        "e_n": st.sampled_from([0.3, 0.7, 1.0]),
    }
)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(configs)
def test_kernels_match_their_numpy_mirror(c):
    rng = np.random.default_rng(c["seed"])
    n = c["n"]
    floor, (clip, lammps, onset) = c["case"]
    # random, possibly overlapping disks in a small periodic box, low enough to hit the floor
    x = np.column_stack([rng.uniform(0, LENGTH, n), rng.uniform(0.4, 3.0, n)])
    v = rng.normal(0, 3, (n, 2))
    omega = rng.normal(0, 3, n)
    d = rng.uniform(0.8, 1.2, n)
    cfg = scene(
        ["gravity", "normal_contact", "tangential_friction", "rotation", floor, "periodic_x"],
        domain={"length": LENGTH},
        contact={
            "e_n": c["e_n"],
            "k_n": 1e4,
            "mu": 0.3,
            "gamma_t_ratio": c["gamma_t"],
            "clip_normal_force": clip,
            "onset_quadrature": onset,
            "damping_convention": "lammps" if lammps else "per_pair",
        },
        particles={"initial_overlap": "allow"},
        # (a skin of 0.3: the overlapping start can throw these soft disks faster than the
        # default skin's half a step allows at this dt, 0.05 / 9.5e-4 = 53 sigma/tau, which
        # stops a run; the skin changes no number)
        numerics={"steps_per_contact": 20, "skin": 0.3},
    )
    sim = Simulation(cfg, particles=particles(x, v, omega, d), contact_stress=clip)
    if clip:  # (measuring never moves a particle: tests/stress/test_dem_contact_stress.py)
        sim.measure_contacts(LayerGrid(y_lo=0.0, width=1.0, n_layers=3))
    p = mirror_params(sim)
    ref = mirror_state(sim)
    for _ in range(30):
        ref = mirror.step(ref, p)
        sim.advance(1)
    s = sim.state
    np.testing.assert_allclose(s.x, ref["x"], rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(s.v, ref["v"], rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(s.w, ref["w"], rtol=1e-8, atol=1e-9)
    np.testing.assert_allclose(s.f, ref["f"], rtol=1e-7, atol=1e-7)
    want = {k: val for k, val in ref["springs"].items() if val != 0}
    got = kernel_springs(sim)
    assert got.keys() == want.keys()
    for key in want:
        assert got[key] == np.float64(want[key]) or abs(got[key] - want[key]) < 1e-10
