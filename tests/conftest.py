"""Settings for the whole suite."""

import pytest
from hypothesis import HealthCheck, settings

# CI runs on 2 shared cores: time-based health checks and deadlines would make results depend on
# the machine's load, not on the code. Property tests still run their full number of examples.
# derandomize: every run draws the same examples (a fixed seed per test, no example database),
# so a test's outcome is a property of the code, never of which examples a run happened to draw.
settings.register_profile(
    "granflow",
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
    derandomize=True,
    database=None,
)
settings.load_profile("granflow")


# ------------------------------------------------------------ the fast tier on pytest-xdist
# `make test` runs `--dist loadgroup --no-loadscope-reorder`: each scope below runs on one
# worker, in the order of the collection, which this hook sorts costliest first
# (docs/performance.md, "The test suite's compiles").

#: tests that share something costly to make share a scope. Mostly compiled DEM kernel
#: variants (an effect set and contact options, granflow_dem.specialise), so that one worker
#: compiles each once: two workers that miss a variant at the same moment both compile it
#: (measured on an empty cache: test_oblique.py and test_physics.py compiled the same 52 s
#: variant side by side). Every other test's scope is its file, as with --dist loadfile.
SHARED_SCOPES = {
    # the binary collisions: the frictional kernel without gravity (periodic, base, planes)
    "dem-collisions": (
        "tests/dem/test_collisions.py",
        "tests/dem/test_oblique.py",
        "tests/dem/test_physics.py::test_pair_forces_sum_to_zero",
        "tests/dem/test_physics.py::test_no_force_without_overlap",
        "tests/bench/test_knob_measurements.py::test_oblique_rebound_error_of_the_nc_knob_falls_at_second_order",
    ),
    # piles and flows under gravity, the frictionless and the threaded kernels
    "dem-piles": (
        "tests/dem/test_engine.py",
        "tests/dem/test_physics.py",
        "tests/dem/test_reorder.py",
        "tests/dem/test_threads.py",
        "tests/dem/test_bookkeeping.py",
        "tests/dem/test_bookkeeping_mirror.py",
        "tests/stress/test_stress_profiles.py",
        "tests/stress/test_frame_burst.py",
    ),
    # the kernel that measures contact stress on the MN01 effects
    "contact-stress": (
        "tests/engines/test_contract.py",
        "tests/stress/test_dem_contact_stress.py",
    ),
    # not a kernel: the session's local dask cluster (tests/sweep/conftest.py), started once
    "dask-cluster": (
        "tests/sweep/test_sweep_dask.py",
        "tests/sweep/test_sweep_signals.py",
    ),
}

#: the scopes that start first, costliest first (a long scope started last runs alone at the
#: end; xdist's own order is by number of tests): their seconds on an empty kernel cache, two
#: workers, in docs/performance.md. The others follow in the collection's order.
FIRST = (
    "dem-piles",
    "dem-collisions",
    "tests/engine_lammps/test_compare.py",
    "tests/reproduce/test_pipeline.py",
    "dask-cluster",
    "tests/core/test_signals.py",
    "tests/sweep/test_sweep_robust.py",
    "tests/profiling/test_synthetic_truth.py",
    "tests/models/test_commands.py",
    "tests/core/test_ballistic_example.py",
    "contact-stress",
    "tests/models/test_fits.py",
    "tests/reproduce/test_interrupt.py",
)

# the longest prefix that matches a test's node id names its scope (a test named in a group
# goes there even when its file is in another)
_PREFIXES = sorted(
    ((prefix, group) for group, prefixes in SHARED_SCOPES.items() for prefix in prefixes),
    key=lambda pair: -len(pair[0]),
)


def scope_of(nodeid: str) -> str:
    """The xdist scope of a test: its shared scope, else its file."""
    for prefix, group in _PREFIXES:
        if nodeid == prefix or nodeid.startswith((prefix + "::", prefix + "[")):
            return group
    return nodeid.split("::", 1)[0]


def pytest_collection_modifyitems(config, items):
    rank = {scope: i for i, scope in enumerate(FIRST)}
    scopes = {}
    for item in items:
        scopes[item.nodeid] = scope = scope_of(item.nodeid)
        item.add_marker(pytest.mark.xdist_group(scope))
    # stable: a scope's tests keep their order (module fixtures, files in a group)
    items.sort(key=lambda item: rank.get(scopes[item.nodeid], len(FIRST)))
