"""The ``[engine]`` section for ``kind = "lammps"``: the core's scene, and the few LAMMPS-only
options.

The scene is the engine-neutral :class:`granflow.scene.Scene` (docs/dem.md), so one scene file
runs in either engine. What LAMMPS cannot do is refused here, naming the key, instead of being
approximated: the ``flat_wall`` and ``lid`` effects, a disordered base, a non-periodic slope,
and the onset quadrature of the built-in engine (docs/lammps-engine.md).
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, field_validator, model_validator

from granflow.scene import ContactConfig, Scene
from granflow_engine_lammps import SUPPORTED_EFFECTS

PairStyle = Literal["gran/hooke/history", "granular"]
#: the pair style that gives each damping convention of the dem engine
PAIR_STYLE_OF_CONVENTION = {"lammps": "gran/hooke/history", "per_pair": "granular"}


class LammpsContactConfig(ContactConfig):
    onset_quadrature: bool = Field(
        False,
        description="LAMMPS integrates plain velocity Verlet: no dashpot weighting at a "
        "contact's start and end (true is refused; the dem engine has it)",
    )

    @field_validator("onset_quadrature")
    @classmethod
    def _no_quadrature(cls, value: bool) -> bool:
        if value:
            raise ValueError(
                "LAMMPS has no onset quadrature (its velocity Verlet applies the dashpot at "
                "whole steps); set onset_quadrature = false, or run this scene with kind = 'dem'"
            )
        return value


class LammpsConfig(Scene):
    """The dem engine's scene, run in LAMMPS (``pair gran/hooke/history`` or ``granular``)."""

    contact: LammpsContactConfig = Field(default_factory=LammpsContactConfig)
    pair_style: PairStyle | None = Field(
        None,
        description="LAMMPS pair style; default from contact.damping_convention: 'lammps' -> "
        "gran/hooke/history (one gamma_n for every pair), 'per_pair' -> granular with "
        "damping coeff_restitution (e_n for every pair type)",
    )
    mpi_ranks: int = Field(
        1,
        ge=1,
        description="MPI ranks; above 1 the run is 'mpiexec -n R lmp' in a child process "
        "(the box is split along x), else the lammps Python module in this process",
    )
    keep_files: bool = Field(
        True,
        description="keep the LAMMPS input, data file, log and dumps in the folder "
        "'<output>.lammps' beside the output (false: delete them after conversion)",
    )

    @model_validator(mode="after")
    def _lammps_can_do_it(self) -> LammpsConfig:
        refused = [e for e in self.effects if e not in SUPPORTED_EFFECTS]
        if refused:
            raise ValueError(
                f"the lammps engine does not implement the effect(s) {', '.join(refused)}; "
                f"it simulates {', '.join(sorted(SUPPORTED_EFFECTS))} (run this scene with "
                "kind = 'dem')"
            )
        for needed in ("periodic_x", "normal_contact"):
            if needed not in self.effects:
                raise ValueError(
                    f"the lammps engine needs the {needed} effect (its box is periodic in x "
                    "and its particles interact through a granular pair style)"
                )
        if self.has("bumpy_base") and self.base.layout != "regular":
            raise ValueError(
                f"base.layout = {self.base.layout!r}: the lammps engine builds only the "
                "regular base (a line of frozen disks); use kind = 'dem' for a disordered base"
            )
        wanted = PAIR_STYLE_OF_CONVENTION[self.contact.damping_convention]
        if self.pair_style is None:
            self.pair_style = wanted
        elif self.pair_style != wanted:
            raise ValueError(
                f"pair_style = {self.pair_style!r} does not give contact.damping_convention = "
                f"{self.contact.damping_convention!r} (that is pair_style = {wanted!r}); "
                "'gran/hooke/history' is the 'lammps' convention, 'granular' the 'per_pair' one"
            )
        return self
