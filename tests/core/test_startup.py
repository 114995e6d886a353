"""Start-up stays cheap: what a command imports before it does its work (docs/performance.md,
"Start-up"). Timing a process would test the machine's load; the modules a fresh interpreter
has imported after the command are the cause of the time, and they are exact."""

from __future__ import annotations

from pathlib import Path

import pytest

from . import cli_runs

#: large libraries, each a tenth of a second or more of start-up
HEAVY = ("numpy", "rich", "pydantic", "numba", "h5py", "scipy", "matplotlib", "dask", "lammps")
ROOT = Path(__file__).resolve().parents[2]
#: the built-in plugins' packages (the DEM engine's among them)
PLUGIN_PACKAGES = tuple(
    sorted(p.name for p in (ROOT / "plugins").iterdir() if (p / "__init__.py").is_file())
)
#: command modules (granflow.commands.*) that only their own command needs
OTHER_COMMANDS = tuple(
    f"granflow.commands.{m}" for m in ("bench", "compare", "fit", "profile", "reproduce", "sweep")
)


def imported_after(*args: str, names=(*HEAVY, "importlib.metadata")) -> set[str]:
    """The modules of ``names`` a fresh interpreter holds after ``granflow ARGS``."""
    return cli_runs.imported_after(*args, names=names)


@pytest.mark.parametrize("args", [["--help"], ["simulate", "--help"], ["--version"]])
def test_help_imports_no_heavy_library(args):
    # --version reads the package metadata, nothing else
    allowed = {"importlib.metadata"} if args == ["--version"] else set()
    assert imported_after(*args) <= allowed


@pytest.mark.parametrize(
    "args", [["plugins"], ["plugins", "--json"], ["plugins", "--kind", "model"]]
)
def test_plugins_reads_the_declarations_alone(args):
    """Listing plugins loads every entry point's class, and those are light: names,
    capabilities and descriptions, with their configs (pydantic) and methods (numpy, numba,
    h5py, scipy) imported on first use (granflow.plugin, ``lazy_import`` and
    ``implementation``). The table is rich's; JSON needs no rich."""
    allowed = {"importlib.metadata"} | ({"rich"} if "--json" not in args else set())
    assert imported_after(*args) <= allowed


def test_plugins_imports_no_plugin_implementation():
    # the modules the declarations name (configs, implementations, knob measurements) stay out
    modules = [
        "granflow_dem.engine",  # imported: it is light, the class lives there
        "granflow_dem.config",
        "granflow_dem.bench_measures",
        "granflow_engine_lammps.engine",
        "granflow_engine_lammps.config",
        "granflow_reader_h5md.reader",
        "granflow_reader_lammps.reader",
        "granflow_reader_mercury.reader",
        "granflow_model_density.model",
        "granflow_model_ns.model",
        "granflow_model_micropolar.model",
        "granflow_model_micropolar.bench_measures",
        "granflow.config",
        "granflow.run",
        "granflow.driver",
    ]
    assert imported_after("plugins", "--json", names=modules) == {"granflow_dem.engine"}


def test_simulate_imports_its_engine_alone(tmp_path):
    """A run imports its own engine plugin and command, not every installed plugin (the
    provenance record names the engine's version from its entry point) nor the other
    commands, and with -q not rich (its one line is plain text). MN01 for 101 steps without
    profiles: its kernels are compiled at install."""
    scene = cli_runs.short_scene(tmp_path, t_end=0.01)
    args = ["-q", "simulate", str(scene), "-o", str(tmp_path / "run.h5")]
    others = (*PLUGIN_PACKAGES, *OTHER_COMMANDS, "rich", "matplotlib", "dask", "lammps")
    assert imported_after(*args, names=others) == {"granflow_dem"}
    assert (tmp_path / "run.h5").is_file()
