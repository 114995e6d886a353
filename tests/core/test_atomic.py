import os
import stat
from pathlib import Path

import pytest

from granflow.atomic import (
    atomic_output,
    check_output_dir,
    check_output_file,
    remove_temporaries,
)
from granflow.errors import OutputPathError


def test_success_renames(tmp_path):
    target = tmp_path / "sub" / "out.txt"
    with atomic_output(target) as tmp:
        tmp.write_text("hello")
        assert not target.exists()
    assert target.read_text() == "hello"
    assert list(target.parent.iterdir()) == [target]


def test_failure_leaves_nothing_and_keeps_old_file(tmp_path):
    target = tmp_path / "out.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_output(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("boom")
    assert target.read_text() == "old"
    assert list(tmp_path.iterdir()) == [target]


@pytest.fixture
def umask():
    """Set a umask for one test (and restore the old one)."""
    old = os.umask(0o022)
    os.umask(old)
    yield lambda mask: os.umask(mask)
    os.umask(old)


@pytest.mark.parametrize(("mask", "mode"), [(0o022, 0o644), (0o027, 0o640), (0o077, 0o600)])
def test_new_files_follow_the_umask(tmp_path, umask, mask, mode):
    umask(mask)
    target = tmp_path / "out.txt"
    with atomic_output(target) as tmp:
        tmp.write_text("x")
    assert stat.S_IMODE(target.stat().st_mode) == mode


@pytest.mark.parametrize(("mask", "mode"), [(0o022, 0o755), (0o027, 0o750), (0o077, 0o700)])
def test_an_engine_folder_follows_the_umask(tmp_path, umask, mask, mode):
    """The folder an engine writes its own files in (kept as <output>.<engine>)."""
    from granflow.atomic import make_temporary_dir

    umask(mask)
    folder = make_temporary_dir(tmp_path / "new", ".run.h5.lammps-")
    assert folder.parent == tmp_path / "new" and folder.name.startswith(".run.h5.lammps-")
    assert stat.S_IMODE(folder.stat().st_mode) == mode


def test_a_replaced_file_keeps_its_mode(tmp_path, umask):
    umask(0o022)
    target = tmp_path / "out.txt"
    target.write_text("old")
    target.chmod(0o600)
    with atomic_output(target) as tmp:
        tmp.write_text("new")
    assert target.read_text() == "new" and stat.S_IMODE(target.stat().st_mode) == 0o600


def test_profile_output_follows_the_umask(tmp_path, umask):
    from click.testing import CliRunner

    from granflow.cli import main

    umask(0o027)
    dump = Path(__file__).resolve().parents[1] / "fixtures" / "lammps" / "chute_small.dump"
    out, csv = tmp_path / "p.h5", tmp_path / "p.csv"
    r = CliRunner().invoke(
        main,
        ["-q", "profile", str(dump), "-o", str(out), "--csv", str(csv), "--sin-theta", "0.45",
         "--set", "reader.base_types=[2]"],
    )  # fmt: skip
    assert r.exit_code == 0, r.output
    assert [stat.S_IMODE(p.stat().st_mode) for p in (out, csv)] == [0o640, 0o640]


@pytest.mark.parametrize(
    ("make", "name", "message"),
    [
        (lambda d: (d / "x").mkdir(), "x", "is a directory; give a file name"),
        (lambda d: (d / "f").write_text(""), "f/x.h5", "f is a file, not a directory"),
        (lambda d: (d / "f").write_text(""), "f/a/b/x.h5", "f is a file, not a directory"),
        (lambda d: None, "/proc/x.h5", "cannot create files in /proc"),
        (lambda d: None, "/dev/null", "exists and is not a regular file"),
        (lambda d: None, "a\0b", "not a valid path"),
    ],
)
def test_unwritable_output_files_are_refused_naming_the_path(tmp_path, make, name, message):
    make(tmp_path)
    before = sorted(tmp_path.iterdir())
    path = name if name.startswith("/") or "\0" in name else tmp_path / name
    with pytest.raises(OutputPathError, match=message) as err:
        check_output_file(path)
    named = repr(path) if "\0" in str(path) else str(path)
    assert err.value.exit_code == 2 and str(err.value).startswith(f"{named}: ")
    assert sorted(tmp_path.iterdir()) == before  # the check itself leaves nothing


def test_missing_directories_are_fine_and_not_made_by_the_check(tmp_path):
    target = tmp_path / "a" / "b" / "out.h5"
    assert check_output_file(target) == target
    assert check_output_dir(tmp_path / "c" / "d") == tmp_path / "c" / "d"
    assert list(tmp_path.iterdir()) == []  # created only when written
    with atomic_output(target) as tmp:
        tmp.write_text("x")
    assert target.read_text() == "x"


def test_output_directories(tmp_path):
    (tmp_path / "f").write_text("")
    with pytest.raises(OutputPathError, match="exists and is not a directory"):
        check_output_dir(tmp_path / "f")
    with pytest.raises(OutputPathError, match="cannot create files in /proc"):
        check_output_dir("/proc/out")
    assert check_output_dir(tmp_path) == tmp_path


def test_atomic_output_itself_refuses_an_impossible_path(tmp_path):
    with pytest.raises(OutputPathError, match="cannot be written"), atomic_output("/proc/x.h5"):
        pass


def test_the_temporaries_of_a_killed_writer_are_removed_and_nothing_else(tmp_path):
    """What a writer killed inside ``atomic_output`` leaves, its temporary file (the name
    ``atomic_output`` gives it: the one seen here), is removed; every other file stays."""
    final = tmp_path / "f.png"
    with atomic_output(final) as tmp:
        tmp.write_bytes(b"whole")
        orphan = tmp_path / f"{tmp.name[:-12]}0123abcd.tmp"  # ``.f.png.<8 hex>.tmp``
    orphan.write_bytes(b"half")
    others = [".f.png.0123abcz.tmp", ".f.pngx.0123abcd.tmp", ".g.png.0123abcd.tmp", "f.png.tmp"]
    for name in others:
        (tmp_path / name).write_bytes(b"")
    assert orphan.name == ".f.png.0123abcd.tmp"
    assert remove_temporaries(final) == [orphan]
    assert not orphan.exists() and final.read_bytes() == b"whole"
    assert all((tmp_path / name).exists() for name in others)
    assert remove_temporaries(tmp_path / "no_such_folder" / "f.png") == []
