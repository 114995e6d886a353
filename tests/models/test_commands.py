"""`granflow fit` and `granflow compare-models` end to end on small synthetic files."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from granflow.cli import main
from granflow.schema import read_profiles, write_profiles, write_profiles_csv


@pytest.fixture
def profile_file(tmp_path, paper, make_profiles):
    path = tmp_path / "profiles.h5"
    write_profiles(path, make_profiles(paper, rng=np.random.default_rng(5)))
    return path


def _run(*args):
    return CliRunner().invoke(main, ["-q", *map(str, args)], catch_exceptions=False)


def test_fit_json_prints_one_object_and_stores_the_fit(profile_file):
    res = _run("fit", profile_file, "--model", "micropolar", "--json")
    assert res.exit_code == 0, res.output
    blob = json.loads(res.stdout)  # exactly one JSON document on stdout
    assert blob["model"] == "micropolar"
    assert set(blob) >= {"parameters", "chi2_dof", "warnings"}
    assert blob["parameters"]["domega0"]["value"] == pytest.approx(2.9, rel=0.2)
    stored = read_profiles(profile_file).fits
    assert set(stored) >= {"density", "micropolar"}
    assert stored["micropolar"].parameters["alpha"][0] == pytest.approx(
        blob["parameters"]["alpha"]["value"]
    )


def test_fit_kinetic_parameters(profile_file):
    res = _run(
        "fit",
        profile_file,
        "--model",
        "micropolar",
        "--parameters",
        "kinetic",
        "--json",
        "--no-store",
    )
    assert res.exit_code == 0, res.output
    p = json.loads(res.stdout)["parameters"]
    assert p["beta"]["value"] == 0.125
    assert p["alpha"]["value"] == pytest.approx(p["n0"]["value"] ** 2)


def test_fit_set_and_dry_run(profile_file):
    res = _run(
        "fit", profile_file, "--model", "micropolar", "--set", "model.solver=stable", "--dry-run"
    )
    assert res.exit_code == 0
    assert 'solver = "stable"' in res.stdout and "# plan:" in res.stdout


def test_fit_bad_option_names_the_key(profile_file):
    res = _run("fit", profile_file, "--model", "micropolar", "--set", "model.solvr=stable")
    assert res.exit_code == 2
    assert "solvr" in res.output


def test_kinetic_needs_the_micropolar_model(profile_file):
    res = _run("fit", profile_file, "--model", "navier-stokes", "--parameters", "kinetic")
    assert res.exit_code == 2


def test_fit_csv_input_is_not_stored(tmp_path, paper, make_profiles):
    path = tmp_path / "p.csv"
    write_profiles_csv(path, make_profiles(paper, rng=np.random.default_rng(2)))
    before = path.read_bytes()
    res = _run("fit", path, "--model", "navier-stokes", "--json")
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["model"] == "navier-stokes"
    assert path.read_bytes() == before


def test_fit_error_leaves_the_file_untouched(tmp_path, paper, make_profiles):
    ps = make_profiles(paper, y=[0.5, 1.5, 2.5])
    path = tmp_path / "few.h5"
    write_profiles(path, ps)
    before = path.read_bytes()
    res = _run("fit", path, "--model", "micropolar")
    assert res.exit_code == 4
    assert "cannot determine" in res.output
    assert path.read_bytes() == before


def test_compare_models_writes_table_figures_and_json(profile_file, tmp_path):
    out = tmp_path / "cmp"
    res = _run("compare-models", profile_file, "-o", out)
    assert res.exit_code == 0, res.output
    for col in ("χ²/dof", "AIC", "BIC", "runs"):
        assert col in res.stdout
    for stem in ("spin", "spin_deviation", "velocity", "density"):
        for ext in ("png", "pdf"):
            assert (out / f"{stem}.{ext}").stat().st_size > 1000
    summary = json.loads((out / "comparison.json").read_text())
    labels = [m["label"] for m in summary["models"]]
    assert labels == ["navier-stokes", "micropolar", "micropolar (kinetic α, β)"]
    aic = {m["label"]: m["aic"] for m in summary["models"]}
    assert aic["micropolar"] < aic["navier-stokes"]


def test_compare_models_rejects_unknown_model(profile_file, tmp_path):
    res = _run("compare-models", profile_file, "--models", "navier-stokes,nope", "-o", tmp_path)
    assert res.exit_code == 2
    assert "nope" in res.output
