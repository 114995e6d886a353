"""The knobs `granflow bench` measures. Each registers itself with :func:`granflow.bench.register`.

Measurement functions import their subsystem lazily, so `granflow bench --list` stays fast.
"""

from __future__ import annotations
