"""An example third-party granflow engine: disks in free flight under gravity, bouncing
elastically off a floor at y = 0 (the disks do not touch each other).

The engine only builds the scene and steps it. granflow's run driver gives it frames,
observables, on-the-fly profiles, checkpoints, Ctrl-C and bit-identical ``--resume``. Every
key has a default, so ``[engine] kind = "ballistic"`` alone is a valid scene.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from pydantic import Field

from granflow.data import Box, Frame, SceneMeta
from granflow.plugin import Engine, PluginConfig, Stepper


class BallisticConfig(PluginConfig):
    count: int = Field(20, ge=1, description="number of disks")
    diameter: float = Field(1.0, gt=0, description="disk diameter, sigma (mass 1)")
    g: float = Field(1.0, gt=0, description="gravity, along -y")
    length: float = Field(20.0, gt=0, description="periodic length in x, sigma")
    height: float = Field(10.0, gt=0, description="initial heights uniform up to this, sigma")
    speed: float = Field(1.0, ge=0, description="initial velocities uniform in +-speed")
    dt: float = Field(1e-3, gt=0, description="time step, tau")


class BallisticEngine(Engine):
    """Disks in free flight bouncing elastically off a floor (example third-party engine)."""

    name = "ballistic"
    Config = BallisticConfig
    capabilities: ClassVar[frozenset[str]] = frozenset(
        {"gravity", "periodic_x", "resume", "on_the_fly_profiles"}
    )

    def start(self, config: BallisticConfig, seed: int, *, workdir=None) -> BallisticStepper:
        return BallisticStepper(config, seed)

    def time_step(self, config: BallisticConfig, seed: int = 0) -> float:
        return config.dt

    def plan(self, config: BallisticConfig, seed: int = 0) -> list[str]:
        return [f"engine ballistic: {config.count} disks bouncing off y = 0, dt = {config.dt:g}"]


class BallisticStepper(Stepper):
    def __init__(self, config: BallisticConfig, seed: int):
        rng = np.random.default_rng(seed)
        c, self.cfg, self.dt, self.step = config, config, config.dt, 0
        self.r = c.diameter / 2
        x, y = rng.uniform(0, c.length, c.count), rng.uniform(self.r, c.height, c.count)
        self.x = np.column_stack([x, y])
        self.v = rng.uniform(-c.speed, c.speed, (c.count, 2))

    def advance(self, n_steps: int) -> None:
        g, r, dt = self.cfg.g, self.r, self.dt
        for _ in range(n_steps):  # exact flight; a disk reaching the floor bounces mid-step
            y, vy = self.x[:, 1], self.v[:, 1]
            y_new, vy_new = y + vy * dt - 0.5 * g * dt * dt, vy - g * dt
            hit = y_new < r
            t_hit = (vy[hit] + np.sqrt(vy[hit] ** 2 + 2 * g * (y[hit] - r))) / g
            v_up, rest = g * t_hit - vy[hit], dt - t_hit
            y_new[hit] = r + v_up * rest - 0.5 * g * rest * rest
            vy_new[hit] = v_up - g * rest
            self.x[:, 0] = np.mod(self.x[:, 0] + self.v[:, 0] * dt, self.cfg.length)
            self.x[:, 1], self.v[:, 1] = y_new, vy_new
            self.step += 1

    def frame(self) -> Frame:
        n = self.cfg.count
        return Frame(
            step=self.step,
            time=self.time,
            position=self.x.copy(),
            velocity=self.v.copy(),
            diameter=np.full(n, self.cfg.diameter),
            mass=np.ones(n),
            fixed=np.zeros(n, bool),
            box=Box(lo=np.zeros(2), hi=np.array([self.cfg.length, np.inf]), periodic=(True, False)),
            ids=np.arange(n),
        )

    def scene_meta(self) -> SceneMeta:
        return SceneMeta(sin_theta=0.0, g=self.cfg.g, diameter=self.cfg.diameter, mass=1.0)

    def observables(self) -> dict[str, float]:
        return {
            "kinetic_energy_translational": 0.5 * float(np.sum(self.v**2)),
            "potential_energy": self.cfg.g * float(np.sum(self.x[:, 1])),
        }

    def state(self) -> dict:
        return {"x": self.x.copy(), "v": self.v.copy(), "step": self.step}

    def restore(self, state) -> None:
        self.x, self.v, self.step = np.array(state["x"]), np.array(state["v"]), int(state["step"])
