"""The reference paper's numbers, in one place: everything that compares with the paper imports
them from here.

Mitarai, Hayakawa & Nakanishi, "Collisional granular flow as a micropolar fluid", PRL 88,
174301 (2002), with the simulation of Mitarai & Nakanishi (2001) ("MN01"). granflow's units:
m, σ, τ = √(σ/g). The paper gives neither ω(0) nor u(0); ``OMEGA0_BOUNDED`` is the spin at the
base of its solution with ω'(0) = 2.9 and a bounded spin far from the base (dω/dy → 0), the
point the model tests and the micropolar bench knobs use (docs/models.md).
"""

from __future__ import annotations

#: the scene (MN01)
SIN_THETA = 0.45
LENGTH = 1002.0  # periodic slope length L, σ
N_FLOWING = 1000
E_N = 0.7
LAYER_WIDTH = 1.0  # σ
WINDOW = (1000.0, 1500.0)  # time average 1000 ≤ t < 1500, τ

#: the reported fit
H = 2.24  # density scale height, σ
T = 2.0  # mean granular temperature m g cosθ h, m σ²/τ²
ALPHA = 0.10  # μ_r/μ at y = 0
BETA = 0.12  # μ_B/(μ σ²)
MU_OVER_RHO0 = 0.95  # σ²/τ
DOMEGA0 = 2.9  # dω/dy at y = 0, 1/(στ)

#: the paper's "simple estimate": α ~ (n₀σ²)², β ~ I/(mσ²) = 1/8 for disks
KINETIC_BETA = 1.0 / 8.0

#: ω(0) of the paper-point solution with a bounded far-field spin (see the module docstring):
#: −2.33609 by the plugin's series and by scipy's solve_bvp alike (tests/models)
OMEGA0_BOUNDED = -2.33609
#: u(0) of the synthetic paper-point profiles (the paper gives none; a typical measured value)
U0_SYNTHETIC = 2.0

#: the numbers a reproduction is compared with, by parameter name
PAPER: dict[str, float] = {
    "h": H,
    "T": T,
    "alpha": ALPHA,
    "beta": BETA,
    "mu_over_rho0": MU_OVER_RHO0,
    "domega0": DOMEGA0,
}
ALPHA_OVER_BETA = ALPHA / BETA
