"""`granflow reproduce` on a flow too small to constrain every fit: a report, not a traceback.

A 60-disk LAMMPS flow (a real LAMMPS run) has 8 usable layers for the micropolar fit's six
parameters. Its design spans 12 decades of singular values, which once ended the run in a
LinAlgError from the covariance-noise correction, and its centre-evaluated variant cannot be
fitted at all (a parameter without sensitivity), which ended the whole report with exit 3.
The default fits stand, so the report is written and says which variant is missing and why.

Its default micropolar fit runs μ/ρ₀ up a flat valley (no shear amplitude the data resolve)
until the shear it sets is below round-off. Where the optimiser stops there is decided by the
last bits of the data and the solver, and once decided between a fit and a zero-sensitivity
error (exit 3): the verdict must not depend on those bits.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from granflow.cli import main
from granflow.reproduce.report import VARIANT_LABELS

pytest.importorskip("lammps")

TINY = (
    'engine.kind="lammps"',
    "engine.particles.count=60",
    "engine.domain.length=60",
    "engine.base.spacing=1.0",
    "run.t_end=60",
    "profile.t_start=20",
    "profile.t_end=60",
)


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    """``reproduced(contact_stress)``: (the output folder, the CLI result) of the tiny flow's
    `reproduce --quick`, run once per setting for the module's tests."""
    runs = {}

    def run(contact_stress: bool):
        if contact_stress not in runs:
            out = tmp_path_factory.mktemp("tiny") / "r"
            sets = [*TINY, *(["profile.contact_stress=true"] if contact_stress else [])]
            args = ["reproduce", "--quick", "-o", str(out)]
            for s in sets:
                args += ["--set", s]
            runs[contact_stress] = (out, CliRunner().invoke(main, args))
        return runs[contact_stress]

    return run


@pytest.mark.slow
@pytest.mark.parametrize("contact_stress", [False, True])
def test_a_tiny_lammps_flow_gets_a_report(reproduced, contact_stress):
    out, result = reproduced(contact_stress)
    assert result.exit_code == 0, result.output
    summary = json.loads((out / "summary.json").read_text())
    report = (out / "report.md").read_text()
    assert "Traceback" not in result.output
    # every variant is either fitted (its numbers in the summary) or named in the report with
    # the reason it could not be, never both, never neither
    for key, label in VARIANT_LABELS.items():
        fitted = summary["mu_over_rho0"][key]["value"] is not None
        named = f"The variant with {label} could not be fitted" in report
        assert fitted != named, (key, fitted, named)


@pytest.mark.slow
def test_the_tiny_flows_micropolar_verdict_does_not_depend_on_round_off(reproduced):
    import warnings

    from granflow.comparison import density_for, fit_with_density
    from granflow.reproduce.analysis import reproduction_models
    from granflow.schema import read_profiles

    out, result = reproduced(False)
    assert result.exit_code == 0
    keys = ("alpha", "beta", "alpha_over_beta", "mu_over_rho0")
    (_, _, ns_cfg), (_, cls, cfg) = reproduction_models()
    verdicts = []
    for seed in range(5):
        ps = read_profiles(out / "profiles.h5")  # (a fresh copy of the data each time)
        rng = np.random.default_rng(seed)
        if seed:  # the data changed in their last bits (1e-13 relative)
            for f in ps.fields.values():
                f.mean[...] = f.mean * (1 + 1e-13 * rng.standard_normal(f.mean.shape))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            fit = fit_with_density(cls(), ps, cfg, density_for(ps, ns_cfg))
        details = fit.info["parameter_details"]
        verdicts.append({k: details[k]["status"] for k in keys})
    # these 8 layers set no shear amplitude: mu/rho0 is undetermined, every time
    assert verdicts[0]["mu_over_rho0"] == "undetermined"
    assert all(v == verdicts[0] for v in verdicts), verdicts
