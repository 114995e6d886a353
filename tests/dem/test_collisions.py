"""Binary collisions against the exact results in docs/dem.md ("Physics", "Measured accuracy").

Head-on restitution (flow-flow and flow-base), the clipped model against an exact ODE solution
(scipy solve_ivp with an event at F_n = 0), the order of convergence in dt, and oblique
collisions against the sticking and sliding tangential-restitution formulas at the default
n_c = 50 (tests/dem/test_oblique.py holds general oblique collisions to an independent
integration).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from granflow_dem.simulation import Simulation

from .conftest import particles, scene

E_N = 0.7
K_N = 1e5


#: every collision here runs the frictional kernel with the regular base: head on (no
#: tangential velocity, no spin) its spring and torque stay exactly zero, so the rebound is the
#: normal law's alone (the same numbers, bit for bit, as the frictionless kernel's), and disks
#: colliding at y = 5, 4 sigma above the base disks' tops, never come near them (the same
#: numbers, bit for bit, as without the base): so the flow-flow and flow-base collisions share
#: their kernel variants, the ones the oblique tests compile anyway (docs/performance.md, "The
#: test suite's compiles")
FRICTIONAL = ["tangential_friction", "rotation", "bumpy_base"]


def head_on(n_c, phase, *, e_n=E_N, clip=False, convention="per_pair", onset=True, v0=1.0):
    """Two unit disks approaching at 2 v0; the contact starts at `phase` of a step after two
    full steps. Returns the measured restitution."""
    cfg = scene(
        ["normal_contact", *FRICTIONAL, "periodic_x"],
        contact={
            "e_n": e_n,
            "k_n": K_N,
            "clip_normal_force": clip,
            "damping_convention": convention,
            "onset_quadrature": onset,
        },
        numerics={"steps_per_contact": n_c},
    )
    probe = Simulation(cfg, particles=particles([[10, 5], [12, 5]]))
    dt = probe.dt
    gap = 2 * v0 * dt * (2 + phase)
    sim = Simulation(cfg, particles=particles([[10, 5], [11 + gap, 5]], v=[[v0, 0], [-v0, 0]]))
    sim.advance(int(4 * n_c) + 10)
    v = sim.velocities()
    return (v[1, 0] - v[0, 0]) / (2 * v0)


def on_base(n_c, phase, *, e_n=E_N, convention="per_pair", v0=1.0):
    """A unit disk falling straight onto a base disk (no gravity). Returns v_out / v_in."""
    cfg = scene(
        ["normal_contact", *FRICTIONAL, "periodic_x"],
        contact={"e_n": e_n, "k_n": K_N, "damping_convention": convention},
        numerics={"steps_per_contact": n_c},
    )
    probe = Simulation(cfg, particles=particles([[50.5, 3]]))
    dt = probe.dt
    gap = v0 * dt * (2 + phase)
    sim = Simulation(cfg, particles=particles([[50.5, 1 + gap]], v=[[0, -v0]]))
    sim.advance(int(6 * probe.numbers.t_c_min / dt * 1.5) + 10)
    return sim.velocities()[0, 1] / v0


PHASES = (np.arange(8) + 0.5) / 8


@pytest.mark.parametrize("collide", [head_on, on_base], ids=["flow-flow", "flow-base"])
def test_restitution_within_half_percent_at_50_steps(collide):
    measured = np.array([collide(50, p) for p in PHASES])
    assert np.all(np.abs(measured / E_N - 1) < 0.005), measured


def _order(errors, n_cs):
    slope, _ = np.polyfit(np.log(n_cs), np.log(np.abs(errors)), 1)
    return -slope


@pytest.mark.parametrize("collide", [head_on, on_base], ids=["flow-flow", "flow-base"])
def test_restitution_error_falls_at_second_order(collide):
    n_cs = np.array([25.0, 50.0, 100.0, 200.0])
    worst = []
    for n_c in n_cs:
        e = np.array([collide(n_c, p) for p in PHASES[::2]])
        worst.append(np.max(np.abs(e / E_N - 1)))
    assert 1.8 < _order(worst, n_cs) < 2.2, worst


def test_plain_verlet_has_a_first_order_phase_window():
    """Without the onset quadrature the error depends on where in a step the contact starts:
    this is why granflow weights the dashpot at the contact's edges (documented choice)."""
    plain = [head_on(50, p, onset=False) for p in (0.0, 1e-6, 0.5)]
    corrected = [head_on(50, p) for p in (0.0, 1e-6, 0.5)]
    assert max(abs(e / E_N - 1) for e in plain) > 0.005
    assert max(abs(e / E_N - 1) for e in corrected) < 0.002


def clipped_exact(e_n, k_n=K_N, m_eff=0.5):
    """Restitution of the clipped linear spring-dashpot: integrate until F_n = 0 (the contact
    ends there, before the overlap is gone), with scipy's adaptive integrator."""
    from granflow_dem.physics import gamma_for
    from scipy.integrate import solve_ivp

    gamma = gamma_for(e_n, k_n, m_eff)

    def rhs(t, y):
        d, dd = y
        return [dd, -(k_n * d + gamma * dd) / m_eff]

    def force_zero(t, y):
        return k_n * y[0] + gamma * y[1]

    force_zero.terminal = True
    force_zero.direction = -1
    sol = solve_ivp(
        rhs, (0, 1.0), [0.0, 1.0], events=force_zero, rtol=1e-12, atol=1e-14, first_step=1e-8
    )
    return -sol.y_events[0][0][1]


def test_clipped_normal_force_raises_restitution_to_the_exact_value():
    exact = clipped_exact(E_N)
    assert exact == pytest.approx(0.718, abs=1e-3)  # Schwager & Poeschel 2007
    measured = np.array([head_on(50, p, clip=True) for p in PHASES[::2]])
    assert np.all(np.abs(measured / exact - 1) < 0.005), (measured, exact)
    unclipped = head_on(50, 0.3)
    assert unclipped == pytest.approx(E_N, rel=0.005)


def test_lammps_convention_gives_base_restitution_060():
    assert on_base(50, 0.3, convention="lammps") == pytest.approx(0.60, abs=0.005)
    assert head_on(50, 0.3, convention="lammps") == pytest.approx(0.70, rel=0.005)


# ----------------------------------------------------------------------------- oblique
K_N_OBLIQUE = 1e8


def oblique(v_t_over_v_n, *, k_t, mu, n_c=50, phase=0.5, convention="per_pair"):
    """Two unit disks, relative normal speed 2 and tangential speed 2 v_t/v_n at the contact
    point, the contact starting at ``phase`` of a step after two full steps. Returns
    beta_t = -(v_t after)/(v_t before) of the contact-point velocity.

    The formulas assume a fixed contact normal; the disks slide v_t t_c past each other while
    in contact, which turns the normal by v_t t_c / sigma. Stiff springs (k_n = 1e8, so
    t_c = 2e-4) keep that below 0.3 %; the formulas depend on k_t / k_n only."""
    cfg = scene(
        ["normal_contact", *FRICTIONAL, "periodic_x"],  # (the base 4 sigma below: unreached)
        contact={
            "e_n": E_N,
            "k_n": K_N_OBLIQUE,
            "k_t": k_t,
            "mu": mu,
            "damping_convention": convention,
        },
        numerics={"steps_per_contact": n_c},
    )
    probe = Simulation(cfg, particles=particles([[10, 5], [12, 5]]))
    dt = probe.dt
    gap = 2 * dt * (2 + phase)
    vt = v_t_over_v_n
    # i at left moving right, j at right moving left; tangential (y) velocities opposite
    sim = Simulation(cfg, particles=particles([[10, 5], [11 + gap, 5]], v=[[1, vt], [-1, -vt]]))
    sim.advance(int(3 * n_c) + 20)
    v = sim.velocities()
    w = sim.spins()

    # n from j to i is -x, t = z x n = (0, -1); contact-point relative tangential velocity:
    def vt_contact(vel, spin):
        rel = vel[0] - vel[1]
        return -rel[1] - (0.5 * spin[0] + 0.5 * spin[1])

    before = vt_contact(np.array([[1, vt], [-1, -vt]]), np.zeros(2))
    return -vt_contact(v, w) / before


def test_sticking_tangential_restitution_matches_formula_at_50_steps():
    k_t = K_N_OBLIQUE / 4
    m_t = 0.5 * 0.5 / 1.5  # m_eff q / (1 + q), q = 1/2 for disks
    m_eff = 0.5
    from granflow_dem.physics import contact_time, gamma_for

    t_c = contact_time(K_N_OBLIQUE, gamma_for(E_N, K_N_OBLIQUE, m_eff), m_eff)
    formula = -math.cos(math.sqrt(k_t / m_t) * t_c)
    assert formula == pytest.approx(0.9197, abs=1e-3)
    # The formula assumes the spring acts over the whole overlap. An unclipped contact ends
    # with an attractive F_n; per_pair caps friction with max(F_n, 0), so that tail slides,
    # while LAMMPS' |F_n| cap (damping_convention = "lammps", the same damping for two equal
    # disks) keeps it sticking: the formula's case. At the default n_c = 50, for every phase
    # of the touch (a spring credited a whole step on the first contact step gave 0.949).
    betas = [oblique(0.05, k_t=k_t, mu=1e3, convention="lammps", phase=p) for p in PHASES]
    assert np.all(np.abs(np.array(betas) - formula) < 1e-3), (betas, formula)
    # with per_pair the attractive tail slides with zero force and drops the spring: less
    # tangential rebound
    assert oblique(0.05, k_t=k_t, mu=1e3) < formula - 0.02


def test_sliding_tangential_restitution_matches_formula_at_50_steps():
    ratio = 5.0
    mu = 0.1
    formula = -1 + mu * (1 + E_N) * 3 / ratio
    assert formula == pytest.approx(-0.898, abs=1e-3)
    betas = [oblique(ratio, k_t=2 * K_N_OBLIQUE / 7, mu=mu, phase=p) for p in PHASES]
    assert np.all(np.abs(np.array(betas) - formula) < 1e-3), (betas, formula)
