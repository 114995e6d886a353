"""Output paths: checked before any work starts, written by write-then-rename.

One rule for every command (the README's "Output files"): a missing output directory is
created (like ``mkdir -p``); a path that cannot be written (a directory where a file is meant,
a file where a directory is meant, a parent that is a file, a place that refuses new files,
``/proc``, a device) is an :class:`~granflow.errors.OutputPathError` (exit 2) naming the path,
raised by :func:`check_output_file` / :func:`check_output_dir` before the work. New files get
the mode the umask gives (0644 under the usual 022); a file that is replaced keeps its mode.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import secrets
from collections.abc import Iterator
from pathlib import Path

from granflow.errors import OutputPathError


def _reason(exc: OSError) -> str:
    return exc.strerror or type(exc).__name__


def _as_path(path: str | os.PathLike) -> Path:
    text = os.fspath(path)
    if not text or "\0" in text:
        raise OutputPathError(repr(text), "not a valid path")
    return Path(text)


def _nearest_existing(path: Path) -> Path:
    """``path`` or its closest ancestor that exists (the place a new file or folder goes)."""
    here = path.absolute()
    while not os.path.lexists(here):
        if here.parent == here:
            break
        here = here.parent
    return here


def _probe(directory: Path, name: str, shown: Path) -> None:
    """Create and remove a file in ``directory``, named as atomic_output names its temporary
    files: the one test that no permission bit, read-only mount or /proc can fool."""
    if not directory.is_dir():
        raise OutputPathError(shown, f"{directory} is a file, not a directory")
    probe = directory / f".{name}.{secrets.token_hex(4)}.tmp"
    try:
        fd = os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except OSError as exc:
        raise OutputPathError(
            shown, f"cannot create files in {directory} ({_reason(exc)})"
        ) from None
    os.close(fd)
    with contextlib.suppress(OSError):
        os.unlink(probe)


def check_output_file(path: str | os.PathLike) -> Path:
    """Refuse an output file that cannot be written; returns the path. A missing parent
    directory is fine (it is created when the file is written)."""
    p = _as_path(path)
    if p.is_dir():
        raise OutputPathError(p, "is a directory; give a file name")
    if os.path.lexists(p) and not p.is_file():
        raise OutputPathError(p, "exists and is not a regular file (a device, socket or pipe)")
    if p.name in ("", ".", ".."):
        raise OutputPathError(p, "is not a file name")
    _probe(_nearest_existing(p.parent), p.name, p)
    return p


def check_output_dir(path: str | os.PathLike) -> Path:
    """Refuse an output directory that cannot be made or written into; returns the path."""
    p = _as_path(path)
    if os.path.lexists(p) and not p.is_dir():
        raise OutputPathError(p, "exists and is not a directory")
    _probe(_nearest_existing(p), "granflow-output", p)
    return p


def _create_temporary(final: Path) -> Path:
    """A new empty file beside ``final``, created with mode 0666 so that the umask, as for any
    new file, decides its permissions (tempfile's 0600 would not follow it)."""
    for _ in range(100):
        tmp = final.parent / f".{final.name}.{secrets.token_hex(4)}.tmp"
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:
            continue
        os.close(fd)
        return tmp
    raise FileExistsError(errno.EEXIST, "no free temporary name", str(final))


def remove_temporaries(final: str | os.PathLike) -> list[Path]:
    """Remove the temporary files :func:`atomic_output` makes for ``final`` (the names
    ``_create_temporary`` gives): for a writer that was killed before it could (a figure
    worker's SIGKILL), and only then, as they are any live writer's too. Returns them."""
    final = _as_path(final)
    pattern = re.compile(rf"\.{re.escape(final.name)}\.[0-9a-f]{{8}}\.tmp")
    removed = []
    with contextlib.suppress(FileNotFoundError):
        for entry in os.scandir(final.parent):
            if pattern.fullmatch(entry.name):
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(entry.path)
                removed.append(Path(entry.path))
    return removed


def make_temporary_dir(parent: Path, prefix: str) -> Path:
    """A new empty folder in ``parent``, created with mode 0777 so that the umask decides
    its permissions, as for any new folder (tempfile.mkdtemp's 0700 would not follow it)."""
    parent.mkdir(parents=True, exist_ok=True)
    for _ in range(100):
        folder = parent / f"{prefix}{secrets.token_hex(4)}"
        try:
            os.mkdir(folder, 0o777)
        except FileExistsError:
            continue
        return folder
    raise FileExistsError(errno.EEXIST, "no free temporary name", str(parent / prefix))


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it onto ``path`` only on success.

    The temporary file lives in the same directory so the final ``os.replace`` is atomic on
    POSIX. On any exception the temporary file is removed and ``path`` is left untouched. A
    path that cannot be written at all is an :class:`OutputPathError` (callers check first
    with :func:`check_output_file`; this is the backstop). A replaced file keeps its mode.
    """
    final = _as_path(path)
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
        tmp = _create_temporary(final)
    except OSError as exc:
        raise OutputPathError(final, f"cannot be written ({_reason(exc)})") from None
    try:
        yield tmp
        with contextlib.suppress(FileNotFoundError):
            os.chmod(tmp, final.stat().st_mode & 0o7777)  # replacing: keep the old mode
        try:
            os.replace(tmp, final)
        except OSError as exc:
            raise OutputPathError(final, f"cannot be written ({_reason(exc)})") from None
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise
