"""``granflow sweep``: parameter sweeps of simulate -> profile -> fit, one Dask task per run.

- :mod:`granflow.sweep.spec`: the sweep file (pydantic), :mod:`granflow.sweep.axes`: products
  and zips of the axes, :mod:`granflow.sweep.plan`: every run resolved through the real
  ``granflow simulate`` path, with its keys in the content-hash cache (:mod:`granflow.cache`);
- :mod:`granflow.sweep.task`: one run on a worker (simulate -> profile -> fit, the core's
  :mod:`granflow.pipeline`), :mod:`granflow.sweep.cluster` and
  :mod:`granflow.sweep.execute`: the Dask side;
- :mod:`granflow.sweep.gather`: the gathered HDF5 file (schema 1.1) and summary CSV,
  :mod:`granflow.sweep.quantities` and :mod:`granflow.sweep.figures`: what is tabulated and
  plotted. docs/sweep.md describes all of it.

Nothing here imports dask at module import, so ``granflow --help`` stays fast.
"""

from granflow.sweep.gather import SweepData, read_run, read_sweep
from granflow.sweep.plan import SweepPlan, build_plan

__all__ = ["SweepData", "SweepPlan", "build_plan", "read_run", "read_sweep", "run_sweep"]


def run_sweep(*args, **kwargs):
    """See :func:`granflow.sweep.execute.run_sweep`."""
    from granflow.sweep.execute import run_sweep as _run

    return _run(*args, **kwargs)
