"""The Verlet list against brute force: every pair within reach + skin, nothing else, sorted."""

from __future__ import annotations

import numpy as np
from granflow_dem._kernels import build_pairs
from hypothesis import given, settings
from hypothesis import strategies as st


def brute_force_pairs(x, rad, n_flow, skin, length, periodic):
    """All (i, j), i < j, i flowing, with centre distance below r_i + r_j + skin (O(N^2))."""
    out = []
    for i in range(n_flow):
        for j in range(i + 1, x.shape[0]):
            dx = x[i, 0] - x[j, 0]
            if periodic:
                dx -= length * np.round(dx / length)
            dy = x[i, 1] - x[j, 1]
            if dx * dx + dy * dy < (rad[i] + rad[j] + skin) ** 2:
                out.append((i, j))
    return out


@settings(max_examples=150, deadline=None)
@given(
    n=st.integers(1, 120),
    length=st.floats(4.0, 40.0),
    height=st.floats(0.5, 30.0),
    periodic=st.booleans(),
    skin=st.floats(0.05, 0.5),
    seed=st.integers(0, 2**32 - 1),
    flier=st.booleans(),
)
def test_build_pairs_matches_brute_force(n, length, height, periodic, skin, seed, flier):
    rng = np.random.default_rng(seed)
    x = np.column_stack([rng.uniform(0, length, n), rng.uniform(-2.0, height, n)])
    if flier:
        x[0, 1] = 1e9  # far above the flow: one more entry in its column, not a taller grid
    rad = rng.uniform(0.2, 0.8, n)
    n_flow = int(rng.integers(1, n + 1))
    if periodic and length < 3 * (2 * rad.max() + skin):
        periodic = False
    pi, pj, ok = build_pairs(x, rad, n_flow, skin, length, periodic)
    assert ok
    got = list(zip(pi.tolist(), pj.tolist(), strict=True))
    assert got == sorted(got)  # the history transfer merges sorted lists
    assert got == brute_force_pairs(x, rad, n_flow, skin, length, periodic)


def test_build_pairs_refuses_non_finite_and_far_positions():
    rad = np.full(3, 0.5)
    for bad in (np.nan, np.inf, 1e17):
        x = np.array([[1.0, 1.0], [2.0, 1.0], [3.0, bad]])
        _, _, ok = build_pairs(x, rad, 3, 0.3, 10.0, True)
        assert not ok


def test_build_pairs_spread_far_in_x_without_periodicity():
    # a bounded box with one particle far out: the columns widen, the memory does not grow
    x = np.array([[0.0, 0.0], [0.9, 0.0], [5.0, 0.0], [1e12, 0.0]])
    rad = np.full(4, 0.5)
    pi, pj, ok = build_pairs(x, rad, 4, 0.3, 1.0, False)
    assert ok
    assert list(zip(pi.tolist(), pj.tolist(), strict=True)) == [(0, 1)]


def test_build_pairs_with_more_pairs_than_its_first_allocation():
    # 60 disks in a 3 x 3 patch with a skin of 4: every one of the 1770 pairs is within reach,
    # more than the 4 n + 1024 entries the scan is given first, so it counts and scans again
    rng = np.random.default_rng(3)
    n = 60
    x = rng.uniform(0.0, 3.0, (n, 2))
    rad = np.full(n, 0.5)
    pi, pj, ok = build_pairs(x, rad, n, 4.0, 100.0, False)
    assert ok
    got = list(zip(pi.tolist(), pj.tolist(), strict=True))
    assert len(got) == n * (n - 1) // 2 > 4 * n + 1024
    assert got == brute_force_pairs(x, rad, n, 4.0, 100.0, False)


def test_build_pairs_with_exactly_as_many_pairs_as_its_first_allocation():
    # 64 disks in a 3 x 3 patch (all 2016 pairs within reach at a skin of 4) and 184 more on a
    # line 5.5 apart (candidates of one another, none a pair): 248 disks, so the scan's first
    # arrays hold 4 n + 1024 = 2016 pairs, exactly as many as there are, and the candidates
    # scanned after the last pair must not take its place
    rng = np.random.default_rng(5)
    cluster = rng.uniform(0.0, 3.0, (64, 2))
    line = np.column_stack((20.0 + 5.5 * np.arange(184), np.zeros(184)))
    x = np.concatenate((cluster, line))
    n = x.shape[0]
    rad = np.full(n, 0.5)
    pi, pj, ok = build_pairs(x, rad, n, 4.0, 100.0, False)
    assert ok
    got = list(zip(pi.tolist(), pj.tolist(), strict=True))
    assert len(got) == 64 * 63 // 2 == 4 * n + 1024
    assert got == brute_force_pairs(x, rad, n, 4.0, 100.0, False)
