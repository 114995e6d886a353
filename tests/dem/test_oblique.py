"""Oblique collisions with friction and spin against an independent integration of the
documented contact law (tests/dem/contact_ode.py: straight flight to the exact instant of
touching, then an 8th-order adaptive integration with an event at every switch of the law).

At the documented defaults (k_n = 2e5, k_t = 2 k_n / 7, mu = 0.5, e_n = 0.7, n_c = 50), two
flowing disks, a disk on a regular base disk, on a fixed disk (as the disordered base puts
them in the neighbour list), on the flat wall and under the lid, sticking and sliding, with
and without a tangential dashpot, each started at 12 phases of a time step: the rebound
velocities and spins must agree to 1e-3 of the collision speed (measured: at most 3.9e-4,
docs/dem.md), and the worst error over the phases must fall at second order from n_c = 50 to
100 (measured orders 1.86 to 2.20).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from click.testing import CliRunner
from granflow_dem.simulation import Simulation

from granflow.cli import main
from granflow.trajectory import iter_frames

from . import contact_ode as ode
from . import oblique
from .conftest import particles, scene

CASES = oblique.FLOW_FLOW + oblique.FLOORS


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_oblique_collision_matches_the_independent_integration_at_second_order(case):
    worst = {n_c: oblique.worst(case, n_c, oblique.PHASES) for n_c in (50.0, 100.0)}
    for key in ("e_v", "e_w"):
        assert worst[50.0][key] <= 1e-3, (key, worst)
        order = math.log2(worst[50.0][key] / worst[100.0][key])
        assert order >= 1.8, (key, order, worst)


def test_oblique_collision_through_the_cli_matches_the_independent_integration(tmp_path):
    case = oblique.FLOW_FLOW[0]  # sticking, with spins, at the defaults
    n_c, phase = 50.0, 0.3
    dt, x, v, w, _ = case.start(n_c, phase)
    rows = ["x,y,vx,vy,omega,diameter"] + [
        ",".join(repr(float(q)) for q in (x[k, 0], x[k, 1], v[k, 0], v[k, 1], w[k], 1.0))
        for k in range(2)
    ]
    (tmp_path / "disks.csv").write_text("\n".join(rows) + "\n")
    t_end = case.steps(n_c, dt) * dt
    (tmp_path / "scene.toml").write_text(
        '[engine]\nkind = "dem"\n'
        'effects = ["normal_contact", "tangential_friction", "rotation", "bumpy_base", '
        '"periodic_x"]\n'  # (the base far below the disks: the other collisions' kernel)
        "[engine.domain]\nlength = 100.0\n"
        f'[engine.particles]\nsource = "file"\nfile = "{tmp_path / "disks.csv"}"\n'
        f"[run]\nt_end = {t_end!r}\nframe_interval = {t_end!r}\nseed = 1\n"
    )
    out = tmp_path / "run.h5"
    res = CliRunner().invoke(main, ["-q", "simulate", str(tmp_path / "scene.toml"), "-o", str(out)])
    assert res.exit_code == 0, res.output
    last = list(iter_frames(out))[-1]
    ref = case.reference(n_c, phase, last.time)
    speed = float(np.hypot(*(np.array(case.v0) - np.array(case.v1))))
    assert np.max(np.abs(last.velocity[:2] - ref.v)) / speed <= 1e-3
    assert 0.5 * np.max(np.abs(last.omega[:2] - ref.w)) / speed <= 1e-3


@pytest.mark.parametrize("convention", ["per_pair", "lammps"])
def test_the_spring_starts_at_the_touch_and_without_onset_quadrature_as_lammps(convention):
    """With the onset quadrature the spring is zero until the disks touch and the first step
    in contact credits it v_t delta / |v_n|, the slip since the touch. Without it (what the
    lammps engine runs), LAMMPS' own update: a whole v_t dt on the first step."""
    effects = oblique.FLOW_FLOW[0].effects()  # (the regular base far below the disks)
    case = oblique.FLOW_FLOW[0]
    for onset in (True, False):
        contact = {"damping_convention": convention, "onset_quadrature": onset}
        cfg = scene(effects, contact=contact, numerics={"steps_per_contact": 50})
        dt, x, v, w, _ = case.start(50.0, 0.3)
        sim = Simulation(cfg, particles=particles(x, v, w))
        for _ in range(10):
            sim.advance(1)
            st = sim.state
            d = st.x[0] - st.x[1]
            delta = 1.0 - float(np.hypot(*d))
            if delta > 0.0:
                break
            assert np.all(st.pair_xi == 0.0)  # (with onset: in the band, a dashpot only)
        n = d / np.hypot(*d)
        rel = st.v[0] - st.v[1]  # the drift velocities of the step just taken
        vt = rel @ np.array([-n[1], n[0]]) - 0.5 * (st.w[0] + st.w[1])
        (xi,) = st.pair_xi
        if onset:  # (up to the prediction of v_n, which the test does not repeat)
            assert xi == pytest.approx(vt * delta / abs(rel @ n), rel=1e-2)
            assert abs(xi) < 0.8 * abs(vt) * dt  # the touch was 0.7 of a step before
        else:
            assert xi == pytest.approx(vt * dt, rel=1e-12)


# ------------------------------------------------------------ the reference's own exactness
def test_the_independent_integration_reproduces_the_exact_results():
    """Head-on restitution exp(-pi b / omega), the clipped contact's 0.718 (Schwager & Poeschel
    2007), and, with stiff springs (the formulas assume a normal that does not turn), the
    always-sticking and always-sliding tangential restitutions of docs/dem.md."""
    law = ode.Law()
    out = ode.collide(ode.Disk(0, 0, 1, 0), ode.Partner("disk", ode.Disk(1.01, 0, -1, 0)), law, 0.1)
    assert (out.v[1, 0] - out.v[0, 0]) / 2 == pytest.approx(0.7, abs=1e-10)
    clipped = ode.Law(clip=True)
    out = ode.collide(ode.Disk(0, 0, 0, -1), ode.Partner("fixed", x=0, y=-1.01), clipped, 0.1)
    assert out.v[0, 1] == pytest.approx(0.718, abs=1e-3)

    def beta(law, ratio):
        disks = ode.Disk(0, 0, 1, ratio), ode.Partner("disk", ode.Disk(1.0001, 0, -1, -ratio))
        out = ode.collide(*disks, law, 0.01)
        rel = out.v[0] - out.v[1]  # t = (0, -1) for the normal -x: v_t = -rel_y - spins
        return -(rel[1] + 0.5 * (out.w[0] + out.w[1])) / (2 * ratio)

    k_n = 1e8
    # sticking needs a cap that never closes before the contact ends: e_n = 1 (no attractive
    # tail), a huge mu; then beta_t = -cos(omega_t t_c), omega_t = sqrt(k_t / (m/6))
    sticking = ode.Law(k_n=k_n, k_t=k_n / 4, mu=1e3, e_n=1.0)
    t_c = sticking.contact_time(0.5)
    assert beta(sticking, 0.05) == pytest.approx(-math.cos(math.sqrt(6 * k_n / 4) * t_c), abs=5e-4)
    sliding = ode.Law(k_n=k_n, mu=0.1)
    assert beta(sliding, 5.0) == pytest.approx(-1 + 0.1 * 1.7 * 3 / 5, abs=1e-3)


def _tiny_rk4_steps(disk, partner, law, t_end, h):
    """The same law by brute force: classic RK4 steps of h from the touch, the Coulomb cap
    applied by projecting the spring after each evaluation, the last step cut at separation.
    Returns the flowing disks' (velocities, spins) at t_end."""
    pair = ode._Pair(disk, partner, law)

    def capped(s, xi):
        out = pair.law_at(s, xi, ode.STICK, 0.0)
        phi = law.kt * xi + pair.gamma_t * out["vt"]
        if abs(phi) <= out["cap"]:
            return out, xi
        sign = -math.copysign(1.0, phi)
        out = pair.law_at(s, 0.0, ode.SLIP, sign)
        return out, (-sign * out["cap"] - pair.gamma_t * out["vt"]) / law.kt

    def rate(s, xi):
        out, _ = capped(s, xi)
        return np.array(out["ds"]), out["vt"]

    def step(s, xi, h):
        k1, l1 = rate(s, xi)
        k2, l2 = rate(s + h / 2 * k1, xi + h / 2 * l1)
        k3, l3 = rate(s + h / 2 * k2, xi + h / 2 * l2)
        k4, l4 = rate(s + h * k3, xi + h * l3)
        s_new = s + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return s_new, capped(s_new, xi + h / 6 * (l1 + 2 * l2 + 2 * l3 + l4))[1]

    t = pair.touching_time()
    s, xi = pair.flight(pair.s0, t), 0.0
    while True:
        s_new, xi_new = step(s, xi, h)
        if pair.geometry(s_new)[0] > 0.0:
            s, xi, t = s_new, xi_new, t + h
            continue
        lo, hi = 0.0, h  # the separation inside this step, by bisection
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if pair.geometry(step(s, xi, mid)[0])[0] > 0.0 else (lo, mid)
        s = pair.flight(step(s, xi, hi)[0], t_end - t - hi)
        rows = [s[0:5], s[5:10]][: 2 if pair.free1 else 1]
        return np.array([r[2:4] for r in rows]), np.array([r[4] for r in rows])


@pytest.mark.slow
@pytest.mark.parametrize("case", [oblique.FLOW_FLOW[0], oblique.FLOW_FLOW[3], oblique.FLOORS[0]])
def test_the_independent_integration_agrees_with_tiny_rk4_steps(case):
    """The event logic (when the spring sticks, slides, lets go) against brute force: RK4 at
    t_c/2000 and t_c/4000 (first order where a step straddles a switch) converges to it, or
    agrees to 1e-8 already."""
    dt, x, v, w, _ = case.start(50.0, 0.5)
    ref = case.reference(50.0, 0.5, 0.05)
    disk = ode.Disk(x[0, 0], x[0, 1], v[0, 0], v[0, 1], w[0])
    if case.partner == "disk":
        partner = ode.Partner("disk", ode.Disk(x[1, 0], x[1, 1], v[1, 0], v[1, 1], w[1]))
    else:
        partner = ode.Partner("fixed", x=(oblique.BASE_DISK + 0.5) * oblique.BASE_SPACING, y=0.0)
    errors = []
    for n in (2000, 4000):
        vel, spin = _tiny_rk4_steps(disk, partner, case.law(), 0.05, case.contact_time() / n)
        errors.append(max(np.max(np.abs(vel - ref.v)), 0.5 * np.max(np.abs(spin - ref.w))))
    assert errors[1] < 1e-4 and (errors[1] <= 0.6 * errors[0] or errors[1] < 1e-8), errors
