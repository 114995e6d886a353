"""numba flags for every kernel of the DEM engine, in one place (see docs/architecture.md)."""

#: fastmath stays off: the kernels must match the numpy references and resume bit for bit.
#: No cfunc wrapper (a C-callable entry point, for ``cfunc``-style addresses): nothing takes a
#: kernel's address, and numba would generate and optimise one for every kernel it compiles.
NUMBA_FLAGS = {
    "cache": True,
    "nogil": True,
    "fastmath": False,
    "error_model": "numpy",
    "no_cfunc_wrapper": True,
}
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

#: the kernels that only other kernels call: no CPython wrapper either. numba gives every
#: ``@njit`` function a wrapper that unboxes its arguments from Python objects, and the
#: kernels take named tuples of up to ~30 arrays, so each wrapper is a large function that
#: numba lowers and LLVM optimises and compiles to machine code, only for it to be dropped
#: when the kernel is linked into its caller. Without them a kernel variant compiles ~13 %
#: faster (docs/performance.md, "The test suite's compiles"), and the step runs as fast,
#: with the same numbers (benchmarks/dem_ab.py). Such a kernel cannot be called from Python
#: (numba would call a null entry point): what tests or Python code call keeps NUMBA_FLAGS.
INNER_FLAGS = {**NUMBA_FLAGS, "no_cpython_wrapper": True}
INNER_BORROWING_FLAGS = {**BORROWING_FLAGS, "no_cpython_wrapper": True}
INNER_PARALLEL_FLAGS = {**PARALLEL_FLAGS, "no_cpython_wrapper": True}
#: the boundary pass's per-contact helpers, which take and return numbers only (no array, so
#: no reference counts): compiled on their own and inlined by LLVM (``forceinline``: its
#: ``alwaysinline``), not by numba (``inline="always"``). numba inlines by copying the
#: callee's IR block by block, each copy with a copy of the whole scope, so the boundary pass
#: with these helpers in it took ~2.3 s of a variant's compile to inline into serial_step
#: (~1.3 s without them); measured in docs/performance.md, "The test suite's compiles". The
#: machine code is not the same, but the numbers are (benchmarks/dem_ab.py: positions the
#: same to the bit, the step 1-4 % faster).
LLVM_INLINED_FLAGS = {**INNER_FLAGS, "forceinline": True}
