"""One sweep run as one Dask task: simulate -> profile -> fit (granflow.pipeline), on a worker.

The task never raises for a failing run: it returns a record with the stage that failed and
the error, so one bad run never stops the others. The record (plain data) travels back to the
client; the files it writes (``<DIR>/cache``) must be on a filesystem the client can read.
"""

from __future__ import annotations

import time
import traceback
import warnings
from pathlib import Path
from typing import Any

from granflow.errors import GranflowError
from granflow.pipeline import error_text
from granflow.sweep.plan import RunTask


def _write_result(task: RunTask, profiles, status: str, errors: dict[str, str]) -> None:
    import json

    import h5py

    from granflow.atomic import atomic_output
    from granflow.schema import write_profile_root

    with atomic_output(task.result_path) as tmp, h5py.File(tmp, "w") as f:
        write_profile_root(f, profiles)
        f.attrs["sweep_key"] = task.run_key
        f.attrs["sweep_simulation_key"] = task.sim_key
        f.attrs["sweep_status"] = status
        f.attrs["sweep_errors"] = json.dumps(errors)


def _fit(task: RunTask, record: dict[str, Any]) -> dict[str, str]:
    """Profile and fit the run, write its result file; returns the models that failed."""
    import json

    from granflow.config import to_toml
    from granflow.pipeline import fit_models, run_profiles

    record["stage"] = "profile"
    fit_section = to_toml({"fit": json.loads(task.fit_toml)})
    profiles = run_profiles(
        Path(task.sim_path),
        task.scene,
        command_line=task.command_line,
        extra_toml=fit_section,
        models=[spec.cls for spec in task.fits],
    )
    record["stage"] = "fit"
    fits, errors, tracebacks = fit_models(
        profiles, [(spec.name, spec.cls, spec.config) for spec in task.fits]
    )
    record["traceback"] += tracebacks
    profiles.fits = fits
    record["stage"] = "write"
    _write_result(task, profiles, "ok" if not errors else "failed", errors)
    return errors


def execute_run(task: RunTask, group: str | None = None) -> dict[str, Any]:
    """Run one task; returns ``{index, key, status, stage, error, warnings, ...}``. ``group``:
    the sweep's run group (granflow.signals.run_group), which an interrupted sweep stops."""
    from granflow.signals import group_stopped, run_group, worker_stopped

    # the sweep, or this worker process, was interrupted before this task began
    if group_stopped(group) is not None or worker_stopped() is not None:
        return _record(task, status="interrupted", stage="not started")
    with run_group(group):
        return _execute(task)


def _record(task: RunTask, *, status: str = "failed", stage: str = "setup") -> dict[str, Any]:
    import socket

    return {
        "index": task.index,
        "key": task.run_key,
        "status": status,
        "stage": stage,
        "error": "",
        "traceback": "",
        "warnings": [],
        "simulated": False,
        "worker": socket.gethostname(),
    }


def _execute(task: RunTask) -> dict[str, Any]:
    from granflow import __version__
    from granflow.driver import RunInterrupted

    record = _record(task)
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            if __version__ != task.granflow_version:
                raise GranflowError(
                    f"this worker has granflow {__version__}, the client "
                    f"{task.granflow_version}: install the same version on every worker"
                )
            from granflow.cache import StageCache
            from granflow.pipeline import simulate_stage

            cache = StageCache(Path(task.result_path).parent)
            record["stage"] = "simulate"
            reused, summary = simulate_stage(
                cache,
                f"sim-{task.sim_key}",
                task.scene,
                Path(task.sim_path),
                command_line=task.command_line,
            )
            if not reused:
                record["simulated"] = True
                record["steps"] = int(summary["steps"])
                record["simulate_s"] = float(summary["wall_s"])
            errors = _fit(task, record)
            if not errors:  # only a run whose every fit succeeded counts as finished
                cache.mark(f"result-{task.run_key}", task.run_key, [Path(task.result_path)])
            record["status"] = "ok" if not errors else "failed"
            record["stage"] = "done" if not errors else "fit " + ", ".join(errors)
            record["error"] = "; ".join(f"{m}: {e}" for m, e in errors.items())
        except RunInterrupted as exc:  # its file holds a checkpoint: the next sweep resumes it
            record["status"] = "interrupted"
            record["error"] = str(exc)
        except Exception as exc:
            record["error"] = error_text(exc)
            if not isinstance(exc, GranflowError):
                record["traceback"] += traceback.format_exc()
    record["warnings"] = sorted({f"{w.category.__name__}: {w.message}" for w in caught})
    record["wall_s"] = time.perf_counter() - t0
    return record
