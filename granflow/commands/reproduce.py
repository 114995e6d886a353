"""`granflow reproduce [-o results/] [--quick] [--force]`: the paper end to end (issue 7)."""

from __future__ import annotations

import signal
from pathlib import Path

import click

from granflow.atomic import check_output_dir
from granflow.commands._common import (
    config_options,
    console,
    dry_run_exit,
    exit_if_signalled,
    held_signals,
    progress_bar,
    stdout,
)


@click.command("reproduce")
@click.option(
    "-o", "--output", type=click.Path(path_type=Path), default=Path("results"),
    show_default=True, help="Directory for the run, profiles, figures and the report.",
)  # fmt: skip
@click.option(
    "--quick", is_flag=True,
    help="The documented shorter preset (a few minutes on 2 cores) instead of the full one.",
)  # fmt: skip
@click.option(
    "--force", is_flag=True, help="Redo every stage, even those whose inputs are unchanged."
)
@config_options
def command(output: Path, quick: bool, force: bool, overrides, dry_run: bool):
    """Simulate the MN01 scene, profile it, fit density, Navier–Stokes and micropolar, and write
    results/report.md, report.html and summary.json beside the paper's numbers.

    Finished stages are reused (cached by a hash of their inputs) unless --force; an
    unfinished simulation is resumed from its checkpoint.
    """
    from granflow.reproduce.pipeline import (
        preset_path,
        preset_plan,
        resolve_preset,
        run_pipeline,
    )

    preset = "quick" if quick else "paper"
    check_output_dir(output)
    if dry_run:
        scene = resolve_preset(preset, overrides)
        plan = [f"preset {preset}: {preset_path(preset)}", *preset_plan(preset, scene)]
        plan += [
            f"simulate -> {output / 'run.h5'} (profiles on the fly, resumed if unfinished)",
            f"profiles -> {output / 'profiles.h5'}, {output / 'profiles.csv'}",
            "fit density, navier-stokes, micropolar (+ kinetic estimates); figures -> "
            f"{output / 'figures'}",
            f"report -> {output / 'report.md'}, report.html, summary.json",
        ]
        dry_run_exit(scene.resolved, plan)
    from granflow.driver import RunInterrupted

    with held_signals() as stop:
        try:
            with progress_bar("reproduce") as progress:
                outcome = run_pipeline(
                    output,
                    preset=preset,
                    overrides=overrides,
                    force=force,
                    progress=progress,
                    stop=stop,
                )
        except RunInterrupted as exc:
            console.print(interrupted_line(exc, output), highlight=False, markup=False)
            raise SystemExit(exc.exit_code) from None
        report_outcome(outcome, quick)
        exit_if_signalled(stop, f"every stage had finished; the results are in {output}")


def interrupted_line(exc, output: Path) -> str:
    """The one line of an interrupted reproduce: where it stopped, and how to go on."""
    name = signal.Signals(exc.signum).name
    if exc.complete:
        return (
            f"interrupted by {name} as the simulation ended: {output / 'run.h5'} is complete; "
            "run the same command again for the other stages"
        )
    if not exc.resumable:  # between two stages, or before the simulation began
        return str(exc)
    return (
        f"interrupted by {name} at t = {exc.summary['time']:.6g} of the simulation: "
        f"{output / 'run.h5'} holds it with a checkpoint; run the same command again to continue"
    )


def report_outcome(outcome, quick: bool) -> None:
    for name, s in outcome.stages.items():
        state = "reused" if s["reused"] else f"{s['seconds']:.1f} s"
        console.print(f"stage {name}: {state}", highlight=False)
    s = outcome.summary
    for key in ("h", "T", "alpha", "beta", "alpha_over_beta", "mu_over_rho0", "domega0"):
        e = s[key]
        status = e.get("status") or "determined"
        if e["ours"] is None:
            ours = "not determined"
        elif e["stderr"] is None:
            ours = f"{e['ours']:.4g} ± ∞ ({status})"
        else:
            ours = f"{e['ours']:.4g} ± {e['stderr']:.2g}"
            if status != "determined":
                limit = " ".join(
                    t for t in (
                        f"> {e['lower_95']:.3g}" if e.get("lower_95") is not None else "",
                        f"< {e['upper_95']:.3g}" if e.get("upper_95") is not None else "",
                    ) if t
                )  # fmt: skip
                ours += f" ({status}{', 95 % ' + limit if limit else ''})"
        stdout.print(f"{key:16s} ours {ours:40s} paper {e['paper']:.3g}")
    console.print(f"wrote {', '.join(str(f) for f in outcome.files)}", highlight=False)
    if quick:
        console.print(
            "this was the quick preset; the full reproduction: granflow reproduce -o results",
            highlight=False,
        )
