"""The paper's numbers, in one place: Mitarai, Hayakawa & Nakanishi, "Collisional granular flow
as a micropolar fluid", PRL 88, 174301 (2002) (docs/reproduction/report.md compares with them).
"""

#: the fitted and measured values the paper reports (h = T / (m g cos θ); ω'(0) = dω/dy at 0)
PAPER: dict[str, float] = {
    "h": 2.24,
    "T": 2.0,
    "alpha": 0.10,
    "beta": 0.12,
    "mu_over_rho0": 0.95,
    "domega0": 2.9,
}
