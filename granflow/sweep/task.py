"""One sweep run as one Dask task: simulate -> profile -> fit, on a worker.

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
from granflow.sweep.plan import RunTask


def _error_text(exc: BaseException) -> str:
    # a GranflowError's message is meant for the user; anything else is a bug: name its type
    return str(exc) if isinstance(exc, GranflowError) else f"{type(exc).__name__}: {exc}"


def _simulate(task: RunTask) -> dict[str, Any]:
    from granflow.provenance import collect

    provenance = collect(config_toml=task.scene_toml, seed=task.run.seed, plugins=[task.engine_cls])
    provenance["command_line"] = task.command_line
    return task.engine_cls().run(
        task.engine_cfg,
        Path(task.sim_path),
        resume=False,
        progress=None,
        provenance=provenance,
        run=task.run,
        profile=task.profile,
    )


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


def execute_run(task: RunTask) -> dict[str, Any]:
    """Run one task; returns ``{index, key, status, stage, error, warnings, ...}``."""
    import socket

    from granflow import __version__

    record: dict[str, Any] = {
        "index": task.index,
        "key": task.run_key,
        "status": "failed",
        "stage": "setup",
        "error": "",
        "traceback": "",
        "warnings": [],
        "simulated": False,
        "worker": socket.gethostname(),
    }
    t0 = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            if __version__ != task.granflow_version:
                raise GranflowError(
                    f"this worker has granflow {__version__}, the client "
                    f"{task.granflow_version}: install the same version on every worker"
                )
            from granflow.schema import read_profiles
            from granflow.sweep.cache import simulation_done

            record["stage"] = "simulate"
            if not simulation_done(task.sim_path):
                summary = _simulate(task)
                record["simulated"] = True
                record["steps"] = int(summary["steps"])
                record["simulate_s"] = float(summary["wall_s"])
            record["stage"] = "profile"
            profiles = read_profiles(task.sim_path)
            fit_errors: dict[str, str] = {}
            fits = {}
            for spec in task.fits:
                record["stage"] = f"fit {spec.name}"
                try:
                    fits[spec.name] = spec.cls().fit(profiles, spec.config)
                except Exception as exc:  # one model failing must not lose the others
                    fit_errors[spec.name] = _error_text(exc)
                    if not isinstance(exc, GranflowError):
                        record["traceback"] += traceback.format_exc()
            profiles.fits = fits
            import json

            from granflow.config import to_toml
            from granflow.provenance import collect

            fit_section = to_toml({"fit": json.loads(task.fit_toml)})
            profiles.provenance = collect(
                config_toml=task.scene_toml + "\n" + fit_section,
                seed=task.run.seed,
                plugins=[task.engine_cls, *(s.cls for s in task.fits)],
            )
            profiles.provenance["command_line"] = task.command_line
            status = "ok" if not fit_errors else "failed"
            record["stage"] = "write"
            _write_result(task, profiles, status, fit_errors)
            record["status"] = status
            record["stage"] = "done" if status == "ok" else "fit " + ", ".join(fit_errors)
            record["error"] = "; ".join(f"{m}: {e}" for m, e in fit_errors.items())
        except Exception as exc:
            record["error"] = _error_text(exc)
            if not isinstance(exc, GranflowError):
                record["traceback"] = traceback.format_exc()
    record["warnings"] = sorted({f"{w.category.__name__}: {w.message}" for w in caught})
    record["wall_s"] = time.perf_counter() - t0
    return record
