"""Synthetic trajectories with known layer fields, and the exact layer averages they imply.

The flowing particles' heights above the base tops are exponential with scale ``h`` (the
density profile n ∝ e^{-y/h}); velocities are u0 + shear·y plus Maxwellian noise of variance
T/m per component, plus an optional flow-wide AR(1) offset that correlates frames in time;
spins are ω0 plus Gaussian noise. Exact layer averages follow from the truncated exponential
(memoryless: every layer's conditional distribution is the same shifted law).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from granflow.data import Box, Frame, SceneMeta

SCENE = SceneMeta(sin_theta=0.45)


@dataclass
class Truth:
    L_x: float = 20.0
    n_flow: int = 400
    h: float = 2.0
    u0: float = 1.0
    shear: float = 0.5
    T: float = 0.8
    omega0: float = -0.3
    omega_sd: float = 0.7
    offset_sd: float = 0.0  # stationary sd of the flow-wide AR(1) velocity offset
    offset_rho: float = 0.0  # its lag-one correlation
    base_y: float = 0.0  # centres of the fixed base disks (d = 1); tops at base_y + 0.5

    @property
    def origin_lab(self) -> float:
        return self.base_y + 0.5 + 1.0

    def layer_moments(
        self, y_lo: np.ndarray, w: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(fraction of particles, E[y], Var[y]) per layer [y_lo, y_lo + w) (y from the origin)."""
        h = self.h
        start = -1.0  # heights are measured from the base tops, one diameter below the origin
        a = np.maximum(y_lo - start, 0.0)
        frac = np.exp(-a / h) - np.exp(-(a + w) / h)
        q = math.exp(-w / h)
        mean_in = h - w * q / (1 - q)  # mean offset inside a layer of the truncated law
        var_in = h * h - w * w * q / (1 - q) ** 2
        return frac, y_lo + mean_in, np.full_like(y_lo, var_in)

    def expected(self, y_lo: np.ndarray, w: float) -> dict[str, np.ndarray]:
        frac, ey, vy = self.layer_moments(y_lo, w)
        n = self.n_flow * frac / (self.L_x * w)
        inertia = 1.0 / 8.0
        return {
            "n": n,
            "area_fraction": n * math.pi / 4,
            "u": self.u0 + self.shear * ey,
            "v": np.zeros_like(ey),
            "omega": np.full_like(ey, self.omega0),
            "T_xx": self.T + self.shear**2 * vy + self.offset_sd**2,
            "T_yy": np.full_like(ey, self.T),
            "T": self.T + 0.5 * (self.shear**2 * vy + self.offset_sd**2),
            "T_rot": np.full_like(ey, inertia * self.omega_sd**2),
            "spin_deviation": np.full_like(ey, -0.5 * self.shear - self.omega0),
            "kinetic_stress_yy": n * self.T,
        }


def make_frames(
    truth: Truth, n_frames: int, seed: int, dt: float = 0.5, t0: float = 0.0, with_base: bool = True
):
    """Yield ``n_frames`` independent-position frames of ``truth``."""
    rng = np.random.default_rng(seed)
    n_base = int(truth.L_x) if with_base else 0
    offset = 0.0
    for i in range(n_frames):
        height = rng.exponential(truth.h, truth.n_flow)  # above the base tops
        y_lab = truth.base_y + 0.5 + height
        y_rel = y_lab - truth.origin_lab
        x = rng.uniform(0, truth.L_x, truth.n_flow)
        if truth.offset_sd > 0:
            innov = truth.offset_sd * math.sqrt(1 - truth.offset_rho**2)
            offset = (
                rng.normal(0, truth.offset_sd)
                if i == 0
                else truth.offset_rho * offset + rng.normal(0, innov)
            )
        sd = math.sqrt(truth.T)
        vx = truth.u0 + truth.shear * y_rel + rng.normal(0, sd, truth.n_flow) + offset
        vy = rng.normal(0, sd, truth.n_flow)
        om = truth.omega0 + rng.normal(0, truth.omega_sd, truth.n_flow)
        bx = np.arange(n_base) + 0.5
        pos = np.concatenate(
            [np.column_stack([bx, np.full(n_base, truth.base_y)]), np.column_stack([x, y_lab])]
        )
        vel = np.concatenate([np.zeros((n_base, 2)), np.column_stack([vx, vy])])
        omega = np.concatenate([np.zeros(n_base), om])
        n = n_base + truth.n_flow
        yield Frame(
            step=i * 100,
            time=t0 + i * dt,
            position=pos,
            velocity=vel,
            diameter=np.ones(n),
            mass=np.ones(n),
            fixed=np.arange(n) < n_base,
            box=Box(lo=np.array([0.0, -0.5]), hi=np.array([truth.L_x, 40.0])),
            omega=omega,
            ids=np.arange(1, n + 1),
        )
