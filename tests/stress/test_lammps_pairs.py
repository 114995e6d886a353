"""The contact stress from real LAMMPS files: a frictional pile that LAMMPS settled at rest on a
bumpy slope, read as its ``dump custom`` plus a ``dump local`` of every contact
(granflow_reader_lammps.pairs). A static pile carries its weight exactly: S_yx = sin θ W and
S_yy = −cos θ W in every layer, whatever the contact law; the couple-stress balance holds up to
the angular momentum that LAMMPS's torques do not conserve (they use the full radius as lever
arm, so a contact's two torques add to (R_i + R_j)(n × f_t), not r (n × f_t))."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from granflow.constitutive import balances
from granflow.data import SceneMeta
from granflow.errors import InputFileError
from granflow.profiling import ProfileSettings, profile_frames

from .balance import assert_pile_carries_its_weight
from .lammps_pile import settled_pile


def _read(atoms, pairs, sin_theta, **extra):
    from granflow_reader_lammps import LammpsDumpConfig, LammpsDumpReader

    cfg = LammpsDumpConfig(base_types=[2], pairs=[pairs], sin_theta=sin_theta, **extra)
    return list(LammpsDumpReader().frames([atoms], cfg))


@pytest.fixture(scope="module")
def pile(tmp_path_factory):
    folder = tmp_path_factory.mktemp("lammps_pile")
    atoms, pairs = settled_pile(folder, sin_theta=0.2)
    return atoms, pairs, _read(atoms, pairs, 0.2)[-1]


def test_a_lammps_pile_on_a_slope_carries_its_weight_exactly(pile):
    *_, frame = pile
    assert np.abs(frame.velocity).max() < 1e-8  # at rest
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # one frame: no error bars
        ps = profile_frames([frame], ProfileSettings(), SceneMeta(sin_theta=0.2))
    # every layer, to round-off
    b, loaded = assert_pile_carries_its_weight(ps, rel=1e-9, layers=5)
    # spin: exact but for LAMMPS's lever arm, Σ |R_i + R_j - r| |n x f_t| per area at most
    c = frame.contacts
    r = np.hypot(*c.branch.T)
    R = 0.5 * frame.diameter
    lever = R[c.i] + R[c.j] - r
    ft = np.abs(c.branch[:, 0] * c.force[:, 1] - c.branch[:, 1] * c.force[:, 0]) / r
    bound = np.sum(np.abs(lever) * ft) / (frame.box.length[0] * ps.layer_width)
    couple = np.max(np.abs(ps.fields["couple_stress_yz"].mean))
    assert np.max(np.abs(b["spin"].residual[loaded])) <= bound < 0.05 * couple
    assert np.max(np.abs(b["spin"].residual[loaded])) < 0.01 * couple


def test_pair_dump_problems_name_the_file_and_the_step(pile, tmp_path):
    atoms, pairs, _ = pile
    text = pairs.read_text()
    renamed = tmp_path / "renamed.dump"
    renamed.write_text(text.replace(" ftx ", " shear_x "))
    with pytest.raises(InputFileError, match="no column 'ftx'"):
        _read(atoms, renamed, 0.2)
    # mapping the renamed column by role reads it again
    frame = _read(atoms, renamed, 0.2, pair_columns={"ftx": "shear_x"})[-1]
    assert frame.contacts.n_contacts > 0
    other_step = tmp_path / "other_step.dump"
    lines = text.splitlines()
    lines[1] = str(int(lines[1]) + 7)
    other_step.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputFileError, match="timestep"):
        _read(atoms, other_step, 0.2)
    with pytest.raises(InputFileError, match="not found"):
        _read(atoms, tmp_path / "missing.dump", 0.2)
    with pytest.raises(InputFileError, match="atom dump"):
        _read(atoms, atoms, 0.2)  # an atom dump given as the pair dump


def test_lumping_the_contacts_at_the_centres_breaks_the_balance_layer_by_layer(pile):
    """What the branch split changes: the same contacts put half at each centre (the
    per-particle virial) miss S_yy = −cos θ W by several per cent in every layer of this pile,
    and more where the packing is layered; split along the branches they meet it to round-off."""
    from granflow.profiling import LayerAccumulator
    from granflow.stress import C_YY, LayerGrid, contact_layer_sums

    *_, frame = pile
    acc = LayerAccumulator(ProfileSettings(), SceneMeta(sin_theta=0.2))
    acc.add(frame)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ps = acc.result()
    g = acc.layer_grid(frame)
    grid = LayerGrid(g.y_lo, g.width, ps.y.size)
    area = frame.box.length[0] * grid.width
    y = frame.position[:, 1]
    want = -SceneMeta(sin_theta=0.2).cos_theta * ps.fields["weight_above"].mean
    loaded = ps.fields["weight_above"].mean > 0.05
    branch = contact_layer_sums(frame.contacts, y, grid)[:, C_YY] / area
    centres = contact_layer_sums(frame.contacts, y, grid, split="centres")[:, C_YY] / area
    assert np.max(np.abs(branch / want - 1)[loaded]) < 1e-9
    missed = np.abs(centres / want - 1)[loaded]
    assert np.min(missed) > 0.01 and np.max(missed) > 0.2


def _engine_scene(**top):
    from granflow_engine_lammps import LammpsConfig

    from granflow.config import validate

    section = {
        "domain": {"length": 16.0},
        "particles": {"count": 90},
        "contact": {"k_n": 2e4, "e_n": 0.1},
        "gravity": {"sin_theta": 0.15},
        **top,
    }
    return validate(LammpsConfig, section, source="t", prefix="engine")


def test_the_lammps_engine_measures_the_contact_stress_of_a_pile_on_the_fly(tmp_path):
    """The engine (one rank, in this process) reads LAMMPS's per-contact forces at every sample
    (`[profile] contact_stress = true`): a dissipative pile that has come to rest on the slope
    carries its weight in every loaded layer to round-off, as the reader path does above."""
    from granflow_engine_lammps import simulate

    from granflow.run import OnTheFlyProfile, RunSettings
    from granflow.schema import read_profiles

    from .lammps_pile import lammps_or_skip

    lammps_or_skip()
    section = {"sample_interval": 1.0, "t_start": 60.0, "contact_stress": True}
    profile = OnTheFlyProfile.from_section(section, source="t")
    out = tmp_path / "run.h5"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a pile at rest: "steady" tests on zero velocities
        simulate(_engine_scene(), out, run=RunSettings(t_end=80.0, seed=3), profile=profile)
    ps = read_profiles(out)
    assert np.nanmax(np.abs(ps.fields["u"].mean)) < 1e-9  # at rest
    b = balances(ps)
    loaded = ps.fields["weight_above"].mean > 0.05
    assert loaded.sum() >= 4
    assert np.max(b["yx"].relative[loaded]) < 1e-9
    assert np.max(b["yy"].relative[loaded]) < 1e-9
    couple = np.max(np.abs(ps.fields["couple_stress_yz"].mean))
    assert np.max(np.abs(b["spin"].residual[loaded])) < 0.01 * couple  # LAMMPS's lever arm


def test_contact_stress_from_a_lammps_run_on_several_ranks_is_refused_before_running(tmp_path):
    from granflow_engine_lammps import simulate

    from granflow.errors import ConfigError
    from granflow.run import OnTheFlyProfile, RunSettings

    profile = OnTheFlyProfile.from_section({"contact_stress": True}, source="t")
    out = tmp_path / "run.h5"
    with pytest.raises(ConfigError, match="in one piece"):
        simulate(_engine_scene(mpi_ranks=2), out, run=RunSettings(t_end=1.0), profile=profile)
    assert not list(tmp_path.iterdir())
