"""Stages cached by a hash of their inputs: a second run reuses finished work unless forced."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from granflow.atomic import atomic_output


def input_hash(inputs: dict[str, Any]) -> str:
    """A stable hash of a stage's inputs (canonical JSON; files hashed by content)."""

    def canon(value: Any) -> Any:
        if isinstance(value, Path):
            return {"file": str(value), "sha256": file_hash(value)}
        if isinstance(value, dict):
            return {str(k): canon(v) for k, v in sorted(value.items())}
        if isinstance(value, (list, tuple)):
            return [canon(v) for v in value]
        return value

    text = json.dumps(canon(inputs), sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def file_hash(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


class StageCache:
    """Records, per stage, the hash of its inputs and the outputs it made."""

    def __init__(self, directory: Path):
        self.directory = Path(directory) / ".stages"

    def _record(self, name: str) -> Path:
        return self.directory / f"{name}.json"

    def is_fresh(self, name: str, key: str, outputs: Sequence[Path]) -> bool:
        record = self._record(name)
        if not record.exists() or not all(Path(o).exists() for o in outputs):
            return False
        try:
            saved = json.loads(record.read_text())
        except json.JSONDecodeError:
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
        key = input_hash(inputs)
        if not force and self.is_fresh(name, key, outputs):
            return True, self.summary(name)
        summary = work() or {}
        self.mark(name, key, outputs, summary)
        return False, summary
