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


def test_fewer_layers_than_parameters_is_bad_input_naming_the_file(tmp_path, paper, make_profiles):
    ps = make_profiles(paper, y=[0.5, 1.5, 2.5])
    path = tmp_path / "few.h5"
    write_profiles(path, ps)
    before = path.read_bytes()
    res = _run("fit", path, "--model", "micropolar")
    assert res.exit_code == 2
    assert "cannot determine" in res.output and "few.h5" in res.output
    assert path.read_bytes() == before


def test_csv_without_sin_theta_needs_the_option(tmp_path, paper, make_profiles):
    path = tmp_path / "p.csv"
    write_profiles_csv(path, make_profiles(paper, rng=np.random.default_rng(2)))
    text = "\n".join(line for line in path.read_text().splitlines() if "sin_theta" not in line)
    path.write_text(text + "\n")
    for command in (("fit", path, "--model", "navier-stokes"), ("compare-models", path)):
        res = _run(*command)
        assert res.exit_code == 2, res.output
        assert "--sin-theta" in res.output
    res = _run("fit", path, "--model", "navier-stokes", "--sin-theta", "0.45", "--json")
    assert res.exit_code == 0, res.output
    blob = json.loads(res.stdout)
    # a CSV holds no covariance: the fit says it treats the layers as independent
    assert blob["uncertainty"]["covariance"] == "diagonal"
    res = _run("fit", path, "--model", "navier-stokes", "--sin-theta", "1.5")
    assert res.exit_code == 2 and "--sin-theta" in res.output


def test_y_range_options_select_the_layers(profile_file):
    res = _run("fit", profile_file, "--model", "navier-stokes", "--y-max", "5", "--json",
               "--no-store")  # fmt: skip
    assert res.exit_code == 0, res.output
    wide = _run("fit", profile_file, "--model", "navier-stokes", "--json", "--no-store")
    assert json.loads(res.stdout)["dof"] < json.loads(wide.stdout)["dof"]
    res = _run("fit", profile_file, "--model", "micropolar", "--y-min", "-1")
    assert res.exit_code == 2 and "y_min" in res.output


def test_a_layer_without_error_is_a_warning_not_a_failure(tmp_path, paper, make_profiles):
    ps = make_profiles(paper, rng=np.random.default_rng(5))
    ps.fields["u"].stderr[2] = 0.0
    path = tmp_path / "p.h5"
    write_profiles(path, ps)
    res = CliRunner().invoke(main, ["fit", str(path), "--model", "navier-stokes", "--no-store"])
    assert res.exit_code == 0, res.output
    assert "y = 2.5" in res.output and "left out" in res.output


def test_compare_models_writes_table_figures_and_json(profile_file, tmp_path):
    out = tmp_path / "cmp"
    res = _run("compare-models", profile_file, "-o", out)
    assert res.exit_code == 0, res.output
    for col in ("χ²/dof", "AIC", "BIC", "runs"):
        assert col in res.stdout
    for stem in ("spin", "spin_deviation", "velocity", "density", "alpha_beta_map"):
        for ext in ("png", "pdf"):
            assert (out / f"{stem}.{ext}").stat().st_size > 1000
    summary = json.loads((out / "comparison.json").read_text())
    labels = [m["label"] for m in summary["models"]]
    assert labels == ["navier-stokes", "micropolar", "micropolar (kinetic α, β)"]
    aic = {m["label"]: m["aic"] for m in summary["models"]}
    assert aic["micropolar"] < aic["navier-stokes"]
    grid = summary["maps"]["micropolar"]
    assert len(grid["alpha"]) == len(grid["beta"]) == 40
    for m in summary["models"]:
        for p in m["parameters"].values():
            assert p["status"] in ("determined", "at a bound", "undetermined", "fixed")
    assert "status" in res.stdout or "determined" in res.stdout or "±" in res.stdout


def test_compare_models_rejects_unknown_model(profile_file, tmp_path):
    res = _run("compare-models", profile_file, "--models", "navier-stokes,nope", "-o", tmp_path)
    assert res.exit_code == 2
    assert "nope" in res.output


def test_the_documented_path_works_with_every_default(tmp_path):
    """simulate -> profile -> fit -> compare-models, with defaults, on a small MN01-like scene
    (60 disks on L = 60, 100 tau averaged, ~4 s of simulation): the first default layer
    (y = -0.5, below the origin) is left out of the flow fits, and every step exits 0."""
    from pathlib import Path

    scene = Path(__file__).resolve().parents[2] / "examples" / "mn01.toml"
    run, prof = tmp_path / "run.h5", tmp_path / "p.h5"
    small = ["--set", "engine.particles.count=60", "--set", "engine.domain.length=60",
             "--set", "run.t_end=160", "--set", "profile.t_start=60",
             "--set", "profile.t_end=160", "--set", "run.checkpoint_interval=0"]  # fmt: skip
    res = _run("simulate", scene, "-o", run, *small)
    assert res.exit_code == 0, res.output
    res = _run("profile", run, "-o", prof)
    assert res.exit_code == 0, res.output
    assert read_profiles(prof).covariance is not None  # the profiler stored it
    for model in ("density", "navier-stokes", "micropolar"):
        res = _run("fit", prof, "--model", model, "--json")
        assert res.exit_code == 0, (model, res.output)
        blob = json.loads(res.stdout)
        assert all(p["status"] for p in blob["parameters"].values())
    res = _run("compare-models", prof, "-o", tmp_path / "cmp")
    assert res.exit_code == 0, res.output
    assert (tmp_path / "cmp" / "alpha_beta_map.png").exists()
