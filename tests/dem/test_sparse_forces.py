"""The large-scene loop (THREADS kernel) zeroes forces and kicks spins only for the particles
whose force a step wrote (a bit set per force buffer), and kicks each block of particles as
soon as its forces are whole. Neither may change a number: marking against the dense passes
must agree bit for bit, and so must a run cut into calls of any length (the first step of a
call kicks in a pass of its own, the last one does not kick). Blocks of 16 particles make a
160-disk pile cross many block and part boundaries."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest
from granflow_dem import compose
from granflow_dem import reorder as R
from granflow_dem import simulation as sim_module
from granflow_dem.config import SceneConfig
from granflow_dem.simulation import Simulation

from .conftest import assert_same_to_round_off

TEMPLATE = (Path(compose.__file__).parent / "_step_template.py").read_text()
PILE = {
    "domain": {"length": 40.0},
    "particles": {"count": 160, "polydispersity": 0.2},
    "contact": {"k_n": 2e4},
    "gravity": {"sin_theta": 0.1},
}
STEPS = 16000  # landed: a pile with lasting base and pair contacts

# two more threaded kernels compiled from edited templates (the costliest compiles of the
# suite, a quarter of its empty-cache time) and 16000 steps each: `make test-slow`
pytestmark = pytest.mark.slow


def variant(sparse: bool, block: int) -> str:
    """The step template with the force marks on or off and ``block`` particles a block."""
    text = TEMPLATE.replace("SPARSE_FORCES = THREADS\n", f"SPARSE_FORCES = {sparse}\n")
    text = text.replace("FUSED_BLOCK = 1024\n", f"FUSED_BLOCK = {block}\n")
    assert text.count(f"SPARSE_FORCES = {sparse}\n") == 1
    assert text.count(f"FUSED_BLOCK = {block}\n") == 1
    return text


def run(monkeypatch, template: str | None, chunks: list[int], threads: int = 1) -> Simulation:
    monkeypatch.setattr(R, "REORDER_MIN_FLOW", 1)
    if template is not None:
        monkeypatch.setattr(
            sim_module, "kernels_for", functools.partial(compose.kernels_for, template=template)
        )
    cfg = SceneConfig.model_validate({**PILE, "numerics": {"threads": threads}})
    sim = Simulation(cfg, seed=8)
    assert sim.flags.threads
    for n in chunks:
        sim.advance(n)
    monkeypatch.undo()
    return sim


def test_marked_forces_match_the_dense_passes_bit_for_bit(monkeypatch):
    marked = run(monkeypatch, variant(True, 16), [STEPS])
    # the dense passes, in calls of uneven length: every call starts with a kick of its own
    dense = run(monkeypatch, variant(False, 16), [997] * (STEPS // 997) + [STEPS % 997])
    assert marked.contact_count > 10 and marked.state.step == dense.state.step == STEPS
    for name in ("x", "v", "w", "f", "tq", "pair_xi", "base_xi", "acc"):
        np.testing.assert_array_equal(getattr(marked.state, name), getattr(dense.state, name))


def test_short_calls_match_one_long_call_bit_for_bit(monkeypatch):
    long = run(monkeypatch, variant(True, 16), [STEPS])
    short = run(monkeypatch, variant(True, 16), [1, 2, 3] * 40 + [STEPS - 240])
    for name in ("x", "v", "w", "f", "tq", "pair_xi", "base_xi", "acc"):
        np.testing.assert_array_equal(getattr(long.state, name), getattr(short.state, name))


def test_small_blocks_match_the_one_thread_loop(monkeypatch):
    blocks = run(monkeypatch, variant(True, 16), [STEPS])
    monkeypatch.setattr(R, "REORDER_MIN_FLOW", 10**9)
    serial = Simulation(SceneConfig.model_validate(PILE), seed=8)
    assert not serial.flags.threads
    serial.state.order = np.arange(serial.n_total)  # the same renumbering on both sides
    serial.advance(STEPS)
    assert_same_to_round_off(serial, blocks)
