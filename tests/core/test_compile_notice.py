"""The first-compile notice (granflow.compile_notice) against numba's real cache: a kernel that
is not in the cache is announced while it compiles, the same kernel loaded from the cache is
not, and compiles outside the engine's package are not the engine's to announce."""

from __future__ import annotations

import importlib.util
import sys
import uuid

import pytest

from granflow.compile_notice import compile_notice, compile_task

ENGINE_MODULE = """
from numba import njit

from granflow.plugin import Engine


@njit(cache=True)
def triple(x):
    return 3.0 * x


class CompilingEngine(Engine):
    name = "compiling"

    def compiles(self, config):
        return "the test kernel for effects " + config
"""


def load(path, name):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture
def engine_file(tmp_path):
    # a fresh file each test: numba's cache (beside it, in __pycache__) starts empty
    path = tmp_path / "engine_module.py"
    path.write_text(ENGINE_MODULE)
    package = f"granflow_compile_test_{uuid.uuid4().hex}"
    yield path, package
    for name in [n for n in sys.modules if n.startswith(package)]:
        del sys.modules[name]


def test_a_compile_is_announced_and_a_cached_kernel_is_not(engine_file):
    path, package = engine_file
    first = load(path, f"{package}_first")
    events = []
    with compile_notice(events.append, first.CompilingEngine(), "gravity") as spans:
        assert first.triple(2.0) == 6.0
    task = compile_task("the test kernel for effects gravity")
    assert task == "compiling the test kernel for effects gravity, once per effect set"
    assert [(e.task, e.completed, e.total, e.unit) for e in events] == [
        (task, 0.0, 1.0, "kernels"),
        (task, 1.0, 1.0, "kernels"),
    ]
    assert spans.compiled == 1 and spans.seconds > 0
    # the same source loaded again: numba finds the machine code in its cache
    again = load(path, f"{package}_again")
    events.clear()
    with compile_notice(events.append, again.CompilingEngine(), "gravity") as spans:
        assert again.triple(2.0) == 6.0
    assert events == [] and spans.compiled == 0


def test_compiles_of_other_packages_are_not_the_engines(engine_file, tmp_path):
    path, package = engine_file
    engine = load(path, f"{package}_engine")
    other = tmp_path / "other_kernel.py"
    other.write_text("from numba import njit\n\n@njit(cache=True)\ndef f(x):\n    return x + 1\n")
    foreign = load(other, f"other_{package}")
    events = []
    with compile_notice(events.append, engine.CompilingEngine(), "gravity"):
        assert foreign.f(1) == 2
    assert events == []


NOT_YET_IMPORTED = """
import importlib.util, sys
from granflow.compile_notice import compile_notice
assert "numba" not in sys.modules
spec = importlib.util.spec_from_file_location(sys.argv[2], sys.argv[1])
events = []

class Engine:  # (compile_notice asks an engine only what it compiles and its module)
    def compiles(self, config):
        return "the test kernel"

Engine.__module__ = sys.argv[2]
with compile_notice(events.append, Engine(), None) as spans:
    assert "numba" not in sys.modules  # the notice imports nothing
    module = importlib.util.module_from_spec(spec)
    sys.modules[sys.argv[2]] = module
    spec.loader.exec_module(module)  # imports numba
    assert module.triple(2.0) == 6.0
assert spans.compiled == 1, spans.compiled
print(len(events))
"""


def test_a_compile_is_announced_when_numba_is_imported_inside_the_block(engine_file):
    """A run whose kernels were built ahead of time never imports numba, so the notice does
    not import it either: it listens from the moment numba is imported, if it is."""
    import subprocess

    path, package = engine_file
    done = subprocess.run(
        [sys.executable, "-c", NOT_YET_IMPORTED, str(path), f"{package}_late"],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["2"]  # running (0 of 1) and done (1 of 1)


def test_nothing_is_listened_to_without_a_listener_or_a_compiling_engine(engine_file):
    path, package = engine_file
    engine = load(path, f"{package}_engine")
    with compile_notice(None, engine.CompilingEngine(), "gravity") as spans:
        assert engine.triple(1.0) == 3.0
    assert spans is None

    class Quiet(engine.CompilingEngine):
        def compiles(self, config):
            return None

    events = []
    with compile_notice(events.append, Quiet(), "gravity") as spans:
        pass
    assert spans is None and events == []


def test_the_cli_prints_the_whole_message_once(capsys):
    from granflow.commands._common import progress_bar
    from granflow.compile_notice import UNIT
    from granflow.progress import ProgressEvent

    effects = ", ".join(f"effect_{i}" for i in range(12))  # wider than any terminal default
    task = compile_task(f"the test kernel for effects {effects}")
    with progress_bar("simulate") as progress:
        for done, known in [(0, 1), (1, 1), (1, 2), (2, 2)]:
            progress(ProgressEvent(task, done, known, unit=UNIT))
    lines = capsys.readouterr().err.splitlines()
    assert lines.count(task) == 1


def test_granflow_compile_warms_a_preset_as_the_reproduction_runs_it():
    """`make install` compiles the paper preset with `granflow compile`; `granflow reproduce`
    runs it with the contact stress measured (another kernel), so that is what is warmed;
    other scenes are warmed as they are."""
    from pathlib import Path

    from granflow.commands.compile_cmd import scene_as_run
    from granflow.reproduce.pipeline import preset_path

    root = Path(__file__).resolve().parents[2]
    assert scene_as_run(preset_path("paper")).profile.contact_stress
    assert scene_as_run(root / "granflow" / "presets" / "mn01_quick.toml").profile.contact_stress
    example = scene_as_run(root / "examples" / "mn01.toml")
    assert example.profile is None or not example.profile.contact_stress


def test_granflow_compile_of_several_scenes_reports_each_in_the_order_given(tmp_path):
    """Several scenes are warmed side by side (a process each, where there are cores); each
    gets its line, in the order given. MN01's kernels are in the cache (`make install` compiles
    them), so the workers only load them."""
    import shutil
    import subprocess
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    copy = tmp_path / "copy_of_mn01.toml"
    shutil.copy(root / "examples" / "mn01.toml", copy)
    done = subprocess.run(
        [sys.executable, "-m", "granflow", "compile", root / "examples" / "mn01.toml", copy],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    lines = [line.split(": ", 1) for line in done.stderr.splitlines() if ".toml: " in line]
    assert [name for name, _ in lines] == ["mn01.toml", "copy_of_mn01.toml"]
    for _, state in lines:
        cache, _, ahead = state.partition("; ")
        assert cache == "kernels already in the cache" or cache.startswith("compiled in ")
        # (granflow_dem.ahead; tests/core/test_ahead.py)
        assert ahead.startswith(("built ahead of time", "not built ahead of time")), state


def test_granflow_compile_checks_every_scene_before_it_compiles_any(tmp_path):
    import subprocess
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    bad = tmp_path / "bad.toml"
    text = (root / "examples" / "mn01.toml").read_text()
    bad.write_text(text.replace("[engine.contact]", "[engine.contact]\nstifness = 3", 1))
    done = subprocess.run(
        [sys.executable, "-m", "granflow", "compile", root / "examples" / "mn01.toml", bad],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 2, done.stderr
    assert "bad.toml" in done.stderr and "stifness" in done.stderr
    assert "compiled" not in done.stderr and "cache" not in done.stderr
