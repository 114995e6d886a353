"""The spin basis in high precision (mpmath), written to the package data
plugins/granflow_model_micropolar/data/micropolar_reference.json.

Run once from the repository root (takes ~1-2 minutes):

    .venv/bin/python tests/reference/make_micropolar_reference.py

For each (alpha, beta*eps^2) it writes, at Y in Y_POINTS, the basis of granflow's micropolar
solution  omega~ = omega0 U + s V + R  (see plugins/granflow_model_micropolar/solution.py):
U = w1/w1(0), V = -w2 + w2(0) U, R = wp - wp(0) U and their Y-derivatives, and w1(0).

Two independent high-precision methods, neither shared with the code under test:
- alpha < 1: the paper's eta-series (recursions of Mitarai, Hayakawa & Nakanishi 2002) summed
  at 80 significant digits until the terms are below 10^-70;
- alpha >= 1 (where the series diverges at the base): the series where alpha*eta^2 <= 0.3, and
  from there to the base mpmath's Taylor-series ODE integrator (mpmath.odefun) at 40 digits for
  w1, w2, wp (the cancellation near the base costs at most 14 of them).
For the paper's point and alpha = 0.5 both methods are run (the ODE from Y = 2 to the base); the
script asserts they agree to 1e-25 and stores the difference. Stored values are therefore
correct to >= 25 significant digits (relative to max(1, |value|)); they are written with 30.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import mpmath as mp

Y_POINTS = ["0", "0.1", "0.25", "0.5", "1", "2", "3", "5", "8", "12", "20"]
CASES = [
    # (alpha, beta*eps^2, label)
    ("0.1", repr(0.12 / 2.24**2), "paper point: alpha=0.10, beta=0.12, h=2.24"),
    ("0.5", "0.05", "moderate coupling"),
    ("0.1", "1e-2", "small beta*eps^2 = 1e-2"),
    ("0.1", "1e-3", "stiff beta*eps^2 = 1e-3"),
    ("0.1", "1e-4", "very stiff beta*eps^2 = 1e-4"),
    ("1", "0.02", "alpha = 1: series diverges at the base"),
    ("1.5", "0.02", "alpha = 1.5"),
    ("5", "0.01", "alpha = 5"),
]
CHECK_BOTH = {0, 1}  # case indices computed by both methods


def series_functions(alpha, b):
    """The eta-series at mp.dps digits: returns Y -> (w1, w1', w2, w2', wp, wp')."""

    def f(m):
        return alpha / m**2 * (4 / b - (m - 2) ** 2)

    a = [mp.mpf(0), 2 * alpha / (9 * b)]
    bb = [mp.mpf(1)]
    c = [mp.mpf(0)]
    k = 0
    # enough terms for eta = 1 when alpha < 1, else for the smallest eta it is used at
    eta_max = 1 if alpha < 1 else mp.sqrt(mp.mpf("0.3") / alpha)
    while True:
        k += 1
        fk = f(2 * k)
        bb.append(fk * bb[k - 1])
        c.append(fk * c[k - 1] - alpha / mp.mpf(k) ** 3 * (1 / b + k - 1) * bb[k - 1])
        if k >= 2:
            a.append(f(2 * k + 1) * a[k - 1])
        big = max(abs(a[k]), abs(bb[k]), abs(c[k])) * eta_max ** (2 * k)
        if k > 10 and abs(fk) * eta_max**2 < 1 and big < mp.mpf(10) ** -70:
            break
        if k > 200000:
            raise RuntimeError("series did not converge")

    def funcs(Y):
        eta = mp.e ** (-Y)
        x = eta**2
        w1 = dw1 = p = dp = C = dC = mp.mpf(0)
        xk = mp.mpf(1)
        for i in range(len(bb)):
            w1 += bb[i] * xk
            dw1 += -2 * i * bb[i] * xk
            C += c[i] * xk
            dC += -2 * i * c[i] * xk
            p += a[i] * eta * xk
            dp += -(2 * i + 1) * a[i] * eta * xk
            xk *= x
        w2 = -Y * w1 + C
        dw2 = -w1 - Y * dw1 + dC
        return w1, dw1, w2, dw2, p, dp

    return funcs


def basis_from(funcs, Ys):
    """U = w1/w1(0), V = -w2 + w2(0) U, R = wp - wp(0) U and Y-derivatives."""
    w10, dw10, w20, dw20, p0, dp0 = funcs(mp.mpf(0))
    out = {k: [] for k in ("U", "dU", "V", "dV", "R", "dR")}
    for Y in Ys:
        w1, dw1, w2, dw2, p, dp = funcs(Y)
        U, dU = w1 / w10, dw1 / w10
        out["U"].append(U)
        out["dU"].append(dU)
        out["V"].append(-w2 + w20 * U)
        out["dV"].append(-dw2 + w20 * dU)
        out["R"].append(p - p0 * U)
        out["dR"].append(dp - p0 * dU)
    out["w1_0"] = w10
    return out


def series_basis(alpha, b, Ys):
    return basis_from(series_functions(alpha, b), Ys)


def ode_basis(alpha, b, Ys, Y1_min=0):
    """Series where it converges fast (alpha eta^2 <= 0.3), mpmath's Taylor-series ODE
    integrator inward from there to the base for w1, w2 and wp (40 digits absorb the
    cancellation near the base); the basis is then formed exactly as for the series."""
    Y1 = max(mp.mpf(Y1_min), mp.log(alpha / mp.mpf("0.3")) / 2)
    fun = series_functions(alpha, b)

    def P(Y):
        x = alpha * mp.e ** (-2 * Y)
        return 2 * x / (b * (1 + x))

    start = fun(Y1)
    # t = Y1 - Y; state (w1, w1', w2, w2', wp, wp')
    rhs = lambda t, s: [  # noqa: E731
        -s[1],
        -2 * P(Y1 - t) * s[0],
        -s[3],
        -2 * P(Y1 - t) * s[2],
        -s[5],
        -(2 * P(Y1 - t) * s[4] + P(Y1 - t) * mp.e ** (-(Y1 - t))),
    ]
    sol = mp.odefun(rhs, 0, list(start)) if Y1 > 0 else None

    def at(Y):
        if Y >= Y1:
            return fun(Y)
        return tuple(sol(Y1 - Y))

    return basis_from(at, Ys)


def main() -> int:
    Ys_text = Y_POINTS
    cases = []
    for i, (alpha_s, b_s, label) in enumerate(CASES):
        t0 = time.perf_counter()
        mp.mp.dps = 80
        alpha, b = mp.mpf(alpha_s), mp.mpf(b_s)
        Ys = [mp.mpf(y) for y in Ys_text]
        if alpha < 1:
            res, method = series_basis(alpha, b, Ys), "series (80 digits)"
        if alpha >= 1 or i in CHECK_BOTH:
            mp.mp.dps = 40
            # for the cross-check, integrate from Y = 2 so the ODE path really is exercised
            ode = ode_basis(
                mp.mpf(alpha_s),
                mp.mpf(b_s),
                [mp.mpf(y) for y in Ys_text],
                Y1_min=0 if alpha >= 1 else 2,
            )
            if alpha >= 1:
                res, method = (
                    ode,
                    "series + mpmath.odefun Taylor integration near the base (40 digits)",
                )
                agreement = None
            else:
                agreement = max(
                    abs(ode[k][j] - res[k][j]) / max(1, abs(res[k][j]))
                    for k in ("U", "dU", "V", "dV", "R", "dR")
                    for j in range(len(Ys))
                )
                assert agreement < mp.mpf("1e-25"), (label, agreement)
        else:
            agreement = None
        mp.mp.dps = 40
        case = {
            "alpha": alpha_s,
            "b_eps2": b_s,
            "label": label,
            "method": method,
            "Y": Ys_text,
            "w1_0": mp.nstr(res["w1_0"], 30),
            "series_vs_ode": None if agreement is None else mp.nstr(agreement, 3),
        }
        for k in ("U", "dU", "V", "dV", "R", "dR"):
            case[k] = [mp.nstr(v, 30) for v in res[k]]
        cases.append(case)
        print(
            f"{label}: {method}; series vs ode {case['series_vs_ode']}; "
            f"{time.perf_counter() - t0:.0f} s",
            file=sys.stderr,
        )
    out = {
        "description": "spin basis U, V, R (and d/dY) of the micropolar solution; see "
        "tests/reference/make_micropolar_reference.py",
        "mpmath": mp.__version__,
        "digits": 25,
        "cases": cases,
    }
    path = (
        Path(__file__).resolve().parents[2]
        / "plugins/granflow_model_micropolar/data/micropolar_reference.json"
    )
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(f"wrote {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
