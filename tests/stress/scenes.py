"""Small DEM scenes for the stress tests, run by the built-in engine's public Python API."""

from __future__ import annotations

import numpy as np

from granflow.data import Box, Frame


def random_frame(seed: int, *, n_flow: int = 120, length: float = 15.0, spins: bool = True):
    """A frame of polydisperse disks over a row of fixed base disks (centres at y = 0): heights
    exponential above the base, a sheared velocity with noise, spins correlated with v_y."""
    rng = np.random.default_rng(seed)
    n_base = int(length)
    xb = np.column_stack([np.arange(n_base) + 0.5, np.zeros(n_base)])
    y = 1.0 + rng.exponential(2.0, n_flow)
    x = np.column_stack([rng.uniform(0, length, n_flow), y])
    heavy = rng.random(n_flow) < 0.3
    d = np.where(heavy, 1.2, 1.0)
    m = np.where(heavy, 1.8, 1.0)
    v = np.column_stack([0.5 * y + rng.normal(0, 0.8, n_flow), rng.normal(0, 0.6, n_flow)])
    om = -0.3 + 0.4 * v[:, 1] + rng.normal(0, 0.5, n_flow)
    return Frame(
        step=seed,
        time=float(seed),
        position=np.vstack([x, xb]),
        velocity=np.vstack([v, np.zeros((n_base, 2))]),
        diameter=np.concatenate([d, np.ones(n_base)]),
        mass=np.concatenate([m, np.ones(n_base)]),
        fixed=np.concatenate([np.zeros(n_flow, bool), np.ones(n_base, bool)]),
        box=Box(np.array([0.0, -1.0]), np.array([length, np.inf]), (True, False)),
        omega=np.concatenate([om, np.zeros(n_base)]) if spins else None,
    )


def settled_pile(
    sin_theta: float = 0.0,
    *,
    seed: int = 3,
    count: int = 80,
    k_n: float = 1e4,
    e_n: float = 0.2,
    t_settle: float = 100.0,
):
    """A frictionless polydisperse pile settled at rest on a regular bumpy base (dissipative,
    soft, so it settles in a few thousand steps): (frame, scene meta, contact law)."""
    from granflow_dem.config import SceneConfig
    from granflow_dem.simulation import Simulation

    from .reference import Law

    cfg = SceneConfig.model_validate({
        "effects": ["gravity", "normal_contact", "bumpy_base", "periodic_x"],
        "domain": {"length": 12.0},
        "gravity": {"sin_theta": sin_theta},
        "particles": {"count": count, "packing": 0.5, "polydispersity": 0.2},
        "contact": {"e_n": e_n, "k_n": k_n},
        "base": {"layout": "regular", "diameter": 1.0, "spacing": 1.0},
    })  # fmt: skip
    sim = Simulation(cfg, seed=seed)
    sim.advance(int(round(t_settle / sim.dt)))
    return sim.frame(), sim.scene_meta(), Law(k_n=k_n, e_n=e_n)
