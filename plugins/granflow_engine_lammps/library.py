"""Finding LAMMPS: the optional ``lammps`` Python module, its MPI library, and ``mpiexec``.

LAMMPS is an optional extra (``pip install "granflow[lammps]"``, which pulls ``lammps[mpi]``);
nothing here is imported until a LAMMPS run starts, so ``granflow plugins`` lists the engine
whether or not LAMMPS is installed.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import sys
import time
from pathlib import Path

from granflow.errors import GranflowError

INSTALL_HINT = (
    'install the optional extra with: pip install "granflow[lammps]" '
    f'(or {sys.executable} -m pip install "lammps[mpi]")'
)


class LammpsUnavailableError(GranflowError):
    """The ``lammps`` module, its shared library or ``mpiexec`` cannot be found."""


def _preload_mpi() -> None:
    """Load ``libmpi.so.12`` by absolute path, with RTLD_GLOBAL.

    The PyPI wheel's ``liblammps.so`` links to it, and the ``mpich`` wheel puts it in
    ``<venv>/lib``, where the dynamic loader does not look; setting LD_LIBRARY_PATH from a
    running interpreter has no effect on ``dlopen`` (the ``lmp`` console script sets it itself).
    """
    for prefix in dict.fromkeys((sys.prefix, sys.base_prefix)):
        libmpi = Path(prefix) / "lib" / "libmpi.so.12"
        if libmpi.exists():
            ctypes.CDLL(str(libmpi), mode=ctypes.RTLD_GLOBAL)
            return


def load_lammps():
    """The ``lammps.lammps`` class, on one OpenMP thread unless OMP_NUM_THREADS is set.

    Raises :class:`LammpsUnavailableError` saying how to install LAMMPS when it is missing.
    """
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    _preload_mpi()
    try:
        from lammps import lammps
    except ImportError as err:
        raise LammpsUnavailableError(
            f"the lammps engine needs the LAMMPS Python module, which is not importable "
            f"({err}); {INSTALL_HINT}"
        ) from None
    except OSError as err:  # the module is there but liblammps or its MPI library is not
        raise LammpsUnavailableError(
            f"liblammps could not be loaded ({err}); {INSTALL_HINT}, or set LD_LIBRARY_PATH to "
            "the folder holding libmpi.so.12"
        ) from None
    return lammps


def lammps_available() -> bool:
    """Whether :func:`load_lammps` would succeed (for tests and ``--dry-run``)."""
    try:
        load_lammps()
    except LammpsUnavailableError:
        return False
    return True


def lammps_version() -> str:
    """LAMMPS's version, e.g. ``'22 Jul 2025 (20250722)'``."""
    lmp = load_lammps()(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
    try:
        number = lmp.version()
    finally:
        lmp.close()
    date = time.strptime(str(number), "%Y%m%d")
    return f"{time.strftime('%d %b %Y', date).lstrip('0')} ({number})"


def mpi_commands(ranks: int) -> list[str]:
    """``[mpiexec, -n, ranks, lmp]`` from this interpreter's environment (the ``lammps[mpi]``
    wheels install both), for runs on several MPI ranks.

    A Python process cannot become several MPI ranks after it started, so those runs are a
    child ``mpiexec -n R lmp`` process.
    """
    bindir = Path(sys.executable).parent
    found = {}
    for name in ("mpiexec", "lmp"):
        here = bindir / name
        path = str(here) if here.exists() else shutil.which(name)
        if path is None:
            raise LammpsUnavailableError(
                f"mpi_ranks = {ranks} runs 'mpiexec -n {ranks} lmp', but {name!r} is not in "
                f"{bindir} nor on PATH; {INSTALL_HINT}, or set mpi_ranks = 1"
            )
        found[name] = path
    return [found["mpiexec"], "-n", str(ranks), found["lmp"]]
