"""The paper's elementary kinetic-theory estimates of the micropolar parameters.

μ ~ √(Tm)/σ, μ_B ~ n v̄ I l ~ σ√(Tm), μ_r ~ n²σ³√(Tm) give, with μ_r/μ = α e^{−2y/h} and
μ_B/μ = βσ² (Mitarai, Hayakawa & Nakanishi 2002, Eqs. 11–13 and 16):

    α ≈ (n₀σ²)²,   β ≈ I/(mσ²) = 1/8 for disks.

The prefactors are O(1) and unknown; when α and β are fitted we report c_α = α/(n₀σ²)² and
c_β = 8β, which are 1 if the estimate is exact.
"""

from __future__ import annotations

#: I/(m σ²) of a uniform disk
DISK_INERTIA_FACTOR = 1.0 / 8.0


def alpha_estimate(n0_sigma2: float) -> float:
    return n0_sigma2**2


def beta_estimate() -> float:
    return DISK_INERTIA_FACTOR


def prefactors(alpha: float, beta: float, n0_sigma2: float) -> tuple[float, float]:
    """(c_α, c_β) = (α/(n₀σ²)², β/(1/8))."""
    return alpha / n0_sigma2**2, beta / DISK_INERTIA_FACTOR
