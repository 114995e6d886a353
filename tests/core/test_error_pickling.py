"""granflow's errors survive pickling (a figure worker's and a sweep's Dask workers' errors come
back through it): the same class, message, exit code and attributes, for the errors whose
``__init__`` takes other arguments than the message."""

from __future__ import annotations

import pickle
import signal
from pathlib import Path

import pytest

from granflow.driver import RunInterrupted
from granflow.errors import (
    ConfigError,
    FitError,
    GranflowError,
    InputFileError,
    OutputPathError,
    SchemaVersionError,
)
from granflow.sweep.execute import SweepInterrupted

ERRORS = [
    ConfigError("must be > 0, got -1", source="scene.toml", key="engine.dt"),
    InputFileError("run.lammpstrj", "not a number: 'x'", line=12),
    SchemaVersionError("profiles.h5", "schema 3.0; this granflow reads 1.x"),
    OutputPathError("/proc/x", "a place that refuses new files"),
    FitError("did not converge"),
    GranflowError("plain"),
    RunInterrupted({"t": 12.5}, int(signal.SIGTERM), "stopped at t = 12.5", resumable=True),
    SweepInterrupted(int(signal.SIGINT), 3, 8, 1, Path("/tmp/cache")),
]


@pytest.mark.parametrize("err", ERRORS, ids=lambda e: type(e).__name__)
def test_an_error_comes_back_from_pickle_as_it_was_raised(err):
    back = pickle.loads(pickle.dumps(err))
    assert type(back) is type(err)
    assert str(back) == str(err)
    assert back.exit_code == err.exit_code
    assert vars(back) == vars(err)


def test_an_attribute_set_in_init_comes_back():
    back = pickle.loads(pickle.dumps(ERRORS[0]))
    assert (back.source, back.key) == ("scene.toml", "engine.dt")
    back = pickle.loads(pickle.dumps(ERRORS[6]))
    assert (back.exit_code, back.resumable, back.summary) == (143, True, {"t": 12.5})
