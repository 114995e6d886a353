"""From the scene's contact law to the numbers engines step with: stiffness, damping, time step.

Every engine of the scene model takes k_n, k_t, the damping and dt from here, so one scene
steps with the same dt in each. Formulas (docs/dem.md, "Physics"), with m_eff the pair's
effective mass and F_n = k_n delta + gamma_n d(delta)/dt: t_c = pi / sqrt(k_n/m_eff - b^2),
b = gamma_n / (2 m_eff), e_n = exp(-pi b / omega); inverse
gamma_n = -2 ln(e_n) sqrt(m_eff k_n / (pi^2 + ln^2 e_n)).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

from granflow.errors import ConfigError
from granflow.scene import Scene, disk_mass

#: below this many steps per contact a collision is not resolved at all
MIN_STEPS_PER_CONTACT = 5.0
#: below this the restitution error is larger than a percent: warn
WARN_STEPS_PER_CONTACT = 20.0
DEFAULT_KN = 2e5


class ResolutionWarning(UserWarning):
    """The time step resolves a contact with fewer than 20 steps."""


def gamma_for(e_n: float, k_n: float, m_eff: float) -> float:
    """Force-form dashpot giving restitution e_n to a pair of effective mass m_eff."""
    if e_n >= 1.0:
        return 0.0
    ln_e = math.log(e_n)
    return -2.0 * ln_e * math.sqrt(m_eff * k_n / (math.pi**2 + ln_e**2))


def contact_time(k_n: float, gamma_n: float, m_eff: float) -> float:
    """Duration of a linear spring-dashpot contact (inf when overdamped)."""
    b = gamma_n / (2.0 * m_eff)
    w2 = k_n / m_eff - b * b
    return math.pi / math.sqrt(w2) if w2 > 0 else math.inf


def restitution(k_n: float, gamma_n: float, m_eff: float) -> float:
    """e_n of an unclipped linear spring-dashpot contact."""
    b = gamma_n / (2.0 * m_eff)
    w2 = k_n / m_eff - b * b
    return math.exp(-math.pi * b / math.sqrt(w2)) if w2 > 0 else 0.0


@dataclass(frozen=True)
class ContactNumbers:
    k_n: float
    k_t: float
    mu: float
    gamma_coef: float  # gamma_n = coef sqrt(m_eff) (per_pair) or coef m_eff (lammps)
    gamma_t_ratio: float
    dt: float
    t_c_min: float  # shortest contact time of any pair type present
    steps_per_contact: float
    pair_types: dict  # name -> {m_eff, gamma_n, t_c, e_n}
    m_ref: float  # mass of a reference particle

    def gamma_n(self, m_eff: float, convention: str) -> float:
        if convention == "lammps":
            return self.gamma_coef * m_eff
        return self.gamma_coef * math.sqrt(m_eff)


def contact_numbers(
    cfg: Scene, m_min: float, has_fixed: bool, source: str = "engine"
) -> ContactNumbers:
    """Stiffness, damping and time step; errors/warnings name the key that sets them."""
    c = cfg.contact
    m_ref = disk_mass(cfg.particles.diameter, cfg.particles.density)
    meff_ref = m_ref / 2.0
    e = c.e_n
    ln2 = math.log(e) ** 2 if e < 1 else 0.0
    if c.t_c is not None:
        k_n = meff_ref * (math.pi**2 + ln2) / c.t_c**2
    else:
        k_n = c.k_n if c.k_n is not None else DEFAULT_KN
    k_t = c.k_t if c.k_t is not None else 2.0 * k_n / 7.0
    if cfg.has("tangential_friction") and k_t <= 0:
        raise ConfigError(
            "k_t must be > 0 with the tangential_friction effect",
            source=source,
            key="engine.contact.k_t",
        )
    g_ref = gamma_for(e, k_n, meff_ref)
    if c.damping_convention == "lammps":
        coef = g_ref / meff_ref
    else:
        coef = g_ref / math.sqrt(meff_ref)
    numbers = ContactNumbers(k_n, k_t, c.mu, coef, c.gamma_t_ratio, 0.0, 0.0, 0.0, {}, m_ref)

    types = {}
    if cfg.has("normal_contact"):
        types["flow-flow (lightest)"] = m_min / 2.0
    if cfg.has("bumpy_base") or cfg.has("flat_wall") or cfg.has("lid") or has_fixed:
        types["flow-fixed (lightest)"] = m_min
    types["flow-flow (reference)"] = meff_ref
    pair_types = {}
    for name, m_eff in types.items():
        gamma = numbers.gamma_n(m_eff, c.damping_convention)
        t_c = contact_time(k_n, gamma, m_eff)
        if not math.isfinite(t_c):
            raise ConfigError(
                f"the {name} contact is overdamped (k_n = {k_n:g}, gamma_n = {gamma:g}, "
                f"m_eff = {m_eff:g}): no bounce; raise e_n or use damping_convention = "
                "'per_pair'",
                source=source,
                key="engine.contact.e_n",
            )
        pair_types[name] = {
            "m_eff": m_eff,
            "gamma_n": gamma,
            "t_c": t_c,
            "e_n": restitution(k_n, gamma, m_eff),
        }
    if len(types) > 1:
        pair_types.pop("flow-flow (reference)")
    t_c_min = min(p["t_c"] for p in pair_types.values())
    n = cfg.numerics
    dt = n.dt if n.dt is not None else t_c_min / n.steps_per_contact
    n_c = t_c_min / dt
    key = "engine.numerics.dt" if n.dt is not None else "engine.numerics.steps_per_contact"
    if n_c < MIN_STEPS_PER_CONTACT:
        raise ConfigError(
            f"dt = {dt:.4g} cannot resolve a contact: the shortest contact lasts "
            f"t_c = {t_c_min:.4g}, only {n_c:.3g} steps (at least {MIN_STEPS_PER_CONTACT:g} "
            f"needed, {WARN_STEPS_PER_CONTACT:g}+ for 1% accuracy, 50 recommended)",
            source=source,
            key=key,
        )
    if n_c < WARN_STEPS_PER_CONTACT:
        warnings.warn(
            f"{source}: {key}: a contact spans only {n_c:.3g} time steps (dt = {dt:.4g}, "
            f"t_c = {t_c_min:.4g}); the restitution error exceeds 1% below "
            f"{WARN_STEPS_PER_CONTACT:g}",
            ResolutionWarning,
            stacklevel=2,
        )
    return ContactNumbers(
        k_n, k_t, c.mu, coef, c.gamma_t_ratio, dt, t_c_min, n_c, pair_types, m_ref
    )
