"""The engine-neutral scene model: what a LAMMPS or MercuryDPM user would call the scene.

Domain, gravity, particles, base (or flat wall and lid) and the contact law's parameters, with
the list of effects to simulate. Every engine's ``[engine]`` section is a :class:`Scene` plus
that engine's own numerics and options (``granflow_dem``'s adds threads, the LAMMPS engine's
the pair style and MPI ranks), so one scene file runs in any engine that has the effects.
Every choice the paper (MN01) leaves silent is a field here with its default and the reason in
its description, so ``granflow simulate --dry-run`` shows the whole scene (docs/dem.md).

:func:`resolve_scene` is both validation stages of a scene file, as ``granflow simulate``,
``reproduce`` and ``sweep`` do them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, get_args

from pydantic import Field, ValidationInfo, field_validator, model_validator

from granflow.config import StrictModel
from granflow.data import SceneMeta

if TYPE_CHECKING:
    from granflow.plugin import Engine
    from granflow.run import OnTheFlyProfile, RunSettings

Effect = Literal[
    "gravity",
    "normal_contact",
    "tangential_friction",
    "rotation",
    "bumpy_base",
    "flat_wall",
    "lid",
    "periodic_x",
]

#: every effect a scene can ask for (an engine declares those it simulates as capabilities)
EFFECTS: frozenset[str] = frozenset(get_args(Effect))

#: the MN01 scene: everything but a flat wall and a lid
DEFAULT_EFFECTS: list[str] = [
    "gravity",
    "normal_contact",
    "tangential_friction",
    "rotation",
    "bumpy_base",
    "periodic_x",
]


class GravityConfig(StrictModel):
    g: float = Field(1.0, gt=0, description="|g|; 1 in granflow units (tau = sqrt(sigma/g))")
    sin_theta: float | None = Field(
        None, ge=-1, le=1, description="sin of the slope angle (MN01: 0.45); or give theta_deg"
    )
    theta_deg: float | None = Field(None, ge=-90, le=90, description="slope angle in degrees")

    @model_validator(mode="after")
    def _one_angle(self) -> GravityConfig:
        if self.sin_theta is not None and self.theta_deg is not None:
            raise ValueError("give sin_theta or theta_deg, not both")
        if self.sin_theta is None and self.theta_deg is None:
            self.sin_theta = 0.45
        return self

    @property
    def sin(self) -> float:
        if self.sin_theta is not None:
            return float(self.sin_theta)
        return math.sin(math.radians(self.theta_deg))

    @property
    def cos(self) -> float:
        return math.sqrt(max(0.0, 1.0 - self.sin**2))


class DomainConfig(StrictModel):
    length: float = Field(
        1002.0,
        gt=0,
        description="length L in x, sigma (periodic with the periodic_x effect); "
        "MN01: L = 1002, fitting 1002 touching base disks exactly",
    )
    height: float = Field(
        50.0,
        gt=0,
        description="nominal box height written as the trajectory's L_y (the free "
        "surface is not bounded by it: particles may fly higher)",
    )


class RegionConfig(StrictModel):
    x_min: float | None = Field(None, description="default 0")
    x_max: float | None = Field(None, description="default the domain length")
    y_min: float | None = Field(
        None, description="default one diameter above the top of the base / wall"
    )
    y_max: float | None = Field(None, description="default: grown until the particles fit")


class ParticlesConfig(StrictModel):
    source: Literal["random", "file"] = Field(
        "random",
        description="'random': non-overlapping placement in region from the run "
        "seed; 'file': explicit particles from a CSV or HDF5 file (columns x,y,vx,vy,omega,"
        "diameter,fixed)",
    )
    count: int = Field(1000, ge=0, description="flowing particles (random source); MN01: 1000")
    diameter: float = Field(1.0, gt=0, description="mean diameter sigma")
    polydispersity: float = Field(
        0.0, ge=0, lt=1, description="diameters uniform in d (1 +- polydispersity)"
    )
    density: float = Field(
        4.0 / math.pi, gt=0, description="mass per area; 4/pi gives m = 1 for d = 1"
    )
    region: RegionConfig = Field(default_factory=RegionConfig)
    packing: float = Field(
        0.3,
        gt=0,
        le=0.6,
        description="area fraction of the random placement (sets the "
        "region's height when y_max is not given); MN01 does not say how it started",
    )
    velocity_std: float = Field(
        0.5, ge=0, description="initial random velocity per component, sigma/tau"
    )
    file: str | None = Field(None, description="particle file for source = 'file'")
    initial_overlap: Literal["error", "allow"] = Field(
        "error",
        description="explicit particles that overlap: stop with an error naming them, "
        "or start anyway (the springs push them apart)",
    )

    @field_validator("count")
    @classmethod
    def _some(cls, count: int, info: ValidationInfo) -> int:
        if count == 0 and info.data.get("source", "random") == "random":
            raise ValueError(
                "a random scene needs at least one flowing particle (count >= 1); for "
                "explicit particles set source = 'file'"
            )
        return count

    @model_validator(mode="after")
    def _file(self) -> ParticlesConfig:
        if self.source == "file" and not self.file:
            raise ValueError("source = 'file' needs file = 'path.csv' or 'path.h5'")
        return self


class ContactConfig(StrictModel):
    e_n: float = Field(0.7, gt=0, le=1, description="normal restitution (MN01: 0.7)")
    k_n: float | None = Field(
        None,
        gt=0,
        description="normal spring, m g / sigma; default 2e5 (Silbert et al. 2001, "
        "LAMMPS' usual choice; the paper gives none). Or give t_c",
    )
    t_c: float | None = Field(
        None,
        gt=0,
        description="contact time of two reference particles (d, m of the "
        "particles section), tau; sets k_n",
    )
    k_t: float | None = Field(
        None, ge=0, description="tangential spring; default 2 k_n / 7 (Silbert et al. 2001)"
    )
    mu: float = Field(0.5, ge=0, description="Coulomb friction (silent in the paper; 0.5)")
    gamma_t_ratio: float = Field(
        0.0,
        ge=0,
        description="tangential dashpot as a fraction of the normal one (0: none, "
        "as in Silbert et al.)",
    )
    clip_normal_force: bool = Field(
        False,
        description="no attraction at the end of a contact: F_n >= 0. Raises the "
        "measured restitution (0.7 -> 0.718, Schwager & Poeschel 2007); LAMMPS does not clip",
    )
    damping_convention: Literal["per_pair", "lammps"] = Field(
        "per_pair",
        description="'per_pair': gamma_n from each pair's m_eff, every pair type "
        "gets e_n; 'lammps': one damping rate from the flow-flow m_eff scaled by each pair's "
        "m_eff (gran/hooke/history), so flow-base e_n is 0.60 at e_n = 0.7, and friction is "
        "capped with |F_n|",
    )
    onset_quadrature: bool = Field(
        True,
        description="weight the dashpot of the force sample next to a contact's start "
        "and end by the part of its time step in contact, so the collision's impulse is "
        "second order in dt for every phase (vanishes as dt -> 0; off: plain velocity Verlet "
        "as LAMMPS, whose e_n error is first order for some phases)",
    )

    @model_validator(mode="after")
    def _one_stiffness(self) -> ContactConfig:
        if self.k_n is not None and self.t_c is not None:
            raise ValueError("give k_n or t_c, not both")
        return self


class BaseConfig(StrictModel):
    layout: Literal["regular", "disordered"] = Field(
        "regular",
        description="'regular': a line of disks (contacts found from x / spacing); "
        "'disordered': random x and heights from the run seed (MercuryDPM-style rough chute)",
    )
    diameter: float = Field(1.0, gt=0, description="base disk diameter (MN01: same as flow)")
    spacing: float | None = Field(
        None,
        gt=0,
        description="centre distance; default the diameter (touching disks, which "
        "the paper implies but does not state). Must divide the periodic length",
    )
    y: float = Field(
        0.0,
        description="height of the base disks' centres (profile y = 0 is one "
        "diameter above their tops)",
    )
    roughness: float = Field(
        0.5, ge=0, le=1, description="disordered layout: heights uniform in y +- roughness d/2"
    )


class WallConfig(StrictModel):
    y: float = Field(0.0, description="height of the flat wall (particles stay above)")


class LidConfig(StrictModel):
    y: float = Field(20.0, description="height of the lid (particles stay below)")


class NumericsConfig(StrictModel):
    """Time step and neighbour search, as every engine of granular contacts has them."""

    steps_per_contact: float = Field(
        50.0,
        gt=0,
        description="n_c: dt = t_c / n_c with t_c the shortest contact time of "
        "any pair type (MN01 silent; 50 as LAMMPS users do). Warning below 20, error below 5",
    )
    dt: float | None = Field(None, gt=0, description="explicit time step (overrides n_c)")
    skin: float = Field(
        0.1,
        gt=0,
        description="Verlet-list skin, sigma: time only, never the trajectory "
        "(docs/accuracy.md has the measured minimum)",
    )
    max_speed: float = Field(
        1e6, gt=0, description="a particle faster than this stops the run with an error"
    )


class Scene(StrictModel):
    """A granular scene on a slope, whichever engine runs it."""

    effects: list[Effect] = Field(
        default_factory=lambda: list(DEFAULT_EFFECTS),
        description="what is simulated; state and kernels exist only for these",
    )
    domain: DomainConfig = Field(default_factory=DomainConfig)
    gravity: GravityConfig = Field(default_factory=GravityConfig)
    particles: ParticlesConfig = Field(default_factory=ParticlesConfig)
    contact: ContactConfig = Field(default_factory=ContactConfig)
    base: BaseConfig = Field(default_factory=BaseConfig)
    wall: WallConfig = Field(default_factory=WallConfig)
    lid: LidConfig = Field(default_factory=LidConfig)
    numerics: NumericsConfig = Field(default_factory=NumericsConfig)

    @model_validator(mode="after")
    def _consistent(self) -> Scene:
        eff = set(self.effects)
        if len(eff) != len(self.effects):
            raise ValueError(f"effects lists an effect twice: {self.effects}")
        if "tangential_friction" in eff and "normal_contact" not in eff:
            raise ValueError("tangential_friction needs normal_contact (mu F_n caps it)")
        if "lid" in eff and ("flat_wall" in eff or "bumpy_base" in eff):
            floor = self.wall.y if "flat_wall" in eff else self.base.y
            if self.lid.y <= floor:
                raise ValueError(f"lid.y ({self.lid.y}) must be above the floor ({floor})")
        return self

    def has(self, effect: str) -> bool:
        return effect in self.effects

    def scene_meta(self) -> SceneMeta:
        """g, sin θ (0 without gravity), and the reference particle's diameter and mass."""
        g = self.gravity
        return SceneMeta(
            sin_theta=g.sin if self.has("gravity") else 0.0,
            g=g.g,
            diameter=self.particles.diameter,
            mass=disk_mass(self.particles.diameter, self.particles.density),
        )


def disk_mass(diameter, density):
    """Mass of a disk (2D: per unit thickness) of ``diameter`` at ``density`` mass per area."""
    return density * math.pi * diameter**2 / 4.0


# ---------------------------------------------------------------------------- scene files
@dataclass
class ResolvedScene:
    """A scene file after both validation stages: the engine, its validated ``[engine]``
    section, ``[run]``, the optional ``[profile]``, and the whole as plain data (with the seed
    drawn, so it repeats the run exactly)."""

    engine_cls: type[Engine]
    engine_cfg: StrictModel
    run: RunSettings
    profile: OnTheFlyProfile | None
    resolved: dict[str, Any]
    #: the scene file, as errors found later (by the run driver) name it
    source: str = "scene"

    def __iter__(self):  # (engine_cls, engine_cfg, run, profile, resolved) = resolve_scene(...)
        return iter((self.engine_cls, self.engine_cfg, self.run, self.profile, self.resolved))

    @property
    def toml(self) -> str:
        from granflow.config import to_toml

        return to_toml(self.resolved)


def _scene_file_model():
    from granflow.run import RunSettings

    class SimulateFile(StrictModel):
        engine: dict[str, Any] = Field(description="engine plugin section (kind = ...)")
        run: RunSettings = Field(default_factory=RunSettings)
        profile: dict[str, Any] | None = Field(None, description="on-the-fly profiles")

    return SimulateFile


def resolve_scene(scene: str | Path, overrides: tuple[str, ...] = ()) -> ResolvedScene:
    """Both validation stages of a scene file (``[engine]`` with its ``kind``, ``[run]``,
    optional ``[profile]``), and the checks that need two sections (the profile window lies in
    the run)."""
    from granflow.config import load_config, resolve_seed
    from granflow.plugin import resolve_plugin_section
    from granflow.run import OnTheFlyProfile, check_profile_window

    source = str(scene)
    top, data = load_config(scene, _scene_file_model(), overrides)
    engine_cls, engine_cfg = resolve_plugin_section(
        "engine", data["engine"], source=source, prefix="engine"
    )
    run = top.run.model_copy(update={"seed": resolve_seed(top.run.seed)})
    profile = None
    if top.profile is not None:
        profile = OnTheFlyProfile.from_section(top.profile, source=source)
    check_profile_window(run, profile, source=source)
    resolved: dict[str, Any] = {
        "engine": {"kind": data["engine"]["kind"], **engine_cfg.model_dump(mode="json")},
        "run": run.model_dump(mode="json", exclude_none=True),
    }
    if profile is not None:
        resolved["profile"] = profile.to_section()
    return ResolvedScene(engine_cls, engine_cfg, run, profile, resolved, source)
