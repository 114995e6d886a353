"""The steady dense flows that the stress tests run with LAMMPS and with the built-in DEM, and
their checks: S_yx = sin θ W, S_yy = −cos θ W and the spin balance in every dense layer."""

from __future__ import annotations

import numpy as np

from granflow.constitutive import balances, dense_layers

#: two inclinations, two base geometries (touching base disks of diameter 1 and 2), two
#: restitutions; nothing in granflow was tuned to them
SCENES = {
    "sin0.38-base1-e0.7": dict(sin_theta=0.38, count=240, base_diameter=1.0, e_n=0.7, seed=7),
    "sin0.42-base2-e0.8": dict(sin_theta=0.42, count=300, base_diameter=2.0, e_n=0.8, seed=5),
}
#: the dense part: layers with at least this fraction of the densest layer's number density
DENSE = 0.8


#: the momentum balances of a dense flow whose contact sums are one snapshot per sample (the
#: LAMMPS engine): each layer within 8 %, 3.5 % on average, resolved to 7 % (``stderr``)
SNAPSHOTS = dict(worst=0.08, mean=0.035, stderr=0.07)
#: ... and integrated over every few steps (the built-in engine's default): within 3 % in
#: every dense layer (the issue's bar), 1.5 % on average, resolved to 3 %
INTEGRATED = dict(worst=0.03, mean=0.015, stderr=0.03)


def assert_dense_flow_balanced(ps, *, worst: float, mean: float, stderr: float) -> np.ndarray:
    """Every dense layer (ten at least) within 3.5 of its standard errors, those at most
    ``stderr`` of the weight, and the momentum balances within ``worst`` (``mean`` on average
    over the layers; SNAPSHOTS, INTEGRATED). Returns the dense layers."""
    dense = dense_layers(ps, DENSE)
    assert dense.sum() >= 10  # a dense flow over ten diameters deep
    for side, b in balances(ps).items():
        assert np.all(np.abs(b.pull[dense]) < 3.5), (side, b.pull[dense])  # balanced
        if side == "spin":  # C_yz changes sign in the flow: no relative measure
            continue
        rel_err = b.stderr[dense] / np.abs(b.predicted[dense])
        assert np.all(rel_err < stderr), (side, rel_err)  # resolved to a few per cent
        assert np.all(b.relative[dense] < worst), (side, b.relative[dense])
        assert np.mean(b.relative[dense]) < mean, (side, b.relative[dense])
    return dense


def assert_antisymmetry_resolved_at_the_base(ps, dense: np.ndarray, sigmas: float) -> None:
    """S_xy − S_yx in the lowest dense layer, where the base's torques act, differs from zero
    by more than ``sigmas`` of its standard errors (the micropolar signal of the issue)."""
    a = ps.fields["stress_antisymmetric"]
    k = int(np.flatnonzero(dense)[0])
    assert abs(a.mean[k]) > sigmas * a.stderr[k], (ps.y[k], a.mean[k], a.stderr[k])


def assert_pile_carries_its_weight(ps, *, rel: float, layers: int):
    """A static pile: S_yx = sin θ W and S_yy = −cos θ W within ``rel`` in every loaded layer
    (at least ``layers`` of them), and a stress that is not symmetric (friction and the bumpy
    base carry the down-slope weight, so the contacts are not central). Returns the balances
    and the loaded layers, for the spin balance, whose tolerance depends on the engine."""
    b = balances(ps)
    loaded = ps.fields["weight_above"].mean > 0.05
    assert loaded.sum() >= layers
    assert np.max(b["yx"].relative[loaded]) < rel
    assert np.max(b["yy"].relative[loaded]) < rel
    assert np.max(np.abs(ps.fields["stress_antisymmetric"].mean)) > 1e-2
    return b, loaded
