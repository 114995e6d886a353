"""Seed files for the fuzz tests, each written by a real program, and the mutations made of
them (tests/data/README.md names the sources).

- LAMMPS: ``tests/fixtures/lammps/chute_small.dump`` and the gzip ``chute_varying.dump.gz``
  (LAMMPS 22 Jul 2025).
- MercuryDPM: its own Chute self-test data (``tests/data/mercurydpm``).
- H5MD: the MercuryDPM chute's frames written by pyh5md.
- granflow run and profile files: a 40-disk run of the MN01 scene by ``granflow simulate``
  (frames and on-the-fly profiles), its profiles by ``granflow profile`` as HDF5 and CSV.
- the scene TOML: ``examples/mn01.toml``.
"""

from __future__ import annotations

import contextlib
import signal
from pathlib import Path

from click.testing import CliRunner
from hypothesis import strategies as st

from granflow.cli import main

ROOT = Path(__file__).resolve().parents[2]
LAMMPS_DUMP = ROOT / "tests" / "fixtures" / "lammps" / "chute_small.dump"
LAMMPS_GZ = ROOT / "tests" / "fixtures" / "lammps" / "chute_varying.dump.gz"
MERCURY = ROOT / "tests" / "data" / "mercurydpm" / "chute_demo_no_restart.data"
SCENE = ROOT / "examples" / "mn01.toml"

#: the longest one fuzz case may take before it counts as a hang (each takes milliseconds)
HANG_S = 60


@contextlib.contextmanager
def no_hang(seconds: int = HANG_S):
    """Fail (instead of waiting forever) when the body runs longer than ``seconds``."""

    def alarm(signum, frame):
        raise TimeoutError(f"a fuzz case ran longer than {seconds} s: a hang")

    old = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


@st.composite
def mutations(draw, data: bytes) -> list[tuple]:
    """A recipe of one to three edits of ``data`` (applied by :func:`apply`): truncate at a
    byte, flip up to 8 bytes, delete or duplicate a line. A recipe, not the bytes, so that a
    failing case prints short."""
    recipe, size, lines = [], len(data), data.count(b"\n") + 1
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["truncate", "flip", "delete_line", "duplicate_line"]))
        if kind == "truncate":
            recipe.append((kind, draw(st.integers(0, max(size - 1, 0)))))
        elif kind == "flip":
            flips = draw(
                st.lists(st.tuples(st.integers(0, max(size - 1, 0)), st.integers(1, 255)),
                         min_size=1, max_size=8)
            )  # fmt: skip
            recipe.append((kind, tuple(flips)))
        else:
            recipe.append((kind, draw(st.integers(0, max(lines - 1, 0)))))
    return recipe


def apply(data: bytes, recipe: list[tuple]) -> bytes:
    out = bytearray(data)
    for kind, arg in recipe:
        if kind == "truncate":
            out = out[: min(arg, len(out))]
        elif kind == "flip":
            for i, x in arg:
                if i < len(out):
                    out[i] ^= x
        else:
            lines = bytes(out).split(b"\n")
            i = min(arg, len(lines) - 1)
            if kind == "delete_line":
                del lines[i]
            else:
                lines.insert(i, lines[i])
            out = bytearray(b"\n".join(lines))
    return bytes(out)


class Tally:
    """Counts the cases a fuzz test tried and how they ended (printed with -s, -rA)."""

    def __init__(self, name: str):
        self.name, self.ok, self.refused = name, 0, 0

    def __str__(self) -> str:
        return (
            f"{self.name}: {self.ok + self.refused} cases, {self.ok} read, {self.refused} refused"
        )


def cli(*args) -> object:
    """``granflow -q ARGS`` in process; returns click's result (exceptions caught)."""
    return CliRunner().invoke(main, ["-q", *map(str, args)])


def assert_clean_exit(result, outputs: list[Path]) -> bool:
    """Exit 0 with every output written, or exit 2 with its error line and no output (nor
    temporary file) at all; anything else (a traceback, another status) fails. True if 0."""
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception  # a traceback: the bug the fuzzing is for (shrunk by hypothesis)
    folder = outputs[0].parent
    if result.exit_code == 0:
        assert all(p.is_file() for p in outputs), result.output
        return True
    assert result.exit_code == 2, result.output
    lines = [x for x in result.stderr.splitlines() if x.strip()]
    # one line; a config with several bad keys adds one "  also KEY: ..." line for each other
    assert lines[0].startswith("error: ") and len(lines[0]) > 8, lines
    assert all(x.startswith("  also ") for x in lines[1:]), lines
    assert not any(p.exists() for p in outputs)
    assert not list(folder.glob(".*.tmp")), list(folder.iterdir())
    return False
