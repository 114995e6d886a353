"""Both time loops zero forces and kick spins only for the particles whose force a step wrote
(a bit set per force buffer, SPARSE_FORCES), and the large-scene loop (THREADS kernel) kicks
each block of particles as soon as its forces are whole. Neither may change a number: marking
against the dense passes must agree bit for bit, in both loops, and so must a run cut into
calls of any length (the first step of a call kicks in a pass of its own, the last one does
not kick). Blocks of 16 particles make a 160-disk pile cross many block and part
boundaries."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from granflow_dem import effects
from granflow_dem import reorder as R
from granflow_dem import simulation as sim_module
from granflow_dem.config import SceneConfig
from granflow_dem.simulation import Simulation

from .conftest import assert_same_to_round_off

PILE = {
    "domain": {"length": 40.0},
    "particles": {"count": 160, "polydispersity": 0.2},
    "contact": {"k_n": 2e4},
    "gravity": {"sin_theta": 0.1},
}
STEPS = 16000  # landed: a pile with lasting base and pair contacts
STATE = ("x", "v", "w", "f", "tq", "pair_xi", "base_xi")

# two more threaded kernels compiled from edited templates (the costliest compiles of the
# suite, a quarter of its empty-cache time), a dense one-thread kernel, and 16000 steps each:
# `make test-slow`
pytestmark = pytest.mark.slow


def run(
    monkeypatch, sparse: bool, block: int | None, chunks: list[int], threads: int = 1
) -> Simulation:
    """The pile stepped with the force marks on or off (effects-table row SPARSE_FORCES): by
    the THREADS kernel with ``block`` particles a block (row FUSED_BLOCK), or, ``block``
    None, by the one-thread loop."""
    threaded = block is not None
    monkeypatch.setattr(R, "REORDER_MIN_FLOW", 1 if threaded else 10**9)
    tuning = {"sparse_forces": sparse, **({"fused_block": block} if threaded else {})}
    monkeypatch.setattr(
        sim_module, "kernel_flags", functools.partial(effects.kernel_flags, **tuning)
    )
    numerics = {"numerics": {"threads": threads}} if threaded else {}
    sim = Simulation(SceneConfig.model_validate({**PILE, **numerics}), seed=8)
    assert sim.flags.threads == threaded and sim.flags.sparse_forces == sparse
    for n in chunks:
        sim.advance(n)
    monkeypatch.undo()
    return sim


def assert_same_state(a: Simulation, b: Simulation) -> None:
    for name in STATE:
        np.testing.assert_array_equal(getattr(a.state, name), getattr(b.state, name))
    assert a.state.totals == b.state.totals


def test_marked_forces_match_the_dense_passes_bit_for_bit(monkeypatch):
    marked = run(monkeypatch, True, 16, [STEPS])
    # the dense passes, in calls of uneven length: every call starts with a kick of its own
    dense = run(monkeypatch, False, 16, [997] * (STEPS // 997) + [STEPS % 997])
    assert marked.contact_count > 10 and marked.state.step == dense.state.step == STEPS
    assert_same_state(marked, dense)


def test_short_calls_match_one_long_call_bit_for_bit(monkeypatch):
    long = run(monkeypatch, True, 16, [STEPS])
    short = run(monkeypatch, True, 16, [1, 2, 3] * 40 + [STEPS - 240])
    assert_same_state(long, short)


def test_small_blocks_match_the_one_thread_loop(monkeypatch):
    blocks = run(monkeypatch, True, 16, [STEPS])
    monkeypatch.setattr(R, "REORDER_MIN_FLOW", 10**9)
    serial = Simulation(SceneConfig.model_validate(PILE), seed=8)
    assert not serial.flags.threads
    serial.state.order = np.arange(serial.n_total)  # the same renumbering on both sides
    serial.advance(STEPS)
    assert_same_to_round_off(serial, blocks)


def test_the_one_thread_loop_marks_as_the_dense_passes_compute_bit_for_bit(monkeypatch):
    # the small scenes' loop marks too (SPARSE_FORCES is on for every scene): against its
    # dense passes, in calls of uneven length, with base and pair contacts and rotation
    marked = run(monkeypatch, True, None, [1, 2, 3] * 40 + [STEPS - 240])
    dense = run(monkeypatch, False, None, [997] * (STEPS // 997) + [STEPS % 997])
    assert marked.contact_count > 10 and marked.state.step == dense.state.step == STEPS
    assert_same_state(marked, dense)
