"""Signals in a sweep's local worker processes (granflow.signals.install_worker_handlers).

A terminal's Ctrl-C reaches every process of its group, the workers too, and a batch system's
SIGTERM often does: a worker must then stop its run at the end of a chunk and write the
interrupted file (which the next sweep resumes), never die with a traceback in the middle of
a numba kernel. The plugin installs the handlers in each worker's main thread, again in every
worker the nanny starts in place of a lost one. Only the sweep's own local cluster gets it;
the workers of an existing cluster (--scheduler) keep their owner's handling.
"""

from __future__ import annotations

from distributed import WorkerPlugin


class WorkerSignals(WorkerPlugin):
    name = "granflow-signals"

    def setup(self, worker) -> None:
        from granflow.signals import install_worker_handlers

        install_worker_handlers()
