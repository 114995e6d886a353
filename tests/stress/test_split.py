"""The branch-line split of a contact between layers (granflow.stress): hand-worked cases,
the independent method-of-planes reference (tests/stress/reference.py) on random contacts, and
the centre-lumped variant."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from granflow.stress import (
    C_CYZ,
    C_RAMP,
    C_XX,
    C_XY,
    C_YX,
    C_YY,
    Contacts,
    LayerContactSums,
    LayerGrid,
    contact_layer_sums,
    split_branch,
)

from . import reference as ref

GRID = LayerGrid(y_lo=0.0, width=1.0, n_layers=3)


def pieces(y0, dy, grid=GRID):
    p = split_branch([y0], [dy], grid)
    return {int(k): (lam, mom, ramp) for k, lam, mom, ramp in
            zip(p.layer, p.length, p.moment, p.ramp, strict=True)}  # fmt: skip


@pytest.mark.parametrize(
    ("y0", "dy", "want"),
    [
        # worked by hand: y(s) = y0 + s dy; per layer (∫ds, ∫s ds, ∫(y(s) - y_k)/w ds)
        (0.5, 1.0, {0: (0.5, 0.125, 0.375), 1: (0.5, 0.375, 0.125)}),
        (1.5, -1.0, {1: (0.5, 0.125, 0.125), 0: (0.5, 0.375, 0.375)}),
        (0.25, 2.0, {0: (0.375, 0.0703125, 0.234375), 1: (0.5, 0.3125, 0.25),
                     2: (0.125, 0.1171875, 0.015625)}),
        (1.0, 0.0, {1: (1.0, 0.5, 0.0)}),  # on an edge: the layer above, as particles are binned
        (1.25, 0.0, {1: (1.0, 0.5, 0.25)}),
        (-0.5, 1.0, {0: (0.5, 0.375, 0.125)}),  # the part below the grid is not listed
        (2.5, 1.0, {2: (0.5, 0.125, 0.375)}),  # nor the part above it
        (0.2, 0.8, {0: (1.0, 0.5, 0.6)}),  # ends on an edge: nothing in the layer above
        (-2.0, 0.5, {}),
    ],
)  # fmt: skip
def test_split_by_hand(y0, dy, want):
    got = pieces(y0, dy)
    assert set(got) == set(want)
    for k, values in want.items():
        np.testing.assert_allclose(got[k], values, rtol=0, atol=1e-15)


def test_a_segment_inside_the_grid_is_split_whole():
    p = split_branch([0.1, 2.9, 1.0], [2.7, -2.8, 0.999], GRID)
    length = np.bincount(p.segment, weights=p.length)
    moment = np.bincount(p.segment, weights=p.moment)
    np.testing.assert_allclose(length, 1.0, rtol=1e-15)
    np.testing.assert_allclose(moment, 0.5, rtol=1e-15)


@given(  # no subnormals: the reference's midpoint y0 + dy/2 underflows there (dy/2 -> 0)
    y0=st.floats(-3, 8, allow_nan=False, allow_subnormal=False),
    dy=st.floats(-4, 4, allow_nan=False, allow_subnormal=False),
    y_lo=st.floats(-2, 2, allow_subnormal=False),
    w=st.floats(0.3, 2.0),
)
def test_split_matches_the_edge_walking_reference(y0, dy, y_lo, w):
    grid = LayerGrid(y_lo, w, 5)
    p = split_branch([y0], [dy], grid)
    got = {int(k): lam for k, lam in zip(p.layer, p.length, strict=True)}
    want = {}
    for k, s1, s2 in ref._pieces(y0, dy, y_lo, w, 5):
        want[k] = want.get(k, 0.0) + s2 - s1
    # where an edge lies within rounding of an end, the two place that end's sliver on either
    # side of it: a layer edge y_e is known to eps |y_e|, so its s = (y_e - y0) / dy to
    # eps (|y_e| + |y0|) / |dy| (y0 = 0.5, dy = 1e-12 against an edge at 0.5 + 1e-12: 2e-5)
    scale = abs(y0) + abs(y_lo) + 5 * w + abs(dy)
    tol = 1e-12 + (8 * np.finfo(float).eps * scale / abs(dy) if dy else 0.0)
    for k in set(got) | set(want):
        assert got.get(k, 0.0) == pytest.approx(want.get(k, 0.0), abs=tol)


def _random_contacts(rng, n_particles=30, k=40):
    y = rng.uniform(-1.5, 6.5, n_particles)
    i = rng.integers(0, n_particles, k)
    j = np.where(rng.random(k) < 0.15, -1, rng.integers(0, n_particles, k))
    branch = rng.normal(0, 0.7, (k, 2))
    force = rng.normal(0, 2.0, (k, 2))
    ti, tj = rng.normal(0, 1, k), np.where(j < 0, 0.0, rng.normal(0, 1, k))
    return y, Contacts(i, j, branch, force, ti, tj)


class _Frame:
    """The little of a frame the reference's layer_stress reads."""

    def __init__(self, y, length):
        self.position = np.column_stack([np.zeros_like(y), y])

        class _Box:
            pass

        self.box = _Box()
        self.box.length = np.array([length, np.inf])


def test_branch_sums_match_the_method_of_planes_reference():
    rng = np.random.default_rng(11)
    y, c = _random_contacts(rng)
    grid = LayerGrid(-1.0, 1.0, 7)
    got = contact_layer_sums(c, y, grid) / (12.0 * grid.width)
    found = [ref.Contact(int(a), int(b), tuple(br), tuple(f), float(t1), float(t2)) for
             a, b, br, f, t1, t2 in zip(c.i, c.j, c.branch, c.force, c.torque_i, c.torque_j,
                                        strict=True)]  # fmt: skip
    want = ref.layer_stress(_Frame(y, 12.0), found, grid.y_lo, grid.width, grid.n_layers)
    for col, name in ((C_XX, "xx"), (C_XY, "xy"), (C_YX, "yx"), (C_YY, "yy"),
                      (C_CYZ, "couple_yz"), (C_RAMP, "asym_ramp")):  # fmt: skip
        np.testing.assert_allclose(got[:, col], want[name], rtol=1e-12, atol=1e-13, err_msg=name)


def test_centre_lumping_puts_half_a_contact_at_each_centre():
    # particle 0 at y = 0.5 (layer 0), particle 1 at y = 2.5 (layer 2): the branch crosses
    # layer 1, which the lumped version leaves empty
    y = np.array([0.5, 2.5])
    c = Contacts(np.array([0]), np.array([1]), np.array([[0.3, 2.0]]), np.array([[1.0, -4.0]]),
                 np.array([0.2]), np.array([0.6]))  # fmt: skip
    lumped = contact_layer_sums(c, y, GRID, split="centres")
    branch = contact_layer_sums(c, y, GRID)
    np.testing.assert_allclose(lumped[:, C_YY], [-4.0, 0.0, -4.0])  # b_y f_y / 2 at each end
    np.testing.assert_allclose(branch[:, C_YY], [-2.0, -4.0, -2.0])  # λ = 1/4, 1/2, 1/4
    np.testing.assert_allclose(lumped[:, C_CYZ], [-0.2, 0.0, -0.2])  # ½ (τ_i − τ_j) b_y / 2
    np.testing.assert_allclose(lumped.sum(0)[:C_CYZ], branch.sum(0)[:C_CYZ])
    with pytest.raises(ValueError, match="split"):
        contact_layer_sums(c, y, GRID, split="nowhere")


def test_layer_contact_sums_average_over_their_interval():
    sums = np.arange(12.0).reshape(2, 6)
    np.testing.assert_allclose(LayerContactSums(GRID, sums, 4.0).mean(), sums / 4.0)
    np.testing.assert_allclose(LayerContactSums(GRID, sums, 0.0).mean(), sums)
    with pytest.raises(ValueError):
        LayerContactSums(GRID, sums[:, :3], 1.0)
    with pytest.raises(ValueError):
        Contacts(np.zeros(2, int), np.zeros(2, int), np.zeros((2, 2)), np.zeros((1, 2)),
                 np.zeros(2), np.zeros(2))  # fmt: skip
