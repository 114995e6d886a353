"""Every kind of bad config, through the real CLI: message, exit status 2, no output file."""

import tomllib
from pathlib import Path

import pytest
from click.testing import CliRunner

from granflow.cli import main

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "mn01.toml"


@pytest.fixture
def scene(tmp_path):
    def write(text: str) -> Path:
        path = tmp_path / "scene.toml"
        path.write_text(text)
        return path

    return write


def simulate(*args):
    return CliRunner().invoke(main, ["simulate", *map(str, args)])


HEAD = '[engine]\nkind = "dem"\n'
CASES = [
    # (scene text, expected fragments of the message)
    (HEAD + "[engine.contact]\ne_m = 0.7\n", ["engine.contact.e_m", "unknown key", "e_n"]),
    (HEAD + '[engine.contact]\ne_n = "high"\n', ["engine.contact.e_n", "valid number", "'high'"]),
    (HEAD + "[engine.contact]\ne_n = 1.5\n", ["engine.contact.e_n", "less than or equal to 1"]),
    (HEAD + "[engine.contact\ne_n = 0.7\n", ["malformed TOML", "line 3"]),
    ('[engine]\nkind = "dme"\n', ["engine.kind", "no engine plugin named 'dme'", "dem"]),
    ("[engine]\ne_n = 0.7\n", ["engine.kind", "missing 'kind'"]),
    (HEAD + "[runn]\nt_end = 5\n", ["runn", "unknown key"]),
    (HEAD + "[engine.particles]\ncount = 0\n", ["engine.particles.count", "at least one"]),
    (
        HEAD + "[run]\nt_end = 50\n[profile]\nt_start = 50\n",
        ["profile.t_start", "run.t_end = 50", "nothing would be profiled"],
    ),
    (
        HEAD + "[run]\nt_end = 50\n[profile]\nt_start = 10\nt_end = 60\n",
        ["profile.t_end", "run.t_end = 50", "after the end of the run"],
    ),
]


@pytest.mark.parametrize("dry_run", [False, True], ids=["run", "dry-run"])
@pytest.mark.parametrize("text, fragments", CASES)
def test_bad_scene_is_explained(scene, tmp_path, text, fragments, dry_run):
    """At config time: a dry run refuses the scene as the run does, before any work."""
    path = scene(text)
    out = tmp_path / "run.h5"
    result = simulate(path, "-o", out, *(["--dry-run"] if dry_run else []))
    assert result.exit_code == 2, result.output
    assert str(path) in result.output.replace("\n", "")
    message = " ".join(result.output.split())
    for fragment in fragments:
        assert fragment in message, (fragment, message)
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene.toml"]


def test_missing_scene_file(tmp_path):
    result = simulate(tmp_path / "absent.toml", "-o", tmp_path / "run.h5")
    assert result.exit_code == 2
    assert "absent.toml: file not found" in " ".join(result.output.split())


def test_bad_override_names_the_key(tmp_path):
    result = simulate(EXAMPLE, "-o", tmp_path / "run.h5", "--set", "engine.contact.e_n=2")
    assert result.exit_code == 2
    assert "engine.contact.e_n" in result.output
    assert not (tmp_path / "run.h5").exists()


@pytest.mark.parametrize("dry_run", [False, True], ids=["run", "dry-run"])
def test_a_run_too_long_to_end_is_refused(tmp_path, dry_run):
    """A stiffness in the wrong units: k_n = 1e30 gives dt = 4.5e-17 and 3.4e19 steps to
    t = 1500, more than a 64-bit step counter holds. Refused before any step, naming the
    step count and what sets dt (it used to start a run that never ends)."""
    out = tmp_path / "run.h5"
    result = simulate(
        EXAMPLE, "-o", out, "--set", "engine.contact.k_n=1e30", "--set", "run.t_end=1500.0",
        *(["--dry-run"] if dry_run else []),
    )  # fmt: skip
    assert result.exit_code == 2, result.output
    message = " ".join(result.output.split())
    for fragment in (str(EXAMPLE), "run.t_end", "3.35e+19 steps", "engine.contact.k_n"):
        assert fragment in message, (fragment, message)
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("dry_run", [False, True], ids=["run", "dry-run"])
def test_a_reproduction_too_long_to_end_is_refused_naming_the_preset(tmp_path, dry_run):
    """The same refusal in `reproduce`, run or dry run: it names the preset's scene file and
    writes nothing, not even the output folder (the run made it before refusing)."""
    from granflow.reproduce.pipeline import preset_path

    out = tmp_path / "results"
    result = CliRunner().invoke(
        main,
        ["reproduce", "-o", str(out), "--set", "engine.contact.k_n=1e30"]
        + (["--dry-run"] if dry_run else []),
    )
    assert result.exit_code == 2, result.output
    message = " ".join(result.output.split())
    for fragment in (str(preset_path("paper")), "run.t_end", "3.35e+19 steps"):
        assert fragment in message, (fragment, message)
    assert not out.exists()


def test_the_longest_run_allowed():
    """MAX_RUN_STEPS steps are allowed, one more step's worth of time is not."""
    from granflow.errors import ConfigError
    from granflow.run import MAX_RUN_STEPS, check_run_length

    dt = 1e-4
    check_run_length(MAX_RUN_STEPS * dt, dt)
    with pytest.raises(ConfigError, match="run.t_end"):
        check_run_length((MAX_RUN_STEPS + 1) * dt, dt)


def test_dry_run_prints_resolved_toml_with_a_drawn_seed(tmp_path):
    result = CliRunner().invoke(
        main,
        ["simulate", str(EXAMPLE), "-o", str(tmp_path / "run.h5"), "--dry-run",
         "--set", "run.seed=7", "--set", "engine.contact.mu=0.3"],
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    resolved = tomllib.loads(result.output)  # the plan is TOML comments
    assert resolved["engine"]["contact"]["mu"] == 0.3
    assert resolved["run"]["seed"] == 7
    assert "# plan:" in result.output
    assert not (tmp_path / "run.h5").exists()


def test_unset_seed_is_drawn_and_recorded(tmp_path):
    text = EXAMPLE.read_text().replace("seed = 1", "")
    scene_file = tmp_path / "s.toml"
    scene_file.write_text(text)
    seeds = set()
    for _ in range(2):
        result = CliRunner().invoke(
            main, ["simulate", str(scene_file), "-o", str(tmp_path / "r.h5"), "--dry-run"]
        )
        assert result.exit_code == 0, result.output
        seeds.add(tomllib.loads(result.output)["run"]["seed"])
    assert len(seeds) == 2


def test_a_dry_run_compiles_nothing(tmp_path):
    """simulate --dry-run plans the paper's scene (1000 disks, 15 million steps) from the
    particles and contact numbers alone: numba is never imported."""
    import subprocess
    import sys

    code = (
        "import sys; from click.testing import CliRunner; from granflow.cli import main; "
        f"r = CliRunner().invoke(main, ['simulate', {str(EXAMPLE)!r}, '-o', 'x.h5', '--dry-run']); "
        "assert r.exit_code == 0, r.output; assert '15002385 steps' in r.output, r.output; "
        "assert 'numba' not in sys.modules, 'numba was imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=tmp_path, timeout=120)
