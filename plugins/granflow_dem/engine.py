"""The ``dem`` engine plugin: starts a :class:`~granflow_dem.simulation.Simulation` as a stepper
of the core's run driver (granflow.driver), which writes the run file, the on-the-fly profiles
and the checkpoints, and takes Ctrl-C / SIGTERM between two compiled chunks.

The stepper's state (``/checkpoint/state`` of a run file) is the simulation's
:class:`~granflow_dem.state.State`: the arrays that exist for the scene's effects (the effects
table, granflow_dem.effects), the step, the totals and the random generator's state (JSON).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

from granflow.plugin import Engine, Stepper, lazy_exports, lazy_import

if TYPE_CHECKING:
    from granflow.config import StrictModel
    from granflow.data import Frame, SceneMeta
    from granflow.run import OnTheFlyProfile, RunSettings
    from granflow_dem.config import SceneConfig
    from granflow_dem.simulation import Simulation

__all__ = ["DEMEngine", "DEMStepper", "OnTheFlyProfile", "RunSettings", "simulate"]

#: imported on first use: listing the installed plugins imports this module, and numpy, pydantic
#: and the run settings' modules would be most of its time (docs/performance.md, "Start-up")
__getattr__ = lazy_exports({"OnTheFlyProfile": "granflow.run", "RunSettings": "granflow.run"})

#: the scene effects the engine simulates: granflow_dem.effects.CAPABILITIES, the effects
#: table's (which imports numpy), written out here so listing plugins does not import it;
#: tests/core/test_registry.py checks that the two agree
EFFECTS = frozenset(
    {"bumpy_base", "flat_wall", "gravity", "lid", "normal_contact", "periodic_x", "rotation",
     "tangential_friction"}
)  # fmt: skip


class DEMEngine(Engine):
    """Built-in numba DEM: 2D frictional inelastic disks, bumpy base, periodic slope."""

    name: ClassVar[str] = "dem"
    Config: ClassVar[type[StrictModel]] = lazy_import("granflow_dem.config:SceneConfig")
    capabilities: ClassVar[frozenset[str]] = EFFECTS | {
        "spin",
        "on_the_fly_profiles",
        "resume",
        "contact_stress",
        "integrated_contact_stress",
    }
    description: ClassVar[str] = "built-in numba DEM (2D disks, spring-dashpot, Cundall-Strack)"

    def start(
        self,
        config: SceneConfig,
        seed: int,
        *,
        workdir: Path | None = None,
        measures: frozenset[str] = frozenset(),
    ) -> DEMStepper:
        """``measures`` with "contact_stress": the run measures it, so the simulation starts
        on the CONTACT_STRESS kernel (Simulation's ``contact_stress``) and never compiles or
        loads the plain one."""
        from granflow_dem.simulation import Simulation

        return DEMStepper(Simulation(config, seed, contact_stress="contact_stress" in measures))

    def compiles(self, config: SceneConfig) -> str:
        return "the DEM kernel for effects " + ", ".join(config.effects)

    def time_step(self, config: SceneConfig, seed: int = 0) -> float:
        from granflow_dem.simulation import InitialScene

        return InitialScene.build(config, seed).numbers.dt

    def plan(self, config: SceneConfig, seed: int = 0) -> list[str]:
        """The scene as the engine would build it, from the particles and contact numbers
        alone: no kernel is compiled or loaded."""
        from granflow_dem import reorder
        from granflow_dem.simulation import InitialScene

        init = InitialScene.build(config, seed)
        n = init.numbers
        c = config.contact
        lines = [
            f"engine dem: {init.n_flow} flowing + {init.n_fixed} fixed disks, effects "
            + ", ".join(config.effects),
            f"k_n = {n.k_n:.6g}, k_t = {n.k_t:.6g}, mu = {c.mu:g}, "
            f"damping {c.damping_convention}, "
            f"{'clipped' if c.clip_normal_force else 'unclipped'} normal force",
            f"dt = {n.dt:.6g} = t_c / {n.steps_per_contact:.4g} "
            f"(shortest contact t_c = {n.t_c_min:.6g})",
        ]
        if init.threaded:
            lines.append(
                f"large scene: particles renumbered in space order every "
                f"{reorder.REORDER_EVERY} steps; time loop in two halves on "
                f"{config.numerics.threads} thread(s) (numerics.threads; the numbers do not "
                "depend on it)"
            )
        for name, p in n.pair_types.items():
            lines.append(
                f"  {name}: m_eff = {p['m_eff']:.4g}, gamma_n = {p['gamma_n']:.5g}, "
                f"t_c = {p['t_c']:.5g}, e_n = {p['e_n']:.4f}"
            )
        return lines


class DEMStepper(Stepper):
    """A :class:`Simulation` as the run driver sees it."""

    def __init__(self, sim: Simulation):
        self.sim = sim

    @property
    def dt(self) -> float:
        return self.sim.dt

    @property
    def step(self) -> int:
        return self.sim.state.step

    def advance(self, n_steps: int) -> None:
        self.sim.advance(n_steps)

    def build_ahead_of_time(self) -> str:
        from granflow_dem import ahead
        from granflow_dem.specialise import build_ahead_of_time

        try:
            return build_ahead_of_time(self.sim.kernels, self.sim.flags)
        except ahead.Unavailable as why:
            return f"not built ahead of time ({why}): its runs load numba"

    def frame(self) -> Frame:
        return self.sim.frame()

    def scene_meta(self) -> SceneMeta:
        return self.sim.scene_meta()

    def observables(self) -> dict[str, float]:
        return self.sim.observables()

    def state(self) -> dict[str, Any]:
        s = self.sim.state
        arrays = {name: arr.copy() for name, arr in s.arrays().items()}
        totals = {f"total_{k}": v for k, v in s.totals._asdict().items()}
        return {
            **arrays,
            **totals,
            "step": s.step,
            "rng_state": json.dumps(s.rng_state, default=int),
            **self.sim.contact_sums_state(),
        }

    def restore(self, state: Mapping[str, Any]) -> None:
        import numpy as np

        from granflow_dem.state import State, names_for, totals_from

        arrays = {k: np.asarray(state[k]) for k in names_for(self.sim.flags) if k in state}
        self.sim.restore(
            State(
                int(state["step"]),
                totals=totals_from(state),
                rng_state=json.loads(state["rng_state"]),
                **arrays,
            )
        )
        self.sim.restore_contact_sums(state)

    def describe(self) -> dict[str, Any]:
        b = self.sim.regular_base
        return {"base_top": b.top if b is not None else math.nan}

    def progress_info(self) -> dict[str, Any]:
        return {"contacts": self.sim.contact_count}

    def measure_contacts(self, grid, every: int = 0) -> None:
        """The CONTACT_STRESS kernel from now on (Simulation.measure_contacts): it measures
        the sums at the last step of every advance, the step the driver samples, or, for
        ``every`` > 0, integrates them over every ``every``-th step."""
        self.sim.measure_contacts(grid, every)

    def contact_sums(self):
        """The sums integrated since the last call, else a snapshot of the current state's
        (``duration = 0``), as the LAMMPS engine's."""
        return self.sim.contact_sums()


def simulate(config: SceneConfig, output: str | Path, **options: Any) -> dict[str, Any]:
    """Run ``config`` to ``run.t_end`` and write ``output``, as ``granflow simulate`` does: the
    core's :func:`granflow.driver.simulate` with this engine (options ``run``, ``profile``,
    ``resume``, ``progress``, ``provenance``, ``source``)."""
    from granflow.driver import simulate as drive

    return drive(DEMEngine(), config, output, **options)
