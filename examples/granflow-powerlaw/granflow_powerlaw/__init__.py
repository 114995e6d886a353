"""An example third-party granflow model: u(y) = u_s - a (y_s - y)^p."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from pydantic import Field as PydanticField

from granflow.data import FitResult, ProfileSet
from granflow.errors import NumericalError
from granflow.plugin import Model, PluginConfig

__version__ = "0.1.0"


class PowerLawConfig(PluginConfig):
    p_max: float = PydanticField(10.0, gt=1.0, description="upper bound of the exponent p")


class PowerLawModel(Model):
    """Power-law velocity profile u = u_s - a (y_s - y)^p (example third-party plugin)."""

    name = "power-law"
    Config = PowerLawConfig
    capabilities = frozenset({"u"})
    parameters: ClassVar[tuple[str, ...]] = ("u_s", "a", "p")

    @staticmethod
    def _curve(theta: np.ndarray, depth: np.ndarray) -> np.ndarray:
        u_s, a, p = theta
        return u_s - a * depth**p

    def fit(self, profiles: ProfileSet, config: PowerLawConfig) -> FitResult:
        from scipy.optimize import least_squares

        if "u" not in profiles.fields:
            raise NumericalError("the power-law model needs a 'u' profile")
        ok = profiles.valid("u")
        y, f = profiles.y[ok], profiles.fields["u"]
        u, err = f.mean[ok], f.stderr[ok]
        if y.size <= len(self.parameters):
            raise NumericalError(
                f"the power-law model has {len(self.parameters)} parameters but only "
                f"{y.size} layers have data"
            )
        sigma = np.where(np.isfinite(err) & (err > 0), err, 1.0)
        y_s = float(y.max() + 0.5 * profiles.layer_width)
        depth = y_s - y
        start = np.array([u.max(), max(u.max() - u.min(), 1e-6) / depth.max(), 1.5])
        res = least_squares(
            lambda t: (self._curve(t, depth) - u) / sigma,
            start,
            bounds=([-np.inf, 0.0, 1e-3], [np.inf, np.inf, config.p_max]),
        )
        dof = y.size - len(start)
        chi2 = float(np.sum(res.fun**2))
        jtj = res.jac.T @ res.jac
        cov = np.linalg.pinv(jtj)
        if not np.all(np.isfinite(err) & (err > 0)):
            cov = cov * chi2 / dof  # unknown errors: scale by the residual variance
        stderr = np.sqrt(np.abs(np.diag(cov)))
        params = {
            n: (float(v), float(e)) for n, v, e in zip(self.parameters, res.x, stderr, strict=True)
        }
        params["y_s"] = (y_s, 0.0)
        curve = np.full_like(profiles.y, np.nan, dtype=float)
        below = profiles.y < y_s
        curve[below] = self._curve(res.x, y_s - profiles.y[below])
        return FitResult(
            model=self.name,
            parameters=params,
            covariance=cov,
            free=self.parameters,
            chi2=chi2,
            dof=dof,
            curves={"u": curve},
            info={"optimizer_status": int(res.status), "n_evaluations": int(res.nfev)},
        )

    def evaluate(self, result: FitResult, y, profiles: ProfileSet, config: PowerLawConfig):
        theta = np.array([result.parameters[n][0] for n in self.parameters])
        y = np.asarray(y, float)
        depth = np.clip(result.parameters["y_s"][0] - y, 0.0, None)
        return {"u": self._curve(theta, depth)}
