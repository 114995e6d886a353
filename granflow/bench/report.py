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


#: run-to-run spread of a timing on these shared machines (docs/accuracy.md: ±20 %)
TIME_NOISE = 0.2


def _setting_text(row) -> str:
    """The setting as it ran: a requested setting that was clipped says so ("500 → 150")."""
    used = row.extra.get("setting_used") if isinstance(row.extra, dict) else None
    if used is not None and used != row.setting:
        return f"{row.setting:g} → {used:g}"
    return f"{row.setting:g}"


def times_within_noise(rows) -> bool:
    """All settings cost the same within the machine's noise: each timing may be ±20 % off,
    so two of them can differ by (1.2/0.8) = 1.5x for no reason but the load."""
    t = [r.seconds for r in rows]
    return max(t) <= min(t) * (1.0 + TIME_NOISE) / (1.0 - TIME_NOISE)


def _axis(ax, which: str, values) -> None:
    """Log scale where the values span a factor 2.5 or more (power laws stay straight lines);
    else linear with plain labels (a log axis over a range of 10 % labels every minor tick into
    an unreadable band)."""
    from matplotlib.ticker import FormatStrFormatter, MaxNLocator

    v = [x for x in values if x > 0]
    axis = ax.xaxis if which == "x" else ax.yaxis
    if v and max(v) / min(v) >= 2.5:
        (ax.set_xscale if which == "x" else ax.set_yscale)("log")
        return
    axis.set_major_locator(MaxNLocator(5))
    axis.set_major_formatter(FormatStrFormatter("%.3g"))


def turns_back(rows) -> bool:
    """In setting order, the time goes back somewhere by less than the machine's noise: a line
    through the points would double back on itself for no real reason."""
    t = [r.seconds for r in sorted(rows, key=lambda r: r.setting)]
    noise = (1.0 + TIME_NOISE) / (1.0 - TIME_NOISE)
    pairs = list(zip(t, t[1:], strict=False))
    ups = any(b > a for a, b in pairs)
    return ups and any(b < a <= b * noise for a, b in pairs)


def plot(path_stem: str | Path, result: KnobResult) -> list[Path]:
    """Error against time (log-log), the default marked; PNG and PDF.

    Where every setting costs the same within the machine's noise (each time ±20 %), the error
    is drawn against the setting instead, and the figure says so; where the times of neighbouring
    settings go back and forth within the noise, the points are not joined into a curve that
    turns back. A setting clipped to what the run holds is labelled "requested → used"."""
    import textwrap

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = sorted(result.rows, key=lambda r: r.setting)
    fig, ax = plt.subplots(figsize=(5.4, 4.0), layout="constrained")
    # an exact zero (bitwise-equal trajectories) is drawn at 1e-17, below double round-off
    ys = [max(r.error, 1e-17) for r in rows]
    exact = all(r.error == 0 for r in rows)
    flat = times_within_noise(rows)
    if flat:
        xs = [r.setting for r in rows]
        _axis(ax, "x", xs)
        _axis(ax, "y", ys)
        ax.plot(xs, ys, "o-", color="C0")
        lo, hi = min(r.seconds for r in rows), max(r.seconds for r in rows)
        ax.set_xlabel(result.setting_label)
        note = (
            f"every setting costs {lo:.3g} … {hi:.3g} ({result.time_label}): equal within the "
            f"machine's noise (each time ±{TIME_NOISE:.0%}), so the error is drawn against the "
            "setting"
        )
    else:
        xs = [r.seconds for r in rows]
        _axis(ax, "x", xs)
        _axis(ax, "y", ys)
        back = turns_back(rows)
        ax.plot(xs, ys, "o" if back else "o-", color="C0")
        ax.set_xlabel(result.time_label)
        note = (
            f"points not joined: neighbouring settings' times differ by less than the "
            f"machine's noise (±{TIME_NOISE:.0%})"
            if back
            else ""
        )
    for r, x, y in zip(rows, xs, ys, strict=True):
        ax.annotate(_setting_text(r), (x, y), textcoords="offset points", xytext=(4, 4),
                    fontsize=8)  # fmt: skip
    d = result.default_row
    if d is not None:
        dx = d.setting if flat else d.seconds
        ax.plot([dx], [max(d.error, 1e-17)], "*", ms=14, color="C3",
                label=f"default ({_setting_text(d)})")  # fmt: skip
        ax.legend(loc="best", fontsize=8)
    if exact:  # nothing to scale: a log axis around the 1e-17 floor, and say why
        ax.set_yscale("log")
        ax.set_ylim(1e-19, 1e-15)
        zero = "the error is exactly 0 for every setting (drawn at 1e-17)"
        note = f"{zero}; {note}" if note else zero
    ax.set_ylabel(result.error_label, fontsize=9)
    ax.set_title("\n".join(textwrap.wrap(result.description, 60)), fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    if note:
        # keep the bottom strip for the note: constrained layout lays the axes out above it
        fig.get_layout_engine().set(rect=(0.0, 0.07, 1.0, 0.93))
        fig.text(0.01, 0.005, "\n".join(textwrap.wrap(note, 95)), fontsize=6.5, color="0.3",
                 va="bottom")  # fmt: skip
    from granflow.figures import write_formats

    out = write_formats(fig, Path(path_stem), dpi=120)
    plt.close(fig)
    return out
