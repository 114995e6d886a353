"""The README's exit-code table, held to: each documented kind of bad input, through the command
line, ends with its status, one line `error: ...` that names the file, key or path, and no
output file (nor a temporary one) left behind.

Output paths are checked before any work: the simulate, reproduce and bench cases below use
the full MN01 scene and presets (minutes of work), so they end at once only if the check comes
first.

Besides bad input (2): a profile no model of it can fit (3, FitError) and a DEM run that
blows up (4, NumericalError) are real cases here; 1 (another GranflowError) is a sweep whose
runs fail (tests/sweep/test_sweep_dask.py), 130 and 143 real signals to real processes
(tests/core/test_signals.py and the sweep, reproduce and lammps signal tests).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from granflow.cli import main  # noqa: E402

from .real_signals import small_scene

ROOT = Path(__file__).resolve().parents[2]
SCENE = ROOT / "examples" / "mn01.toml"
SWEEP = ROOT / "examples" / "sweep_mn01.toml"
DUMP = ROOT / "tests" / "fixtures" / "lammps" / "chute_small.dump"
DUMP_ARGS = ["--sin-theta", "0.45", "--set", "reader.base_types=[2]"]


def _inputs(d: Path) -> dict[str, Path]:
    """Input files of the cases, made in ``d``."""
    (d / "a_dir").mkdir()
    (d / "a_file").write_text("not a directory\n")
    bad_toml = d / "bad.toml"
    bad_toml.write_text("[engine\nkind = 'dem'\n")
    truncated = d / "truncated.dump"
    text = DUMP.read_text()
    truncated.write_text(text[: len(text) - 300])
    header_only = d / "header_only.csv"
    header_only.write_text("# sin_theta = 0.45\ny,n,n_err\n")
    # a density that rises with height: no atmosphere n0 exp(-y/h) fits it
    rows = "".join(f"{k + 0.5},{0.1 * (k + 1):.1f},0.01\n" for k in range(5))
    (d / "rising.csv").write_text("# sin_theta = 0.45\ny,n,n_err\n" + rows)
    (d / "tiny.toml").write_text(TINY_SCENE)
    return {"bad_toml": bad_toml, "truncated": truncated, "header_only": header_only}


#: 80 disks, a run of seconds; with e_n = 1e-40 the dashpot's rate b (2 b dt = 3.7 at the
#: default dt = t_c / 50: t_c is long, the damping fast) makes the explicit integration grow
#: without bound: a real blow-up that the kernel catches (NumericalError, exit 4)
TINY_SCENE = small_scene("t_end = 5.0\nseed = 11\n")

# (case id, argv with {d} for the case's folder, exit status, fragment of the error line)
CASES = [
    ("simulate-malformed-toml", ["simulate", "{d}/bad.toml", "-o", "{d}/r.h5"], 2,
     "malformed TOML"),
    ("simulate-unknown-key", ["simulate", SCENE, "-o", "{d}/r.h5", "--set",
     "engine.contact.mux=1"], 2, "engine.contact.mux: unknown key"),
    ("simulate-unknown-engine", ["simulate", SCENE, "-o", "{d}/r.h5", "--engine", "nope"], 2,
     "no engine plugin named 'nope'"),
    ("simulate-output-in-proc", ["simulate", SCENE, "-o", "/proc/x.h5"], 2, "/proc/x.h5"),
    ("simulate-output-is-a-dir", ["simulate", SCENE, "-o", "{d}/a_dir"], 2,
     "a_dir: is a directory; give a file name"),
    ("simulate-resume-is-a-dir", ["simulate", SCENE, "-o", "{d}/r.h5", "--resume", "{d}/a_dir"],
     2, "a_dir: cannot open the run to resume"),
    ("simulate-parent-is-a-file", ["simulate", SCENE, "-o", "{d}/a_file/r.h5"], 2,
     "a_file is a file, not a directory"),
    ("profile-missing-input", ["profile", "{d}/nothing.dump", "-o", "{d}/p.h5"], 2,
     "nothing.dump: file not found"),
    ("profile-truncated-dump", ["profile", "{d}/truncated.dump", "-o", "{d}/p.h5", *DUMP_ARGS],
     2, "truncated.dump:"),
    ("profile-output-in-proc", ["profile", DUMP, "-o", "/proc/x.h5", *DUMP_ARGS], 2,
     "/proc/x.h5: cannot create files in /proc"),
    ("profile-csv-is-a-dir", ["profile", DUMP, "-o", "{d}/p.h5", "--csv", "{d}/a_dir",
     *DUMP_ARGS], 2, "a_dir: is a directory"),
    ("profile-device", ["profile", DUMP, "-o", "/dev/null", *DUMP_ARGS], 2,
     "/dev/null: exists and is not a regular file"),
    ("profile-no-inclination", ["profile", DUMP, "-o", "{d}/p.h5", "--set",
     "reader.base_types=[2]"], 2, "--sin-theta"),
    ("profile-unknown-reader", ["profile", DUMP, "-o", "{d}/p.h5", "--reader", "nope"], 2,
     "no reader plugin named 'nope'"),
    ("profile-empty-window", ["profile", DUMP, "-o", "{d}/p.h5", *DUMP_ARGS, "--set",
     "reader.dt=1e-4", "--set", "profile.t_start=1e6"], 2, "no frames to profile"),
    ("profile-usage", ["profile", DUMP], 2, "Missing option '-o'"),
    ("fit-missing-file", ["fit", "{d}/none.h5", "--model", "density"], 2,
     "none.h5: file not found"),
    ("fit-header-only-csv", ["fit", "{d}/header_only.csv", "--model", "density"], 2,
     "header_only.csv:2: a header but no data rows"),
    ("fit-unknown-model", ["fit", "{d}/header_only.csv", "--model", "nope"], 2,
     "no model plugin named 'nope'"),
    ("compare-output-in-proc", ["compare-models", "{d}/header_only.csv", "-o", "/proc/c"], 2,
     "/proc/c: cannot create files in /proc"),
    ("reproduce-output-in-proc", ["reproduce", "-o", "/proc/r"], 2, "/proc/r"),
    ("reproduce-output-is-a-file", ["reproduce", "-o", "{d}/a_file"], 2,
     "a_file: exists and is not a directory"),
    ("compare-output-is-a-file", ["compare-models", "{d}/header_only.csv", "-o", "{d}/a_file"],
     2, "a_file: exists and is not a directory"),
    ("bench-output-in-proc", ["bench", "micropolar.rtol", "-o", "/proc/b"], 2, "/proc/b"),
    ("bench-unknown-knob", ["bench", "no.such.knob"], 2, "unknown knob(s) no.such.knob"),
    ("sweep-output-in-proc", ["sweep", SWEEP, "-o", "/proc/s"], 2, "/proc/s"),
    ("sweep-malformed", ["sweep", "{d}/bad.toml", "-o", "{d}/s"], 2, "malformed TOML"),
    ("fit-cannot-be-fitted", ["fit", "{d}/rising.csv", "--model", "density"], 3,
     "n(y) does not decrease with height"),
    ("simulate-blows-up", ["simulate", "{d}/tiny.toml", "-o", "{d}/r.h5", "--set",
     "engine.contact.e_n=1e-40"], 4, "in one step"),
]  # fmt: skip


@pytest.mark.parametrize(("argv", "status", "fragment"), [c[1:] for c in CASES],
                         ids=[c[0] for c in CASES])  # fmt: skip
def test_bad_input_exit_status_one_line_and_no_output(tmp_path, argv, status, fragment):
    _inputs(tmp_path)
    before = sorted(p.name for p in tmp_path.iterdir())
    args = [str(a).replace("{d}", str(tmp_path)) for a in argv]
    r = CliRunner().invoke(main, ["-q", *args])
    assert r.exit_code == status, r.output
    lines = [line for line in r.stderr.splitlines() if line.strip()]
    if fragment.startswith("Missing option"):
        assert fragment in r.stderr  # a usage error: click's usage hint, then its message
    else:
        assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
        assert fragment in lines[0], lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written, no temp


def test_the_real_process_exits_2_with_one_line():
    """The console script's own process (not CliRunner): status 2 and a single stderr line."""
    r = subprocess.run(
        [sys.executable, "-m", "granflow", "profile", str(DUMP), "-o", "/proc/x.h5", *DUMP_ARGS],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "error: /proc/x.h5: cannot create files in /proc (No such file or directory)"
    ]


def test_the_readme_table_is_the_errors_table():
    from granflow import errors

    readme = (ROOT / "README.md").read_text()
    for code in (0, 1, 2, 3, 4, 130, 143):
        assert f"| {code} |" in readme
    assert errors.ConfigError.exit_code == errors.InputFileError.exit_code == 2
    assert errors.OutputPathError.exit_code == errors.PluginNotFoundError.exit_code == 2
    assert (errors.FitError.exit_code, errors.NumericalError.exit_code) == (3, 4)
    assert (errors.EXIT_SIGINT, errors.EXIT_SIGTERM) == (130, 143)
