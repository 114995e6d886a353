"""The content-hash cache of finished runs, in ``<DIR>/cache/``.

Two levels, so that changing only the fit settings re-fits without re-simulating:

- ``sim-<key>.h5``: the engine's run file; key = hash of the fully resolved scene (engine, run,
  profile sections), the granflow version and the engine plugin's version.
- ``result-<key>.h5``: a profile file (common schema) with the run's fits; key = hash of the
  simulation key and the resolved fit settings. Its root attribute ``sweep_status`` is ``ok``
  only when every fit succeeded; only then does it count as finished.

Both are written atomically (granflow.atomic), so a file that exists is complete: an
interrupted sweep leaves finished runs and nothing half-written, and resumes at run granularity.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

CACHE_DIR = "cache"


def content_key(obj: Any) -> str:
    """SHA-256 (first 32 hex digits) of the canonical JSON of ``obj``: sorted keys, floats by
    ``repr`` (exact), so the same resolved config always gives the same key."""
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:32]


def sim_path(out_dir: Path, key: str) -> Path:
    return Path(out_dir) / CACHE_DIR / f"sim-{key}.h5"


def result_path(out_dir: Path, key: str) -> Path:
    return Path(out_dir) / CACHE_DIR / f"result-{key}.h5"


def _attrs(path: Path, group: str | None = None) -> dict[str, Any] | None:
    import h5py

    try:
        with h5py.File(path, "r") as f:
            g = f[group] if group else f
            return dict(g.attrs)
    except (OSError, KeyError):
        return None


def simulation_done(path: str | Path) -> bool:
    """A complete engine run file with profiles (not an interrupted one)."""
    p = Path(path)
    if not p.is_file():
        return False
    attrs = _attrs(p)
    if attrs is None or attrs.get("status") != "complete":
        return False
    return _attrs(p, "profiles") is not None


def result_done(path: str | Path, key: str) -> bool:
    """A result file of this run key whose fits all succeeded."""
    p = Path(path)
    if not p.is_file():
        return False
    attrs = _attrs(p)
    return attrs is not None and attrs.get("sweep_key") == key and attrs.get("sweep_status") == "ok"
