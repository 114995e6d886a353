"""Submit a sweep's runs to Dask, one independent task per run, and collect their records.

Runs whose result is already in the cache are not submitted (a repeated sweep does nothing new;
an interrupted one resumes). A run that fails, in its task or because its worker died, gets a
record with its error; the others go on.

Interrupted (SIGINT / SIGTERM, a flag from granflow.signals): the runs that have not started
are cancelled, the running ones are told to stop (:func:`granflow.signals.stop_runs` on every
worker, for this sweep's run group only), and the sweep waits until they have written their
interrupted files, which the next sweep resumes; then :class:`SweepInterrupted`.
"""

from __future__ import annotations

import contextlib
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from granflow.errors import GranflowError
from granflow.progress import ProgressCallback, report
from granflow.signals import StopFlag
from granflow.sweep.plan import SweepPlan, result_done

#: how often the sweep looks at finished runs and at the stop flag, in seconds
POLL_SECONDS = 0.1
#: how long an interrupted sweep waits for its running runs to write their files
DRAIN_SECONDS = 120.0


class SweepInterrupted(GranflowError):
    """A sweep stopped by SIGINT or SIGTERM; finished runs are in the cache, the running ones
    left interrupted files; the same sweep again resumes. ``exit_code`` 130 or 143."""

    def __init__(self, signum: int, finished: int, total: int, stopped: int, cache: Path):
        flag = StopFlag(signum)
        self.exit_code = flag.exit_status
        self.finished, self.stopped = finished, stopped
        super().__init__(
            f"interrupted by {flag.name}: {finished} of {total} runs to do finished (kept in "
            f"{cache}), {stopped} stopped with a checkpoint; run the same command again to "
            "resume"
        )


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
    stop: StopFlag | None = None,
) -> SweepOutcome:
    """Execute the unfinished runs of ``plan``. ``client``: an existing ``distributed.Client``
    (tests, notebooks); otherwise one is opened on ``scheduler`` or a new local cluster, whose
    logging is shown only when ``verbose``.

    A worker that dies (killed, out of memory) does not lose its runs: Dask gives its tasks to
    the other workers (and the local cluster's nanny starts a new one); a task that kills
    ``distributed.scheduler.allowed-failures`` + 1 workers (default 4) fails with a record.

    ``stop``: a flag that SIGINT / SIGTERM set (granflow.signals.deferred_signals); when it is
    set the sweep stops (module docstring) and raises :class:`SweepInterrupted`. Without one,
    a KeyboardInterrupt (Python's own Ctrl-C) stops it the same way and is raised again."""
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
            check_shared_directory(c, plan.out_dir)
            outcome.workers = len(c.scheduler_info().get("workers", {}))
            group = f"granflow-sweep-{uuid.uuid4().hex[:12]}"  # this sweep's runs, to stop
            if stop:  # a signal while the cluster started: submit nothing
                raise SweepInterrupted(stop.signum, 0, total, 0, plan.out_dir / "cache")
            # a fresh Dask key per submission: a task cancelled by Ctrl-C may still be running
            # on its worker (Dask cannot stop a running function) when the sweep resumes
            futures = {
                c.submit(execute_run, tasks[key], group, key=f"{group}-{key}"): key for key in todo
            }
            report(progress, "sweep", 0, total, unit="runs", info={"cached": cached})
            done = 0

            def collect(future) -> None:
                nonlocal done
                key = futures[future]
                try:
                    record = future.result()
                except Exception as exc:  # the worker died, or the task could not start
                    record = _invalid(-1, f"the Dask task failed: {type(exc).__name__}: {exc}")
                    record["stage"] = "dask"
                for i in todo[key]:
                    records[i] = {**record, "index": i}
                done += 1
                failed = sum(r["status"] != "ok" for r in records.values())
                report(progress, "sweep", done, total, unit="runs", info={"failed": failed})

            try:
                signum = _collect_until_stopped(futures, collect, stop)
            except KeyboardInterrupt:  # Python's own Ctrl-C (no stop flag): stop, then re-raise
                _stop_runs(c, futures, signal.SIGINT, group)
                raise
            if signum is not None:
                stopped = _stop_runs(c, futures, signum, group)
                finished = sum(result_done(tasks[k].result_path, k) for k in todo)
                raise SweepInterrupted(signum, finished, total, stopped, plan.out_dir / "cache")
        remove_orphans(plan.out_dir / "cache")
    outcome.records = [records[i] for i in range(len(plan.runs))]
    return outcome


def _collect_until_stopped(futures, collect, stop: StopFlag | None) -> int | None:
    """Hand each finished future to ``collect`` as it finishes; returns the signal number when
    ``stop`` was set first, None when every run finished."""
    from distributed import as_completed

    pending = as_completed(futures)
    while not pending.is_empty():
        if stop:
            return stop.signum
        if pending.has_ready():
            for future in pending.next_batch(block=False):
                collect(future)
        else:
            time.sleep(POLL_SECONDS)
    return stop.signum if stop else None


def _stop_runs(client, futures, signum: int, group: str) -> int:
    """Cancel the runs not started, stop the running ones of ``group`` at the end of their
    chunks and wait until they have written their files; returns how many were running."""
    from granflow.signals import active_runs, stop_runs

    try:
        answers = client.run(stop_runs, signum, group, on_error="return").values()
    except Exception:  # a worker or the scheduler is gone: nothing more to tell
        answers = []
    told = sum(n for n in answers if isinstance(n, int))
    for future in futures:
        future.cancel()
    deadline = time.monotonic() + DRAIN_SECONDS
    while time.monotonic() < deadline:
        try:
            counts = client.run(active_runs, group, on_error="return")
        except Exception:
            break
        if not any(isinstance(n, int) and n > 0 for n in counts.values()):
            break
        time.sleep(POLL_SECONDS)
    return told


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
