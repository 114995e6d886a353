"""One collision of the documented DEM contact law, integrated event by event: the independent
truth the oblique-collision tests (tests/dem/test_oblique.py) hold the kernels to.

It shares no code and no discretisation with granflow_dem. Its numbers come from the formulas
of docs/dem.md (Physics), not from a Simulation: m = density pi d^2 / 4, I = m d^2 / 8,
gamma_n = -2 ln e_n sqrt(m_eff k_n / (pi^2 + ln^2 e_n)) per pair (``per_pair``) or one damping
rate of the reference flow-flow pair times each pair's m_eff (``lammps``), k_t = 2 k_n / 7 by
default, t_c = pi / sqrt(k_n / m_eff - (gamma_n / 2 m_eff)^2), dt = t_c / n_c for the lightest
flow-flow pair. The law, with n the unit normal towards the flowing disk 0, t = z x n:

    F_n = k_n delta - gamma_n v_n   (clipped at 0 with ``clip``)
    v_t = (v_0 - v_1) . t - (r_0 w_0 + r_1 w_1),   d xi / dt = v_t from the instant of touching
    F_t = -k_t xi - gamma_t v_t,  |F_t| <= mu max(F_n, 0)  (``lammps``: mu |F_n|), the spring
          held at the cap while sliding; torque -r F_t on each partner.

There is no gravity: the flight before the contact is a straight line up to the exact instant
of touching (a root of a quadratic, or of a linear equation for a plane), and after it the
velocities stay as they left the contact. Through the contact, scipy's
DOP853 (8th order, rtol 1e-12) integrates each smooth piece of the law: every switch (sticking
to sliding and back, F_n through zero, separation) is an event that ends a piece, so no step
straddles a kink. The switch back to sticking is the continuum limit of the Coulomb rule: the
spring sticks again once the slip rate it would take on, k_t v_t + gamma_t dv_t/dt, no longer
outruns the rate of the cap, so the derivatives of v_n and v_t are written out below
(with the turning of the contact normal, d n / dt = ((v_0 - v_1) . t) t / r for two disks).
Where F_n passes zero the cap is zero and every switch meets; there the law's own rule
decides (a zero cap below F_n = 0 lets go of the spring; a cap opening from zero holds it if
it opens faster than the slip loads it), and each switch waits for its condition to hold by
1e-12 of the force scale, so that round-off at such a point cannot stall the integration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import solve_ivp

STICK, SLIP, FREE = 0, 1, 2
DENSITY = 4.0 / math.pi  # docs/dem.md: density default 4/pi, so m = 1 for d = 1


@dataclass(frozen=True)
class Law:
    """The contact law's parameters (docs/dem.md defaults)."""

    k_n: float = 2e5
    k_t: float | None = None  # None: 2 k_n / 7
    mu: float = 0.5
    e_n: float = 0.7
    gamma_t_ratio: float = 0.0
    clip: bool = False
    convention: str = "per_pair"
    density: float = DENSITY
    d_ref: float = 1.0  # reference particle diameter (the lammps damping rate)

    @property
    def kt(self) -> float:
        return 2.0 * self.k_n / 7.0 if self.k_t is None else self.k_t

    def mass(self, d: float) -> float:
        return self.density * math.pi * d * d / 4.0

    def _gamma_per_pair(self, m_eff: float) -> float:
        if self.e_n >= 1.0:
            return 0.0
        ln_e = math.log(self.e_n)
        return -2.0 * ln_e * math.sqrt(m_eff * self.k_n / (math.pi**2 + ln_e**2))

    def gamma_n(self, m_eff: float) -> float:
        if self.convention == "lammps":
            m_ref = self.mass(self.d_ref) / 2.0
            return self._gamma_per_pair(m_ref) / m_ref * m_eff
        return self._gamma_per_pair(m_eff)

    def contact_time(self, m_eff: float) -> float:
        b = self.gamma_n(m_eff) / (2.0 * m_eff)
        return math.pi / math.sqrt(self.k_n / m_eff - b * b)

    def time_step(self, n_c: float, d_min: float = 1.0) -> float:
        """dt = t_c / n_c of the lightest flow-flow pair (docs/dem.md, Time integration)."""
        return self.contact_time(self.mass(d_min) / 2.0) / n_c


@dataclass(frozen=True)
class Disk:
    """A flowing disk: centre, velocity, spin, diameter."""

    x: float
    y: float
    vx: float = 0.0
    vy: float = 0.0
    w: float = 0.0
    d: float = 1.0


@dataclass(frozen=True)
class Partner:
    """What disk 0 hits: ``disk`` (flowing, ``body``), ``fixed`` (a fixed disk at x, y of
    diameter d), ``wall`` (the plane y = y, disk above) or ``lid`` (the plane y = y, below)."""

    kind: str
    body: Disk | None = None
    x: float = 0.0
    y: float = 0.0
    d: float = 1.0


@dataclass
class Outcome:
    """The state at ``t_end``: velocities v (k x 2), spins w (k) of the flowing disks, positions
    x; the instants of touching and separation, and the pieces the contact was cut into."""

    x: np.ndarray
    v: np.ndarray
    w: np.ndarray
    t_touch: float
    t_separate: float
    pieces: list = field(default_factory=list)


class _Pair:
    """Disk 0 and its partner; state s = [x0, y0, vx0, vy0, w0, x1, y1, vx1, vy1, w1] (a fixed
    partner's velocities stay 0)."""

    def __init__(self, disk: Disk, partner: Partner, law: Law):
        self.law = law
        self.kind = partner.kind
        self.r0 = disk.d / 2.0
        self.m0 = law.mass(disk.d)
        self.i0 = self.m0 * disk.d**2 / 8.0
        self.free1 = partner.kind == "disk"
        if self.free1:
            b = partner.body
            self.r1 = b.d / 2.0
            self.m1 = law.mass(b.d)
            self.i1 = self.m1 * b.d**2 / 8.0
            m_eff = self.m0 * self.m1 / (self.m0 + self.m1)
            rest = [b.x, b.y, b.vx, b.vy, b.w]
        else:
            self.r1 = partner.d / 2.0 if partner.kind == "fixed" else 0.0
            m_eff = self.m0
            rest = [partner.x, partner.y, 0.0, 0.0, 0.0]
        self.plane_y = partner.y
        self.up = -1.0 if partner.kind == "lid" else 1.0  # a plane's normal towards disk 0
        self.gamma_n = law.gamma_n(m_eff)
        self.gamma_t = law.gamma_t_ratio * self.gamma_n
        # the integrator's longest step: events are found from sign changes between steps, so
        # no step may hide a switch and its return
        self.max_step = law.contact_time(m_eff) / 100.0
        self.s0 = np.array([disk.x, disk.y, disk.vx, disk.vy, disk.w, *rest])

    def geometry(self, s):
        """(delta, n_x, n_y, 1/r: the curvature of the normal's turning)."""
        if self.kind in ("disk", "fixed"):
            dx, dy = s[0] - s[5], s[1] - s[6]
            r = math.hypot(dx, dy)
            return self.r0 + self.r1 - r, dx / r, dy / r, 1.0 / r
        return self.r0 - self.up * (s[1] - self.plane_y), 0.0, self.up, 0.0

    def flight(self, s, dt):
        """The state after a straight flight of dt."""
        out = s.copy()
        out[0:2] += dt * s[2:4]
        out[5:7] += dt * s[7:9]
        return out

    def touching_time(self) -> float:
        """The instant delta = 0 of the straight flight from s0: a root of a quadratic
        (two disks) or a linear equation (a plane)."""
        s = self.s0
        if self.geometry(s)[0] >= 0.0:
            raise ValueError("the disks start in contact: start them apart")
        if self.kind in ("wall", "lid"):
            return -self.geometry(s)[0] / (self.up * -s[3])
        dx, dy = s[0] - s[5], s[1] - s[6]
        ux, uy = s[2] - s[7], s[3] - s[8]
        reach = self.r0 + self.r1
        a, b, c = ux * ux + uy * uy, dx * ux + dy * uy, dx * dx + dy * dy - reach * reach
        disc = b * b - a * c
        if b >= 0.0 or disc < 0.0:
            raise ValueError("the disks never touch")
        return c / (-b + math.sqrt(disc))  # the smaller root, without cancellation

    def law_at(self, s, xi, mode, sign):
        """Everything the law gives at state s: a dict of the forces, the state's derivative,
        and the rates the switching events need."""
        law = self.law
        delta, nx, ny, curvature = self.geometry(s)
        tx, ty = -ny, nx
        ux, uy = s[2] - s[7], s[3] - s[8]
        vn = ux * nx + uy * ny
        v_slide = ux * tx + uy * ty  # the centres' tangential relative velocity (turns n)
        vt = v_slide - (self.r0 * s[4] + self.r1 * s[9])
        fn_raw = law.k_n * delta - self.gamma_n * vn
        fn = max(fn_raw, 0.0) if law.clip else fn_raw
        cap = law.mu * (abs(fn) if law.convention == "lammps" else max(fn, 0.0))
        if mode == STICK:
            ft = -law.kt * xi - self.gamma_t * vt
        elif mode == SLIP:
            ft = sign * cap
        else:
            ft = 0.0
        fx, fy = fn * nx + ft * tx, fn * ny + ft * ty  # on disk 0
        ax0, ay0, alpha0 = fx / self.m0, fy / self.m0, -self.r0 * ft / self.i0
        ax1 = ay1 = alpha1 = 0.0
        if self.free1:
            ax1, ay1, alpha1 = -fx / self.m1, -fy / self.m1, -self.r1 * ft / self.i1
        arx, ary = ax0 - ax1, ay0 - ay1
        dvn = arx * nx + ary * ny + v_slide * v_slide * curvature
        dvt = arx * tx + ary * ty - v_slide * vn * curvature - (self.r0 * alpha0 + self.r1 * alpha1)
        dfn_raw = -law.k_n * vn - self.gamma_n * dvn
        dfn = 0.0 if law.clip and fn_raw < 0.0 else dfn_raw
        if law.convention == "lammps":
            dcap = law.mu * math.copysign(dfn, fn)
        else:
            dcap = law.mu * dfn if fn > 0.0 else 0.0
        ds = [s[2], s[3], ax0, ay0, alpha0, 0.0, 0.0, 0.0, 0.0, 0.0]
        if self.free1:
            ds[5:] = [s[7], s[8], ax1, ay1, alpha1]
        return {
            "delta": delta,
            "fn_raw": fn_raw,
            "dfn_raw": dfn_raw,
            "cap": cap,
            "dcap": dcap,
            "vt": vt,
            "dvt": dvt,
            "ds": ds,
        }


class _Contact:
    """One contact from the touch to the separation, integrated piece by piece.

    Three modes: STICK (the spring xi is a state, d xi/dt = v_t), SLIP (F_t = sign x cap, the
    spring held at the cap) and FREE (a cap of zero: an unclipped per-pair contact while it
    attracts, or a clipped one past F_n = 0; no tangential force, no spring)."""

    def __init__(self, pair: _Pair):
        self.pair = pair
        law = pair.law
        self.zero_cap_below = law.clip or law.convention != "lammps"  # cap 0 while F_n < 0
        # a cap this small is zero: where F_n passes zero every switch happens at once; each
        # switch waits for its condition to hold by this hair (tiny_cap or tiny_rate): a switch
        # back at once, where both conditions are zero, would stall the integration
        self.tiny_cap = 1e-12 * law.mu * law.k_n * pair.r0
        self.tiny_rate = self.tiny_cap / pair.max_step

    def slip_rate(self, s, sign) -> float:
        """How fast the slip the spring would take on outruns the cap's rate, while sliding."""
        law, pair = self.pair.law, self.pair
        out = pair.law_at(s, 0.0, SLIP, sign)
        return -sign * (law.kt * out["vt"] + pair.gamma_t * out["dvt"]) - out["dcap"]

    def events(self, mode, sign, fn_direction):
        """The event functions of one piece: separation, F_n through zero, the mode's switch."""
        pair, law = self.pair, self.pair.law

        def separate(_t, y):
            return pair.geometry(y)[0]

        def normal_zero(_t, y):
            return pair.law_at(y[:10], y[10] if mode == STICK else 0.0, mode, sign)["fn_raw"]

        def stick_to_slip(_t, y):
            out = pair.law_at(y[:10], y[10], STICK, 0.0)
            return abs(law.kt * y[10] + pair.gamma_t * out["vt"]) - out["cap"] - self.tiny_cap

        def slip_to_stick(_t, y):
            return self.slip_rate(y[:10], sign) + self.tiny_rate

        separate.terminal, separate.direction = True, -1.0
        normal_zero.terminal, normal_zero.direction = True, fn_direction
        if mode == FREE:
            return [separate, normal_zero]
        switch = stick_to_slip if mode == STICK else slip_to_stick
        switch.terminal, switch.direction = True, (1.0 if mode == STICK else -1.0)
        return [separate, normal_zero, switch]

    def first_mode(self, s):
        """(mode, sign, xi) at the touch (xi = 0): sticking, unless the tangential dashpot alone
        exceeds the cap; then it slides if the slip outruns the cap's rate, else it sticks with
        the spring at the cap."""
        pair, law = self.pair, self.pair.law
        out = pair.law_at(s, 0.0, STICK, 0.0)
        phi = pair.gamma_t * out["vt"]  # k_t xi + gamma_t v_t
        if abs(phi) <= out["cap"]:
            return STICK, 0.0, 0.0
        sign = -math.copysign(1.0, phi)
        if self.slip_rate(s, sign) >= 0.0:
            return SLIP, sign, 0.0
        return STICK, 0.0, (-sign * out["cap"] - pair.gamma_t * out["vt"]) / law.kt

    def next_mode(self, which, s, xi, mode, sign, fn_direction):
        """(mode, sign, xi, fn_direction) after piece-ending event ``which`` (1: F_n through
        zero, 2: the mode's switch)."""
        pair, law = self.pair, self.pair.law
        out = pair.law_at(s, xi, mode, sign)
        falling = out["dfn_raw"] < 0.0
        if which == 1:
            fn_direction = 1.0 if falling else -1.0  # the next crossing is back the other way
        if which == 1 or out["cap"] <= self.tiny_cap:
            # F_n through (or a hair from) zero, where the cap is zero and the modes meet
            if falling and (which != 1 or self.zero_cap_below):
                # no friction until F_n has crossed (a hair away: an error below tiny_cap
                # times that time) or, with a zero cap below, until it comes back
                return FREE, sign, xi, fn_direction
            # the cap opens from zero at the rate mu |dF_n/dt|: the spring sticks (with
            # F_t = 0) if the slip it would take on grows no faster, else it slides
            at = pair.law_at(s, 0.0, FREE, 0.0)
            rate = law.kt * at["vt"] + pair.gamma_t * at["dvt"]
            if abs(rate) <= law.mu * abs(at["dfn_raw"]):
                return STICK, sign, -pair.gamma_t * at["vt"] / law.kt, fn_direction
            return SLIP, -math.copysign(1.0, rate), xi, fn_direction
        if mode == STICK:  # (where the spring reaches the cap smoothly, sliding follows)
            sign = -math.copysign(1.0, law.kt * xi + pair.gamma_t * out["vt"])
            return SLIP, sign, xi, fn_direction
        return STICK, sign, (-sign * out["cap"] - pair.gamma_t * out["vt"]) / law.kt, fn_direction

    def run(self, s, t: float, t_max: float):
        """From the touch (t, state s) to the separation: (state, time, pieces)."""
        pair = self.pair
        mode, sign, xi = self.first_mode(s)
        fn_direction = -1.0  # F_n > 0 at the touch: it can only cross zero downwards first
        pieces = []
        for _ in range(1000):

            def rhs(_t, y, mode=mode, sign=sign):
                out = pair.law_at(y[:10], y[10] if mode == STICK else 0.0, mode, sign)
                return out["ds"] + [out["vt"]] if mode == STICK else out["ds"]

            events = self.events(mode, sign, fn_direction)
            y0 = np.concatenate([s, [xi]]) if mode == STICK else s.copy()
            sol = solve_ivp(
                rhs,
                (t, t_max),
                y0,
                method="DOP853",
                rtol=1e-12,
                atol=1e-15,
                max_step=pair.max_step,
                events=events,
            )
            if sol.status != 1:
                raise RuntimeError(f"the contact did not end before t = {t_max}: {sol.message}")
            which = next(k for k in range(len(events)) if sol.t_events[k].size)
            t = float(sol.t_events[which][0])
            y = sol.y_events[which][0]
            s, xi = y[:10].copy(), (y[10] if mode == STICK else 0.0)
            pieces.append((("stick", "slip", "free")[mode], t))
            if which == 0:
                return s, t, pieces
            mode, sign, xi, fn_direction = self.next_mode(which, s, xi, mode, sign, fn_direction)
        raise RuntimeError("the contact law switched more than 1000 times")


def collide(disk: Disk, partner: Partner, law: Law, t_end: float) -> Outcome:
    """Disk 0 against its partner from t = 0 to t_end (flight, one contact, flight)."""
    pair = _Pair(disk, partner, law)
    t_touch = pair.touching_time()
    s, t_sep, pieces = _Contact(pair).run(pair.flight(pair.s0, t_touch), t_touch, t_end)
    s = pair.flight(s, t_end - t_sep)
    k = 2 if pair.free1 else 1
    rows = [s[0:5], s[5:10]][:k]
    return Outcome(
        x=np.array([r[0:2] for r in rows]),
        v=np.array([r[2:4] for r in rows]),
        w=np.array([r[4] for r in rows]),
        t_touch=t_touch,
        t_separate=t_sep,
        pieces=pieces,
    )
