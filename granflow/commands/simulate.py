"""`granflow simulate SCENE.toml -o run.h5 [--resume run.h5]`: run a scene with an engine (issue 3).

Scene file layout (docs/dem.md): ``[engine]`` with ``kind`` (the engine plugin, e.g. "dem")
and that engine's settings; ``[run]`` (t_end, frame_interval, observable_interval, seed);
optional ``[profile]`` (on-the-fly layer profiles: sample_interval and the profile settings).
The run itself is the core's run driver (granflow.driver), whichever the engine.
"""

from __future__ import annotations

from pathlib import Path

import click

from granflow.atomic import check_output_file
from granflow.commands._common import config_options, console, dry_run_exit, progress_bar


@click.command("simulate")
@click.argument("scene", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "-o",
    "--output",
    required=True,
    type=click.Path(dir_okay=False, path_type=Path),
    help="output file (H5MD trajectory, observables, profiles, checkpoint)",
)
@click.option(
    "--resume",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="continue the run in this file (from its checkpoint) up to run.t_end",
)
@click.option(
    "--engine",
    "engine_name",
    default=None,
    metavar="NAME",
    help="engine plugin to run the scene with (overrides engine.kind, e.g. --engine lammps)",
)
@config_options
def command(
    scene: Path,
    output: Path,
    resume: Path | None,
    engine_name: str | None,
    overrides,
    dry_run: bool,
):
    """Run SCENE.toml with its engine plugin and write a trajectory / profiles to OUTPUT."""
    from granflow import pipeline
    from granflow.driver import RunInterrupted, plan
    from granflow.scene import resolve_scene

    if engine_name is not None:  # last, so it wins over a --set engine.kind=...
        overrides = (*overrides, f"engine.kind={engine_name}")
    resolved = resolve_scene(scene, overrides)
    check_output_file(output)
    if dry_run:
        lines = plan(resolved.engine_cls(), resolved.engine_cfg, resolved.run, resolved.profile)
        lines.append(f"write {output}" + (f" continuing {resume}" if resume else ""))
        dry_run_exit(resolved.resolved, lines)
    try:
        with progress_bar("simulate") as progress:
            summary = pipeline.simulate(resolved, output, resume=resume, progress=progress)
    except RunInterrupted as exc:
        if exc.resumable:
            console.print(
                f"interrupted at t = {exc.summary['time']:.6g}: {output} is complete up to there "
                f"and holds a checkpoint; continue with: granflow simulate {scene} -o {output} "
                f"--resume {output}"
            )
        else:
            console.print(str(exc))
        raise SystemExit(exc.exit_code) from None
    console.print(
        f"wrote {output}: {summary['steps']} steps to t = {summary['time']:.6g} in "
        f"{summary['wall_s']:.3g} s ({summary['steps_per_s']:.4g} steps/s), seed {summary['seed']}"
    )
