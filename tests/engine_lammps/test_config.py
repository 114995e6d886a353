"""The lammps engine's scene config and its translation to LAMMPS commands (no LAMMPS needed)."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from click.testing import CliRunner
from granflow_dem import DEMEngine
from granflow_engine_lammps import LammpsConfig, LammpsEngine, LammpsScene
from granflow_engine_lammps.script import lammps_gamma_n

from granflow.config import validate
from granflow.contact import restitution
from granflow.errors import ConfigError


def config(**section) -> LammpsConfig:
    return validate(LammpsConfig, section, source="scene.toml", prefix="engine")


def small(**extra) -> dict:
    scene = {"domain": {"length": 30.0}, "particles": {"count": 40}, "contact": {"k_n": 2e4}}
    for key, value in extra.items():
        scene[key] = {**scene.get(key, {}), **value} if isinstance(value, dict) else value
    return scene


def test_pair_style_follows_the_damping_convention():
    assert config().pair_style == "granular"
    assert config(contact={"damping_convention": "lammps"}).pair_style == "gran/hooke/history"
    assert config(pair_style="gran/hooke/history", contact={"damping_convention": "lammps"})


@pytest.mark.parametrize(
    ("section", "key", "words"),
    [
        ({"effects": ["gravity", "normal_contact", "periodic_x", "lid"]}, "engine", "lid"),
        (
            {"effects": ["gravity", "normal_contact", "periodic_x", "flat_wall"]},
            "engine",
            "flat_wall",
        ),
        ({"effects": ["gravity", "normal_contact", "bumpy_base"]}, "engine", "periodic_x"),
        ({"base": {"layout": "disordered"}}, "engine", "disordered"),
        ({"contact": {"onset_quadrature": True}}, "engine.contact.onset_quadrature", "onset"),
        ({"pair_style": "gran/hooke/history"}, "engine", "damping_convention"),
        ({"mpi_ranks": 0}, "engine.mpi_ranks", "greater than or equal to 1"),
    ],
)
def test_what_lammps_cannot_do_is_refused_by_name(section, key, words):
    with pytest.raises(ConfigError) as err:
        config(**section)
    message = str(err.value)
    assert f"{key}:" in message and words in message and "scene.toml" in message


def test_gran_hooke_history_gets_one_gamma_n_and_its_restitutions():
    cfg = config(**small(contact={"damping_convention": "lammps", "e_n": 0.7}))
    scene = LammpsScene.build(cfg, seed=1)
    style, coeff = scene.pair_commands()
    words = style.split()
    assert words[:2] == ["pair_style", "gran/hooke/history"] and coeff == "pair_coeff * *"
    k_n, k_t, gamma_n, gamma_t, mu, dampflag = map(float, words[2:8])
    assert (k_n, k_t, mu, gamma_t, dampflag) == pytest.approx((2e4, 2e4 * 2 / 7, 0.5, 0, 0))
    # LAMMPS's dashpot force is m_eff gamma_n d(delta)/dt: flow-flow m_eff = 1/2 gets e_n,
    # a flowing disk on a frozen base disk (m_eff = 1) gets less (docs/dem.md "Physics",
    # the lammps convention)
    assert gamma_n == pytest.approx(lammps_gamma_n(0.7, 2e4, 0.5), rel=1e-15)
    assert restitution(k_n, gamma_n * 0.5, 0.5) == pytest.approx(0.7, rel=1e-12)
    assert restitution(k_n, gamma_n * 1.0, 1.0) == pytest.approx(0.6, abs=0.005)
    assert scene.numbers.pair_types["flow-fixed (lightest)"]["e_n"] == pytest.approx(
        restitution(k_n, gamma_n, 1.0), rel=1e-12
    )


def test_granular_style_has_per_pair_restitution_and_tangential_ratio():
    cfg = config(**small(contact={"e_n": 0.8, "gamma_t_ratio": 0.5, "mu": 0.3}))
    (style, coeff) = LammpsScene.build(cfg, seed=1).pair_commands()
    assert style == "pair_style granular"
    words = coeff.split()
    assert words[3:5] == ["hooke", "20000"] and float(words[5]) == 0.8
    i = words.index("linear_history")
    assert [float(w) for w in words[i + 1 : i + 4]] == pytest.approx([2e4 * 2 / 7, 0.5, 0.3])
    assert words[-2:] == ["damping", "coeff_restitution"]


def test_clipping_and_no_friction_translate():
    clipped = config(**small(contact={"clip_normal_force": True, "damping_convention": "lammps"}))
    assert LammpsScene.build(clipped, 1).pair_commands()[0].endswith(" limit_damping")
    clipped = config(**small(contact={"clip_normal_force": True}))
    assert LammpsScene.build(clipped, 1).pair_commands()[1].endswith(" limit_damping")
    frictionless = config(
        **small(effects=["gravity", "normal_contact", "rotation", "bumpy_base", "periodic_x"])
    )
    coeff = LammpsScene.build(frictionless, 1).pair_commands()[1].split()
    i = coeff.index("linear_history")
    assert float(coeff[i + 3]) == 0.0  # mu = 0: no tangential force at all


def test_no_rotation_integrates_translation_only():
    cfg = config(
        **small(
            effects=["gravity", "normal_contact", "tangential_friction", "bumpy_base", "periodic_x"]
        )
    )
    setup = LammpsScene.build(cfg, 1).setup_commands(
        frame_every=10, sample_every=0, observable_every=10
    )
    assert "fix integrate flow nve  # no rotation effect: spins stay 0" in setup
    assert not any("nve/sphere" in line for line in setup)


def test_initial_state_and_dt_are_the_dem_engines():
    """Same scene and seed: both engines start from the same particles with the same dt."""
    from granflow_dem.simulation import Simulation

    cfg = config(**small(particles={"polydispersity": 0.2}))
    dem_cfg = validate(
        DEMEngine.Config, small(particles={"polydispersity": 0.2}), source="s", prefix="engine"
    )
    scene = LammpsScene.build(cfg, seed=7)
    frame = Simulation(dem_cfg, seed=7).frame()
    np.testing.assert_array_equal(scene.position, frame.position)
    np.testing.assert_array_equal(scene.velocity, frame.velocity)
    np.testing.assert_array_equal(scene.diameter, frame.diameter)
    np.testing.assert_array_equal(scene.fixed, frame.fixed)
    np.testing.assert_array_equal(scene.ids, frame.ids)
    np.testing.assert_allclose(scene.mass, frame.mass, rtol=1e-15)
    assert scene.dt == Simulation(dem_cfg, seed=7).dt


def test_data_file_and_input_are_complete(tmp_path):
    cfg = config(**small(gravity={"sin_theta": 0.4}))
    scene = LammpsScene.build(cfg, seed=3)
    scene.write_data(tmp_path / "granflow.data")
    lines = (tmp_path / "granflow.data").read_text().splitlines()
    assert f"{scene.n_total} atoms" in lines
    atoms = lines[lines.index("Atoms # sphere") + 2 : lines.index("Velocities") - 1]
    table = np.array([line.split() for line in atoms], float)
    np.testing.assert_array_equal(table[:, 0], np.arange(1, scene.n_total + 1))
    np.testing.assert_array_equal(table[:, 1], np.where(scene.fixed, 2, 1))
    np.testing.assert_array_equal(table[:, 4:6], scene.position)
    setup = scene.setup_commands(frame_every=5, sample_every=7, observable_every=3)
    gravity = [line for line in setup if line.startswith("fix gravity")][0].split()
    assert [float(v) for v in gravity[6:8]] == pytest.approx([0.4, -math.sqrt(1 - 0.16)])
    assert any(line.startswith("set type 1 density/disc") for line in setup)
    assert "dump frames all custom 5 frames.dump id type x y vx vy omegaz diameter mass" in setup
    assert any(line.startswith("dump samples all custom 7 ") for line in setup)


def test_importing_the_plugin_does_not_import_lammps():
    code = "import sys, granflow_engine_lammps; assert 'lammps' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_the_engine_needs_nothing_of_the_dem_engine():
    """The scene, its particles and contact numbers are the core's (granflow.scene)."""
    code = (
        "import sys; from granflow.config import validate; "
        "from granflow_engine_lammps import LammpsConfig, LammpsEngine, LammpsScene; "
        "cfg = validate(LammpsConfig, {'particles': {'count': 30}, 'domain': {'length': 30.0}}, "
        "source='t'); LammpsScene.build(cfg, 1); LammpsEngine().plan(cfg, 1); "
        "assert not [m for m in sys.modules if m.startswith('granflow_dem')], sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_plugins_command_lists_the_engine(lammps_registered):
    from granflow.cli import main

    result = CliRunner().invoke(main, ["plugins"])
    assert result.exit_code == 0, result.output
    assert "lammps" in result.output


def test_missing_lammps_says_how_to_install(monkeypatch, tmp_path):
    import builtins

    from granflow_engine_lammps import LammpsUnavailableError, simulate

    from granflow.run import RunSettings

    real_import = builtins.__import__

    def no_lammps(name, *args, **kwargs):
        if name == "lammps" or name.startswith("lammps."):
            raise ImportError("No module named 'lammps'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_lammps)
    monkeypatch.delitem(sys.modules, "lammps", raising=False)
    with pytest.raises(LammpsUnavailableError, match=r'pip install "granflow\[lammps\]"'):
        simulate(config(**small()), tmp_path / "run.h5", run=RunSettings(t_end=1))
    assert list(tmp_path.iterdir()) == []


def test_resume_is_refused(tmp_path):
    from granflow_engine_lammps import simulate

    with pytest.raises(ConfigError, match="cannot resume") as err:
        simulate(config(**small()), tmp_path / "run.h5", resume=tmp_path / "run.h5")
    assert err.value.key == "--resume"


def test_periodic_checkpoints_are_refused_by_name(tmp_path):
    from granflow_engine_lammps import simulate

    from granflow.run import RunSettings

    with pytest.raises(ConfigError, match="checkpoint") as err:
        simulate(config(**small()), tmp_path / "run.h5", run=RunSettings(checkpoint_interval=1.0))
    assert err.value.key == "run.checkpoint_interval"
    assert not (tmp_path / "run.h5").exists()


def test_plan_names_style_dt_and_ranks():
    from granflow.driver import plan
    from granflow.run import RunSettings

    lines = plan(LammpsEngine(), config(**small(), mpi_ranks=2), RunSettings(t_end=2.0, seed=1))
    text = "\n".join(lines)
    assert "granular hooke" in text and "dt = " in text and "mpiexec -n 2 lmp" in text
