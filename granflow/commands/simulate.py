"""`granflow simulate SCENE.toml -o run.h5 [--resume run.h5]`: run a scene with an engine (issue 3).

Scene file layout (docs/dem.md): ``[engine]`` with ``kind`` (the engine plugin, e.g. "dem")
and that engine's settings; ``[run]`` (t_end, frame_interval, observable_interval, seed);
optional ``[profile]`` (on-the-fly layer profiles: sample_interval and the profile settings).
The run itself is the core's run driver (granflow.driver), whichever the engine.
"""

from __future__ import annotations

import signal
from pathlib import Path

import click

from granflow.atomic import check_output_file
from granflow.commands._common import (
    config_options,
    console,
    dry_run_exit,
    exit_if_signalled,
    held_signals,
    progress_bar,
)


@click.command("simulate")
@click.argument("scene", type=click.Path(dir_okay=False, path_type=Path))
@click.option(
    "-o",
    "--output",
    required=True,
    type=click.Path(path_type=Path),  # checked by check_output_file: one line, exit 2
    help="output file (H5MD trajectory, observables, profiles, checkpoint)",
)
@click.option(
    "--resume",
    type=click.Path(path_type=Path),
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
    """Run SCENE.toml with its engine plugin and write a trajectory / profiles to OUTPUT.

    Ctrl-C or SIGTERM stops the run at the end of its current chunk of steps: OUTPUT then
    holds the run up to there with a checkpoint, and the line printed says how to continue
    it (--resume OUTPUT). A --resume of a run that is complete to run.t_end does nothing."""
    from granflow import pipeline
    from granflow.driver import RunInterrupted, plan
    from granflow.scene import resolve_scene

    with held_signals() as stop:
        hint = resume_hint(scene, output, overrides, engine_name)
        if engine_name is not None:  # last, so it wins over a --set engine.kind=...
            overrides = (*overrides, f"engine.kind={engine_name}")
        resolved = resolve_scene(scene, overrides)
        check_output_file(output)
        if dry_run:
            lines = plan(
                resolved.engine_cls(), resolved.engine_cfg, resolved.run, resolved.profile,
                source=resolved.source,
            )  # fmt: skip
            lines.append(f"write {output}" + (f" continuing {resume}" if resume else ""))
            dry_run_exit(resolved.resolved, lines)
        try:
            with progress_bar("simulate") as progress:
                summary = pipeline.simulate(resolved, output, resume=resume, progress=progress)
        except RunInterrupted as exc:
            message = str(exc)
            if exc.resumable:
                message = (
                    f"interrupted by {signal.Signals(exc.signum).name} at t = "
                    f"{exc.summary['time']:.6g}: {output} "
                    f"holds the run up to there and a checkpoint; continue with: {hint}"
                )
            console.plain(message)
            raise SystemExit(exc.exit_code) from None
        finished = f"the run had finished; {output} is complete"
        exit_if_signalled(stop, finished)  # (then this line instead of the usual one)
        if summary.get("already_complete"):
            console.plain(
                f"{resume} is complete to t = {summary['time']:.6g} (run.t_end): nothing to "
                "do, nothing written; raise run.t_end to continue it"
            )
        else:
            console.plain(
                f"wrote {output}: {summary['steps']} steps to t = {summary['time']:.6g} in "
                f"{summary['wall_s']:.3g} s ({summary['steps_per_s']:.4g} steps/s), seed "
                f"{summary['seed']}"
            )
        exit_if_signalled(stop, finished)


def resume_hint(scene: Path, output: Path, overrides, engine_name: str | None) -> str:
    """The command that continues an interrupted run: this one, with ``--resume OUTPUT``,
    the same ``--set`` overrides and engine, quoted for a POSIX shell."""
    import shlex

    words = ["granflow", "simulate", str(scene), "-o", str(output), "--resume", str(output)]
    for override in overrides:
        words += ["--set", override]
    if engine_name is not None:
        words += ["--engine", engine_name]
    return shlex.join(words)
