"""`granflow reproduce` on a flow too small to constrain every fit: a report, not a traceback.

A 60-disk LAMMPS flow (a real LAMMPS run) has 8 usable layers for the micropolar fit's six
parameters. Its design spans 12 decades of singular values, which once ended the run in a
LinAlgError from the covariance-noise correction, and its centre-evaluated variant cannot be
fitted at all (a parameter without sensitivity), which ended the whole report with exit 3.
The default fits stand, so the report is written and says which variant is missing and why.
"""

from __future__ import annotations

import json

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


@pytest.mark.slow
@pytest.mark.parametrize("contact_stress", [False, True])
def test_a_tiny_lammps_flow_gets_a_report(tmp_path, contact_stress):
    sets = [*TINY, *(["profile.contact_stress=true"] if contact_stress else [])]
    args = ["reproduce", "--quick", "-o", str(tmp_path / "r")]
    for s in sets:
        args += ["--set", s]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == 0, result.output
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    report = (tmp_path / "r" / "report.md").read_text()
    assert "Traceback" not in result.output
    # every variant is either fitted (its numbers in the summary) or named in the report with
    # the reason it could not be, never both, never neither
    for key, label in VARIANT_LABELS.items():
        fitted = summary["mu_over_rho0"][key]["value"] is not None
        named = f"The variant with {label} could not be fitted" in report
        assert fitted != named, (key, fitted, named)
