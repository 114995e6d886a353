"""Progress reporting: the core calls a callback, the CLI draws it with rich; the core never prints.

A long-running core function takes ``progress: ProgressCallback | None``. It calls
``progress(ProgressEvent(...))`` now and then; ``None`` means nobody is listening.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class ProgressEvent:
    task: str  # short label, e.g. "simulate", "profile"
    completed: float  # in the task's own unit (simulated time, frames, bytes, ...)
    total: float | None  # None when unknown
    unit: str = ""
    info: dict[str, Any] = field(default_factory=dict)  # e.g. {"steps/s": 1.2e5, "contacts": 311}


ProgressCallback = Callable[[ProgressEvent], None]


def report(progress: ProgressCallback | None, *args: Any, **kwargs: Any) -> None:
    """Call ``progress`` with a new event when somebody listens; do nothing otherwise."""
    if progress is not None:
        progress(ProgressEvent(*args, **kwargs))
