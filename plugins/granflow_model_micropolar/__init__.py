"""Model ``micropolar``: the micropolar fluid of Mitarai, Hayakawa & Nakanishi (PRL 88, 174301).

Modules: ``series`` (the paper's η-series, order K selectable), ``stable`` (+ ``_kernels``: the
two-sweep Green's-function solver for α ≥ 1 and small βε²), ``solution`` (one interface, the
automatic choice), ``kinetic`` (the paper's estimates α ≈ (n₀σ²)², β ≈ 1/8), ``model`` (the
plugin: fields, fit, evaluate), ``accuracy`` (error-versus-time sweeps against mpmath).
"""

from granflow_model_micropolar.model import MicropolarConfig, MicropolarModel

__all__ = ["MicropolarConfig", "MicropolarModel"]
