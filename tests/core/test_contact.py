"""The contact law's numbers every engine of the scene model steps with (granflow.contact)."""

import math

import pytest

from granflow.contact import contact_numbers, contact_time, gamma_for, restitution
from granflow.scene import Scene


@pytest.mark.parametrize(("k_n", "t_c"), [(1e4, 0.02236), (1e5, 0.007070), (1e6, 0.002236)])
def test_contact_time_of_two_unit_disks_at_e_n_0_7(k_n, t_c):
    """Hand-computed values for e_n = 0.7, m_eff = 1/2 (docs/dem.md, "Physics")."""
    gamma = gamma_for(0.7, k_n, 0.5)
    assert contact_time(k_n, gamma, 0.5) == pytest.approx(t_c, rel=2e-4)
    assert restitution(k_n, gamma, 0.5) == pytest.approx(0.7, rel=1e-12)


def test_dt_and_the_restitution_of_each_pair_type():
    per_pair = contact_numbers(Scene(), 1.0, has_fixed=True)
    assert per_pair.dt == pytest.approx(per_pair.t_c_min / 50, rel=1e-15)
    assert {round(p["e_n"], 12) for p in per_pair.pair_types.values()} == {0.7}
    lammps = Scene.model_validate({"contact": {"damping_convention": "lammps"}})
    numbers = contact_numbers(lammps, 1.0, has_fixed=True)
    base = numbers.pair_types["flow-fixed (lightest)"]
    assert base["m_eff"] == 1.0 and base["e_n"] == pytest.approx(0.60, abs=0.005)
    # one damping rate for all pairs: gamma_n / m_eff is the flow-flow pair's
    flow = numbers.pair_types["flow-flow (lightest)"]
    assert base["gamma_n"] / base["m_eff"] == pytest.approx(flow["gamma_n"] / flow["m_eff"])
    assert flow["e_n"] == pytest.approx(0.7, rel=1e-12)
    assert math.isfinite(numbers.dt)
