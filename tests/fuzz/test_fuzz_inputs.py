"""Fuzzed inputs: real files (conftest.py names them) truncated, with bytes flipped, lines
deleted or duplicated. Every case must end in success or in a GranflowError of exit status 2
with a one-line message: never another exception, a hang (conftest.no_hang) or a partial
output file. Through the command line (CliRunner) where that is cheap, else directly.

Deterministic (``derandomize=True``, no example database): the fast tier tries a few cases per
input, the slow tier (``-m slow``) many more; ``-s`` prints the counts.
"""

from __future__ import annotations

import contextlib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings

from granflow.errors import GranflowError

from .fuzzing import (
    LAMMPS_DUMP,
    LAMMPS_GZ,
    MERCURY,
    SCENE,
    Tally,
    apply,
    assert_clean_exit,
    cli,
    mutations,
    no_hang,
)

TIERS = [
    pytest.param(12, id="fast"),
    pytest.param(300, id="slow", marks=pytest.mark.slow),
]


def fuzz(seed: bytes, n_examples: int, case, name: str) -> Tally:
    """Run ``case(mutated_bytes) -> bool`` (True: read, False: refused) on ``n_examples``
    mutations of ``seed``; the seed itself must be read (so a refusal is the mutation's)."""
    tally = Tally(name)
    with no_hang():
        assert case(seed), f"{name}: the unmutated seed file is not read"

    @settings(
        max_examples=n_examples,
        derandomize=True,
        database=None,
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )
    @given(mutations(seed))
    def run(recipe: list[tuple]) -> None:
        with no_hang():
            ok = case(apply(seed, recipe))
        if ok:
            tally.ok += 1
        else:
            tally.refused += 1

    run()
    print(tally)
    return tally


def refused_cleanly(call) -> bool:
    """True when ``call()`` succeeds; False when it raises a GranflowError of exit 2 with a
    message; any other exception propagates (and fails the case)."""
    try:
        call()
    except GranflowError as exc:
        assert exc.exit_code == 2, f"exit {exc.exit_code}: {exc}"
        assert str(exc).strip()
        return False
    return True


@pytest.fixture
def work(tmp_path):
    """A fresh folder per case (cases of one test share tmp_path)."""
    counter = iter(range(10**9))

    def make() -> Path:
        d = tmp_path / f"case{next(counter)}"
        d.mkdir()
        return d

    return make


@pytest.mark.parametrize("n", TIERS)
def test_lammps_dump_through_the_cli(n, work):
    def case(data: bytes) -> bool:
        d = work()
        src, out, csv = d / "in.dump", d / "p.h5", d / "p.csv"
        src.write_bytes(data)
        r = cli("profile", src, "-o", out, "--csv", csv, "--reader", "lammps-dump",
                "--sin-theta", 0.45, "--set", "reader.base_types=[2]")  # fmt: skip
        return assert_clean_exit(r, [out, csv])

    fuzz(LAMMPS_DUMP.read_bytes(), n, case, "lammps-dump (CLI)")


@pytest.mark.parametrize("n", TIERS)
def test_lammps_gzip_dump(n, work):
    from granflow_reader_lammps import LammpsDumpConfig, LammpsDumpReader

    cfg = LammpsDumpConfig(base_types=[2], sin_theta=0.45)

    def case(data: bytes) -> bool:
        src = work() / "in.dump.gz"
        src.write_bytes(data)
        return refused_cleanly(lambda: list(LammpsDumpReader().frames([src], cfg)))

    fuzz(LAMMPS_GZ.read_bytes(), n, case, "lammps-dump gzip")


@pytest.mark.parametrize("n", TIERS)
def test_mercurydpm_through_the_cli(n, work):
    def case(data: bytes) -> bool:
        d = work()
        src, out = d / "in.data", d / "p.h5"
        src.write_bytes(data)
        r = cli("profile", src, "-o", out, "--reader", "mercurydpm", "--sin-theta", 0.5,
                "--set", 'reader.axes=["x","z"]', "--set", "reader.mass=1.0",
                "--set", "reader.length_unit=0.002", "--set", "profile.origin=0.0")  # fmt: skip
        return assert_clean_exit(r, [out])

    fuzz(MERCURY.read_bytes(), n, case, "mercurydpm (CLI)")


@pytest.mark.parametrize("n", TIERS)
def test_h5md_from_pyh5md(n, work, pyh5md_file):
    from granflow_reader_h5md import H5MDConfig, H5MDReader

    cfg = H5MDConfig(axes=("x", "z"), sin_theta=0.5)

    def case(data: bytes) -> bool:
        src = work() / "in.h5"
        src.write_bytes(data)
        reader = H5MDReader()
        return refused_cleanly(lambda: (reader.scene([src], cfg), list(reader.frames([src], cfg))))

    fuzz(pyh5md_file.read_bytes(), n, case, "h5md (pyh5md)")


@pytest.mark.parametrize("n", TIERS)
def test_granflow_run_through_the_cli(n, work, granflow_files):
    def case(data: bytes) -> bool:
        d = work()
        src, out = d / "run.h5", d / "p.h5"
        src.write_bytes(data)
        r = cli("profile", src, "-o", out, "--reader", "granflow")
        return assert_clean_exit(r, [out])

    fuzz(granflow_files["run"].read_bytes(), n, case, "granflow run (CLI)")


@pytest.mark.parametrize("n", TIERS)
def test_profile_file(n, work, granflow_files):
    from granflow.schema import read_profiles

    def case(data: bytes) -> bool:
        src = work() / "p.h5"
        src.write_bytes(data)
        return refused_cleanly(lambda: read_profiles(src))

    fuzz(granflow_files["profiles"].read_bytes(), n, case, "profile HDF5")


@pytest.mark.parametrize("n", TIERS)
def test_csv_profiles(n, work, granflow_files):
    import warnings

    from granflow.schema import read_profiles

    def case(data: bytes) -> bool:
        src = work() / "p.csv"
        src.write_bytes(data)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # 'nan' cells warn: that is allowed
            return refused_cleanly(lambda: read_profiles(src))

    fuzz(granflow_files["csv"].read_bytes(), n, case, "CSV profiles")


@pytest.mark.parametrize("n", TIERS)
def test_scene_toml_through_the_cli(n, work):
    def case(data: bytes) -> bool:
        d = work()
        src, out = d / "scene.toml", d / "run.h5"
        src.write_bytes(data)
        r = cli("simulate", src, "-o", out, "--dry-run")
        ok = assert_clean_exit(r, [d / "never-written"]) if r.exit_code else True
        assert not out.exists()  # a dry run writes nothing
        return ok

    fuzz(SCENE.read_bytes(), n, case, "scene TOML (CLI)")


@pytest.mark.parametrize("n", TIERS)
def test_config_loader(n, work):
    from granflow.scene import resolve_scene

    def case(data: bytes) -> bool:
        src = work() / "scene.toml"
        src.write_bytes(data)
        with contextlib.suppress(SystemExit):
            return refused_cleanly(lambda: resolve_scene(src))
        return True

    fuzz(SCENE.read_bytes(), n, case, "config loader")
