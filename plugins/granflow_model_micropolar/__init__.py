"""Model ``micropolar``: the micropolar fluid of Mitarai, Hayakawa & Nakanishi (PRL 88, 174301).

Modules: ``series`` (the paper's η-series, order K selectable), ``stable`` (+ ``_kernels``: the
two-sweep Green's-function solver for α ≥ 1 and small βε²), ``solution`` (one interface, the
automatic choice), ``kinetic`` (the paper's estimates α ≈ (n₀σ²)², β ≈ 1/8), ``model`` (the
plugin's methods: fields, fit, evaluate), ``accuracy`` (error-versus-time sweeps against mpmath).

The entry point's class :class:`MicropolarModel` is declared here, light; its methods are
``model.MicropolarModelImpl``'s, imported on first use (granflow.plugin, ``implementation``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar

from granflow.plugin import Model, lazy_exports, lazy_import

if TYPE_CHECKING:
    from granflow.config import StrictModel
    from granflow_model_micropolar.model import MicropolarConfig


class MicropolarModel(Model):
    """Micropolar fluid (Mitarai, Hayakawa & Nakanishi 2002): spin coupled to the flow."""

    name: ClassVar[str] = "micropolar"
    Config: ClassVar[type[StrictModel]] = lazy_import(
        "granflow_model_micropolar.model:MicropolarConfig"
    )
    parameters: ClassVar[tuple[str, ...]] = (
        "alpha",
        "beta",
        "alpha_over_beta",
        "mu_over_rho0",
        "domega0",
        "omega0",
        "domega_inf",
        "u0",
        "A0",
        "h",
        "T",
    )
    description: ClassVar[str] = (
        "micropolar fluid on the slope: series and stable solvers, paper's kinetic estimates"
    )
    implementation: ClassVar[str] = "granflow_model_micropolar.model:MicropolarModelImpl"


__getattr__ = lazy_exports({"MicropolarConfig": "granflow_model_micropolar.model"})

__all__ = ["MicropolarConfig", "MicropolarModel"]
