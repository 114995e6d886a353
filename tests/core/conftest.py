import numpy as np
import pytest

from granflow.data import Field, FitResult, ProfileSet, SceneMeta


@pytest.fixture
def profile_set():
    """A small profile set with every CSV field, one empty layer and one fit."""
    rng = np.random.default_rng(1)
    y = np.arange(12) + 0.5
    fields = {}
    for name in ("n", "u", "omega", "T", "T_xx"):
        mean = rng.normal(size=y.size)
        stderr = rng.uniform(0.01, 0.1, size=y.size)
        count = rng.uniform(5, 50, size=y.size)
        mean[-1] = stderr[-1] = np.nan  # the top layer is empty
        count[-1] = 0
        fields[name] = Field.known(name, mean, stderr, count)
    ps = ProfileSet(
        y=y,
        fields=fields,
        scene=SceneMeta(sin_theta=0.45, g=1.0, diameter=1.0, mass=1.0),
        layer_width=1.0,
        t_start=1000.0,
        t_end=1500.0,
        n_frames=500,
        source={"kind": "engine", "name": "dem", "inputs": ["run.h5"]},
        provenance={"granflow_version": "0.1.0", "seed_entropy": 42, "command_line": "granflow x"},
        attrs={"steady": True, "drift_u_sigma": 0.3},
    )
    ps.fits["density"] = FitResult(
        model="density",
        parameters={"h": (2.24, 0.02), "T": (2.0, 0.018)},
        covariance=np.array([[4e-4]]),
        free=("h",),
        chi2=9.5,
        dof=9,
        curves={"n": np.exp(-y / 2.24)},
        warnings=["example warning"],
        info={"solver": "least_squares"},
    )
    return ps
