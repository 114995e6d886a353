"""Tables, records and error-versus-time plots of bench results."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

from granflow.atomic import atomic_output
from granflow.bench.framework import KnobResult


def table(result: KnobResult):
    """A rich table: setting, error, time, cost relative to the default."""
    from rich.table import Table

    t = Table(title=f"{result.knob}: {result.description}", title_justify="left")
    t.add_column(result.setting_label, justify="right")
    t.add_column(result.error_label, justify="right")
    t.add_column(result.time_label, justify="right")
    t.add_column("cost vs default", justify="right")
    for row in sorted(result.rows, key=lambda r: r.setting):
        mark = " (default)" if row.setting == result.default else ""
        t.add_row(
            f"{row.setting:g}{mark}",
            f"{row.error:.3e}",
            f"{row.seconds:.3e}",
            f"{result.relative_cost(row):.2f}x",
        )
    return t


def write_record(path: str | Path, results: Sequence[KnobResult], meta: dict) -> None:
    record = {"meta": meta, "knobs": [r.to_json() for r in results]}
    with atomic_output(path) as tmp:
        tmp.write_text(json.dumps(record, indent=2, allow_nan=True) + "\n")


def plot(path_stem: str | Path, result: KnobResult) -> list[Path]:
    """Log-log error against time, the default marked; PNG and PDF."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = sorted(result.rows, key=lambda r: r.setting)
    fig, ax = plt.subplots(figsize=(5.0, 3.8), layout="constrained")
    xs = [r.seconds for r in rows]
    # an exact zero (bitwise-equal trajectories) is drawn at 1e-17, below double round-off
    ys = [max(r.error, 1e-17) for r in rows]
    ax.loglog(xs, ys, "o-", color="C0")
    for r, x, y in zip(rows, xs, ys, strict=True):
        ax.annotate(f"{r.setting:g}", (x, y), textcoords="offset points", xytext=(4, 4), fontsize=8)
    d = result.default_row
    if d is not None:
        ax.loglog([d.seconds], [max(d.error, 1e-17)], "*", ms=14, color="C3", label="default")
        ax.legend(loc="best")
    ax.set_xlabel(result.time_label)
    ax.set_ylabel(result.error_label)
    ax.set_title(f"{result.knob} ({result.setting_label})", fontsize=10)
    ax.grid(True, which="both", alpha=0.3)
    stem = Path(path_stem)
    out = []
    for ext in ("png", "pdf"):
        target = stem.with_suffix(f".{ext}")
        with atomic_output(target) as tmp:
            fig.savefig(tmp, format=ext, dpi=120)
        out.append(target)
    plt.close(fig)
    return out
