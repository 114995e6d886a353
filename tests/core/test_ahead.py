"""Kernels built ahead of time (granflow_dem.ahead): a run on them is the JIT's run to the bit
and imports no numba; a call of other types, another machine's build and a failed build all
leave the JIT."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import uuid
from pathlib import Path

import h5py
import numpy as np
import pytest
from granflow_dem import ahead
from granflow_dem.ahead import AheadKernels

from .cli_runs import short_scene, simulate


def compiled(scene: Path) -> Path:
    """``scene`` after ``granflow compile`` of it: its kernel built ahead of time. Skipped,
    with the reason, on a machine where it cannot be built (no C compiler): runs there use
    the JIT, which the rest of the suite tests."""
    done = subprocess.run(
        [sys.executable, "-m", "granflow", "compile", str(scene)],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    line = next(line for line in done.stderr.splitlines() if line.startswith(f"{scene.name}: "))
    if "not built ahead of time" in line:
        pytest.skip(line)
    assert "built ahead of time" in line, done.stderr
    return scene


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    """MN01 for 0.5 tau (5000 steps: list builds, contacts starting and ending), frames every
    0.1 tau, its kernel built ahead of time (``make install``'s ``granflow compile`` of
    examples/mn01.toml has built it already; else here, ~10 s)."""
    return compiled(short_scene(tmp_path_factory.mktemp("ahead"), t_end=0.5, frame_interval=0.1))


#: the run and profile of the preset's test scene: 0.5 tau, the contact stress profiled
MEASURING = """
[run]
t_end = 0.5
frame_interval = 0.25
observable_interval = 0.1
seed = 1

[profile]
sample_interval = 0.1
layer_width = 1.0
t_start = 0.0
t_end = 0.5
contact_stress = true
"""


@pytest.fixture(scope="module")
def built_measuring(tmp_path_factory) -> Path:
    """The paper preset for 0.5 tau with the contact stress profiled every 0.1 tau: the
    kernel ``granflow reproduce`` runs (``make install`` builds it), whose ``serial_step``
    the JIT compiles twice (its force buffers with the sums and without), so the build has
    two versions of it."""
    root = Path(__file__).resolve().parents[2]
    text = (root / "granflow" / "presets" / "mn01_paper.toml").read_text()
    scene = tmp_path_factory.mktemp("ahead_measuring") / "measuring.toml"
    scene.write_text(text.split("\n[run]")[0] + MEASURING)
    return compiled(scene)


def run(scene: Path, out: Path, aot: str) -> bool:
    """``granflow -q simulate`` of ``scene`` with GRANFLOW_AOT=``aot``; whether it imported
    numba."""
    return "numba" in simulate(scene, out, {**os.environ, "GRANFLOW_AOT": aot}, ("numba",))


def contents(path: Path) -> dict[str, object]:
    """Every dataset's values and every attribute of the run file but the provenance's
    (times, host, command line)."""
    found: dict[str, object] = {}

    def visit(name, obj):
        if name.startswith("provenance"):
            return
        for key, value in obj.attrs.items():
            found[f"{name}@{key}"] = referenced(obj.file, value)
        if isinstance(obj, h5py.Dataset):
            found[name] = obj[()]

    with h5py.File(path, "r") as f:
        f.visititems(visit)
    return found


def referenced(file: h5py.File, value):
    """An attribute with its HDF5 object references (dimension scales') as the names of the
    objects they refer to, which two files can share."""
    if isinstance(value, np.ndarray) and value.dtype.hasobject:  # (REFERENCE_LIST: records)
        return repr([referenced(file, item) for item in value.tolist()])
    if isinstance(value, tuple):
        return tuple(referenced(file, item) for item in value)
    if isinstance(value, list):
        return [referenced(file, item) for item in value]
    if isinstance(value, h5py.Reference):
        return file[value].name
    return value


def test_a_run_built_ahead_of_time_is_the_jits_to_the_bit_and_imports_no_numba(built, tmp_path):
    out = tmp_path / "run.h5"  # (one path for both: the run file records its own path)
    assert not run(built, out, "1")
    ahead_of_time = contents(out)
    assert run(built, out, "0")
    assert_same(ahead_of_time, contents(out))


def test_a_run_measuring_the_contact_stress_on_the_build_is_the_jits_to_the_bit(
    built_measuring, tmp_path
):
    out = tmp_path / "run.h5"
    assert not run(built_measuring, out, "1")  # (the profiles need no numba either)
    ahead_of_time = contents(out)
    assert run(built_measuring, out, "0")
    assert_same(ahead_of_time, contents(out))
    assert any("stress" in name for name in ahead_of_time), sorted(ahead_of_time)


def assert_same(a: dict[str, object], b: dict[str, object]) -> None:
    assert a.keys() == b.keys() and any("position" in k for k in a)
    for name in a:
        if isinstance(a[name], np.ndarray):
            assert a[name].dtype == b[name].dtype, name
            assert np.array_equal(a[name], b[name], equal_nan=a[name].dtype.kind == "f"), name
        else:
            assert a[name] == b[name], name


@pytest.fixture(autouse=True)
def fresh_kernels(monkeypatch):
    """Each test finds the kernels afresh (as a new process would), under its GRANFLOW_AOT."""
    from granflow_dem import specialise

    monkeypatch.setattr(specialise, "_loaded", {})


def kernels_and_arguments(scene: Path):
    """The scene's simulation on its kernels, and the arguments of its ``run_steps`` as the
    simulation passes them."""
    import granflow_dem.simulation as S

    from granflow.scene import resolve_scene

    sim = S.Simulation(resolve_scene(scene).engine_cfg, seed=1)
    s = sim.state
    arguments = (0, s.kernel_arrays(), sim.bodies, s.pairs(), sim.params, s.totals, S._NO_SUMS)
    return sim, arguments


def test_the_types_check_takes_exactly_the_types_built_for(built, monkeypatch):
    """What numba's dispatcher would compile another version for, the check refuses (the call
    goes to the JIT); what it would run, the check takes."""
    monkeypatch.setenv("GRANFLOW_AOT", "1")
    sim, args = kernels_and_arguments(built)
    name = ahead.module_name(sim.kernels.__name__, ahead.machine())
    record = json.loads((ahead.folder() / f"{name}.json").read_text())
    (types,) = record["functions"]["run_steps"]  # one version: one signature compiled
    matches = ahead._checker(types)
    assert matches(args)
    n_steps, arrays, bodies, pairs, params, totals, sums = args
    x = arrays.x
    refused = {
        "a float32 array": arrays._replace(x=x.astype(np.float32)),
        "a strided view": arrays._replace(x=np.repeat(x, 2, axis=0)[::2]),
        "a read-only array": arrays._replace(x=np.array(x, copy=True)),
        "a 1-D array": arrays._replace(x=x.ravel()),
        "a plain tuple": tuple(arrays),
    }
    refused["a read-only array"].x.flags.writeable = False
    for what, wrong in refused.items():
        assert not matches((n_steps, wrong, bodies, pairs, params, totals, sums)), what
    assert not matches((float(n_steps), arrays, bodies, pairs, params, totals, sums))
    assert not matches((True, arrays, bodies, pairs, params, totals, sums))
    assert matches((np.int64(n_steps), arrays, bodies, pairs, params, totals, sums))
    first = params._fields[0]  # an int64: a float in its place is refused
    assert type(getattr(params, first)) is int
    assert not matches((n_steps, arrays, bodies, pairs, params._replace(**{first: 1.0}),
                        totals, sums))  # fmt: skip
    assert not matches(args[:-1])


def test_a_call_the_check_refuses_goes_to_the_jit(built, monkeypatch):
    """The checked function calls the build when the types match and the JIT's function
    otherwise; both give the same list."""
    monkeypatch.setenv("GRANFLOW_AOT", "1")
    sim, (_, arrays, bodies, pairs, params, _, _) = kernels_and_arguments(built)
    assert isinstance(sim.kernels, AheadKernels)
    called = []
    jit = sim.kernels.jit()

    def jit_rebuild(*args):
        called.append(args)
        return jit.rebuild(*args)

    rebuild = ahead._checked(sim.kernels.rebuild.versions, jit_rebuild)
    by_build, ok = rebuild(arrays, bodies, pairs, params)
    assert ok and called == []
    frozen = arrays._replace(x_build=arrays.x_build.copy())
    frozen.x.flags.writeable = False  # (rebuild writes x_build only: the JIT compiles it)
    try:
        by_jit, ok = rebuild(frozen, bodies, pairs, params)
    finally:
        frozen.x.flags.writeable = True
    assert ok and len(called) == 1
    for a, b in zip(by_build, by_jit, strict=True):
        assert np.array_equal(a, b)


def test_another_cpu_setting_finds_no_build(built, monkeypatch):
    """numba's CPU settings are part of the machine a build is for: with another one the run
    uses the JIT (which compiles for that setting)."""
    monkeypatch.setenv("GRANFLOW_AOT", "1")
    sim, _ = kernels_and_arguments(built)
    assert ahead.load(sim.kernels.__name__, lambda: None) is not None
    # a setting nothing was built for (only hashed here: nothing is compiled for it); not
    # "generic", which make test-portable runs with and may have built
    monkeypatch.setenv("NUMBA_CPU_NAME", f"no-such-cpu-{uuid.uuid4().hex}")
    assert ahead.load(sim.kernels.__name__, lambda: None) is None
    monkeypatch.setenv("GRANFLOW_AOT", "0")
    assert ahead.load(sim.kernels.__name__, lambda: None) is None


def test_other_kernels_come_from_the_jit_module(built, monkeypatch):
    monkeypatch.setenv("GRANFLOW_AOT", "1")
    sim, _ = kernels_and_arguments(built)
    kernels = sim.kernels
    assert isinstance(kernels, AheadKernels)
    assert kernels.near_boundaries is kernels.jit().near_boundaries
    assert kernels.__name__ == kernels.jit().__name__
    with pytest.raises(AttributeError):
        kernels.__no_such_thing__  # noqa: B018


def test_without_a_c_compiler_nothing_is_built_and_the_reason_is_given(
    built, monkeypatch, tmp_path
):
    """numba's ahead-of-time compiler needs a C compiler; where there is none the build stops
    at once with numba's reason, writes nothing, and the runs keep the JIT."""
    from granflow_dem import specialise

    monkeypatch.setenv("GRANFLOW_AOT", "0")
    sim, _ = kernels_and_arguments(built)
    sim.advance(1)  # (the JIT's signatures, which a build exports)
    monkeypatch.setenv("GRANFLOW_AOT", "1")
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    monkeypatch.setattr(ahead, "folder", lambda: tmp_path / "built")
    with pytest.raises(ahead.Unavailable, match="compiler") as why:
        specialise.build_ahead_of_time(sim.kernels, sim.flags)
    assert "\n" not in str(why.value)
    assert list((tmp_path / "built").glob("*.json")) == []
    assert ahead.load(sim.kernels.__name__, lambda: None) is None


def test_a_kernel_built_ahead_of_time_lets_other_threads_run(built, monkeypatch):
    """As the JIT's kernels (``nogil``), the build releases the GIL while it steps, so two
    runs in threads of one process (a Dask worker's) step side by side. This thread keeps
    running while another takes 100 000 steps in one kernel call: the longest it waits
    between two of its iterations is a small part of the call (a held GIL would stop it for
    the whole call)."""
    import threading
    import time

    monkeypatch.setenv("GRANFLOW_AOT", "1")
    sim, _ = kernels_and_arguments(built)
    assert isinstance(sim.kernels, AheadKernels)
    sim.advance(1)
    stepper = threading.Thread(target=sim.advance, args=(100_000,))
    longest = 0.0
    start = last = time.perf_counter()
    stepper.start()
    while stepper.is_alive():
        now = time.perf_counter()
        longest = max(longest, now - last)
        last = now
    stepper.join()
    took = time.perf_counter() - start
    assert sim.state.step == 100_001
    assert longest < 0.25 * took, (longest, took)
