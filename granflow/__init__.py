"""granflow: from granular-flow simulations to layer profiles and fitted continuum models."""

from __future__ import annotations

__all__ = ["__version__"]


def __getattr__(name: str) -> str:
    # looked up on first use (importlib.metadata takes a tenth of a second to import): the
    # command line takes signals as a flag before anything slow is imported (granflow.entry)
    if name != "__version__":
        raise AttributeError(f"module 'granflow' has no attribute {name!r}")
    from importlib.metadata import PackageNotFoundError, version

    try:
        value = version("granflow")
    except PackageNotFoundError:  # running from a source tree that was never installed
        value = "0.0.0+unknown"
    globals()["__version__"] = value
    return value
