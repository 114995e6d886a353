"""Kernels built ahead of time: a run of a warmed effect set starts without numba.

A run that loads its kernels through numba pays numba's import and the kernels' load from the
JIT cache, ~0.3 s of a 0.6 s start-up here (docs/performance.md, "Start-up"). ``granflow
compile`` (and so ``make install``) therefore also builds each scene's kernel module as a
CPython extension with numba's ahead-of-time compiler (``numba.pycc``): the functions that
Python calls (:data:`EXPORTED`), a version for each signature the JIT compiled of them, for
this machine's CPU and its features, as the JIT would. A later run with the same kernel (the same
flags and sources: the kernel's name, granflow_dem.specialise) imports that extension and
never imports numba. The machine code comes from the same source and LLVM, and the numbers are
the same to the bit (tests/core/test_ahead.py runs MN01 both ways).

What keeps it safe:

- **the same machine, Python, numpy and numba**: the extension's name carries a hash of the
  kernel's name, the CPU (/proc/cpuinfo's model and flags), Python's version and numpy's and
  numba's; anything else finds no extension and uses the JIT. Without /proc/cpuinfo (not
  Linux) nothing is built or loaded;
- **the types**: an exported function does not check its arguments (a wrong type would read
  memory wrongly), so each call is checked first against the types of each version built,
  and a call that matches none goes to the JIT function instead, as numba's dispatcher would
  compile another version;
- **everything else** a kernel module has (the kernels tests call) comes from the JIT module,
  imported on first use;
- ``GRANFLOW_AOT=0`` turns it off (benchmarks that compare kernel versions do); a threaded
  kernel (``parallel=True``) is never built ahead of time.

A failed build (no C compiler, a numba without the ahead-of-time compiler) leaves the JIT,
and ``granflow compile`` says why.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.metadata
import importlib.util
import inspect
import json
import os
import sys
import sysconfig
import tempfile
import warnings
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import numpy as np

from granflow.atomic import atomic_output

#: what Python calls in a kernel module (simulation.py, priming.py): each is exported when the
#: JIT compiled it (``zeroed_sums`` only in a kernel that measures the contact stress)
EXPORTED = ("run_steps", "rebuild", "serial_step", "zeroed_sums")
#: the switch: "0" loads and builds nothing ahead of time
ENV = "GRANFLOW_AOT"
#: the lines of /proc/cpuinfo that say which instructions the machine code may use
_CPU_KEYS = ("vendor_id", "cpu family", "model", "model name", "flags", "Features",
             "CPU implementer", "CPU architecture", "CPU variant", "CPU part", "isa")  # fmt: skip
_SUFFIX = sysconfig.get_config_var("EXT_SUFFIX") or ".so"


class Unavailable(Exception):
    """Why a kernel module was not built ahead of time (the JIT serves its runs)."""


def enabled() -> bool:
    return os.environ.get(ENV, "1") != "0"


def folder() -> Path:
    from granflow_dem.specialise import cache_dir

    return cache_dir() / "ahead-of-time"


def machine() -> str | None:
    """What the machine code depends on, hashed: the CPU (and numba's CPU settings), Python,
    numpy and numba; None where the CPU cannot be read (then nothing is built or loaded)."""
    try:
        block = Path("/proc/cpuinfo").read_text().split("\n\n")[0]
    except OSError:
        return None
    cpu = sorted(
        line.strip() for line in block.splitlines() if line.split(":")[0].strip() in _CPU_KEYS
    )
    if not cpu:
        return None
    try:
        numba_version = importlib.metadata.version("numba")
    except importlib.metadata.PackageNotFoundError:
        return None
    # numba's own CPU settings, which the build follows as the JIT does
    chosen = [os.environ.get(name, "") for name in ("NUMBA_CPU_NAME", "NUMBA_CPU_FEATURES")]
    parts = [*cpu, *chosen, sys.version, _SUFFIX, np.__version__, numba_version]
    return hashlib.sha256("\0".join(parts).encode()).hexdigest()


#: how a build is made here (its exports, the settings of _as_the_jit): a new number when that
#: changes, so that older builds are not loaded
BUILD_FORMAT = 3


def module_name(kernel_name: str, machine_hash: str) -> str:
    key = f"{kernel_name}\0{machine_hash}\0{BUILD_FORMAT}"
    digest = hashlib.sha256(key.encode()).hexdigest()
    return f"granflow_aot_{digest[:20]}"


class AheadKernels:
    """A kernel module as a run uses it: the exported functions built ahead of time, checked
    against their types, and anything else from the JIT module (``jit()``), imported on first
    use. ``__name__`` is the JIT module's, so a run file records the same kernel."""

    def __init__(self, name: str, functions: dict[str, Callable], load_jit: Callable):
        self.__name__ = name
        self._load_jit = load_jit
        self._jit: ModuleType | None = None
        self.__dict__.update(functions)

    def jit(self) -> ModuleType:
        if self._jit is None:
            self._jit = self._load_jit()
        return self._jit

    def __getattr__(self, attr: str):  # only for what the extension does not export
        if attr.startswith("__"):
            raise AttributeError(attr)
        return getattr(self.jit(), attr)


def load(kernel_name: str, load_jit: Callable[[], ModuleType]) -> AheadKernels | None:
    """The ahead-of-time build of the kernel ``kernel_name`` for this machine, or None (none
    built, turned off, another machine's or Python's)."""
    if not enabled():
        return None
    machine_hash = machine()
    if machine_hash is None:
        return None
    name = module_name(kernel_name, machine_hash)
    where = folder()
    try:
        built = json.loads((where / f"{name}.json").read_text())
        spec = importlib.util.spec_from_file_location(name, where / f"{name}{_SUFFIX}")
        extension = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(extension)
    except (OSError, ValueError, ImportError):
        return None
    if built.get("kernel") != kernel_name:
        return None
    kernels: AheadKernels | None = None

    def jit_function(function_name: str):
        return lambda *args: getattr(kernels.jit(), function_name)(*args)

    functions = {}
    for function_name, signatures in built["functions"].items():
        versions = []
        for k, types in enumerate(signatures):
            matches = _checker(types)
            if matches is None:
                return None
            versions.append((matches, getattr(extension, _export_name(function_name, k))))
        functions[function_name] = _checked(versions, jit_function(function_name))
    kernels = AheadKernels(kernel_name, functions, load_jit)
    return kernels


def _export_name(function_name: str, k: int) -> str:
    """The name of the build's ``k``-th version of ``function_name`` (one per signature the
    JIT compiled: ``serial_step`` has two in a kernel that measures the contact stress, its
    force buffers with the sums and without)."""
    return f"{function_name}_v{k}"


def _checked(versions: list[tuple[Callable, Callable]], jit: Callable) -> Callable:
    """A function that calls the first of ``versions`` (a types check and the built function)
    whose check the arguments pass, else ``jit``."""

    def call(*args):
        for matches, built in versions:
            if matches(args):
                return built(*args)
        return jit(*args)

    call.versions = versions
    return call


# ------------------------------------------------------------------ argument types
# A description of numba's argument types in JSON (written at the build, read at a run):
# ["array", dtype, ndim, layout, writable], ["named", "module:qualname", [items]],
# ["tuple", [items]], ["scalar", dtype] and ["none"].


def _describe(numba_type) -> list:
    from numba.core import types

    if isinstance(numba_type, types.Array):
        if not numba_type.aligned:
            raise Unavailable(f"an unaligned array argument ({numba_type})")
        return ["array", str(numba_type.dtype), numba_type.ndim, numba_type.layout,
                numba_type.mutable]  # fmt: skip
    if isinstance(numba_type, types.BaseNamedTuple):
        cls = numba_type.instance_class
        items = [_describe(t) for t in numba_type.types]
        return ["named", f"{cls.__module__}:{cls.__qualname__}", items]
    if isinstance(numba_type, types.BaseTuple):
        return ["tuple", [_describe(t) for t in numba_type.types]]
    if isinstance(numba_type, types.Literal):
        raise Unavailable(f"a literal argument ({numba_type})")
    if isinstance(numba_type, (types.Integer, types.Float, types.Boolean)):
        return ["scalar", str(np.dtype(str(numba_type)))]
    if isinstance(numba_type, types.NoneType):
        return ["none"]
    raise Unavailable(f"an argument of type {numba_type}, which the types check does not know")


#: the Python types numba types as each numpy scalar type (Python's int as int64 and so on)
_PYTHON_SCALARS = {"int64": (int,), "float64": (float,), "bool": (bool,)}


def _checker(types: list) -> Callable[[tuple], bool] | None:
    """A function that says whether a call's argument tuple has exactly ``types`` (as numba
    would type it), written out as one expression; None if a named tuple's class is gone."""
    names: dict[str, object] = {"np": np}
    try:
        test = _test("args", ["tuple", types], names)
    except (ImportError, AttributeError, ValueError):
        return None
    namespace = dict(names)
    exec(f"def matches(args):\n    return {test}\n", namespace)
    return namespace["matches"]


def _test(value: str, described: list, names: dict) -> str:
    kind = described[0]
    if kind == "array":
        _, dtype, ndim, layout, writable = described
        dtype_name = _constant(names, np.dtype(dtype))
        tests = [f"type({value}) is np.ndarray", f"{value}.dtype == {dtype_name}",
                 f"{value}.ndim == {ndim}", f"{value}.flags.aligned"]  # fmt: skip
        if layout == "C":
            tests.append(f"{value}.flags.c_contiguous")
        elif layout == "F":
            tests.append(f"{value}.flags.f_contiguous")
        if writable:
            tests.append(f"{value}.flags.writeable")
        return "(" + " and ".join(tests) + ")"
    if kind in ("named", "tuple"):
        items = described[2] if kind == "named" else described[1]
        if kind == "named":
            module, _, qualname = described[1].partition(":")
            cls = importlib.import_module(module)
            for part in qualname.split("."):
                cls = getattr(cls, part)
            head = f"type({value}) is {_constant(names, cls)}"
        else:
            head = f"type({value}) is tuple and len({value}) == {len(items)}"
        inner = [_test(f"{value}[{k}]", item, names) for k, item in enumerate(items)]
        return "(" + " and ".join([head, *inner]) + ")"
    if kind == "scalar":
        scalar = np.dtype(described[1]).type
        allowed = (*_PYTHON_SCALARS.get(np.dtype(described[1]).name, ()), scalar)
        return f"type({value}) in {_constant(names, frozenset(allowed))}"
    if kind == "none":
        return f"{value} is None"
    raise ValueError(f"unknown argument kind {kind!r}")


def _constant(names: dict, value) -> str:
    name = f"_c{len(names)}"
    names[name] = value
    return name


# ------------------------------------------------------------------ the build


def build(kernels: ModuleType, kernel_name: str) -> str:
    """Build ``kernels`` (a JIT kernel module whose exported functions this process has
    called) ahead of time for this machine; what was built, in words. Raises
    :class:`Unavailable` with the reason where it cannot."""
    if not enabled():
        raise Unavailable(f"turned off by {ENV}=0")
    machine_hash = machine()
    if machine_hash is None:
        raise Unavailable("this machine's CPU cannot be read (/proc/cpuinfo)")
    name = module_name(kernel_name, machine_hash)
    cc = _compiler(name)  # first: a missing tool chain is the likeliest reason
    exports = {}  # every signature the JIT compiled of each function Python calls
    for function_name in EXPORTED:
        dispatcher = getattr(kernels, function_name, None)
        signatures = list(getattr(dispatcher, "signatures", []))
        if signatures:
            exports[function_name] = (dispatcher, signatures)
    if "run_steps" not in exports:
        raise Unavailable("the time loop was not compiled in this process")
    described = {
        fn: [[_describe(t) for t in sig] for sig in sigs] for fn, (_, sigs) in exports.items()
    }
    where = folder()
    where.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=where) as tmp:
        _compile(cc, exports, Path(tmp))
        os.replace(Path(tmp) / f"{name}{_SUFFIX}", where / f"{name}{_SUFFIX}")
    record = {"kernel": kernel_name, "functions": described}
    with atomic_output(where / f"{name}.json") as tmp:  # (its presence says the build is whole)
        tmp.write_text(json.dumps(record, indent=1))
    versions = [f"{fn} ×{len(sigs)}" if len(sigs) > 1 else fn for fn, (_, sigs) in exports.items()]
    return "built ahead of time (" + ", ".join(versions) + ")"


def _compiler(name: str):
    """numba's ahead-of-time compiler for the extension ``name`` (it checks for a C compiler)."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # numba.pycc is pending deprecation
            from numba.pycc import CC
        return CC(name)
    except Exception as error:  # an import or a tool chain numba cannot find
        raise Unavailable(
            f"numba's ahead-of-time compiler is not usable: {_line(error)}"
        ) from error


def _compile(cc, exports: dict, output: Path) -> None:
    cc.output_dir = str(output)
    cc.target_cpu = "host"
    for function_name, (dispatcher, signatures) in exports.items():
        for k, signature in enumerate(signatures):
            export = _export_name(function_name, k)
            cc.export(export, signature)(_trampoline(export, dispatcher))
    with _as_the_jit(), open(os.devnull, "w") as quiet:
        try:
            with contextlib.redirect_stdout(quiet):
                cc.compile()
        except Exception as error:  # the C compiler or linker missing or failing
            raise Unavailable(f"the ahead-of-time build failed: {_line(error)}") from error


def _line(error: Exception) -> str:
    """An error's first sentence (numba's and the tool chain's messages go on with advice)."""
    text = str(error).strip()
    if not text:
        return type(error).__name__
    first = text.splitlines()[0]
    return first.split(". ")[0].rstrip(".") + "."


def _trampoline(function_name: str, dispatcher) -> Callable:
    """A function that calls ``dispatcher`` with its own arguments: what is exported, so that
    the kernel itself is compiled as the JIT compiles it, a function called by another (an
    exported kernel is compiled by numba's ahead-of-time pipeline, which fails on an inlined
    helper's status variable in serial_step)."""
    params = ", ".join(inspect.signature(dispatcher.py_func).parameters)
    namespace = {"__name__": f"{dispatcher.py_func.__module__}_ahead", "_kernel": dispatcher}
    exec(f"def {function_name}({params}):\n    return _kernel({params})\n", namespace)
    return namespace[function_name]


@contextlib.contextmanager
def _as_the_jit():
    """Two of the JIT's settings that numba's ahead-of-time compiler does not take, set on it
    for the build (internal hooks, checked to exist, else no build):

    - the host's CPU features: its code generator takes the CPU model's default features,
      the JIT the host's, which a virtual machine may have fewer of;
    - the GIL released while a kernel runs (the kernels' ``nogil``): its exported wrappers
      hold it, so threads of one process (a Dask worker's) would step one at a time."""
    from numba.core import codegen
    from numba.pycc import compiler

    aot = getattr(codegen, "AOTCPUCodegen", None)
    flags = getattr(compiler, "Flags", None)
    if aot is None or not hasattr(aot, "_customize_tm_features") or flags is None:
        raise Unavailable("this numba's ahead-of-time compiler is not the one expected")
    if not hasattr(flags(), "release_gil"):
        raise Unavailable("this numba's compiler flags have no release_gil")

    class Releasing(flags):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.release_gil = True

    features = aot._customize_tm_features
    aot._customize_tm_features = lambda self: self._get_host_cpu_features()
    compiler.Flags = Releasing
    try:
        yield
    finally:
        aot._customize_tm_features = features
        compiler.Flags = flags
