"""The sweep file: validation errors (file, key path, value, what is allowed; exit 2; no
output), axis expansion, cache keys, and --dry-run. No Dask needed here."""

from __future__ import annotations

import itertools

import pytest
from click.testing import CliRunner
from hypothesis import given
from hypothesis import strategies as st

from granflow.errors import ConfigError
from granflow.sweep.axes import expand
from granflow.sweep.plan import build_plan

GOOD = """\
[axes]
"engine.gravity.sin_theta" = [0.40, 0.45]
"run.seed" = [1, 2, 3]
[fit]
models = ["density"]
"""


def run_cli(cli, *args):
    return CliRunner().invoke(cli, ["sweep", *map(str, args)])


@pytest.mark.parametrize(
    ("body", "expected"),
    [
        ('colour = "red"\n[axes]\n"run.seed" = [1]\n', ["colour", "unknown key", "allowed keys"]),
        ('[axes]\n"seed" = [1, 2]\n', ["axes.seed", "SECTION.KEY", "engine, run, profile"]),
        ('[axes]\n"run.seed" = []\n', ["axes", "no values"]),
        ('[axes]\n"run.seed" = [1, 1]\n', ["axes.run.seed", "twice"]),
        ("[axes]\n", ["axes", "at least one axis"]),
        ('[axes]\n"run.seed" = 3\n', ["axes.run.seed", "list"]),
        (
            'combine = "zip"\n[axes]\n"run.seed" = [1, 2]\n"engine.contact.mu" = [0.5]\n',
            ["combine", "equal length", "run.seed has 2", "engine.contact.mu has 1"],
        ),
        ('combine = "mix"\n[axes]\n"run.seed" = [1]\n', ["combine", "'product'", "'zip'"]),
        (
            '[axes]\n"run.seed" = [1]\n[fit]\nmodels = ["densty"]\n',
            ["fit.densty.kind", "no model plugin named 'densty'", "density"],
        ),
        (
            '[axes]\n"run.seed" = [1]\n[fit]\nmodels = ["density"]\n[fit.micropolar]\n'
            "solver = 'stable'\n",
            ["fit.micropolar", "not in fit.models"],
        ),
        (
            '[axes]\n"run.seed" = [1]\n[fit]\nmodels = ["density"]\n[fit.density]\nweights = 1\n',
            ["fit.density.weights", "'stderr'", "'none'"],
        ),
        (
            '[axes]\n"run.seed" = [1]\n[set]\n"run.seed" = 2\n',
            ["set.run.seed", "both an axis and fixed"],
        ),
        (
            '[axes]\n"engine.contact.e_n" = [1.5, 2.0]\n',
            ["every run of the sweep is invalid", "engine.contact.e_n", "1.5"],
        ),
    ],
)
def test_bad_sweep_files_name_the_key_exit_2_and_write_nothing(
    tmp_path, make_sweep, cli, body, expected
):
    path = make_sweep(body)
    out = tmp_path / "out"
    result = run_cli(cli, path, "-o", out)
    assert result.exit_code == 2, result.output
    assert str(path) in result.output
    for text in expected:
        assert text in result.output.replace("\n", " "), (text, result.output)
    assert not out.exists()


def test_missing_base_scene_and_missing_seed_are_refused(tmp_path, make_sweep, cli, tiny_scene):
    path = tmp_path / "s.toml"
    path.write_text('scene = "nowhere.toml"\n[axes]\n"run.seed" = [1]\n')
    result = run_cli(cli, path, "-o", tmp_path / "out")
    assert result.exit_code == 2
    assert "scene" in result.output and "nowhere.toml" in result.output
    unseeded = tiny_scene.replace("seed = 1\n", "")
    path = make_sweep('[axes]\n"engine.contact.mu" = [0.3, 0.5]\n', scene=unseeded)
    result = run_cli(cli, path, "-o", tmp_path / "out")
    assert result.exit_code == 2 and "run.seed is unset" in result.output.replace("\n", " ")
    assert not (tmp_path / "out").exists()


def test_a_base_scene_without_profile_settings_is_refused(tmp_path, make_sweep, cli, tiny_scene):
    scene = tiny_scene[: tiny_scene.index("[profile]")]
    result = run_cli(cli, make_sweep(GOOD, scene=scene), "-o", tmp_path / "out")
    assert result.exit_code == 2 and "no profile section" in result.output.replace("\n", " ")


def test_product_order_and_zip():
    axes = {"a": [1, 2], "b": ["x", "y", "z"]}
    runs = expand(axes, "product", source="s")
    assert runs == [{"a": a, "b": b} for a in (1, 2) for b in ("x", "y", "z")]
    assert expand({"a": [1, 2], "b": [3, 4]}, "zip", source="s") == [
        {"a": 1, "b": 3},
        {"a": 2, "b": 4},
    ]


@given(st.lists(st.integers(1, 4), min_size=1, max_size=4))
def test_product_has_every_combination_once(lengths):
    axes = {f"k{i}": list(range(n)) for i, n in enumerate(lengths)}
    runs = expand(axes, "product", source="s")
    combos = {tuple(r.values()) for r in runs}
    assert len(runs) == len(combos) == int(__import__("math").prod(lengths))
    assert combos == set(itertools.product(*axes.values()))


def test_plan_resolves_every_run_through_simulate_and_keys_are_stable(tmp_path, make_sweep):
    path = make_sweep(GOOD + '[set]\n"run.t_end" = 24.0\n')
    plan = build_plan(path, tmp_path / "out")
    assert len(plan.runs) == 6
    first = plan.runs[0].task
    assert first.engine_cfg.gravity.sin_theta == 0.40 and first.run.seed == 1
    assert first.run.t_end == 24.0  # [set] applies to every run
    assert (
        plan.runs[5].task.engine_cfg.gravity.sin_theta == 0.45 and plan.runs[5].task.run.seed == 3
    )
    assert first.profile.settings.y_min == -0.5  # the scene's [profile] section is kept
    keys = [r.task.run_key for r in plan.runs]
    assert len(set(keys)) == 6
    again = build_plan(path, tmp_path / "elsewhere")
    assert [r.task.run_key for r in again.runs] == keys  # content, not location or time
    # a change in the fit settings changes the run key but not the simulation key
    changed = make_sweep(
        GOOD.replace(
            'models = ["density"]', "models = [\"density\"]\n[fit.density]\nweights = 'none'"
        )
        + '[set]\n"run.t_end" = 24.0\n',
        name="s2.toml",
    )
    other = build_plan(changed, tmp_path / "out")
    assert other.runs[0].task.sim_key == first.sim_key
    assert other.runs[0].task.run_key != first.run_key


def test_an_invalid_run_is_kept_in_the_plan_with_its_error(tmp_path, make_sweep):
    path = make_sweep('[axes]\n"engine.contact.e_n" = [0.7, 1.5]\n[fit]\nmodels = ["density"]\n')
    plan = build_plan(path, tmp_path / "out")
    assert plan.runs[0].task is not None and plan.runs[1].task is None
    assert "engine.contact.e_n" in plan.runs[1].error and "1.5" in plan.runs[1].error


def test_inline_scene_table(tmp_path, tiny_scene):
    import tomllib

    from granflow.config import to_toml

    scene = tomllib.loads(tiny_scene)
    path = tmp_path / "inline.toml"
    path.write_text(to_toml({"scene": scene, "axes": {"run.seed": [4, 5]}}))
    plan = build_plan(path, tmp_path / "out")
    assert [r.task.run.seed for r in plan.runs] == [4, 5]
    assert plan.resolved["scene"] == "(inline table)"


def test_dry_run_prints_the_resolved_sweep_and_the_plan(tmp_path, make_sweep, cli):
    import tomllib

    path = make_sweep('[axes]\n"engine.contact.e_n" = [0.7, 1.5]\n[fit]\nmodels = ["density"]\n')
    out = tmp_path / "out"
    result = run_cli(cli, path, "-o", out, "--dry-run", "--set", "combine=zip")
    assert result.exit_code == 0, result.output
    text, _, plan = result.output.partition("# plan:")
    resolved = tomllib.loads(text)
    assert resolved["combine"] == "zip" and resolved["fit"]["models"] == ["density"]
    assert resolved["profile"]["t_start"] == 5.0
    assert "run 0: engine.contact.e_n = 0.7: to run" in plan
    assert "run 1: engine.contact.e_n = 1.5: INVALID" in plan
    assert not out.exists()


def test_config_error_type_for_api_users(tmp_path, make_sweep):
    with pytest.raises(ConfigError, match="axes.seed"):
        build_plan(make_sweep('[axes]\n"seed" = [1]\n'), tmp_path / "out")


def test_nested_tables_and_set_overrides_address_key_paths(tmp_path, make_sweep):
    body = '[axes.run]\nseed = [1, 2]\n[fit]\nmodels = ["density"]\n'
    plan = build_plan(
        make_sweep(body),
        tmp_path / "out",
        ("axes.engine.gravity.sin_theta=[0.3, 0.5]", "set.run.t_end=21.0"),
    )
    assert list(plan.axes) == ["run.seed", "engine.gravity.sin_theta"]
    assert len(plan.runs) == 4 and plan.runs[3].task.engine_cfg.gravity.sin_theta == 0.5
    assert all(r.task.run.t_end == 21.0 for r in plan.runs)


def test_workers_and_scheduler_together_are_refused(tmp_path, make_sweep, cli):
    result = run_cli(
        cli, make_sweep(GOOD), "-o", tmp_path / "out", "--scheduler", "tcp://x:1", "--workers", 2
    )
    assert result.exit_code == 2 and "--workers" in result.output
    assert not (tmp_path / "out").exists()
