"""Gather a sweep into one HDF5 file (the profile schema with a sweep dimension, schema 1.1)
and a summary CSV. Layout (docs/sweep.md)::

    /                     attrs schema="granflow.sweep", schema_version="1.1", granflow_version
    /provenance           attrs: as in every granflow file (the resolved sweep file as config)
    /sweep                attrs combine, axes (JSON list of key paths), n_runs, sweep_file,
                          base_scene
    /sweep/index          (R,) int64, dimension scale "run"
    /sweep/values/<key>   (R,) the axis value of each run (float64, int64 or string)
    /sweep/status         (R,) "ok" | "failed";  stage, error, key: (R,) strings
    /sweep/summary/<q>/{value,stderr,status}   (R,) h, T, u_mean, alpha, beta,
                          mu_over_rho0_<model>; status: determined | at a bound | undetermined
    /runs/<index>         a full profile root (schema 1.1) per run that produced profiles
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from granflow.atomic import atomic_output
from granflow.data import ProfileSet
from granflow.errors import InputFileError
from granflow.schema import SCHEMA_VERSION
from granflow.sweep.quantities import QUANTITIES, quantities, statuses

SWEEP_SCHEMA = "granflow.sweep"
SWEEP_SCHEMA_VERSION = SCHEMA_VERSION


def _axis_array(values: list[Any]):
    """float64 / int64 for numbers, strings otherwise (tables and lists JSON-encoded)."""
    if all(isinstance(v, bool) for v in values):
        return np.array([str(v).lower() for v in values], dtype=object), True
    if all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return np.array(values, dtype=np.int64), False
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        return np.array(values, dtype=np.float64), False
    return np.array(
        [v if isinstance(v, str) else json.dumps(v) for v in values], dtype=object
    ), True


def _strings(group, name: str, items: list[str], long_name: str, scale=None):
    import h5py

    ds = group.create_dataset(name, data=np.array(items, dtype=object), dtype=h5py.string_dtype())
    ds.attrs["long_name"] = long_name
    if scale is not None:
        ds.dims[0].attach_scale(scale)
    return ds


def run_profiles(plan, outcome) -> dict[int, ProfileSet]:
    """The profile set (with fits) of every run that has a result file."""
    from granflow.schema import read_profiles

    out = {}
    for run in plan.valid_runs():
        path = Path(run.task.result_path)
        if path.is_file() and outcome.records[run.index]["stage"] not in ("config", "dask"):
            out[run.index] = read_profiles(path)
    return out


def write_sweep_file(path: Path, plan, outcome, profiles: dict[int, ProfileSet]) -> None:
    """Write the gathered file atomically."""
    import h5py

    from granflow import __version__
    from granflow.config import to_toml
    from granflow.provenance import collect
    from granflow.schema import write_profile_root, write_provenance

    records = outcome.records
    n = len(records)
    summary = {i: quantities(ps) for i, ps in profiles.items()}
    status = {i: statuses(ps) for i, ps in profiles.items()}
    with atomic_output(path) as tmp, h5py.File(tmp, "w") as f:
        f.attrs["schema"] = SWEEP_SCHEMA
        f.attrs["schema_version"] = SWEEP_SCHEMA_VERSION
        f.attrs["granflow_version"] = __version__
        write_provenance(f.create_group("provenance"), collect(config_toml=to_toml(plan.resolved)))
        sw = f.create_group("sweep")
        sw.attrs["combine"] = plan.sweep.combine
        sw.attrs["axes"] = json.dumps(list(plan.axes))
        sw.attrs["n_runs"] = n
        sw.attrs["sweep_file"] = str(plan.sweep_path)
        sw.attrs["base_scene"] = plan.base_source
        index = sw.create_dataset("index", data=np.arange(n, dtype=np.int64))
        index.attrs["long_name"] = "run index"
        index.make_scale("run")
        values = sw.create_group("values")
        for key in plan.axes:
            arr, is_text = _axis_array([run.values[key] for run in plan.runs])
            if is_text:
                ds = _strings(values, key, list(arr), f"axis {key}", index)
            else:
                ds = values.create_dataset(key, data=arr)
                ds.attrs["long_name"] = f"axis {key}"
                ds.dims[0].attach_scale(index)
        _strings(sw, "status", [r["status"] for r in records], "ok or failed", index)
        _strings(sw, "stage", [r["stage"] for r in records], "stage reached or failed", index)
        _strings(sw, "error", [r["error"] for r in records], "error message ('' if none)", index)
        _strings(sw, "key", [r.get("key", "") for r in records], "content hash of the run", index)
        sg = sw.create_group("summary")
        for q in QUANTITIES:
            g = sg.create_group(q.name)
            g.attrs["units"] = q.units
            g.attrs["long_name"] = q.long_name
            for part, k in (("value", 0), ("stderr", 1)):
                data = np.array(
                    [summary.get(i, {}).get(q.name, (math.nan, math.nan))[k] for i in range(n)]
                )
                ds = g.create_dataset(part, data=data)
                ds.attrs["units"] = q.units
                ds.dims[0].attach_scale(index)
            _strings(
                g,
                "status",
                [status.get(i, {}).get(q.name, "") for i in range(n)],
                "determined, at a bound, undetermined or fixed ('' where missing)",
                index,
            )
        runs = f.create_group("runs", track_order=True)
        for i in sorted(profiles):
            g = runs.create_group(str(i))
            write_profile_root(g, profiles[i])
            g.attrs["schema_version"] = SWEEP_SCHEMA_VERSION
            g.attrs["sweep_index"] = i
            g.attrs["sweep_key"] = records[i].get("key", "")
            g.attrs["sweep_status"] = records[i]["status"]
            g.attrs["sweep_error"] = records[i]["error"]
            g.attrs["sweep_values"] = json.dumps(plan.runs[i].values)


def summary_csv_text(plan, outcome, profiles: dict[int, ProfileSet]) -> str:
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    header = ["index", *plan.axes, "status"]
    for q in QUANTITIES:
        header += [q.name, f"{q.name}_err", f"{q.name}_status"]
    w.writerow(header)
    for run, record in zip(plan.runs, outcome.records, strict=True):
        ps = profiles.get(run.index)
        qs = quantities(ps) if ps is not None else {}
        st = statuses(ps) if ps is not None else {}
        row = [run.index, *(run.values[k] for k in plan.axes), record["status"]]
        for q in QUANTITIES:
            v, e = qs.get(q.name, (math.nan, math.nan))
            row += [
                "" if not math.isfinite(v) else repr(v),
                "" if not math.isfinite(e) else repr(e),
                st.get(q.name, ""),
            ]
        w.writerow(row)
    return out.getvalue()


def write_outputs(plan, outcome) -> dict[str, Any]:
    """Everything a finished sweep writes into its output directory: ``sweep.h5``,
    ``summary.csv`` and ``figures/``. Returns the profiles, the summary and the paths."""
    from granflow.sweep.figures import sweep_figures

    out = plan.out_dir
    profiles = run_profiles(plan, outcome)
    summary = {i: quantities(ps) for i, ps in profiles.items()}
    write_sweep_file(out / "sweep.h5", plan, outcome, profiles)
    with atomic_output(out / "summary.csv") as tmp:
        tmp.write_text(summary_csv_text(plan, outcome, profiles), encoding="utf-8")
    figures = sweep_figures(plan, summary, out / "figures")
    return {
        "profiles": profiles,
        "summary": summary,
        "sweep_file": out / "sweep.h5",
        "summary_csv": out / "summary.csv",
        "figures": figures,
    }


# ---------------------------------------------------------------------------- reading
@dataclass
class SweepData:
    """What ``read_sweep`` returns: the sweep dimension and its summary table."""

    axes: list[str]
    values: dict[str, np.ndarray]
    status: list[str]
    errors: list[str]
    summary: dict[str, tuple[np.ndarray, np.ndarray]]
    runs: list[int]  # indices with a profile root under /runs


def _text(ds) -> list[str]:
    return [s.decode() if isinstance(s, bytes) else str(s) for s in ds[()]]


def _open(path: Path):
    import h5py

    from granflow.schema import check_version

    p = Path(path)
    try:
        f = h5py.File(p, "r")
    except (OSError, FileNotFoundError) as exc:
        raise InputFileError(p, f"cannot open as HDF5 ({exc})") from None
    try:
        if f.attrs.get("schema") != SWEEP_SCHEMA:
            raise InputFileError(
                p, f"not a granflow sweep file (no attribute schema={SWEEP_SCHEMA!r} on /)"
            )
        check_version(f.attrs.get("schema_version", ""), p)
    except BaseException:
        f.close()
        raise
    return f


def read_sweep(path: Path) -> SweepData:
    with _open(path) as f:
        sw = f["sweep"]
        axes = json.loads(sw.attrs["axes"])
        values = {}
        for key in axes:
            ds = sw["values"][key]
            values[key] = np.array(_text(ds)) if ds.dtype.kind == "O" else ds[()]
        summary = {q: (g["value"][()], g["stderr"][()]) for q, g in sw["summary"].items()}
        return SweepData(
            axes=axes,
            values=values,
            status=_text(sw["status"]),
            errors=_text(sw["error"]),
            summary=summary,
            runs=sorted(int(k) for k in f["runs"]),
        )


def read_run(path: Path, index: int) -> ProfileSet:
    """The profile set of run ``index`` (``/runs/<index>``), via granflow.schema."""
    from granflow.schema import read_profile_root

    with _open(path) as f:
        if str(index) not in f["runs"]:
            raise InputFileError(path, f"run {index} has no profiles (it failed, or no such run)")
        return read_profile_root(f["runs"][str(index)], path)
