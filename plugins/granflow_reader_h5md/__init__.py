"""granflow reader plugins ``granflow`` (granflow run files) and ``h5md`` (H5MD from others)."""

from granflow_reader_h5md.reader import (
    GranflowRunConfig,
    GranflowRunReader,
    H5MDConfig,
    H5MDReader,
)

__all__ = ["GranflowRunConfig", "GranflowRunReader", "H5MDConfig", "H5MDReader"]
