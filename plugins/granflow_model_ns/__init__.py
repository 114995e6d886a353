"""Model ``navier-stokes``: the Newtonian solution on the slope, spin slaved to the vorticity.

With ρ = ρ₀e^{−y/h} and μ uniform, the down-slope momentum balance and a stress-free surface
give ũ = −e^{−Y} + A₀, i.e. u = u0 + u_s (1 − e^{−y/h}) with u_s = g h² sinθ/(μ/ρ₀), and a
Newtonian fluid's particles spin with half the vorticity, ω = ½(∇×v)_z = −½ du/dy =
−(u_s/2h) e^{−y/h}. Free parameters: μ/ρ₀ and u0 (A₀ = 1 + u0/u_s is reported); h is fixed by
the density fit that runs first. The fields are compared as the profiler measured the data
(layer means, ``granflow_model_ns.flow``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar

from granflow.plugin import Model, lazy_exports, lazy_import

if TYPE_CHECKING:
    from granflow.config import StrictModel
    from granflow_model_ns.model import NavierStokesConfig, ns_fields


class NavierStokesModel(Model):
    """Newtonian fluid: u = u0 + u_s (1 - exp(-y/h)), omega = -du/dy / 2.

    Declared here, light; the fields and the fit are :mod:`granflow_model_ns.model`'s, imported
    on first use (granflow.plugin, ``implementation``)."""

    name: ClassVar[str] = "navier-stokes"
    Config: ClassVar[type[StrictModel]] = lazy_import("granflow_model_ns.model:NavierStokesConfig")
    parameters: ClassVar[tuple[str, ...]] = ("mu_over_rho0", "u0", "A0", "omega0", "domega0",
                                             "h", "T")  # fmt: skip
    description: ClassVar[str] = "Navier-Stokes on the slope: u = -exp(-Y) + A0, omega = -du/dy/2"
    implementation: ClassVar[str] = "granflow_model_ns.model:NavierStokesModelImpl"


__getattr__ = lazy_exports(
    {"NavierStokesConfig": "granflow_model_ns.model", "ns_fields": "granflow_model_ns.model"}
)

__all__ = ["NavierStokesConfig", "NavierStokesModel", "ns_fields"]
