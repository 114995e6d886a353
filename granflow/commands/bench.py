"""`granflow bench`: what accuracy costs in time (issue 6)."""

from __future__ import annotations

import json
import platform
from pathlib import Path

import click

from granflow.atomic import check_output_dir
from granflow.commands._common import console, progress_bar, stdout


@click.command("bench")
@click.argument("knobs", nargs=-1)
@click.option("--quick", is_flag=True, help="A short smoke run (under 2 minutes); checks shapes.")
@click.option(
    "-o", "--output", type=click.Path(path_type=Path), default=None,
    help="Directory for bench.json and the error-versus-time plots (PNG and PDF).",
)  # fmt: skip
@click.option("--list", "list_only", is_flag=True, help="List the knobs and exit.")
@click.option("--json", "as_json", is_flag=True, help="Print the record as JSON on stdout.")
def command(knobs, quick, output, list_only, as_json):
    """Measure error against wall time for every numerical knob (or the KNOBS named).

    Each knob is measured at several settings; the table shows the error against a reference,
    the time it costs and the cost relative to the default. Curves that must be monotone are
    checked, and a violation is an error (exit 1).
    """
    from granflow import bench
    from granflow.bench import report
    from granflow.errors import GranflowError

    if output is not None:
        check_output_dir(output)
    installed = bench.load_knobs()
    if list_only:
        for name, knob in sorted(installed.items()):
            stdout.print(f"{name:24s} {knob.description} (default {knob.default:g})")
        return
    with progress_bar("bench") as progress:
        results = bench.run(knobs, quick=quick, progress=progress)
    meta = {
        "quick": quick,
        "machine": platform.machine(),
        "processor": platform.processor(),
        "python": platform.python_version(),
    }
    if as_json:
        click.echo(json.dumps({"meta": meta, "knobs": [r.to_json() for r in results]}, indent=2))
    else:
        for result in results:
            stdout.print(report.table(result))
            for note in result.notes:
                stdout.print(f"  note: {note}")
    if output is not None:
        output.mkdir(parents=True, exist_ok=True)
        report.write_record(output / "bench.json", results, meta)
        for result in results:
            report.plot(output / result.knob, result)
        console.print(f"wrote {output / 'bench.json'} and {len(results)} plots")
    problems = [
        p for r in results for p in bench.monotonicity_violations(r, installed[r.knob].slack)
    ]
    if problems:
        raise GranflowError("curves that must be monotone are not:\n  " + "\n  ".join(problems))
