"""The one-thread boundary pass visits, of the particles listed near the base, only those whose
gap at the list build the distance moved since may have closed (kernel/admission.py). Each
call of the time loop admits them afresh from the true distance moved, and within a call the
admission grows with a bound on it, so a run cut into calls of other lengths admits other
particles at each step; none of it may change a number. (The admission's other check is the
numpy mirror, which tests every particle at every step: tests/dem/test_bookkeeping_mirror.py.)
"""

from __future__ import annotations

import numpy as np
import pytest
from granflow_dem.config import SceneConfig
from granflow_dem.simulation import Simulation

STATE = ("x", "v", "w", "f", "tq", "pair_xi", "base_j", "base_xi")
STEPS = 16000  # the pile has landed on the bumps: base contacts come and go


def landed(convention: str, chunks: list[int]) -> Simulation:
    contact = {"k_n": 2e4, "damping_convention": convention}
    if convention == "lammps":
        contact["onset_quadrature"] = False  # (the kernel the LAMMPS comparison runs)
    cfg = SceneConfig.model_validate(
        {
            "domain": {"length": 40.0},
            "particles": {"count": 160},
            "contact": contact,
            "gravity": {"sin_theta": 0.1},
        }
    )
    sim = Simulation(cfg, seed=3)
    for n in chunks:
        sim.advance(n)
    return sim


@pytest.mark.parametrize("convention", ["per_pair", "lammps"])
def test_a_run_cut_into_calls_of_any_length_ends_on_the_same_bits(convention):
    whole = landed(convention, [STEPS])
    rng = np.random.default_rng(0)
    cuts = []
    while sum(cuts) < STEPS:
        cuts.append(int(min(rng.choice([1, 1, 2, 5, 40, 333]), STEPS - sum(cuts))))
    cut = landed(convention, cuts)
    assert whole.state.step == cut.state.step == STEPS and len(cuts) > 40
    assert (whole.state.base_j[:, 0] >= 0).sum() >= 10  # disks holding base springs
    assert whole.state.totals.rebuilds >= 5
    for name in STATE:
        np.testing.assert_array_equal(getattr(cut.state, name), getattr(whole.state, name))
    assert cut.state.totals == whole.state.totals
