"""The content-hash cache: a stage's outputs are reused while the hash of its inputs holds.

A stage (a simulation, a set of fits, a report) has a name; its record
``<dir>/.stages/<name>.json`` holds the key of its inputs (:func:`content_key`: canonical JSON,
files by their content), the content hash of every output it made, and its summary. A stage is
fresh when its key matches and every output still has the recorded content. Outputs are
written atomically (granflow.atomic), so an output that exists is complete; its record is
written after it, so an output without a record is made again.

``granflow reproduce`` keeps its stages' outputs under fixed names in its folder; a sweep names
them by key (``<DIR>/cache/sim-<key>.h5``, ``result-<key>.h5``) so identical runs share them.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from granflow.atomic import atomic_output


def content_key(obj: Any) -> str:
    """SHA-256 (first 32 hex digits) of the canonical JSON of ``obj``: sorted keys, floats by
    ``repr`` (exact), paths replaced by the hash of the file's content, so the same inputs
    always give the same key, wherever and whenever they are hashed."""

    def canon(value: Any) -> Any:
        if isinstance(value, Path):
            return {"file": str(value), "sha256": file_hash(value)}
        if isinstance(value, dict):
            return {str(k): canon(v) for k, v in sorted(value.items())}
        if isinstance(value, (list, tuple)):
            return [canon(v) for v in value]
        return value

    text = json.dumps(canon(obj), sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:32]


def file_hash(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


class StageCache:
    """Records, per stage, the key of its inputs and the outputs it made (module docstring)."""

    def __init__(self, directory: str | Path):
        self.directory = Path(directory) / ".stages"

    def _record(self, name: str) -> Path:
        return self.directory / f"{name}.json"

    def is_fresh(self, name: str, key: str, outputs: Sequence[Path]) -> bool:
        record = self._record(name)
        if not record.exists() or not all(Path(o).exists() for o in outputs):
            return False
        try:
            saved = json.loads(record.read_text())
        except (json.JSONDecodeError, OSError):
            return False
        return saved.get("key") == key and saved.get("outputs") == [
            file_hash(Path(o)) for o in outputs
        ]

    def mark(self, name: str, key: str, outputs: Sequence[Path], summary: dict | None = None):
        self.directory.mkdir(parents=True, exist_ok=True)
        data = {
            "key": key,
            "outputs": [file_hash(Path(o)) for o in outputs],
            "summary": summary or {},
        }
        with atomic_output(self._record(name)) as tmp:
            tmp.write_text(json.dumps(data, indent=2, default=str))

    def summary(self, name: str) -> dict:
        record = self._record(name)
        return json.loads(record.read_text()).get("summary", {}) if record.exists() else {}

    def run(
        self,
        name: str,
        inputs: dict[str, Any],
        outputs: Sequence[Path],
        work: Callable[[], dict | None],
        *,
        force: bool = False,
    ) -> tuple[bool, dict]:
        """Run ``work`` unless its inputs and outputs are unchanged; return (reused, summary)."""
        return self.run_keyed(name, content_key(inputs), outputs, work, force=force)

    def run_keyed(
        self,
        name: str,
        key: str,
        outputs: Sequence[Path],
        work: Callable[[], dict | None],
        *,
        force: bool = False,
    ) -> tuple[bool, dict]:
        """:meth:`run` for a caller that made the key of the inputs itself."""
        if not force and self.is_fresh(name, key, outputs):
            return True, self.summary(name)
        summary = work() or {}
        self.mark(name, key, outputs, summary)
        return False, summary
