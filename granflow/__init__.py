"""granflow: from granular-flow simulations to layer profiles and fitted continuum models."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("granflow")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
