"""`pip install .` installs the core and every built-in plugin; a third-party plugin shows up.

These tests build real wheels and install them into scratch directories, then run granflow in a
fresh interpreter that sees only those directories plus the dependencies: the plugins must be
found through the installed entry points, not through the source tree (the fixtures
``installed``, ``pip_install`` and ``run_isolated`` are in tests/core/conftest.py).
"""

import json
import os
import subprocess
import sys
import sysconfig
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "granflow-powerlaw"
BUILTIN_PACKAGES = {
    "granflow_dem",
    "granflow_engine_lammps",
    "granflow_reader_h5md",
    "granflow_reader_lammps",
    "granflow_reader_mercury",
    "granflow_model_density",
    "granflow_model_ns",
    "granflow_model_micropolar",
}


def test_wheel_contains_core_and_every_builtin_plugin(installed):
    _, target = installed
    packages = {p.name for p in target.iterdir() if (p / "__init__.py").exists()}
    assert {"granflow"} | BUILTIN_PACKAGES <= packages
    (dist_info,) = target.glob("granflow-*.dist-info")
    eps = (dist_info / "entry_points.txt").read_text()
    assert "[granflow.engines]" in eps and "[granflow.models]" in eps
    assert "granflow = granflow.entry:main" in eps


def test_installed_wheel_finds_builtins_through_entry_points(installed, run_isolated):
    tmp, target = installed
    result = run_isolated(target, "plugins", "--json", cwd=tmp)
    assert result.returncode == 0, result.stderr
    plugins = {p["name"]: p for p in json.loads(result.stdout)}
    for name in ("dem", "granflow", "h5md", "lammps-dump", "mercurydpm", "density",
                 "navier-stokes", "micropolar"):  # fmt: skip
        assert plugins[name]["error"] is None, plugins[name]
    probe = subprocess.run(
        [sys.executable, "-S", "-c", "import granflow, granflow_model_ns; "
         "print(granflow.__file__); print(granflow_model_ns.__file__)"],
        cwd=tmp, capture_output=True, text=True,
        env={**os.environ, "PYTHONPATH": os.pathsep.join(
            [str(target), sysconfig.get_paths()["purelib"]])},
    )  # fmt: skip
    files = probe.stdout.split()
    assert files and all(f.startswith(str(target)) for f in files), probe.stdout + probe.stderr


def test_third_party_plugin_installs_and_appears(installed, pip_install, run_isolated):
    tmp, target = installed
    pip_install(target, EXAMPLE, tmp)
    result = run_isolated(target, "plugins", "--json", "--kind", "model", cwd=tmp)
    assert result.returncode == 0, result.stderr
    plugins = {p["name"]: p for p in json.loads(result.stdout)}
    assert plugins["power-law"]["package"] == "granflow-powerlaw"
    assert plugins["power-law"]["error"] is None


def test_third_party_plugin_works_in_fit(installed, pip_install, run_isolated):
    """The example plugin, installed from its wheel, fits a power law u(y) in `granflow fit`."""
    tmp, target = installed
    pip_install(target, EXAMPLE, tmp)
    csv = tmp / "power.csv"
    rows = ["# sin_theta = 0.45", "y,u,u_err"]
    for y in [0.5 + k for k in range(10)]:
        u = 5.0 - 0.3 * (10.0 - y) ** 1.5  # exact power law, p = 1.5, y_s = 10
        rows.append(f"{y!r},{u!r},0.01")
    csv.write_text("\n".join(rows) + "\n")
    result = run_isolated(target, "fit", str(csv), "--model", "power-law", "--json", cwd=tmp)
    assert result.returncode == 0, result.stderr
    fit = json.loads(result.stdout)
    assert fit["model"] == "power-law"
    assert abs(fit["parameters"]["p"]["value"] - 1.5) < 1e-6
    assert abs(fit["parameters"]["a"]["value"] - 0.3) < 1e-6
