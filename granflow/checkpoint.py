"""Checkpoints in a run file: the core's layout, which holds any engine's state.

Layout (version 2)::

    /checkpoint           attrs version, step, time, dt, seed, engine (the plugin's name),
                          engine_config (JSON of the validated [engine] section), run_settings
    /checkpoint/state     the stepper's state(): arrays as datasets (rewritten in place by
                          periodic checkpoints), numbers and strings as attrs; engine-private
    /checkpoint/profile   the on-the-fly profile accumulator's state

The run driver (granflow.driver) writes it at the end of every run, on SIGINT / SIGTERM and
every ``run.checkpoint_interval``; :func:`read_checkpoint` reads it back for ``--resume``.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from granflow.errors import InputFileError

if TYPE_CHECKING:
    from granflow.config import StrictModel
    from granflow.plugin import Engine

CHECKPOINT_VERSION = 2


@dataclass
class Checkpoint:
    """What ``/checkpoint`` of a run file holds (see the module docstring)."""

    path: Path
    engine: str
    engine_config: dict[str, Any]
    seed: int
    step: int
    time: float
    dt: float
    state: dict[str, Any] = field(default_factory=dict)
    profile_state: dict[str, Any] | None = None
    status: str = ""  # the file's: complete, interrupted or checkpoint (a periodic copy)
    #: how the run measured its contact stress: steps between integrated states, 0 for the
    #: sampled states alone; None when it measured none or the file predates the record
    contact_stress_every: int | None = None


def read_checkpoint(path: str | Path) -> Checkpoint:
    """The checkpoint of a run file, or an :class:`InputFileError` saying why there is none."""
    import h5py

    path = Path(path)
    if path.is_dir():
        raise InputFileError(path, "cannot open the run to resume: it is a directory")
    if not path.exists():
        raise InputFileError(path, "cannot open the run to resume: file not found")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        reason = " ".join(str(exc).split())  # h5py's messages span lines
        raise InputFileError(path, f"cannot open the run to resume ({reason})") from None
    with f:
        if "checkpoint" not in f:
            raise InputFileError(path, "no /checkpoint: this file cannot be resumed")
        g = f["checkpoint"]
        version = int(g.attrs.get("version", 0))
        if version != CHECKPOINT_VERSION:
            raise InputFileError(
                path,
                f"checkpoint version {version}, this granflow reads version "
                f"{CHECKPOINT_VERSION}: the run was written by another granflow; run it again",
            )
        return Checkpoint(
            path=path,
            engine=str(g.attrs["engine"]),
            engine_config=json.loads(g.attrs["engine_config"]),
            seed=int(g.attrs["seed"]),
            step=int(g.attrs["step"]),
            time=float(g.attrs["time"]),
            dt=float(g.attrs["dt"]),
            state=_read_group(g["state"]),
            profile_state=_read_group(g["profile"]) if "profile" in g else None,
            status=str(f.attrs.get("status", "")),
            contact_stress_every=(
                int(g.attrs["contact_stress_every"]) if "contact_stress_every" in g.attrs else None
            ),
        )


def resumable(path: str | Path, engine: Engine, config: StrictModel, t_end: float) -> bool:
    """Whether ``path`` is an earlier run of this very scene, stopped before ``t_end``, that
    the engine can continue."""
    if "resume" not in engine.capabilities or engine.whole_run(config):
        return False
    try:
        ck = read_checkpoint(path)
    except (InputFileError, KeyError, ValueError):
        return False
    from granflow.run import end_step

    same = ck.engine == engine.name and ck.engine_config == config.model_dump(mode="json")
    return same and ck.step < end_step(t_end, ck.dt)


def _read_group(g) -> dict[str, Any]:
    out: dict[str, Any] = {k: np.asarray(v[()]) for k, v in g.items()}
    out.update({k: (v.item() if isinstance(v, np.generic) else v) for k, v in g.attrs.items()})
    return out


def _put(group, name: str, arr: np.ndarray) -> None:
    """Write ``arr`` as ``group[name]``, in place when it exists: periodic checkpoints reuse
    their datasets (resizable along the first axis, as a neighbour list's length changes)
    instead of deleting and recreating them, which HDF5 would not give the space back for."""
    arr = np.asarray(arr)
    ds = group.get(name)
    if (
        ds is not None
        and ds.dtype == arr.dtype
        and ds.ndim == arr.ndim
        and ds.shape[1:] == arr.shape[1:]
        and (ds.shape == arr.shape or ds.maxshape[:1] == (None,))  # (a scalar: maxshape ())
    ):
        if ds.shape != arr.shape:
            ds.resize(arr.shape)
        ds[...] = arr
        return
    if ds is not None:
        del group[name]
    if arr.ndim == 0:
        group.create_dataset(name, data=arr)
    else:
        group.create_dataset(name, data=arr, maxshape=(None, *arr.shape[1:]), chunks=True)


def write_group(group, values: Mapping[str, Any]) -> None:
    """Arrays as datasets (rewritten in place), everything else as attributes."""
    arrays = {k: v for k, v in values.items() if isinstance(v, np.ndarray)}
    for name in set(group) - set(arrays):
        del group[name]
    for name, arr in arrays.items():
        _put(group, name, arr)
    for key in set(group.attrs) - (set(values) - set(arrays)):
        del group.attrs[key]
    for key, value in values.items():
        if key not in arrays:
            group.attrs[key] = value
