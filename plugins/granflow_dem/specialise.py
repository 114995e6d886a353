"""Writes a specialised copy of the DEM kernel for each flag set, and imports it.

``kernels_for(flags)`` copies the template package ``granflow_dem/kernel/`` into granflow's
kernel cache with its ``flags.py`` written from ``flags`` (``KernelFlags.block``, from the
effects table) and imports the copy's ``step`` module (``run_steps``, ``prime_forces``,
``rebuild``). numba compiles that copy with the flags as constants (dead code removed), and
because the copy is a real package on disk, its ``cache=True`` machine code is reused by
every later run with the same flags.

The copy's name carries a hash of everything its machine code is made from: the flags, the
template's files, and every module of this package that they import, directly or through
one another (found by reading their imports). numba's own cache checks only the time stamp
of the file a function is in, and would not notice an edit of a kernel it calls from another
file.

Where ``granflow compile`` has built a copy ahead of time for this machine
(granflow_dem.ahead), ``kernels_for`` hands out that build instead, without importing the copy
or numba; the copy is imported if a function the build does not export is asked for.
"""

from __future__ import annotations

import ast
import hashlib
import importlib
import importlib.util
import json
import os
import sys
from pathlib import Path
from types import ModuleType

from granflow_dem import ahead
from granflow_dem.ahead import AheadKernels

_HERE = Path(__file__).parent
#: this package's name (granflow_dem; another one for another revision's copy, dem_ab.py)
_PACKAGE = __name__.rpartition(".")[0]
TEMPLATE = _HERE / "kernel"
_FLAGS_HEADER = (
    '"""The flags of this specialised kernel: written by {0}.specialise, do not edit."""\n\n'
)


def cache_dir() -> Path:
    """``$GRANFLOW_KERNEL_CACHE``, else ``$XDG_CACHE_HOME/granflow/dem-kernels`` (~/.cache)."""
    env = os.environ.get("GRANFLOW_KERNEL_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "granflow" / "dem-kernels"


def specialised_sources(flags, template: Path = TEMPLATE) -> dict[str, str]:
    """The files of the copy for ``flags``: the template's modules, ``flags.py`` written."""
    sources = {p.name: p.read_text() for p in sorted(template.glob("*.py"))}
    if "flags.py" not in sources or "step.py" not in sources:
        raise RuntimeError(f"{template} is not a kernel template (no flags.py or step.py)")
    sources["flags.py"] = _FLAGS_HEADER.format(_PACKAGE) + flags.block()
    return sources


def imported_modules(sources: dict[str, str]) -> list[Path]:
    """The files of this package that ``sources`` import, directly or through one another.

    Remembered in the kernel cache under a hash of ``sources`` and of every file of this
    package (so an edit anywhere finds them again): parsing the kernel's sources took a tenth
    of a second of every run's start-up (docs/performance.md, "Start-up")."""
    digest = hashlib.sha256(f"{_PACKAGE}\0".encode())
    for name, text in sorted(sources.items()):
        digest.update(f"{name}\0{text}\0".encode())
    for path in sorted(_HERE.rglob("*.py")):
        digest.update(f"{path.relative_to(_HERE).as_posix()}\0".encode() + path.read_bytes())
    memo = cache_dir() / f"imports-{digest.hexdigest()[:16]}.json"
    try:
        return [_HERE / name for name in json.loads(memo.read_text())]
    except (OSError, ValueError):
        pass
    found = _imported_modules(sources)
    memo.parent.mkdir(parents=True, exist_ok=True)
    _write_if_changed(memo, json.dumps([p.relative_to(_HERE).as_posix() for p in found]))
    return found


def _imported_modules(sources: dict[str, str]) -> list[Path]:
    found: dict[Path, None] = {}
    todo = list(sources.values())
    while todo:
        for path in _package_imports(todo.pop()):
            if path not in found:
                found[path] = None
                todo.append(path.read_text())
    return sorted(found)


def _package_imports(text: str) -> list[Path]:
    paths = []
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [f"{node.module}.{a.name}" for a in node.names] + [node.module]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        for name in names:
            head, _, rest = name.partition(".")
            if head != _PACKAGE or not rest:
                continue
            path = _HERE.joinpath(*rest.split(".")).with_suffix(".py")
            if path.is_file():
                paths.append(path)
    return paths


_loaded: dict[tuple, ModuleType] = {}


def kernels_for(flags, template: Path = TEMPLATE) -> ModuleType | AheadKernels:
    """The specialised kernel module for ``flags`` (``run_steps``, ``rebuild``, ...): built
    ahead of time where ``granflow compile`` built it for this machine (granflow_dem.ahead),
    else the JIT's.

    ``template``: another kernel template folder to copy instead of this package's (tests
    compile variants of it beside the installed one)."""
    key = (flags, Path(template).resolve())
    if key in _loaded:
        return _loaded[key]
    sources = specialised_sources(flags, Path(template))
    name = kernel_name(flags, sources)
    kernels = None
    if not flags.threads:
        kernels = ahead.load(f"{name}.step", lambda: _jit_kernels(name, sources))
    if kernels is None:
        kernels = _jit_kernels(name, sources)
    _loaded[key] = kernels
    return kernels


def kernel_name(flags, sources: dict[str, str]) -> str:
    """The name of the copy: the flags and a hash of everything its machine code is made of."""
    digest = hashlib.sha256()
    for name, text in sorted(sources.items()):
        digest.update(f"{name}\0{text}\0".encode())
    for path in imported_modules(sources):
        digest.update(f"{path.name}\0{path.read_text()}\0".encode())
    return f"{_PACKAGE}_kernel_{flags.key()}_{digest.hexdigest()[:12]}"


def _jit_kernels(name: str, sources: dict[str, str]) -> ModuleType:
    """The copy ``name`` written to the kernel cache and imported (numba loads or compiles its
    machine code on first call)."""
    if f"{name}.step" in sys.modules:
        return sys.modules[f"{name}.step"]
    from granflow.numba_loading import install

    install()  # the cached machine code loads without numba's registry refresh
    folder = cache_dir() / name
    folder.mkdir(parents=True, exist_ok=True)
    for file_name, text in sources.items():
        _write_if_changed(folder / file_name, text)
    spec = importlib.util.spec_from_file_location(
        name, folder / "__init__.py", submodule_search_locations=[str(folder)]
    )
    package = importlib.util.module_from_spec(spec)
    sys.modules[name] = package
    spec.loader.exec_module(package)
    return importlib.import_module(f"{name}.step")


def build_ahead_of_time(kernels, flags) -> str:
    """Build ``kernels`` (what :func:`kernels_for` gave for ``flags`` to a simulation that has
    run) ahead of time for this machine (granflow_dem.ahead); what happened, in words. Raises
    ``ahead.Unavailable`` with the reason where it cannot."""
    if isinstance(kernels, AheadKernels):
        return "built ahead of time already"
    if flags.threads:  # numba's ahead-of-time compiler has no parallel loops
        raise ahead.Unavailable("a threaded kernel")
    return ahead.build(kernels, kernels.__name__)


def _write_if_changed(path: Path, text: str) -> None:
    """Write ``path`` unless it holds ``text`` already (its time stamp, which numba's cache
    checks, stays); atomically, so a concurrent run never imports a half-written file."""
    if path.exists() and path.read_text() == text:
        return
    tmp = path.with_suffix(f".{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
