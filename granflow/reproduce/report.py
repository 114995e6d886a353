"""The reproduction report: one list of blocks rendered to Markdown and to HTML (figures
inline), plus ``summary.json``."""

from __future__ import annotations

import base64
import html
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from granflow.atomic import atomic_output

QUANTITIES = {
    "h": ("density scale height h", "σ"),
    "T": ("mean granular temperature T̄ = m g cosθ h", "m σ²/τ²"),
    "alpha": ("α = μ_r/μ at y = 0", ""),
    "beta": ("β = μ_B/(μ σ²)", ""),
    "alpha_over_beta": ("α/β", ""),
    "mu_over_rho0": ("μ/ρ₀", "σ²/τ"),
    "domega0": ("ω'(0) = dω/dy at y = 0", "1/(στ)"),
}
FIGURES = [
    ("spin", "Fig. 1(a): spin ω(y), data against the models (segments: each model as the "
             "profiler measures it; thin lines: its point values); dashed: the series K = 1…5"),
    ("spin_deviation", "Fig. 1(b): ½(∇×v)_z − ω over the layers y ≥ 0, data and models by the "
                       "profiler's finite differences"),
    ("velocity", "mean velocity u(y)"),
    ("density", "number density n(y) with the exponential fit (log axis)"),
    ("temperature", "granular temperature T(y) and its mean T̄ from h"),
    ("alpha_beta_map", "the α–β valley: profile χ² of the micropolar fit over α and β (the "
                       "other parameters fitted at each point), Δχ² contours 2.30/6.18/11.8"),
]  # fmt: skip
#: the figures of "the constitutive law, measured" (drawn where the profiles allow)
CONSTITUTIVE_FIGURES = [
    ("flow", "the flow: a 60σ stretch of the slope at the end of the run, every disk to scale "
             "and coloured by its spin, the base disks grey; dashed: the profile origin y = 0"),
    ("stress", "S_yx and S_yy per layer (total with errors, kinetic and contact parts) against "
               "sin θ W and −cos θ W, W the measured weight above"),
    ("couple_stress", "the couple stress C_yz (total, kinetic, contact) with the spin balance's "
                      "∫_y^∞ (S_xy − S_yx) dy, and the antisymmetric stress S_xy − S_yx"),
    ("coefficients", "μ, μ_B and μ_r per layer against the paper's kinetic-theory estimates "
                     "(eq. (mumu), prefactors 1), and α(y) e^{2y/h}, β(y) against the measured "
                     "constants (bands), the fit's (dashed) and the paper's (dotted)"),
]  # fmt: skip
VARIANT_LABELS = {
    "centre": "models at the layer centres",
    "diagonal": "layers independent (diagonal covariance)",
}


@dataclass
class Block:
    kind: str  # "h1", "h2", "p", "table", "figure", "code", "list"
    content: Any


def _num(x: Any, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    if isinstance(x, float):
        return f"{x:.{digits}g}"
    return str(x)


def _param(model: dict | None, name: str) -> dict:
    if not model:
        return {}
    return model.get("parameters", {}).get(name) or {}


def _source(models: list[dict], name: str) -> dict | None:
    return next((m for m in models if m.get("label") == name), None)


def summary_record(comparison: dict[str, Any], paper: dict[str, float]) -> dict[str, Any]:
    """``{"h": {"ours", "stderr", "stderr_unscaled", "status", "lower_95", "upper_95", "paper",
    "centre", "diagonal"}, ...}`` from the comparison record."""
    from granflow.paper import ALPHA_OVER_BETA

    targets = {**paper, "alpha_over_beta": ALPHA_OVER_BETA}
    variants = comparison.get("variants", {})
    out: dict[str, Any] = {}

    def pick(record: dict | None, name: str) -> dict:
        if not record:
            return {}
        if name in ("h", "T"):
            return _param(record.get("density"), name)
        return _param(_source(record.get("models", []), "micropolar"), name)

    for name in QUANTITIES:
        p = pick(comparison, name)
        entry = {
            "ours": p.get("value"),
            "stderr": p.get("stderr"),
            "stderr_unscaled": p.get("stderr_unscaled"),
            "status": p.get("status", "determined" if p.get("stderr") is not None else None),
            "lower_95": p.get("lower_95"),
            "upper_95": p.get("upper_95"),
            "paper": targets[name],
        }
        for key in VARIANT_LABELS:
            v = pick(variants.get(key), name)
            entry[key] = {"value": v.get("value"), "stderr": v.get("stderr"),
                          "status": v.get("status")}  # fmt: skip
        out[name] = entry
    return out


def _limit_text(entry: dict) -> str:
    parts = []
    if entry.get("lower_95") is not None:
        parts.append(f"> {_num(entry['lower_95'])}")
    if entry.get("upper_95") is not None:
        parts.append(f"< {_num(entry['upper_95'])}")
    return " and ".join(parts)


def _deviation(entry: dict) -> str:
    ours, err, paper = entry["ours"], entry["stderr"], entry["paper"]
    if ours is None:
        return "not determined"
    status = entry.get("status") or "determined"
    if status != "determined":
        limit = _limit_text(entry)
        if limit and entry.get("upper_95") is not None and paper > entry["upper_95"]:
            return f"{status}; the paper's value lies above our 95 % limit"
        if limit and entry.get("lower_95") is not None and paper < entry["lower_95"]:
            return f"{status}; the paper's value lies below our 95 % limit"
        return f"{status}" + ("; the paper's value is inside our 95 % limits" if limit else "")
    rel = (ours - paper) / paper
    if err:
        return f"{rel:+.0%} ({(ours - paper) / err:+.1f} σ)"
    return f"{rel:+.0%}"


def _explain(summary: dict, comparison: dict) -> list[str]:
    """Honest words on where our α, β differ from the paper's, and why."""
    mp = _source(comparison["models"], "micropolar")
    lines = []
    warnings = (mp or {}).get("warnings", [])
    degenerate = [w for w in warnings if "degenera" in w or "not determined" in w
                  or "profile likelihood" in w]  # fmt: skip
    for name in ("alpha", "beta", "alpha_over_beta"):
        e = summary[name]
        label = name.replace("_over_", "/")
        status = e.get("status") or "determined"
        if e["ours"] is None:
            lines.append(f"{label}: not determined by these data.")
            continue
        if status == "determined" and (e["stderr"] is None or e["stderr"] > abs(e["ours"])):
            status = "undetermined"
        if status != "determined":
            limit = _limit_text(e)
            lines.append(
                f"{label} = {_num(e['ours'])} ± {_num(e['stderr'])}: {status} by these data"
                + (f"; profile-likelihood 95 % limit {label} {limit}" if limit else "")
                + f" (paper: {_num(e['paper'])}). It is a limit, not a measurement."
            )
            continue
        rel = abs(e["ours"] - e["paper"]) / e["paper"]
        within = e["stderr"] is not None and abs(e["ours"] - e["paper"]) <= 2 * e["stderr"]
        verb = "agrees with" if rel < 0.25 or within else "differs from"
        lines.append(
            f"{label} = {_num(e['ours'])} ± {_num(e['stderr'])} {verb} the paper's "
            f"{_num(e['paper'])} ({_deviation(e)})."
        )
    lines.append(
        "Why α and β can differ: in this dilute flow u(y) barely constrains α (the paper: "
        '"the data can be reasonably fit with any small value of α, as long as α/β is chosen '
        'appropriately"), so α and β are strongly correlated and only their ratio and the '
        "spin profile near the base pin them down (the α–β map below shows the valley); and "
        "our silent choices (contact stiffness, friction, damping convention, base geometry, "
        "below) are ours, not the paper's, and move h and T by tens of percent "
        "(docs/mn01-calibration.md)."
    )
    if degenerate:
        lines.append("The fit's own identifiability warnings: " + "; ".join(degenerate))
    return lines


def _pm(pair) -> str:
    if not pair or pair[0] is None:
        return "–"
    return f"{_num(pair[0], 3)} ± {_num(pair[1], 2)}"


def constitutive_blocks(record: dict | None) -> list[Block]:
    """The section "the constitutive law, measured": balances, coefficients, verdict."""
    out = [Block("h2", "The constitutive law, measured")]
    if not record:
        return []
    figures = set(record.get("figures", []))
    if "flow.png" in figures:
        out.append(Block("figure", ("figures/flow.png", CONSTITUTIVE_FIGURES[0][1])))
    if not record.get("available"):
        out.append(Block("p", f"Not measured: {record.get('note', '')}."))
        return out
    out.append(Block("p", (
        "The DEM knows every contact force, so the stress and couple stress are measured layer "
        "by layer (docs/profiles.md: Irving–Kirkwood, every contact split along its branch line "
        "between the layers it crosses, kinetic and contact parts), and the paper's "
        "coefficients follow without a fit: μ = (S_xy + S_yx)/(2u'), "
        "μ_r = (S_yx − S_xy)/(2(u' + 2ω)), μ_B = C_yz/ω', α(y) = μ_r/μ, β(y) = μ_B/(μσ²). "
        "First the exact balances of steady flow, which any stress measurement must pass."
    )))  # fmt: skip
    bal = record.get("balances", {})
    rows = [["y [σ]", "S_yx", "sin θ W", "rel.", "S_yy", "−cos θ W", "rel.",
             "C_yz", "∫(S_xy − S_yx)", "diff. / stderr"]]  # fmt: skip
    yx, yy, spin = bal.get("yx", {}), bal.get("yy", {}), bal.get("spin", {})
    for k, y in enumerate(yx.get("y", [])):

        def at(b, key, k=k):
            v = b.get(key, [])
            return v[k] if k < len(v) else None

        pull = None
        if at(spin, "residual") is not None and at(spin, "stderr"):
            pull = at(spin, "residual") / at(spin, "stderr")
        rows.append([_num(y), _num(at(yx, "measured"), 4), _num(at(yx, "predicted"), 4),
                     _num(at(yx, "relative"), 2), _num(at(yy, "measured"), 4),
                     _num(at(yy, "predicted"), 4), _num(at(yy, "relative"), 2),
                     _num(at(spin, "measured"), 3), _num(at(spin, "predicted"), 3),
                     _num(pull, 2)])  # fmt: skip
    out.append(Block("table", rows))
    worst = record.get("balance_worst", {})
    out.append(Block("p", (
        f"Dense layers (n at least a tenth of its largest): the largest relative deviation is "
        f"{_num(worst.get('yx'), 2)} for S_yx = sin θ W and {_num(worst.get('yy'), 2)} for "
        "S_yy = −cos θ W. The couple stress is compared with the exact layer form of "
        "dC_yz/dy + S_xy − S_yx = 0; the last column is the difference in standard errors."
    )))  # fmt: skip
    s = record.get("coefficients", {}).get("summary", {})
    fitted, paper = record.get("fitted", {}), record.get("paper", {})
    rows = [["", "measured (no fit)", "fitted (micropolar)", "paper"]]
    for key, name, label in (("alpha0", "alpha", "α(0)"), ("beta", "beta", "β"),
                             ("alpha_over_beta", "alpha_over_beta", "α/β")):  # fmt: skip
        m = s.get(key) or {}
        rows.append([label, _pm((m.get("value"), m.get("stderr"))), _pm(fitted.get(name)),
                     _num(paper.get(name), 3)])  # fmt: skip
    out.append(Block("table", rows))
    v = record.get("verdict", {})
    agree = v.get("agree")
    words = ("**agrees** with" if agree else "does **not** agree with") if agree is not None else (
        "cannot be compared with")  # fmt: skip
    if "fitted_limits_95" in v:  # the fit did not determine α/β: its profile range decides
        lo, hi = v["fitted_limits_95"]
        where = (
            "inside it"
            if v.get("side") == "inside"
            else f"{_num(v.get('outside_sigma'), 2)} of its standard errors {v.get('side')} it"
        )
        out.append(Block("p", (
            f"Verdict: the measured α/β = {_pm(v.get('measured_alpha_over_beta'))} {words} the "
            f"fit, which does not determine α/β: its profile-likelihood 95 % range is "
            f"{_limit_text({'lower_95': lo, 'upper_95': hi})}, and the measurement lies {where} "
            f"(agreement meaning within {_num(v.get('agree_within_sigma'))} σ of the range; "
            "the two come from the same run, so the σ is indicative)."
        )))  # fmt: skip
    else:
        out.append(Block("p", (
            f"Verdict: the measured α/β = {_pm(v.get('measured_alpha_over_beta'))} {words} the "
            f"fitted {_pm(v.get('fitted_alpha_over_beta'))} "
            f"(difference {_num(v.get('difference_sigma'), 2)} σ, agreement meaning within "
            f"{_num(v.get('agree_within_sigma'))} σ; the two come from the same run, so their "
            "errors are not independent and the σ is indicative)."
        )))  # fmt: skip
    mf = record.get("measured_fit", {})
    if "error" in mf:
        out.append(Block("p", f"The micropolar model with the measured α, β: {mf['error']}"))
    elif mf:
        per = mf.get("field_chi2", {})
        free = record.get("fitted_field_chi2", {})
        parts = []
        for name in ("u", "omega"):
            if name in per:
                p, f = per[name], free.get(name, {})
                parts.append(f"{name}: χ² = {_num(p.get('chi2'), 3)} over {p.get('points')} "
                             f"layers (free fit: {_num(f.get('chi2'), 3)})")  # fmt: skip
        out.append(Block("p", (
            "The micropolar model with α and β held at the measured values (the rest fitted: "
            f"μ/ρ₀, ω(0), u(0), the far-field spin slope): χ²/dof = {_num(mf.get('chi2_dof'), 3)} "
            f"against {_num(record.get('fitted_chi2_dof'), 3)} for the free fit; per field, "
            "layers independent: " + "; ".join(parts) + "."
        )))  # fmt: skip
    notes = record.get("coefficients", {}).get("notes", [])
    if notes:
        out.append(Block("list", notes))
    for stem, caption in CONSTITUTIVE_FIGURES[1:]:
        if f"{stem}.png" in figures:
            out.append(Block("figure", (f"figures/{stem}.png", caption)))
    return out


def _variant_rows(comparison: dict) -> list[list[str]]:
    """Default fit against the centre-evaluated and diagonal-covariance variants."""
    from granflow.reproduce.analysis import VARIANT_QUANTITIES

    variants = comparison.get("variants", {})
    head = ["", "default (layer means, full covariance)",
            *[VARIANT_LABELS[k] for k in VARIANT_LABELS if k in variants]]  # fmt: skip
    rows = [head]

    def cell(p: dict) -> str:
        if not p or p.get("value") is None:
            return "–"
        text = f"{_num(p['value'], 4)} ± {_num(p.get('stderr'), 2)}"
        if p.get("status") not in (None, "determined"):
            text += f" ({p['status']})"
        return text

    for model in ("micropolar", "navier-stokes"):
        for name in VARIANT_QUANTITIES + ("chi2_dof",):
            base = _source(comparison["models"], model)
            if base is None or (name != "chi2_dof" and name not in base["parameters"]):
                continue
            row = [f"{model}: {name}"]
            for record in [comparison, *[variants[k] for k in VARIANT_LABELS if k in variants]]:
                m = _source(record.get("models", []), model)
                if name == "chi2_dof":
                    row.append(_num((m or {}).get("chi2_dof"), 4))
                else:
                    row.append(cell(_param(m, name)))
            rows.append(row)
    for name in ("h",):
        row = [f"density: {name}"]
        for record in [comparison, *[variants[k] for k in VARIANT_LABELS if k in variants]]:
            row.append(cell(_param(record.get("density"), name)))
        rows.append(row)
    return rows


def blocks(
    *,
    preset: str,
    scene_text: str,
    scene_toml: str,
    sim: dict,
    stages: dict,
    comparison: dict,
    summary: dict,
    calibration: dict | None,
    provenance: dict,
) -> list[Block]:
    checks = comparison.get("checks", {})
    models = {m["label"]: m for m in comparison["models"]}
    b: list[Block] = [
        Block("h1", "granflow reproduce: collisional granular flow as a micropolar fluid")
    ]
    b.append(
        Block(
            "p",
            "Mitarai, Hayakawa & Nakanishi, PRL 88, 174301 (2002), reproduced end to end: the "
            f"MN01 scene simulated with granflow's DEM (preset '{preset}'), profiled in 1σ "
            "layers, fitted with the density, Navier–Stokes and micropolar models. Every model "
            "is compared with the data as the profiler measured them (number-weighted layer "
            "means, ½(∇×v)_z − ω by the profiler's finite differences), with the profiles' "
            "between-layer covariance from the same time blocks; a fit the data reject "
            "(p < 0.01) reports its errors scaled by √(χ²/dof) (docs/models.md).",
        )
    )
    ratio = checks.get("omega_chi2_ratio_near_base")
    verdict = []
    if ratio is not None:
        better = checks.get("micropolar_better_near_base")
        verdict.append(
            f"Near the base (y < {checks.get('near_base_y_max')}σ) the micropolar fit's χ² of ω "
            f"is {_num(checks['micropolar']['omega_chi2_near_base'])} over "
            f"{checks['micropolar']['omega_points_near_base']} layers against "
            f"{_num(checks['navier-stokes']['omega_chi2_near_base'])} for Navier–Stokes "
            f"(ratio {_num(ratio)}): the micropolar model "
            + (
                "**does** follow the sharp change of spin better."
                if better
                else "does **not** do better here."
            )
        )
        verdict.append(
            "Whole profiles: χ²/dof "
            f"{_num(models['micropolar']['chi2_dof'])} (micropolar) against "
            f"{_num(models['navier-stokes']['chi2_dof'])} (Navier–Stokes); lowest AIC: "
            + ("micropolar." if checks.get("micropolar_lower_aic") else "Navier–Stokes.")
        )
    sd = checks.get("spin_deviation_first_layer")
    low = checks.get("spin_deviation_smallest_above")
    if sd and low:
        verdict.append(
            f"½(∇×v)_z − ω in the first layer (y = {_num(sd['y'])}) is {_num(sd['value'])} ± "
            f"{_num(sd['stderr'])} ({_num(sd['significance'])} σ from zero), against "
            f"{_num(low['value'])} ± {_num(low['stderr'])} at its smallest further up "
            f"(y = {_num(low['y'])}): "
            + (
                "large near the base, as in Fig. 1(b)."
                if checks.get("spin_deviation_large_near_base")
                else "not clearly larger near the base."
            )
            + " (In the dilute top it grows again, as the paper also notes.)"
        )
    steady = comparison.get("steadiness", {})
    if steady:
        verdict.append(
            "Steadiness over the window (first against second half, u and T): "
            + ("steady." if steady.get("steady") else f"NOT steady: {json.dumps(steady)}")
        )
    b.append(Block("h2", "Result"))
    b.append(Block("list", verdict))

    b.append(Block("h2", "Our numbers beside the paper's"))
    rows = [["quantity", "ours", "± stderr", "(unscaled)", "status", "95 % limits (profile)",
             "paper", "difference", "at the layer centres"]]  # fmt: skip
    for name, (label, unit) in QUANTITIES.items():
        e = summary[name]
        centre = e.get("centre", {})
        rows.append(
            [f"{label}" + (f" [{unit}]" if unit else ""), _num(e["ours"], 4), _num(e["stderr"], 2),
             _num(e.get("stderr_unscaled"), 2), str(e.get("status") or "–"),
             _limit_text(e) or "–", _num(e["paper"], 3), _deviation(e),
             _num(centre.get("value"), 4)
             + (f" ({centre['status']})" if centre.get("status") not in (None, "determined")
                else "")]
        )  # fmt: skip
    b.append(Block("table", rows))
    b.append(
        Block(
            "p",
            "± stderr is the reported error: for a fit the data reject (p < 0.01) it is the "
            "Jacobian error scaled by √(χ²/dof), and the unscaled one stands beside it. A "
            "parameter at a bound or undetermined is a limit, not a measurement: its "
            "profile-likelihood one-sided 95 % limits are given instead. The last column is "
            "the same fit with the models evaluated at the layer centres (what the paper's "
            "own fit likely did).",
        )
    )
    b.append(Block("list", _explain(summary, comparison)))
    b.extend(constitutive_blocks(comparison.get("constitutive")))
    if comparison.get("variants"):
        b.append(Block("h2", "What the forward model and the covariance change"))
        b.append(
            Block(
                "p",
                "The same profiles fitted three ways: the default (each model measured as the "
                "profiler measured the data, full between-layer covariance), with the models "
                "at the layer centres, and with the layers treated as independent.",
            )
        )
        b.append(Block("table", _variant_rows(comparison)))
        for key, label in VARIANT_LABELS.items():
            error = (comparison["variants"].get(key) or {}).get("error")
            if error:
                b.append(Block("p", f"The variant with {label} could not be fitted: {error}."))

    b.append(Block("h2", "All fits"))
    rows = [["model", "free", "χ²/dof", "AIC", "BIC", "warnings"]]
    for m in comparison["models"]:
        rows.append(
            [m["label"], str(len(m["free"])), _num(m["chi2_dof"]), _num(m["aic"], 5),
             _num(m["bic"], 5), "; ".join(m["warnings"]) or "–"]
        )  # fmt: skip
    b.append(Block("table", rows))
    names = sorted({k for m in comparison["models"] for k in m["parameters"]})
    rows = [["parameter", *[m["label"] for m in comparison["models"]]]]
    for k in names:
        row = [k]
        for m in comparison["models"]:
            p = m["parameters"].get(k)
            if not p:
                row.append("")
                continue
            status = p.get("status")
            mark = f" ({status})" if status not in (None, "determined") else ""
            row.append(f"{_num(p['value'], 4)} ± {_num(p['stderr'], 2)}{mark}")
        rows.append(row)
    b.append(Block("table", rows))
    d = comparison["density"]["parameters"]
    text = (
        f"Density fit over 0.5 ≤ y ≤ {comparison.get('density_y_max', '∞')}: "
        f"h = {_num(d['h']['value'], 4)} ± {_num(d['h']['stderr'], 2)}, "
        f"T̄ = {_num(d['T']['value'], 4)} ± {_num(d['T']['stderr'], 2)}, "
        f"χ²/dof = {_num(comparison['density']['chi2_dof'])}."
    )
    whole = comparison.get("density_all_layers")
    if whole:
        w = whole["parameters"]
        text += (
            f" Over every layer above the base: h = {_num(w['h']['value'], 4)} ± "
            f"{_num(w['h']['stderr'], 2)} (χ²/dof = {_num(whole['chi2_dof'])}). The two differ "
            "because the measured n(y) is not a single exponential: T rises with height, and "
            "the dilute top is nearly ballistic. The flow fits use the first."
        )
    diag = _param((comparison.get("variants", {}).get("diagonal") or {}).get("density"), "h")
    if diag.get("value") is not None:
        text += (
            f" With the layers treated as independent the same fit gives h = "
            f"{_num(diag['value'], 4)} ± {_num(diag.get('stderr'), 2)}: a single exponential "
            "does not describe n(y) within its errors, so its best misfit depends on how the "
            "layers are weighted; the error, scaled by √(χ²/dof), covers the difference."
        )
    b.append(Block("p", text))

    b.append(Block("h2", "Figures"))
    for stem, caption in FIGURES:
        b.append(Block("figure", (f"figures/{stem}.png", caption)))

    b.append(Block("h2", "What the run cost"))
    rows = [["stage", "reused", "wall time [s]", "detail"]]
    for name, s in stages.items():
        detail = ""
        if name == "simulate" and "steps" in s:
            detail = (
                f"{s['steps']} steps to t = {_num(s.get('time'), 6)}, "
                f"{_num(s.get('steps_per_s'), 4)} steps/s"
                + (", resumed" if s.get("resumed") else "")
            )
        rows.append([name, "yes" if s["reused"] else "no", _num(s["seconds"], 4), detail])
    b.append(Block("table", rows))
    if sim:
        b.append(
            Block(
                "p",
                f"Simulation: {sim.get('particles', '?')} flowing disks, "
                f"dt = {_num(sim.get('dt'), 4)}, "
                f"{sim.get('steps')} steps in {_num(sim.get('wall_s'), 4)} s of wall time when it "
                f"ran ({_num(sim.get('steps_per_s'), 4)} steps/s), seed {sim.get('seed')}.",
            )
        )

    if calibration:
        b.append(Block("h2", "The paper's regime: calibration of the silent choices"))
        b.append(Block("p", calibration.get("summary", "")))
        rows = [["run", "setting", "h", "T near the base", "u mean", "steady"]]
        for r in calibration.get("runs", []):
            rows.append(
                [r["name"], r["setting"], _num(r.get("h"), 3), _num(r.get("T_base"), 2),
                 _num(r.get("u_mean"), 3), str(r.get("steady"))]
            )  # fmt: skip
        b.append(Block("table", rows))

    b.append(Block("h2", "The scene"))
    b.append(
        Block(
            "p",
            "The embedded preset, verbatim. Lines marked 'silent' are choices the paper does not "
            "state: they are ours, and docs/mn01-calibration.md says how they were chosen.",
        )
    )
    b.append(Block("code", scene_text))
    b.append(Block("p", "Fully resolved configuration (every default written out):"))
    b.append(Block("code", scene_toml))

    b.append(Block("h2", "Provenance"))
    b.append(Block("table", [["key", "value"], *[[k, str(v)] for k, v in provenance.items()]]))
    return b


def to_markdown(blocks: list[Block]) -> str:
    out = []
    for blk in blocks:
        if blk.kind == "h1":
            out.append(f"# {blk.content}\n")
        elif blk.kind == "h2":
            out.append(f"## {blk.content}\n")
        elif blk.kind == "p":
            out.append(f"{blk.content}\n")
        elif blk.kind == "list":
            out.append("\n".join(f"- {line}" for line in blk.content) + "\n")
        elif blk.kind == "table":
            head, *rows = blk.content
            cells = lambda r: "| " + " | ".join(str(c).replace("|", "\\|") for c in r) + " |"  # noqa: E731
            out.append("\n".join([cells(head), "|" + "---|" * len(head), *map(cells, rows)]) + "\n")
        elif blk.kind == "figure":
            path, caption = blk.content
            out.append(f"![{caption}]({path})\n\n*{caption}*\n")
        elif blk.kind == "code":
            out.append(f"```toml\n{blk.content.rstrip()}\n```\n")
    return "\n".join(out)


def _inline_md(text: str) -> str:
    import re

    return re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", html.escape(text))


def to_html(blocks: list[Block], base: Path) -> str:
    parts = [
        "<!DOCTYPE html><html><head><meta charset='utf-8'><title>granflow reproduce</title>",
        "<style>body{font-family:sans-serif;max-width:60em;margin:2em auto;line-height:1.45}"
        "table{border-collapse:collapse;margin:1em 0}"
        "td,th{border:1px solid #ccc;padding:.25em .6em}"
        "th{background:#f3f3f3}pre{background:#f7f7f7;padding:1em;overflow-x:auto}"
        "figure{margin:1.5em 0}img{max-width:100%}</style></head><body>",
    ]
    for blk in blocks:
        if blk.kind in ("h1", "h2"):
            parts.append(f"<{blk.kind}>{html.escape(blk.content)}</{blk.kind}>")
        elif blk.kind == "p":
            parts.append(f"<p>{_inline_md(blk.content)}</p>")
        elif blk.kind == "list":
            parts.append(
                "<ul>" + "".join(f"<li>{_inline_md(x)}</li>" for x in blk.content) + "</ul>"
            )
        elif blk.kind == "table":
            head, *rows = blk.content
            parts.append(
                "<table><tr>"
                + "".join(f"<th>{html.escape(str(c))}</th>" for c in head)
                + "</tr>"
                + "".join(
                    "<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in r) + "</tr>"
                    for r in rows
                )
                + "</table>"
            )
        elif blk.kind == "figure":
            path, caption = blk.content
            file = base / path
            if file.exists():
                data = base64.b64encode(file.read_bytes()).decode()
                img = f"<img alt='{html.escape(caption)}' src='data:image/png;base64,{data}'>"
            else:
                img = f"<p><em>missing figure {html.escape(path)}</em></p>"
            parts.append(f"<figure>{img}<figcaption>{html.escape(caption)}</figcaption></figure>")
        elif blk.kind == "code":
            parts.append(f"<pre>{html.escape(blk.content)}</pre>")
    parts.append("</body></html>")
    return "\n".join(parts)


def temperature_figure(profiles_path: Path, directory: Path) -> list[Path]:
    """T(y) and the T̄ the density fit implies (not among compare-models' figures)."""
    from granflow.figures import save
    from granflow.figures import temperature_figure as draw
    from granflow.schema import read_profiles

    ps = read_profiles(profiles_path)
    dens = ps.fits.get("density")
    return save(draw(ps, dens.parameters["T"] if dens else None), directory, "temperature")


def _chi2_record(comparison: dict) -> dict[str, dict[str, float | None]]:
    """χ²/dof of each paper model in the default fit and in each variant."""
    records = {"default": comparison, **comparison.get("variants", {})}
    out = {}
    for model in ("navier-stokes", "micropolar"):
        out[model] = {
            key: (_source(rec.get("models", []), model) or {}).get("chi2_dof")
            for key, rec in records.items()
        }
    return out


def _constitutive_summary(record: dict | None) -> dict | None:
    if not record or not record.get("available"):
        return None if not record else {"available": False}
    return {
        "available": True,
        "measured": record.get("coefficients", {}).get("summary"),
        "fitted": record.get("fitted"),
        "paper": record.get("paper"),
        "verdict": record.get("verdict"),
        "balance_worst": record.get("balance_worst"),
        "measured_fit_chi2_dof": (record.get("measured_fit") or {}).get("chi2_dof"),
    }


def write_report(
    out: Path,
    *,
    preset: str,
    scene_toml: str,
    scene_path: Path,
    sim: dict,
    stages: dict,
    comparison: dict,
) -> dict:
    from granflow.paper import PAPER
    from granflow.provenance import collect

    temperature_figure(out / "fitted.h5", out / "figures")
    summary = summary_record(comparison, PAPER)
    calibration = None
    cal_file = scene_path.with_name("mn01_calibration.json")
    if cal_file.exists():
        calibration = json.loads(cal_file.read_text())
    prov = collect(config_toml="", seed=sim.get("seed"))
    prov.pop("config_toml", None)
    blks = blocks(
        preset=preset,
        scene_text=scene_path.read_text(),
        scene_toml=scene_toml,
        sim=sim,
        stages=stages,
        comparison=comparison,
        summary=summary,
        calibration=calibration,
        provenance=prov,
    )
    record = {
        **summary,
        "verdict": {
            k: comparison.get("checks", {}).get(k)
            for k in (
                "micropolar_better_near_base",
                "omega_chi2_ratio_near_base",
                "micropolar_lower_aic",
                "spin_deviation_large_near_base",
            )
        },
        "chi2_dof": _chi2_record(comparison),
        "constitutive": _constitutive_summary(comparison.get("constitutive")),
        "preset": preset,
        "cost": {k: v for k, v in sim.items() if k in ("steps", "wall_s", "steps_per_s", "dt")},
    }
    for name, text in (
        ("report.md", to_markdown(blks)),
        ("report.html", to_html(blks, out)),
        ("summary.json", json.dumps(record, indent=2, allow_nan=False) + "\n"),
    ):
        with atomic_output(out / name) as tmp:
            tmp.write_text(text, encoding="utf-8")
    return record
