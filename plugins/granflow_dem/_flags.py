"""numba flags for every kernel of the DEM engine, in one place (see docs/architecture.md)."""

#: fastmath stays off: the kernels must match the numpy references and resume bit for bit.
NUMBA_FLAGS = {"cache": True, "nogil": True, "fastmath": False, "error_model": "numpy"}
#: the time loop of a threaded scene (the THREADS effect flag): the same, plus prange
PARALLEL_FLAGS = {**NUMBA_FLAGS, "parallel": True}
