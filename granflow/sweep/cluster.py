"""Where the runs execute: a local ``dask.distributed`` cluster, or an existing one.

Local default: one single-threaded worker *process* per core (numba kernels hold the GIL, so
threads would not run in parallel), never more workers than runs.
"""

from __future__ import annotations

import contextlib
import logging
import os
from collections.abc import Iterator
from pathlib import Path

from granflow.errors import ConfigError, GranflowError


def _distributed():
    try:
        import distributed
    except ImportError:
        raise GranflowError(
            "granflow sweep needs dask.distributed: pip install 'granflow[sweep]' "
            "(or pip install 'dask[distributed]')"
        ) from None
    return distributed


def default_workers(n_runs: int) -> int:
    return max(1, min(os.cpu_count() or 1, n_runs))


#: loggers whose chatter a sweep hides unless --verbose: the scheduler's and nannies' INFO lines
#: (34 of them for a two-run sweep), and the CommClosedError tracebacks that asyncio and
#: tornado log when a cluster shuts down with connections still closing
CLUSTER_LOGGERS = ("distributed", "tornado", "asyncio")


def silence_cluster_logs() -> list[tuple[logging.Logger, int]]:
    """Silence the cluster's loggers; returns (logger, old level) pairs. The sweep command calls
    it for the whole process (tracebacks of connections closing can come after the cluster)."""
    _distributed()  # importing it configures its loggers: do that first, then override
    saved = [(logging.getLogger(name), logging.getLogger(name).level) for name in CLUSTER_LOGGERS]
    for lg, _ in saved:
        lg.setLevel(logging.CRITICAL + 1)
    return saved


@contextlib.contextmanager
def quiet_cluster_logs(verbose: bool) -> Iterator[None]:
    """Silence the cluster's own logging for the duration (nothing changes with ``verbose``).
    What matters to the user, a run that failed or a worker that was lost, the sweep reports
    itself."""
    if verbose:
        yield
        return
    saved = silence_cluster_logs()
    try:
        yield
    finally:
        for lg, level in saved:
            lg.setLevel(level)


@contextlib.contextmanager
def open_client(
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    n_runs: int = 1,
    verbose: bool = False,
) -> Iterator[object]:
    """A ``distributed.Client``: connected to ``scheduler``, or to a fresh local cluster of
    ``workers`` processes (closed again on exit). Its logging is shown only when ``verbose``."""
    with quiet_cluster_logs(verbose):
        with _open_client(scheduler, workers, n_runs, verbose) as client:
            yield client


@contextlib.contextmanager
def _open_client(scheduler, workers, n_runs, verbose) -> Iterator[object]:
    distributed = _distributed()
    if scheduler is not None:
        if workers is not None:
            raise ConfigError(
                "--workers applies to the local cluster; an existing cluster (--scheduler) "
                "has its own workers",
                source="--workers",
            )
        try:
            client = distributed.Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise GranflowError(
                f"cannot connect to the Dask scheduler at {scheduler!r} ({exc}); start one "
                "with 'dask scheduler' and 'dask worker ADDRESS', or leave out --scheduler "
                "for a local cluster"
            ) from None
        with client:
            yield client
        return
    from granflow.sweep.worker_signals import WorkerSignals

    n = workers if workers is not None else default_workers(n_runs)
    cluster = distributed.LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        dashboard_address=":0",  # a free port: never collide with another cluster
        # the worker processes' own logging: errors only, or whatever -v asked of the root
        silence_logs=False if verbose else logging.CRITICAL,
    )
    with cluster, distributed.Client(cluster) as client:
        # before any run is submitted: a worker's Ctrl-C stops its run cleanly
        client.register_plugin(WorkerSignals())
        yield client


def check_shared_directory(client, directory: Path) -> None:
    """Every worker must see the sweep's output directory (runs write their cache files
    there): true on one machine, and on clusters with a shared filesystem."""
    directory = Path(directory).resolve()
    probe = directory / ".granflow-sweep-probe"
    probe.write_text("probe\n")
    try:
        seen = client.run(os.path.exists, str(probe))
    finally:
        probe.unlink(missing_ok=True)
    blind = sorted(w for w, ok in seen.items() if not ok)
    if blind:
        raise GranflowError(
            f"{len(blind)} Dask worker(s) cannot see the output directory {directory} "
            f"({', '.join(blind[:3])}): put -o DIR on a filesystem shared with the workers"
        )
