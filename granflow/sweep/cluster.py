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


@contextlib.contextmanager
def open_client(
    *, scheduler: str | None = None, workers: int | None = None, n_runs: int = 1
) -> Iterator[object]:
    """A ``distributed.Client``: connected to ``scheduler``, or to a fresh local cluster of
    ``workers`` processes (closed again on exit)."""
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
    n = workers if workers is not None else default_workers(n_runs)
    cluster = distributed.LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        dashboard_address=":0",  # a free port: never collide with another cluster
        silence_logs=logging.ERROR,
    )
    with cluster, distributed.Client(cluster) as client:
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
