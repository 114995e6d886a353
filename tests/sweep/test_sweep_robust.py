"""A sweep is quiet when all is well (no Dask INFO lines, no shutdown tracebacks; -v shows
them) and survives losing a worker: one worker process SIGKILLed mid-sweep (a real signal to
the real process), every run still finishes, with the results of a clean sweep."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import pytest

from granflow.schema import read_profiles
from granflow.sweep import build_plan, run_sweep

pytest.importorskip("distributed")

SEEDS_12 = '[axes]\n"run.seed" = [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12]\n'
FIT = '[fit]\nmodels = ["density"]\n'


def _sweep(*args):
    return subprocess.run(
        [sys.executable, "-m", "granflow", *args],
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_a_sweep_is_quiet_by_default_and_verbose_on_request(tmp_path, make_sweep):
    path = make_sweep('[axes]\n"run.seed" = [1, 2]\n' + FIT)
    r = _sweep("sweep", str(path), "-o", str(tmp_path / "out"), "--workers", "2")
    assert r.returncode == 0, r.stderr
    lines = r.stderr.splitlines()
    assert not [x for x in lines if "INFO" in x or "distributed" in x or "Traceback" in x], lines
    assert any(x.startswith("sweep ") and "100%" in x for x in lines)  # the bar over the runs
    assert any("2 run(s) executed on 2 worker(s)" in x for x in lines)
    r = _sweep("-v", "sweep", str(path), "-o", str(tmp_path / "out-v"), "--workers", "1")
    assert r.returncode == 0, r.stderr
    assert "INFO distributed.scheduler" in r.stderr


@pytest.mark.slow
def test_a_sweep_survives_a_worker_killed_mid_sweep(tmp_path, make_sweep):
    import distributed

    path = make_sweep(SEEDS_12 + FIT)
    killed: list[int] = []

    def kill_a_busy_worker(client):
        def on_progress(event):
            if killed or event.completed < 1:
                return
            busy = [w for w, keys in client.processing().items() if keys]
            pids = client.run(os.getpid, workers=busy[:1])
            (pid,) = pids.values()
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

        return on_progress

    outcomes = {}
    for name in ("killed", "clean"):
        with (
            distributed.LocalCluster(
                n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0",
                silence_logs=50,
            ) as cluster,
            distributed.Client(cluster) as client,
        ):  # fmt: skip
            plan = build_plan(path, tmp_path / name)
            progress = kill_a_busy_worker(client) if name == "killed" else None
            outcomes[name] = (plan, run_sweep(plan, client=client, progress=progress))
            if name == "killed":  # the nanny started a new worker process in its place
                assert killed[0] not in client.run(os.getpid).values()
    assert len(killed) == 1
    (plan_k, out_k), (plan_c, out_c) = outcomes["killed"], outcomes["clean"]
    assert [r["status"] for r in out_k.records] == ["ok"] * 12, [r["error"] for r in out_k.records]
    assert out_k.executed == out_c.executed == 12
    for run_k, run_c in zip(plan_k.runs, plan_c.runs, strict=True):
        a, b = read_profiles(run_k.task.result_path), read_profiles(run_c.task.result_path)
        for name in a.fields:
            for part in ("mean", "stderr", "count"):
                x, y = getattr(a.fields[name], part), getattr(b.fields[name], part)
                assert x.tobytes() == y.tobytes(), (run_k.index, name, part)
        assert a.fits["density"].parameters == b.fits["density"].parameters
    # what the killed worker was writing is not left behind
    assert not list((tmp_path / "killed" / "cache").glob(".*.tmp"))
