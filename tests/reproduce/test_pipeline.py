"""`granflow reproduce` end to end on a tiny version of the quick preset (seconds, not minutes)."""

import json
import signal
import tomllib

import pytest
from click.testing import CliRunner

from granflow.cache import StageCache
from granflow.cli import main
from granflow.driver import RunInterrupted
from granflow.paper import PAPER
from granflow.profiling import ProfileWarning
from granflow.reproduce.pipeline import run_pipeline
from granflow.reproduce.report import _explain, summary_record
from granflow.schema import read_profiles
from granflow.signals import StopFlag

TINY = (
    "engine.particles.count=60",
    "engine.domain.length=60",
    "engine.base.spacing=1.0",
    "run.t_end=60",
    "profile.t_start=20",
    "profile.t_end=60",  # 40 tau: layers enough for the 6-parameter micropolar fit (6 valid)
    "run.frame_start=59",  # the burst of frames for the picture of the flow
)


def unsteady():
    """40 τ of a 60-disk flow from t = 20 is not steady: its T differs between the window's
    halves by 7.6 standard errors (p ~ 1e-6), the young flow's trend, not chance. Every run
    that profiles it must say so."""
    return pytest.warns(ProfileWarning, match="the flow is not steady over the time window")


@pytest.fixture(scope="module")
def outcome(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    with unsteady():
        return run_pipeline(out, preset="quick", overrides=TINY)


def test_every_output_is_written(outcome):
    out = outcome.out_dir
    for name in ("run.h5", "profiles.h5", "profiles.csv", "fitted.h5", "report.md",
                 "report.html", "summary.json", "comparison.json"):  # fmt: skip
        assert (out / name).stat().st_size > 0, name
    for stem in ("spin", "spin_deviation", "velocity", "density", "temperature", "alpha_beta_map"):
        assert (out / "figures" / f"{stem}.png").stat().st_size > 1000
        assert (out / "figures" / f"{stem}.pdf").exists()


def test_summary_has_ours_stderr_paper_for_each_quantity(outcome):
    summary = json.loads((outcome.out_dir / "summary.json").read_text())
    for name, paper in PAPER.items():
        entry = summary[name]
        assert {"ours", "stderr", "stderr_unscaled", "status", "lower_95", "upper_95", "paper",
                "centre", "diagonal"} == set(entry)  # fmt: skip
        assert entry["paper"] == paper
        assert entry["status"] in ("determined", "at a bound", "undetermined", "fixed")
    assert summary["alpha_over_beta"]["paper"] == pytest.approx(0.10 / 0.12)
    assert set(summary["chi2_dof"]["micropolar"]) == {"default", "centre", "diagonal"}
    fitted = read_profiles(outcome.out_dir / "fitted.h5")
    assert {"density", "navier-stokes", "micropolar"} <= set(fitted.fits)
    h, h_err = fitted.fits["density"].parameters["h"]
    assert summary["h"]["ours"] == h and summary["h"]["stderr"] == h_err
    assert 0.2 < h < 10  # a real flow, not a placeholder
    assert summary["cost"]["steps"] > 0 and summary["cost"]["steps_per_s"] > 0


def test_report_shows_numbers_figures_and_settings(outcome):
    md = (outcome.out_dir / "report.md").read_text()
    head = "| quantity | ours | ± stderr | (unscaled) | status | 95 % limits (profile) | paper |"
    assert head in md
    assert "figures/spin.png" in md and "Fig. 1(b)" in md
    assert "clip_normal_force = true" in md  # the preset verbatim, silent choices marked
    assert "silent, calibrated" in md
    html = (outcome.out_dir / "report.html").read_text()
    # every figure inline: the six of the fits, the picture of the flow (and the stress figures
    # where the run measured contact stresses)
    assert html.count("data:image/png;base64,") == md.count("](figures/") >= 7
    assert "What the forward model and the covariance change" in md
    assert "at the layer centres" in md
    assert "What the run cost" in html


def test_report_has_the_measured_constitutive_law_section_and_the_picture(outcome):
    md = (outcome.out_dir / "report.md").read_text()
    assert "## The constitutive law, measured" in md
    assert "figures/flow.png" in md and (outcome.out_dir / "figures" / "flow.png").exists()
    record = json.loads((outcome.out_dir / "comparison.json").read_text())["constitutive"]
    assert record["available"]  # the built-in engine measured the contact stress


def test_second_run_reuses_every_stage_and_force_redoes_them(outcome):
    again = run_pipeline(outcome.out_dir, preset="quick", overrides=TINY)
    assert all(s["reused"] for s in again.stages.values()), again.stages
    with unsteady():
        forced = run_pipeline(outcome.out_dir, preset="quick", overrides=TINY, force=True)
    assert not any(s["reused"] for s in forced.stages.values())


def test_a_changed_setting_reruns_from_the_simulation(outcome):
    """A longer run.t_end continues the simulation from its checkpoint. Stopped (as by a
    signal) before the fits, which a rerun would repeat for a minute: the stages after a
    continued simulation are test_interrupt.py's, the fits' rerun the forced run's above."""
    stop = StopFlag()

    def stop_after_the_profiles(event):
        if event.info.get("stage") == "profiles":
            stop.set(signal.SIGINT)

    interrupted = pytest.raises(
        RunInterrupted, match=r"compare stage \(stages done: simulate, profiles\)"
    )
    with interrupted, unsteady():
        run_pipeline(
            outcome.out_dir,
            preset="quick",
            overrides=(*TINY, "run.t_end=61"),
            progress=stop_after_the_profiles,
            stop=stop,
        )
    simulated = StageCache(outcome.out_dir).summary("simulate")  # the stage's record
    assert simulated["resumed"]  # run again (a reused stage keeps the forced whole run's record)
    assert simulated["steps"] < 0.1 * simulated["time"] / simulated["dt"]  # from t = 60


def test_dry_run_prints_the_preset_and_plan(tmp_path):
    result = CliRunner().invoke(main, ["reproduce", "--quick", "-o", str(tmp_path), "--dry-run"])
    assert result.exit_code == 0, result.output
    resolved = tomllib.loads(result.output)
    assert resolved["engine"]["contact"]["clip_normal_force"] is True
    assert resolved["engine"]["particles"]["count"] == 250
    assert "# plan:" in result.output and "report.md" in result.output
    assert list(tmp_path.iterdir()) == []


def test_undetermined_parameters_are_called_so():
    comparison = {
        "density": {"parameters": {"h": {"value": 2.2, "stderr": 0.01},
                                   "T": {"value": 1.96, "stderr": 0.01}}},
        "models": [{"label": "micropolar", "warnings": [], "parameters": {
            "alpha": {"value": 1e-8, "stderr": 0.2},
            "beta": {"value": 1e-8, "stderr": None},
            "mu_over_rho0": {"value": 0.9, "stderr": 0.05},
            "domega0": {"value": 3.0, "stderr": 0.3}}}],
    }  # fmt: skip
    summary = summary_record(comparison, PAPER)
    lines = " ".join(_explain(summary, comparison))
    assert "alpha = 1e-08 ± 0.2: undetermined" in lines  # its error exceeds its value
    assert "beta = 1e-08 ± –: undetermined" in lines
    assert "alpha/beta: not determined" in lines  # no ratio given, none invented
