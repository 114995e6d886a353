"""Tiny scenes and a real two-worker ``dask.distributed`` cluster for the sweep tests.

The scenes are MN01 shrunk: N = 45 disks on a periodic slope L = 30, k_n = 2000 (t_c ~ 0.05,
dt ~ 2.5e-3 at n_c = 20), t_end = 20 tau: a run takes about a second once the kernels are
compiled (they are cached on disk, so only the suite's first run compiles them)."""

from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

TINY_SCENE = textwrap.dedent(
    """\
    [engine]
    kind = "dem"
    effects = ["gravity", "normal_contact", "tangential_friction", "rotation", "bumpy_base",
               "periodic_x"]
    [engine.domain]
    length = 30.0
    height = 20.0
    [engine.gravity]
    sin_theta = 0.45
    [engine.particles]
    count = 45
    packing = 0.3
    velocity_std = 0.5
    [engine.contact]
    e_n = 0.7
    k_n = 2000.0
    [engine.numerics]
    steps_per_contact = 20
    [run]
    t_end = 20.0
    frame_interval = 0.0
    observable_interval = 1.0
    seed = 1
    [profile]
    sample_interval = 0.25
    y_min = -0.5
    t_start = 5.0
    t_end = 20.0
    """
)


@pytest.fixture
def make_sweep(tmp_path):
    """``make_sweep(body)``: a sweep file over the tiny scene (written beside it)."""

    def make(body: str, scene: str = TINY_SCENE, name: str = "sweep.toml") -> Path:
        (tmp_path / "scene.toml").write_text(scene)
        path = tmp_path / name
        path.write_text('scene = "scene.toml"\n' + textwrap.dedent(body))
        return path

    return make


@pytest.fixture(scope="session")
def dask_client():
    """Two single-threaded worker processes, as the sweep's local default uses."""
    distributed = pytest.importorskip("distributed")
    with (
        distributed.LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0",
            silence_logs=40,
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        yield client


@pytest.fixture
def cli():
    """The sweep command inside granflow's click group (errors -> messages and exit codes)."""
    import click

    from granflow.cli import GranflowGroup
    from granflow.commands.sweep import command

    @click.group(cls=GranflowGroup)
    @click.pass_context
    def group(ctx):
        ctx.ensure_object(dict)
        ctx.obj["verbosity"] = -1

    group.add_command(command)
    return group


@pytest.fixture(scope="session")
def tiny_scene() -> str:
    return TINY_SCENE
