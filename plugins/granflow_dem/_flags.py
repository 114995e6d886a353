"""numba flags for every kernel of the DEM engine, in one place (see docs/architecture.md)."""

#: fastmath stays off: the kernels must match the numpy references and resume bit for bit.
NUMBA_FLAGS = {"cache": True, "nogil": True, "fastmath": False, "error_model": "numpy"}
#: the time loop of a threaded scene (the THREADS effect flag): the same, plus prange
PARALLEL_FLAGS = {**NUMBA_FLAGS, "parallel": True}
#: the serial kick pass and its parts: they allocate nothing and return no arrays, so they are
#: compiled without numba's reference counting (their caller holds every array they take for
#: the whole call). numba's pass that removes reference counts leaves them in any kernel with
#: more than one loop: two atomic operations per array per call (docs/dem.md, "The kernel's
#: parts").
BORROWING_FLAGS = {**NUMBA_FLAGS, "_nrt": False}


def _numba_takes_nrt() -> bool:
    """Whether this numba has the (private) ``_nrt`` option; without it the kick pass keeps
    its reference counts: slower by a few tenths of a microsecond a step, the same numbers."""
    from numba.core.cpu import CPUTargetOptions

    return hasattr(CPUTargetOptions, "_nrt")


if not _numba_takes_nrt():
    BORROWING_FLAGS = NUMBA_FLAGS
