"""Oblique collisions with friction and spin, run by the engine and by the independent
event-resolved integrator (tests/dem/contact_ode.py), for tests/dem/test_oblique.py and
tests/dem/measure_collisions.py.

A case is the state at the instant of touching; both sides start it ``(2 + phase)`` time
steps earlier, on the straight line back (no gravity), so the contact begins at ``phase`` of a
step. The engine runs through ``granflow_dem.Simulation`` with explicit particles (or the CLI,
in the test) at the documented defaults unless a case says otherwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from granflow_dem.simulation import Simulation

from . import contact_ode as ode
from .conftest import particles, scene

BASE_SPACING = 2.5  # one regular base disk within reach: 40 of them on the box's L = 100
BASE_DISK = 20  # the one hit, at x = (20 + 1/2) 2.5 = 51.25
WALL_Y = 0.0
LID_Y = 20.0
FIXED_AT = (51.0, 0.4)  # a fixed disk, as the disordered base puts them in the neighbour list


@dataclass(frozen=True)
class Case:
    """Disk 0 (and disk 1 for ``partner = "disk"``) at the instant of touching."""

    name: str
    partner: str  # disk | base | fixed | wall | lid
    normal_deg: float  # direction of the contact normal (towards disk 0), degrees
    v0: tuple[float, float]
    w0: float
    v1: tuple[float, float] = (0.0, 0.0)
    w1: float = 0.0
    contact: dict = field(default_factory=dict)  # overrides of the documented defaults

    def law(self) -> ode.Law:
        c = self.contact
        return ode.Law(
            k_n=c.get("k_n", 2e5),
            k_t=c.get("k_t"),
            mu=c.get("mu", 0.5),
            e_n=c.get("e_n", 0.7),
            gamma_t_ratio=c.get("gamma_t_ratio", 0.0),
            clip=c.get("clip_normal_force", False),
            convention=c.get("damping_convention", "per_pair"),
        )

    def touching(self):
        """(x0, x1 or the partner's centre / plane height) at the instant of touching."""
        a = math.radians(self.normal_deg)
        n = np.array([math.cos(a), math.sin(a)])
        if self.partner == "disk":
            x1 = np.array([50.0, 10.0])
            return x1 + n, x1
        if self.partner == "base":
            centre = np.array([(BASE_DISK + 0.5) * BASE_SPACING, 0.0])
            return centre + n, centre
        if self.partner == "fixed":
            centre = np.array(FIXED_AT)
            return centre + n, centre
        if self.partner == "wall":
            return np.array([50.0, WALL_Y + 0.5]), None
        return np.array([50.0, LID_Y - 0.5]), None

    def effects(self) -> list[str]:
        # the wall and the lid cases run one kernel variant with both planes, and the others one
        # with the regular base (compiles fewer, docs/performance.md): the disk stays far from
        # the other plane (y <= 2 against LID_Y, y >= 18 against WALL_Y), and two disks far from
        # the base (y = 10 and up); a fixed disk's collision has the base 10 sigma below it
        planes = ["flat_wall", "lid"]
        floor = planes if self.partner in ("wall", "lid") else ["bumpy_base"]
        return ["normal_contact", "tangential_friction", "rotation", *floor, "periodic_x"]

    def config(self, n_c: float):
        return scene(
            self.effects(),
            contact=dict(self.contact),
            numerics={"steps_per_contact": n_c},
            base={"spacing": BASE_SPACING, "y": -10.0 if self.partner == "fixed" else 0.0},
            wall={"y": WALL_Y},
            lid={"y": LID_Y},
        )

    def contact_time(self) -> float:
        law = self.law()
        return law.contact_time(0.5 if self.partner == "disk" else 1.0)

    def start(self, n_c: float, phase: float):
        """(dt, particles x, v, w at t = 0, number of flowing disks) of the run."""
        dt = self.law().time_step(n_c)
        t0 = (2.0 + phase) * dt
        x0, x1 = self.touching()
        v0, v1 = np.array(self.v0), np.array(self.v1)
        if self.partner == "disk":
            x = [x0 - v0 * t0, x1 - v1 * t0]
            return dt, np.array(x), np.array([v0, v1]), np.array([self.w0, self.w1]), 2
        if self.partner == "fixed":
            x = [x0 - v0 * t0, x1]
            return dt, np.array(x), np.array([v0, [0.0, 0.0]]), np.array([self.w0, 0.0]), 1
        return dt, np.array([x0 - v0 * t0]), np.array([v0]), np.array([self.w0]), 1

    def steps(self, n_c: float, dt: float) -> int:
        """Steps to a time well past the separation (1.5 contact times after touching)."""
        return int(math.ceil((3.0 * dt + 1.5 * self.contact_time()) / dt)) + 5

    def reference(self, n_c: float, phase: float, t_end: float) -> ode.Outcome:
        dt, x, v, w, n_flow = self.start(n_c, phase)
        disk = ode.Disk(x[0, 0], x[0, 1], v[0, 0], v[0, 1], w[0])
        if self.partner == "disk":
            partner = ode.Partner("disk", ode.Disk(x[1, 0], x[1, 1], v[1, 0], v[1, 1], w[1]))
        elif self.partner in ("base", "fixed"):
            _, centre = self.touching()
            partner = ode.Partner("fixed", x=centre[0], y=centre[1])
        else:
            partner = ode.Partner(self.partner, y=WALL_Y if self.partner == "wall" else LID_Y)
        return ode.collide(disk, partner, self.law(), t_end)

    def engine(self, n_c: float, phase: float):
        """(velocities, spins, time) of the flowing disks after the engine's run."""
        dt, x, v, w, n_flow = self.start(n_c, phase)
        sim = Simulation(self.config(n_c), particles=particles(x, v, w, n_flow=n_flow))
        assert sim.dt == dt or abs(sim.dt / dt - 1) < 1e-13, (sim.dt, dt)  # docs/dem.md's dt
        sim.advance(self.steps(n_c, dt))
        return sim.velocities()[:n_flow], sim.spins()[:n_flow], sim.time

    def tangential(self, v, w) -> float:
        """Contact-point tangential velocity along the touching normal's t = z x n."""
        a = math.radians(self.normal_deg)
        if self.partner in ("wall", "lid"):
            n = np.array([0.0, 1.0 if self.partner == "wall" else -1.0])
        else:
            n = np.array([math.cos(a), math.sin(a)])
        t = np.array([-n[1], n[0]])
        rel = v[0] - (v[1] if len(v) > 1 else 0.0)
        return float(rel @ t - 0.5 * (w[0] + (w[1] if len(w) > 1 else 0.0)))


def compare(case: Case, n_c: float, phase: float) -> dict[str, float]:
    """The engine against the reference: e_v, the largest velocity error over the flowing
    disks' components, and e_w, the largest spin error times the radius (a contact-point
    speed), both divided by the relative speed at touching; and the relative error of the
    tangential restitution beta_t at the contact point."""
    v, w, t_end = case.engine(n_c, phase)
    ref = case.reference(n_c, phase, t_end)
    speed = float(np.hypot(*(np.array(case.v0) - np.array(case.v1))))
    before = case.tangential(np.array([case.v0, case.v1]), np.array([case.w0, case.w1]))
    beta = -case.tangential(v, w) / before
    beta_ref = -case.tangential(ref.v, ref.w) / before
    return {
        "e_v": float(np.max(np.abs(v - ref.v))) / speed,
        "e_w": 0.5 * float(np.max(np.abs(w - ref.w))) / speed,
        "beta": beta,
        "beta_ref": beta_ref,
        "e_beta": abs(beta / beta_ref - 1.0),
    }


def worst(case: Case, n_c: float, phases) -> dict[str, float]:
    """The largest of each error over the phases."""
    rows = [compare(case, n_c, p) for p in phases]
    return {k: max(r[k] for r in rows) for k in ("e_v", "e_w", "e_beta")}


# Collisions at the documented defaults (k_n = 2e5, k_t = 2k_n/7, mu = 0.5, e_n = 0.7, per-pair
# damping, no gamma_t) unless ``contact`` says otherwise: sticking, a slide that sticks again,
# and a slide throughout, each with spin on both partners.
FLOW_FLOW = (
    Case("sticking", "disk", 200.0, (0.6, 0.3), 2.0, (-0.4, -0.1), -1.0),
    Case("sliding", "disk", 170.0, (1.0, 3.0), 1.0, (-1.0, -2.0), -2.0),
    Case("sticking, gamma_t", "disk", 190.0, (1.0, 0.2), 1.0, (-0.5, -0.3), 1.0,
         contact={"gamma_t_ratio": 0.5}),
    Case("sliding, gamma_t", "disk", 190.0, (1.0, 0.2), 5.0, (-0.5, -0.3), 1.0,
         contact={"gamma_t_ratio": 0.5}),
)  # fmt: skip
FLOORS = (
    Case("regular base", "base", 80.0, (0.8, -1.0), 3.0),
    Case("fixed disk", "fixed", 100.0, (-0.5, -1.0), -2.0),
    Case("wall", "wall", 90.0, (1.0, -1.0), 2.0),
    Case("lid", "lid", -90.0, (-0.7, 1.0), 1.0),
    Case("wall, gamma_t", "wall", 90.0, (0.4, -1.0), 1.0, contact={"gamma_t_ratio": 0.5}),
)
PHASES = (np.arange(12) + 0.5) / 12
