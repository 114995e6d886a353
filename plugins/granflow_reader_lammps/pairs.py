"""LAMMPS ``dump local`` files of per-contact forces: the contact part of the stress.

A LAMMPS run writes them beside its ``dump custom`` (docs/profiles.md, "Readers and what they
provide")::

    compute pid all property/local patom1 patom2
    compute pf all pair/local fx fy p1 p2
    dump p all local 1000 pairs.dump c_pid[1] c_pid[2] c_pf[1] c_pf[2] c_pf[3] c_pf[4]
    dump_modify p colname 1 id1 colname 2 id2 colname 3 fx colname 4 fy colname 5 ftx &
        colname 6 fty

``compute pair/local fx fy`` is the normal force on atom ``id1`` (LAMMPS: (x_1 − x_2) times the
pair style's scalar force); ``p1 p2`` of the granular pair styles (``gran/hooke/history``,
``gran/hertz/history``, ``granular``) are the tangential force on atom ``id1``. The torques
follow LAMMPS's own convention for those styles, τ_k = −R_k (n × f_t) on both atoms (n the unit
vector from atom 2 to atom 1, R the atom's radius). The branch comes from the atom dump's
positions at the same timestep (minimum image across periodic boundaries). Contacts with
``fix wall/gran`` walls are not in ``compute pair/local``: a base made of frozen atoms is.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from granflow.data import Frame
from granflow.errors import InputFileError
from granflow.stress import Contacts

#: the per-contact quantities and the dump column names they are read from by default
#: (``dump_modify colname`` as in the module docstring); ``reader.pair_columns`` renames them.
#: The force components are along the dump axes of ``reader.axes``: for axes = ["x", "z"] the
#: roles are fx, fz, ftx, ftz.
ROLES = ("id1", "id2", "f{a}", "f{b}", "ft{a}", "ft{b}")


def roles_for(axes: tuple[str, str]) -> tuple[str, ...]:
    a, b = axes
    return tuple(r.format(a=a, b=b) for r in ROLES)


class PairTable:
    """One timestep of a pair dump: atom ids and forces in the dump's units."""

    def __init__(self, step: int, ids: np.ndarray, normal: np.ndarray, tangential: np.ndarray):
        self.step, self.ids, self.normal, self.tangential = step, ids, normal, tangential


def _tables_of(path: Path, columns: dict[str, str], axes) -> Iterator[PairTable]:
    from granflow.reading import RowStatus
    from granflow_reader_lammps.reader import _open, _Stream

    roles = roles_for(axes)
    with _open(path) as fh:
        s = _Stream(fh, path)
        while True:
            step = n = None
            while True:
                at = s.line
                line = s.readline()
                if line is None:
                    if step is None and n is None:
                        return
                    raise InputFileError(path, "truncated: the file ends in a header", line=at)
                text = line.decode("ascii", "replace").strip()
                if not text:
                    continue
                if not text.startswith("ITEM:"):
                    raise InputFileError(
                        path, f"expected an 'ITEM:' line, got {text[:60]!r}", line=at
                    )
                item = text[5:].strip()
                if item.startswith("ENTRIES"):
                    names = item[7:].split()
                    break
                if item == "TIMESTEP":
                    step = _number(s, path, int)
                elif item == "NUMBER OF ENTRIES":
                    n = _number(s, path, int)
                elif item.startswith("BOX BOUNDS"):
                    for _ in range(3):
                        s.readline()
                elif item in ("TIME", "UNITS"):
                    s.readline()
                elif item.startswith("ATOMS") or item == "NUMBER OF ATOMS":
                    raise InputFileError(
                        path,
                        "this is an atom dump (ITEM: ATOMS), not a pair dump (dump local with "
                        "ITEM: ENTRIES); give it as the input and the dump local as reader.pairs",
                        line=at,
                    )
                else:
                    raise InputFileError(path, f"unknown header item 'ITEM: {item}'", line=at)
            if step is None or n is None:
                raise InputFileError(
                    path, "pair dump header lacks ITEM: TIMESTEP or NUMBER OF ENTRIES", line=at
                )
            index = {}
            for role in roles:
                name = columns.get(role, role)
                if name not in names:
                    raise InputFileError(
                        path,
                        f"the pair dump has no column {name!r} for {role} (ENTRIES: "
                        f"{' '.join(names)}); name the columns with dump_modify colname or map "
                        f"them with --set reader.pair_columns.{role}=...",
                        line=at,
                    )
                index[role] = names.index(name)
            col_map = np.full(len(names), -1, dtype=np.int64)
            for k, role in enumerate(roles):
                col_map[index[role]] = k
            status, row, col, first, values = s.parse_rows(n, len(names), col_map, len(roles))
            if status != RowStatus.OK:
                raise InputFileError(
                    path,
                    f"the pair entries of step {step} are unreadable at entry {row + 1} "
                    f"(column {col + 1}): truncated file, wrong column count or not a number",
                    line=first,
                )
            values = np.array(values)
            if not np.isfinite(values).all():
                raise InputFileError(path, f"non-finite pair force at step {step}", line=first)
            yield PairTable(int(step), values[:, :2].astype(np.int64), values[:, 2:4],
                            values[:, 4:6])  # fmt: skip


def _number(s, path: Path, kind):
    at = s.line
    raw = s.readline()
    try:
        return kind((raw or b"").strip())
    except ValueError:
        raise InputFileError(path, f"expected a number, got {raw!r}", line=at) from None


class PairStream:
    """The pair tables of several ``dump local`` files in time order, looked up by step."""

    def __init__(self, paths: Sequence[Path], columns: dict[str, str], axes, scale: float):
        self.paths = [Path(p) for p in paths]
        self._tables = (t for p in self.paths for t in _tables_of(p, columns, axes))
        self._next: PairTable | None = None
        self.scale = scale  # force in granflow units per dump unit

    def at(self, step: int) -> PairTable:
        while self._next is None or self._next.step < step:
            self._next = next(self._tables, None)
            if self._next is None:
                raise InputFileError(
                    self.paths[-1],
                    f"the pair dumps have no entries for timestep {step} of the atom dump: "
                    "write both dumps at the same steps",
                )
        if self._next.step != step:
            raise InputFileError(
                self.paths[0],
                f"the pair dumps skip timestep {step} of the atom dump (next: "
                f"{self._next.step}): write both dumps at the same steps",
            )
        return self._next


def contacts_for(frame: Frame, table: PairTable, scale: float, path: Path) -> Contacts:
    """The frame's :class:`~granflow.stress.Contacts` from one pair table (slope frame,
    granflow units: positions are already scaled; forces are multiplied by ``scale``). The
    torque's z is the slope frame's (a × b of the dump axes): the cross product is taken in the
    slope frame's components, so no sign flip is needed for axes = ["x", "z"]."""
    if frame.ids is None:
        raise InputFileError(path, "the atom dump needs an id column to match the pair dump's ids")
    order = np.argsort(frame.ids)
    sorted_ids = frame.ids[order]
    pos = np.searchsorted(sorted_ids, table.ids)
    clipped = np.minimum(pos, sorted_ids.size - 1)
    found = (pos < sorted_ids.size) & (sorted_ids[clipped] == table.ids)
    if not found.all():
        missing = int(table.ids[~found][0])
        raise InputFileError(
            path,
            f"timestep {table.step}: the pair dump names atom {missing}, which the atom dump "
            "does not have (dump every atom)",
        )
    idx = order[pos]
    i, j = idx[:, 0], idx[:, 1]
    both_fixed = frame.fixed[i] & frame.fixed[j]
    # the flowing atom first: the force on it is −(the force on atom 1) when atom 1 is fixed
    swap = frame.fixed[i] & ~frame.fixed[j]
    sign = np.where(swap, -1.0, 1.0)[:, None]
    a, b = np.where(swap, j, i), np.where(swap, i, j)
    keep = ~both_fixed
    a, b, sign = a[keep], b[keep], sign[keep]
    fn, ft = scale * table.normal[keep] * sign, scale * table.tangential[keep] * sign
    d = frame.position[b] - frame.position[a]
    length = np.asarray(frame.box.length, float)
    for axis in (0, 1):
        if frame.box.periodic[axis] and math.isfinite(length[axis]):
            d[:, axis] -= length[axis] * np.round(d[:, axis] / length[axis])
    r = np.hypot(d[:, 0], d[:, 1])
    n = -d / np.where(r > 0, r, 1.0)[:, None]  # from b to a
    cross = n[:, 0] * ft[:, 1] - n[:, 1] * ft[:, 0]
    radius = 0.5 * np.asarray(frame.diameter, float)
    return Contacts(
        i=a, j=b, branch=d, force=fn + ft,
        torque_i=-radius[a] * cross, torque_j=-radius[b] * cross,
    )  # fmt: skip
