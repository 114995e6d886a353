"""Submit a sweep's runs to Dask, one independent task per run, and collect their records.

Runs whose result is already in the cache are not submitted (a repeated sweep does nothing new;
an interrupted one resumes). A run that fails, in its task or because its worker died, gets a
record with its error; the others go on.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from granflow.progress import ProgressCallback, report
from granflow.sweep.plan import SweepPlan, result_done


@dataclass
class SweepOutcome:
    records: list[dict[str, Any]]  # one per run, in run-index order
    executed: int = 0  # tasks submitted this time
    cached: int = 0  # runs found finished in the cache
    workers: int = 0
    notes: list[str] = field(default_factory=list)

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [r for r in self.records if r["status"] != "ok"]


def _invalid(index: int, error: str) -> dict[str, Any]:
    return {
        "index": index,
        "status": "failed",
        "stage": "config",
        "error": error,
        "traceback": "",
        "warnings": [],
        "simulated": False,
    }


def pending(plan: SweepPlan) -> dict[str, list[int]]:
    """run key -> run indices, for the valid runs not yet finished (identical runs share one
    key and run once)."""
    todo: dict[str, list[int]] = {}
    for run in plan.valid_runs():
        t = run.task
        if not result_done(t.result_path, t.run_key):
            todo.setdefault(t.run_key, []).append(run.index)
    return todo


def run_sweep(
    plan: SweepPlan,
    *,
    client=None,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: ProgressCallback | None = None,
    verbose: bool = False,
) -> SweepOutcome:
    """Execute the unfinished runs of ``plan``. ``client``: an existing ``distributed.Client``
    (tests, notebooks); otherwise one is opened on ``scheduler`` or a new local cluster, whose
    logging is shown only when ``verbose``.

    A worker that dies (killed, out of memory) does not lose its runs: Dask gives its tasks to
    the other workers (and the local cluster's nanny starts a new one); a task that kills
    ``distributed.scheduler.allowed-failures`` + 1 workers (default 4) fails with a record."""
    import uuid

    from granflow.sweep.cluster import check_shared_directory, open_client
    from granflow.sweep.task import execute_run

    (plan.out_dir / "cache").mkdir(parents=True, exist_ok=True)
    records: dict[int, dict[str, Any]] = {}
    for run in plan.runs:
        if run.task is None:
            records[run.index] = _invalid(run.index, run.error or "invalid config")
    todo = pending(plan)
    tasks = {run.task.run_key: run.task for run in plan.valid_runs()}
    todo_indices = {i for indices in todo.values() for i in indices}
    cached = 0
    for run in plan.valid_runs():
        if run.index not in todo_indices:
            records[run.index] = {
                "index": run.index,
                "key": run.task.run_key,
                "status": "ok",
                "stage": "cached",
                "error": "",
                "traceback": "",
                "warnings": [],
                "simulated": False,
            }
            cached += 1
    outcome = SweepOutcome(records=[], executed=len(todo), cached=cached)
    total = len(todo)
    if todo:
        ctx = (
            contextlib.nullcontext(client)
            if client is not None
            else open_client(scheduler=scheduler, workers=workers, n_runs=total, verbose=verbose)
        )
        with ctx as c:
            from distributed import as_completed

            check_shared_directory(c, plan.out_dir)
            outcome.workers = len(c.scheduler_info().get("workers", {}))
            # a fresh Dask key per submission: a task cancelled by Ctrl-C may still be running
            # on its worker (Dask cannot stop a running function) when the sweep resumes
            futures = {
                c.submit(
                    execute_run, tasks[key], key=f"granflow-sweep-{key}-{uuid.uuid4().hex[:8]}"
                ): key
                for key in todo
            }
            report(progress, "sweep", 0, total, unit="runs", info={"cached": cached})
            done = 0
            try:
                for future in as_completed(futures):
                    key = futures[future]
                    try:
                        record = future.result()
                    except Exception as exc:  # the worker died, or the task could not start
                        record = _invalid(-1, f"the Dask task failed: {type(exc).__name__}: {exc}")
                        record["stage"] = "dask"
                    for i in todo[key]:
                        records[i] = {**record, "index": i}
                    done += 1
                    report(
                        progress,
                        "sweep",
                        done,
                        total,
                        unit="runs",
                        info={"failed": sum(r["status"] != "ok" for r in records.values())},
                    )
            except BaseException:  # Ctrl-C: stop what runs; finished runs stay in the cache
                for future in futures:
                    future.cancel()
                raise
        remove_orphans(plan.out_dir / "cache")
    outcome.records = [records[i] for i in range(len(plan.runs))]
    return outcome


def remove_orphans(cache: Path) -> list[Path]:
    """Remove the temporary files that a worker killed while writing left in ``cache``
    (``.NAME.XXXXXXXX.tmp``, granflow.atomic's names) once ``NAME`` itself exists, i.e. once
    the run was finished elsewhere; returns what was removed."""
    removed = []
    for tmp in cache.glob(".*.*.tmp"):
        final = tmp.with_name(tmp.name[1:].rsplit(".", 2)[0])
        if final.exists():
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
                removed.append(tmp)
    return removed
