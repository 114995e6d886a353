"""What reader plugins share: a fast parser for rows of numbers, the quasi-2D check, and the
first frame that holds particles. Public, so a third-party reader can use them too
(docs/profiles.md, "Writing a reader").

- :func:`parse_block` parses ``n_rows`` lines of whitespace-separated numbers from a bytes
  buffer in one compiled pass (``granflow/_reading_kernels.py``); every value equals Python's
  ``float(token)`` bit for bit. The LAMMPS dump and MercuryDPM ``.data`` readers use it.
- :func:`flatness_problem` decides whether a 3D file is quasi-2D data: a spread normal to the
  plane that is small against the particle size (MercuryDPM's Chute demo writes a chute one
  diameter wide with a jitter of 1.5e-3 diameters) is 2D data; a real third dimension is not.
- :func:`first_populated` skips the empty frames at the start of a file written before any
  particle was inserted.
"""

from __future__ import annotations

import contextlib
import enum
from collections.abc import Iterable, Iterator
from typing import NamedTuple

import numpy as np

from granflow.data import Frame
from granflow.errors import GranflowError, InputFileError

#: default of the readers' ``flat_tolerance``: the largest spread normal to the plane, in median
#: particle diameters, that is still 2D data. At 0.1 d two touching disks seen in the plane are
#: closer than d by at most 1 - sqrt(1 - 0.1^2) = 0.5 %, and no particle can pass another.
FLAT_TOLERANCE = 0.1


class RowStatus(enum.IntEnum):
    """Outcome of :func:`parse_block` (the kernel's integer codes)."""

    OK = 0
    TOO_FEW_TOKENS = 1  # a row with fewer values than columns
    TOO_MANY_TOKENS = 2  # a row with more values than columns
    BAD_NUMBER = 3  # a token that is not a number
    TOO_FEW_ROWS = 4  # the buffer ends before n_rows rows
    TRAILING_TEXT = 5  # non-blank text after the rows (check_trailing only)


class ParsedBlock(NamedTuple):
    """``status``; the ``row`` and ``column`` of the first problem; ``offset``: bytes from
    ``start`` to the problem, or past the last row's newline (one more than the bytes left when
    the last row ends the buffer without one); ``values`` (n_rows, n_out), valid where OK."""

    status: RowStatus
    row: int
    column: int
    offset: int
    values: np.ndarray


def parse_block(
    block: bytes,
    n_rows: int,
    n_cols: int,
    col_map: np.ndarray | None = None,
    n_out: int | None = None,
    start: int = 0,
    check_trailing: bool = True,
) -> ParsedBlock:
    """Parse ``n_rows`` lines of ``n_cols`` whitespace-separated numbers from ``block[start:]``.

    Column ``c`` goes to ``values[:, col_map[c]]``; a negative ``col_map[c]`` skips the column
    unparsed (default: every column, in order). With ``check_trailing``, text after the rows
    must be blank. Nothing is raised for bad text: the status says what and where.
    """
    from granflow import _reading_kernels as k

    if n_rows < 0 or n_cols < 1:
        raise ValueError(f"n_rows must be >= 0 and n_cols >= 1 (got {n_rows}, {n_cols})")
    cols = np.arange(n_cols) if col_map is None else np.asarray(col_map, np.int64)
    width = int(cols.max(initial=-1)) + 1 if n_out is None else int(n_out)
    if cols.shape != (n_cols,) or int(cols.max(initial=-1)) >= width:
        raise ValueError(f"col_map must have {n_cols} entries below n_out = {width}")
    out = np.empty((n_rows, width))
    buf = np.frombuffer(block, dtype=np.uint8)[start:]
    scratch = np.zeros(k.SCRATCH, dtype=np.uint8)
    endp = np.zeros(1, dtype=np.int64)
    status, row, col, offset = k.parse_rows(
        buf, n_rows, n_cols, cols.astype(np.int64), out, k.POW10, scratch, endp, check_trailing
    )
    return ParsedBlock(RowStatus(int(status)), int(row), int(col), int(offset), out)


def flatness_problem(
    out_of_plane: np.ndarray, diameter: np.ndarray | float, tolerance: float
) -> str | None:
    """None when positions normal to the plane spread over at most ``tolerance`` median
    particle diameters (2D or quasi-2D data); otherwise the sentence that says why not."""
    third = np.asarray(out_of_plane, float)
    if third.size == 0:
        return None
    spread = float(np.max(third) - np.min(third))
    d = float(np.median(diameter)) if np.size(diameter) else 0.0
    if spread <= tolerance * d:
        return None
    relative = f" = {spread / d:.3g} particle diameters" if d > 0 else ""
    return (
        f"spreads over {spread:g}{relative}, more than reader.flat_tolerance = {tolerance:g} "
        "diameters: 3D data; granflow profiles 2D and quasi-2D flows (choose the plane with "
        "reader.axes, or raise reader.flat_tolerance for a thin slab)"
    )


#: what h5py and numpy raise on a damaged HDF5 file: a bad superblock or B-tree (OSError,
#: RuntimeError), a missing or mistyped object (KeyError, TypeError), data of the wrong shape
#: (ValueError, IndexError), undecodable names or attributes (UnicodeDecodeError)
HDF5_DAMAGE = (OSError, RuntimeError, KeyError, TypeError, ValueError, IndexError)


@contextlib.contextmanager
def hdf5_errors(path) -> Iterator[None]:
    """Turn what a damaged HDF5 file makes h5py raise into an InputFileError naming the file
    (exit 2). Wrap the reading code of an HDF5 reader, generators included."""
    try:
        yield
    except GranflowError:
        raise
    except HDF5_DAMAGE as exc:
        what = str(exc).splitlines()[0][:200] if str(exc) else type(exc).__name__
        raise InputFileError(
            path, f"damaged or not a readable HDF5 file ({type(exc).__name__}: {what})"
        ) from None


def first_populated(frames: Iterable[Frame]) -> Frame | None:
    """The first frame with a flowing particle (the scene's particle size comes from it), else
    the first frame, else None. Files written before the first insertion start empty."""
    first = None
    for frame in frames:
        if first is None:
            first = frame
        if frame.n_particles and not np.asarray(frame.fixed, bool).all():
            return frame
    return first
