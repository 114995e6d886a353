"""Sweeps on a real local ``dask.distributed`` cluster (two worker processes): results equal
the same runs done one by one, the cache, interruption and resumption, failing runs, the
gathered file, and the command end to end."""

from __future__ import annotations

import math

import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from granflow.schema import SCHEMA_VERSION
from granflow.sweep import build_plan, read_run, read_sweep, run_sweep
from granflow.sweep.gather import write_outputs
from granflow.sweep.plan import result_done

pytest.importorskip("distributed")

TWO_BY_TWO = """\
[axes]
"engine.gravity.sin_theta" = [0.40, 0.45]
"run.seed" = [1, 2]
[fit]
models = ["density", "navier-stokes"]
[fit.navier-stokes]
weights = "none"
"""


def assert_same_profiles(a, b):
    assert a.y.tobytes() == b.y.tobytes()
    assert sorted(a.fields) == sorted(b.fields)
    for name in a.fields:
        for part in ("mean", "stderr", "count"):
            x, y = getattr(a.fields[name], part), getattr(b.fields[name], part)
            assert x.tobytes() == y.tobytes(), (name, part)  # bit for bit, NaNs included
    assert (a.t_start, a.t_end, a.n_frames) == (b.t_start, b.t_end, b.n_frames)


def test_sweep_equals_the_same_runs_done_one_by_one(tmp_path, make_sweep, dask_client):
    from granflow import plugin
    from granflow.cli import main
    from granflow.schema import read_profiles

    plan = build_plan(make_sweep(TWO_BY_TWO), tmp_path / "out")
    outcome = run_sweep(plan, client=dask_client)
    assert outcome.executed == 4 and outcome.workers == 2
    written = write_outputs(plan, outcome)
    # warnings raised on the workers come back with the records (the tiny flow always has some)
    assert any("ProfileWarning" in w for r in outcome.records for w in r["warnings"])
    for run, record in zip(plan.runs, outcome.records, strict=True):
        sin_theta, seed = run.values["engine.gravity.sin_theta"], run.values["run.seed"]
        alone = tmp_path / f"alone-{run.index}.h5"
        result = CliRunner().invoke(
            main,
            [
                "-q",
                "simulate",
                str(tmp_path / "scene.toml"),
                "-o",
                str(alone),
                "--set",
                f"engine.gravity.sin_theta={sin_theta}",
                "--set",
                f"run.seed={seed}",
            ],
        )
        assert result.exit_code == 0, result.output
        expected = read_profiles(alone)
        swept = read_run(written["sweep_file"], run.index)
        assert_same_profiles(swept, expected)
        for spec in plan.fits:
            model = plugin.get("model", spec.name)
            try:
                fit = model().fit(expected, model.Config(**spec.config.model_dump()))
            except Exception as exc:  # the sweep must have recorded the same failure
                assert spec.name not in swept.fits
                assert str(exc) in record["error"]
                continue
            got = swept.fits[spec.name]
            assert got.parameters == fit.parameters  # exact floats
            assert np.array_equal(got.covariance, fit.covariance)
            assert got.warnings == fit.warnings


def test_repeated_sweep_does_nothing_and_interrupted_sweep_resumes(
    tmp_path, make_sweep, dask_client
):
    plan = build_plan(
        make_sweep('[axes]\n"run.seed" = [1, 2, 3]\n[fit]\nmodels = ["density"]\n'),
        tmp_path / "out",
    )

    def interrupt_after_first(event):
        if event.completed >= 1:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_sweep(plan, client=dask_client, progress=interrupt_after_first)
    done_after_interrupt = [
        r.index for r in plan.runs if result_done(r.task.result_path, r.task.run_key)
    ]
    assert 1 <= len(done_after_interrupt) < 3

    resumed = run_sweep(plan, client=dask_client)
    assert resumed.executed <= 3 - len(done_after_interrupt)  # finished runs not repeated
    assert all(r["status"] == "ok" for r in resumed.records)
    for i in done_after_interrupt:
        assert resumed.records[i]["stage"] == "cached"

    # everything is cached now: no task is submitted, no cluster is even contacted
    again = run_sweep(plan, scheduler="tcp://127.0.0.1:9")
    assert again.executed == 0 and again.cached == 3
    assert [r["stage"] for r in again.records] == ["cached"] * 3


def test_changing_only_the_fit_refits_without_resimulating(tmp_path, make_sweep, dask_client):
    body = '[axes]\n"run.seed" = [1, 2]\n[fit]\nmodels = ["density"]\n'
    plan = build_plan(make_sweep(body), tmp_path / "out")
    assert all(r["simulated"] for r in run_sweep(plan, client=dask_client).records)
    refit = build_plan(
        make_sweep(body + "[fit.density]\nweights = 'none'\n", name="refit.toml"),
        tmp_path / "out",
    )
    records = run_sweep(refit, client=dask_client).records
    assert [r["status"] for r in records] == ["ok", "ok"]
    assert not any(r["simulated"] for r in records)


def test_failing_runs_are_reported_and_do_not_stop_the_others(tmp_path, make_sweep, dask_client):
    # run 1 fails on its worker (no particle file), run 2 already in its config (e_n > 1)
    body = """\
    combine = "zip"
    [axes]
    "engine.particles.source" = ["random", "file", "random"]
    "engine.contact.e_n" = [0.7, 0.7, 1.5]
    [set]
    "engine.particles.file" = "no-such-particles.csv"
    [fit]
    models = ["density"]
    """
    path = make_sweep(body)
    plan = build_plan(path, tmp_path / "out")
    outcome = run_sweep(plan, client=dask_client)
    status = [(r["status"], r["stage"]) for r in outcome.records]
    assert status == [("ok", "done"), ("failed", "simulate"), ("failed", "config")]
    assert "no-such-particles.csv" in outcome.records[1]["error"]
    assert "engine.contact.e_n" in outcome.records[2]["error"]

    written = write_outputs(plan, outcome)
    data = read_sweep(written["sweep_file"])
    assert data.status == ["ok", "failed", "failed"] and data.runs == [0]
    assert "no-such-particles.csv" in data.errors[1]
    assert math.isfinite(data.summary["h"][0][0]) and math.isnan(data.summary["h"][0][1])

    # the command: exits non-zero after writing what succeeded, and says which runs failed
    from granflow.cli import GranflowGroup  # noqa: F401

    result = CliRunner().invoke(
        _cli(),
        [
            "sweep",
            str(path),
            "-o",
            str(tmp_path / "cli"),
            "--scheduler",
            dask_client.scheduler.address,
        ],
    )
    assert result.exit_code == 1, result.output
    text = result.output.replace("\n", " ")
    assert "2 of 3 runs failed (run 1, 2)" in text
    assert (tmp_path / "cli" / "sweep.h5").is_file()


def _cli():
    import click

    from granflow.cli import GranflowGroup
    from granflow.commands.sweep import command

    @click.group(cls=GranflowGroup)
    @click.pass_context
    def group(ctx):
        ctx.ensure_object(dict)
        ctx.obj["verbosity"] = -1

    group.add_command(command)
    return group


def test_gathered_file_is_the_profile_schema_with_a_sweep_dimension(
    tmp_path, make_sweep, dask_client
):
    from granflow.schema import read_profile_root, read_profiles

    plan = build_plan(
        make_sweep(TWO_BY_TWO.replace('"run.seed" = [1, 2]', '"run.seed" = [3]')), tmp_path / "out"
    )
    outcome = run_sweep(plan, client=dask_client)
    written = write_outputs(plan, outcome)
    with h5py.File(written["sweep_file"], "r") as f:
        assert f.attrs["schema"] == "granflow.sweep" and f.attrs["schema_version"] == SCHEMA_VERSION
        assert list(f["sweep/values/engine.gravity.sin_theta"][()]) == [0.40, 0.45]
        assert list(f["sweep/values/run.seed"][()]) == [3, 3]
        assert f["sweep/index"].attrs["CLASS"] == b"DIMENSION_SCALE"
        for i, run in enumerate(plan.runs):
            root = f["runs"][str(i)]
            assert root.attrs["schema"] == "granflow.profiles"
            assert root.attrs["sweep_key"] == run.task.run_key
            ps = read_profile_root(root, written["sweep_file"])
            assert_same_profiles(ps, read_profiles(run.task.result_path))
            # provenance names the client's command, not the worker process's
            assert "multiprocessing" not in ps.provenance["command_line"]
            assert ps.provenance["seed_entropy"] == 3
            h = ps.fits["density"].parameters["h"]
            assert f["sweep/summary/h/value"][i] == h[0]
            assert f["sweep/summary/h/stderr"][i] == h[1]
    csv = written["summary_csv"].read_text().splitlines()
    assert csv[0].startswith("index,engine.gravity.sin_theta,run.seed,status,h,h_err,h_status")
    assert len(csv) == 3
    # every number carries its fit's status, so an undetermined one never reads as measured
    header = csv[0].split(",")
    for line in csv[1:]:
        row = dict(zip(header, line.split(","), strict=True))
        assert row["h_status"] in ("determined", "at a bound", "undetermined")
    with h5py.File(written["sweep_file"], "r") as f:
        assert f["sweep/summary/h/status"].shape == (2,)
    assert sorted(p.name for p in written["figures"]) == sorted(
        f"sweep_{a}.{e}" for a in ("engine_gravity_sin_theta", "run_seed") for e in ("png", "pdf")
    )


def test_command_on_its_own_local_cluster(tmp_path, make_sweep):
    path = make_sweep('[axes]\n"run.seed" = [1, 2]\n[fit]\nmodels = ["density"]\n')
    out = tmp_path / "out"
    result = CliRunner().invoke(_cli(), ["sweep", str(path), "-o", str(out), "--workers", "2"])
    assert result.exit_code == 0, result.output
    assert "2 run(s) executed on 2 worker(s)" in result.output.replace("\n", " ")
    assert (out / "sweep.h5").is_file() and (out / "figures" / "sweep_run_seed.png").is_file()
    again = CliRunner().invoke(_cli(), ["sweep", str(path), "-o", str(out)])
    assert again.exit_code == 0, again.output
    assert "0 run(s) executed, 2 found in the cache" in again.output.replace("\n", " ")
